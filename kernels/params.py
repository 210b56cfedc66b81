"""Constants every pass reads, packed in one ``@wp.struct`` so kernels take a single argument."""

import warp as wp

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


def row_kernel(plain):
    """Decorator: mark a kernel as the row form of the thread-per-particle kernel ``plain``."""

    def mark(kernel):
        kernel.dropsph_row_lanes = ROW_LANES
        kernel.dropsph_plain = plain
        return kernel

    return mark


def row_kernel_pair(make, name: str):
    """The row kernel ``name`` and its thread twin ``name + "_plain"`` built from one source.

    ``make(rows)`` returns the kernel's Python function; its ``if wp.static(rows):`` branches (resolved when
    the kernel is built, so the other form's code is never generated) take the particle and lane from
    ``wp.tid()``, stride by ``wp.block_dim()`` and add the lanes' parts with tile sums, or take one lane
    and stride 1.  Returns ``(row, plain)``, the row kernel marked as :func:`row_kernel` of ``plain``.

    Warp infers a kernel's launch dimensionality from every ``wp.tid()`` unpacking in its source, dead
    ``wp.static`` branches included: ``i, lane = wp.tid()`` would make the thread form 2D and cost it the
    CPU's linear-index fast path (passes 3-14 % slower at 1e4 particles, measured).  So the factory calls
    the row form's ``tid`` through ``row_wp = wp if rows else None``, the warp module in the row form only."""
    plain = wp.kernel(make(False), name=f"{name}_plain")
    return row_kernel(plain)(wp.kernel(make(True), name=name)), plain
