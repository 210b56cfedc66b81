"""Free-surface curvature of the Laplace-pressure model (p = sigma kappa on the free surface).

``numerics.curvature_estimator = "wide_normal"`` (``laplace_2d.toml``, ``square_relaxation_2d.toml``):

1. ``compute_wide_normals``: -grad c (stored unnormalised: |grad c| tells a thin sheet), whose direction is a
   smooth unit normal n_i = -grad c / |grad c|, of the colour function
   c = sum_j V W(r_ij, H) of the liquid with the wide support H = WIDE_SUPPORT_RATIO h, for every fluid
   particle on or next to the free surface (a free-surface particle, or one with a free-surface neighbour).
   With support h the colour gradient is noise one support deep; with 2h the normal field is defined and
   smooth over the whole neighbourhood of a surface particle.
2. ``compute_surface_curvature``: at each free-surface particle the divergence of that field by the
   renormalised (first-order consistent) SPH gradient over the fluid neighbours on its side (n_j . n_i > 0:
   not the far face of a thin sheet) whose normal has a direction (|grad c| at least DIRECTION_MIN of a flat
   surface's: the mid-plane of a sheet three particles thick has none, and its round-off unit normals made the
   flat faces of such a sheet read the curvature of its rims),

       kappa = tr(G L),  G = sum_j V (n_j - n_i) (x) grad W_ij,  L = (sum_j V (x_j - x_i) (x) grad W_ij)^-1,

   which is exact for a linear field even on the one-sided neighbourhood of a surface particle.  Exact for
   linear fields, it returns the curvature of the level set through the neighbourhood's kernel-weighted
   centroid, o = sum_j W_ij (x_j - x_i).n_i / sum_j W_ij below the particle (o < 0); the level set through
   x_i has kappa_i = kappa / (1 - kappa o / (d - 1)), and the surface, a depth
   delta = dx / 2 + max(0, max_j (x_j - x_i).n_i) further out (half a spacing beyond the outermost liquid
   along n), kappa_s = kappa_i / (1 + kappa_i delta / (d - 1)) (concentric level sets, (d - 1) / r).
   It falls back to the surface-layer estimate below where L does not exist (|det| < DET_MIN: a sheet one or
   two particles thick, a lone particle), where |grad c| is under WIDE_MIN_FRACTION of a flat surface's (a
   sheet thinner than ~2h), and where the layer estimate reads a radius under h / SMALL_RADIUS (a rim: a
   support of 2h cannot resolve it).

``"surface_layer"`` (the estimator before session 7): kappa = (d - 1) sum_j V (n_j - n_i).grad W_ij /
sum_j V (x_j - x_i).grad W_ij over the neighbours of the surface layer (|n| > threshold), with the support-h
normals of ``compute_normals`` (the far face of a sheet thinner than h counts: the flat faces of a sheet three
particles thick read kappa dx ~ 0.1 in 3D, 0.3 in 2D).  Its rows disagree (outer / middle / inner row 1.47 / 1.03
/ 0.44 of the exact curvature on a relaxed 2D drop at R/dx = 20) and its mean drifts with resolution (Laplace
pressure 1.043 / 0.967 / 0.929 at R/dx = 20 / 30 / 40).

Both estimators take fluid neighbours only (a wall is handled by the wetting terms).
"""

import warp as wp

from .cell_grid import cell_slot, query_start, query_stop
from .lanes import row_ops
from .params import SphParams, row_kernel_pair
from .sph_kernels import cubic_grad, cubic_w

wp.set_module_options({"enable_backward": False})

# kappa_layer h / (d - 1) above this (a rim, a thin sheet: radius < h / 0.6) takes the layer estimate
SMALL_RADIUS = 0.6
WIDE_MIN_FRACTION = 0.5  # |grad c| below this fraction of a flat surface's: a sheet thinner than ~2h, fall back
WIDE_SUPPORT_RATIO = 2.0  # H / h of the colour function behind the normals (1.5 is noisier: 2D R/dx 20 std x1.3)
DET_MIN = 0.02  # smallest |det L^-1| renormalised (a half space gives 0.25 in 2D, 0.125 in 3D; a sheet ~0)
# a wide normal under this fraction of a flat surface's |grad c| has no direction (its unit vector is round-off:
# the mid-plane of a sheet three particles thick, where the two faces' gradients cancel)
DIRECTION_MIN = 0.05
# cells whose gap to the query centre exceeds the wide support by this many cell widths are skipped: far more than
# the float32 rounding of the binning (x / width ~ 1e2, so ~1e-5), far less than a particle spacing
CULL_MARGIN = wp.constant(1.0e-3)


def flat_surface_gradient(support: float, dimension: int) -> float:
    """|grad c| [1/m] on the surface of a half-space of liquid, c = sum V W(r, support): the kernel's integral over
    the surface plane (numpy, at start-up)."""
    import numpy as np

    from .sph_kernels import cubic_w_host

    s = np.linspace(0.0, support, 4001)
    w = cubic_w_host(s, support, dimension)
    integrand = 2.0 * w if dimension == 2 else 2.0 * np.pi * s * w
    return float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(s)))


@wp.func
def near_free_surface(
    i: int,
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
):
    """Whether fluid particle i is free surface or has a free-surface fluid neighbour."""
    if particle_free_surface[i] != 0:
        return True
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        if j < params.fluid_count:
            if particle_free_surface[j] != 0:
                return True
    return False


@wp.func
def unit_or_zero(v: wp.vec3):
    length = wp.length(v)
    if length > 1.0e-30:
        return v / length
    return wp.vec3(0.0)


@wp.func
def wide_gradient_term(
    i: int, j: int, xi: wp.vec3, particle_x: wp.array(dtype=wp.vec3), params: SphParams, wide: float, wide_norm: float
):
    """V grad W(x_i - x_j, wide) for a fluid particle j other than i inside the wide support, else 0."""
    term = wp.vec3(0.0)
    if j < params.fluid_count and j != i:
        rij = xi - particle_x[j]
        r = wp.length(rij)
        if r < wide:
            term = params.volume * cubic_grad(rij, r, wide, wide_norm)
    return term


@wp.func
def cell_gap(u: float, c: int, lo: int, hi: int, dim: int):
    """Gap, in cell widths, between a query centre at u (its coordinate / cell width) and cell c of an axis whose
    query spans cells lo..hi: 0 inside the cell, and 0 where the span wraps the whole table (2D's z, a small table:
    the cell coordinate no longer says where its points are)."""
    if hi - lo + 1 >= dim:
        return 0.0
    return wp.max(wp.max(float(c) - u, u - float(c + 1)), 0.0)


@wp.func
def lane_offset(k: int, lane: int, stride: int):
    """Offset, in a cell whose first point is the query's k-th candidate, of the first point that ``lane`` of
    ``stride`` lanes takes when the query's n-th candidate is lane n % stride's (0 <= lane < stride)."""
    return (lane - k % stride + stride) % stride


def _wide_normals_grid(rows: bool):
    row_wp = wp if rows else None  # see row_kernel_pair: the row form's tid only
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_wide_normals(
        grid: wp.uint64,
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        wide: float,
        wide_norm: float,
        # outputs
        wide_normal: wp.array(dtype=wp.vec3),
    ):
        # the wp.HashGrid form (the grid holds every particle, fluid and wall); -grad c with grad c = sum V grad W.
        # Row form: every lane walks the query, each takes every block_dim-th candidate (the gathers and the
        # kernel gradients, the costly part of ~3400 candidates in 3D, are spread over the lanes)
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        if lane == 0:
            wide_normal[i] = wp.vec3(0.0)
        if not near_free_surface(i, particle_free_surface, neighbor_start, neighbor_count, neighbor_index, params):
            return
        xi = particle_x[i]
        grad_c = wp.vec3(0.0)
        query = wp.hash_grid_query(grid, xi, wide)
        j = int(0)
        k = int(0)
        while wp.hash_grid_query_next(query, j):
            if wp.static(rows):
                if k % stride == lane:
                    grad_c += wide_gradient_term(i, j, xi, particle_x, params, wide, wide_norm)
                k += 1
            else:
                grad_c += wide_gradient_term(i, j, xi, particle_x, params, wide, wide_norm)
        if wp.static(rows):
            grad_c = wp.static(lane_ops.sum)(grad_c)
        if lane == 0:
            wide_normal[i] = -grad_c

    return compute_wide_normals


def _wide_normals_cells(rows: bool):
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_wide_normals_cells(
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        wide: float,
        wide_norm: float,
        cell_width_inv: float,
        dims: wp.vec3i,
        cell_start: wp.array(dtype=wp.int32),
        cell_count: wp.array(dtype=wp.int32),
        cell_points: wp.array(dtype=wp.int32),
        # outputs
        wide_normal: wp.array(dtype=wp.vec3),
    ):
        # the CellGrid form (a CUDA frame loop), the same sum in the same order as compute_wide_normals (the query's
        # cells x fastest, then y, then z); row form: the lanes take every block_dim-th candidate, as the HashGrid
        # form's lanes do, so a frame loop's partial sums are the host-driven step's, bit for bit, on a GPU too.
        # Unlike a HashGrid query, a cell's points lie in one run of cell_points, so a lane jumps straight to its
        # own candidates (the k-th of the query is lane k % block_dim's) instead of walking all ~3400 in 3D
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        if lane == 0:
            wide_normal[i] = wp.vec3(0.0)
        if not near_free_surface(i, particle_free_surface, neighbor_start, neighbor_count, neighbor_index, params):
            return
        xi = particle_x[i]
        grad_c = wp.vec3(0.0)
        lo = query_start(xi, wide, cell_width_inv)
        hi = query_stop(xi, wide, cell_width_inv, dims, lo)
        u = xi * cell_width_inv  # the position in cell widths, as the grid binned it
        reach = wide * cell_width_inv + CULL_MARGIN
        k = int(0)
        for cz in range(lo[2], hi[2] + 1):
            gz = cell_gap(u[2], cz, lo[2], hi[2], dims[2])
            for cy in range(lo[1], hi[1] + 1):
                gy = cell_gap(u[1], cy, lo[1], hi[1], dims[1])
                for cx in range(lo[0], hi[0] + 1):
                    s = cell_slot(cx, cy, cz, dims)
                    gx = cell_gap(u[0], cx, lo[0], hi[0], dims[0])
                    # a cell wholly beyond the wide support adds only zero terms: skipped (the 5^3 box's
                    # corners, ~1/3 of its candidates in 3D), the same sum bit for bit
                    near = gx * gx + gy * gy + gz * gz < reach * reach
                    first = cell_start[s]
                    count = cell_count[s]
                    if near:  # the thread form: one lane, offset 0, stride 1
                        for m in range(first + lane_offset(k, lane, stride), first + count, stride):
                            grad_c += wide_gradient_term(i, cell_points[m], xi, particle_x, params, wide, wide_norm)
                    k += count
        if wp.static(rows):
            grad_c = wp.static(lane_ops.sum)(grad_c)
        if lane == 0:
            wide_normal[i] = -grad_c

    return compute_wide_normals_cells


# Row kernels (a block of lanes per particle, the GPU's small scenes) and their thread twins (``_plain``); the
# wide query visits ~3400 candidates per particle in 3D, one thread's serial chain of dependent loads
compute_wide_normals, compute_wide_normals_plain = row_kernel_pair(_wide_normals_grid, "compute_wide_normals")
compute_wide_normals_cells, compute_wide_normals_cells_plain = row_kernel_pair(
    _wide_normals_cells, "compute_wide_normals_cells"
)


def _surface_curvature(rows: bool):
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_surface_curvature(
        particle_x: wp.array(dtype=wp.vec3),
        particle_normal: wp.array(dtype=wp.vec3),
        wide_normal: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        normal_threshold: float,
        sigma: float,
        use_wide: int,
        wide_min: float,
        # outputs
        surface_pressure: wp.array(dtype=float),
    ):
        # surface_pressure = sigma kappa on free-surface particles (0 elsewhere); see the module docstring
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        if lane == 0:
            surface_pressure[i] = 0.0
        if particle_free_surface[i] == 0:
            return
        xi = particle_x[i]
        dim1 = float(params.dimension - 1)
        # surface-layer sums (the "surface_layer" estimator, and the fallback)
        ni = particle_normal[i]
        li = wp.length(ni)
        layer = li > normal_threshold
        nhat_i = wp.vec3(0.0)
        if layer:
            nhat_i = ni / li
        div_n = float(0.0)
        div_x = float(0.0)
        # renormalised-gradient sums of the wide normals (stored as -grad c: |grad c| tells a sheet thinner than 2h)
        wide_ok = use_wide != 0 and wp.length(wide_normal[i]) > wide_min
        wi = unit_or_zero(wide_normal[i])
        direction_min = wide_min * (DIRECTION_MIN / WIDE_MIN_FRACTION)  # |grad c| a neighbour's normal needs
        moment = wp.mat33(0.0)
        grad_n = wp.mat33(0.0)
        offset = float(0.0)
        weight = float(0.0)
        outward = float(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            k += stride * params.neighbor_stride
            if j < params.fluid_count:
                rij = xi - particle_x[j]
                r = wp.length(rij)
                gw = params.volume * cubic_grad(rij, r, params.support, params.kernel_norm)
                if layer:
                    nj = particle_normal[j]
                    lj = wp.length(nj)
                    if lj > normal_threshold:
                        div_n += wp.dot(nj / lj - nhat_i, gw)
                        div_x -= wp.dot(rij, gw)
                if wide_ok:
                    # a normal with a direction, on this side of the liquid (not the far face of a thin sheet)
                    wide_j = wide_normal[j]
                    length_j = wp.length(wide_j)
                    wj = wp.vec3(0.0)
                    if length_j > direction_min:
                        wj = wide_j / length_j
                    if wp.dot(wj, wi) > 0.0:
                        moment += wp.outer(-rij, gw)
                        grad_n += wp.outer(wj - wi, gw)
                        w = cubic_w(r, params.support, params.kernel_norm)
                        along = -wp.dot(rij, wi)
                        offset += w * along
                        weight += w
                        outward = wp.max(outward, along)
        if wp.static(rows):
            div_n = wp.static(lane_ops.sum)(div_n)
            div_x = wp.static(lane_ops.sum)(div_x)
            moment = wp.static(lane_ops.sum)(moment)
            grad_n = wp.static(lane_ops.sum)(grad_n)
            offset = wp.static(lane_ops.sum)(offset)
            weight = wp.static(lane_ops.sum)(weight)
            outward = wp.static(lane_ops.max)(outward)
        kappa = float(0.0)
        have = False
        if wide_ok and layer and div_x > 0.1:
            # a feature smaller than the wide support (a sheet's rim): the layer estimate resolves it, 2h does not
            if div_n / div_x * params.support > SMALL_RADIUS:
                wide_ok = False
        if wide_ok and weight > 0.0:
            if params.dimension == 2:
                moment[2, 2] = 1.0
            if wp.abs(wp.determinant(moment)) > DET_MIN:
                g = grad_n * wp.inverse(moment)
                kappa = g[0, 0] + g[1, 1] + g[2, 2]
                kappa = kappa / (1.0 - kappa * (offset / weight) / dim1)  # at x_i, not at the centroid
                depth = 0.5 * params.spacing + outward
                kappa = kappa / (1.0 + kappa * depth / dim1)  # at the surface
                have = True
        if not have and layer and div_x > 0.1:
            kappa = dim1 * div_n / div_x
            have = True
        if have and lane == 0:
            surface_pressure[i] = sigma * kappa

    return compute_surface_curvature


# row kernel (a block of lanes per particle: the GPU's small scenes) and its thread twin
compute_surface_curvature, compute_surface_curvature_plain = row_kernel_pair(
    _surface_curvature, "compute_surface_curvature"
)
