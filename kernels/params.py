"""Constants every pass reads, packed in one ``@wp.struct`` so kernels take a single argument."""

import warp as wp

from .lanes import THREADS, TILES, WARPS

wp.set_module_options({"enable_backward": False})


@wp.struct
class SphParams:
    fluid_count: int  # particles [0, fluid_count) are fluid, the rest are solid boundary particles
    dimension: int  # 2 or 3 (2D runs in the z = 0 plane)
    spacing: float  # lattice spacing dx [m]
    support: float  # kernel support radius h [m]
    kernel_norm: float  # cubic spline normalisation for h and the dimension
    volume: float  # particle volume V [m^d]: 1 / (lattice kernel sum), so sum_j V W_ij = 1 on the lattice
    mass: float  # particle mass m = rho0 V [kg]
    rest_density: float  # rho0 [kg/m^3]
    viscosity: float  # dynamic viscosity mu [Pa s]
    eta2: float  # (0.01 h)^2 [m^2], regularises 1/r^2 in Laplacian-type sums
    gravity: wp.vec3  # [m/s^2]
    # slot of neighbour m of particle i: neighbor_start[i] + m * neighbor_stride (1: compact rows, CSR;
    # NEIGHBOR_SLICE on the GPU's thread kernels: rows interleaved in slices, see kernels/neighbors.py)
    neighbor_stride: int
    # numerics.free_surface_condition = "ghost_fill": 1, and the full-lattice sum K of the PPE coefficients a_ij
    # (the diagonal of a bulk row), the weight of a surface row's missing support is K minus what it has
    ghost_fill: int
    ghost_diag: float
    # numerics.wall_velocity = "morris": the cap beta_max = 1.5 of (u_i - u_wall) / u_i; 0: walls at rest
    wall_velocity_cap: float


# Neighbour passes come in two forms.  The row kernel runs one block of ROW_LANES threads per particle:
# the lanes stride through the particle's neighbour row (coalesced loads, many in flight) and a tile
# reduction adds their parts; it wins on a GPU that a thread per particle cannot fill (small scenes, where
# every pass is one thread's chain of dependent loads).  Its ``_plain`` twin (a thread per particle, the
# same code with one lane) wins on large scenes and on the CPU.  On the CPU device a block is one thread,
# so both sum in list order; on the GPU the row kernel's lane sums differ from it by float32 rounding.
ROW_LANES = 32


def row_kernel(plain, warps=None):
    """Decorator: mark a kernel as the row form (TILES, kernels/lanes.py) of the thread-per-particle kernel
    ``plain``, with ``warps`` its WARPS twin (the same source with warp shuffles; CUDA only)."""

    def mark(kernel):
        kernel.dropsph_row_lanes = ROW_LANES
        kernel.dropsph_plain = plain
        kernel.dropsph_warps = warps
        return kernel

    return mark


def warps_kernel(function, name: str, source_module: str):
    """The WARPS form of a row kernel: built in a Warp module of its own, ``<source_module>_warps``, so that a
    CPU run (which never launches it) never builds its CUDA-only shuffles, and the tile module's hash is its own."""
    module = f"{source_module}_warps"
    wp.set_module_options({"enable_backward": False}, module=module)
    return wp.kernel(function, name=f"{name}_warps", module=module)


def row_kernel_pair(make, name: str):
    """The row kernel ``name``, its thread twin ``name + "_plain"`` and its warp twin ``name + "_warps"``, built
    from one source.

    ``make(form)`` (form: THREADS, TILES or WARPS of kernels/lanes.py) returns the kernel's Python function; its
    ``if wp.static(rows):`` branches (resolved when the kernel is built, so the other forms' code is never
    generated) take the particle and lane from ``wp.tid()``, stride by the form's ``lanes()`` and combine the
    lanes' parts with the form's ``sum`` / ``max`` / ``min`` (``lane_ops = row_ops(form)``, called as
    ``wp.static(lane_ops.sum)(x)``), or take one lane and stride 1.  Returns ``(row, plain)``, the row kernel
    marked as :func:`row_kernel` of ``plain`` with its warp twin.

    Warp infers a kernel's launch dimensionality from every ``wp.tid()`` unpacking in its source, dead
    ``wp.static`` branches included: ``i, lane = wp.tid()`` would make the thread form 2D and cost it the
    CPU's linear-index fast path (passes 3-14 % slower at 1e4 particles, measured).  So the factory calls
    the row form's ``tid`` through ``row_wp = wp if rows else None``, the warp module in the row forms only."""
    plain = wp.kernel(make(THREADS), name=f"{name}_plain")
    return row_kernel_forms(make, name, plain), plain


def row_kernel_forms(make, name: str, plain):
    """The row kernel ``name`` (TILES) with its warp twin (WARPS), both from ``make(form)`` as in
    :func:`row_kernel_pair`, for a thread twin ``plain`` written apart."""
    warps = warps_kernel(make(WARPS), name, make.__module__)
    return row_kernel(plain, warps)(wp.kernel(make(TILES), name=name))
