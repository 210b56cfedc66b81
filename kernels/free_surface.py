"""Free-surface detection.

Two tests (walls count as neighbours in both):
- position divergence div r_i = -sum_j V r_ij . grad W_ij below ``threshold`` (Lee et al. 2008; d in
  the bulk, ~d/2 on a flat surface);
- for near-bulk candidates (div r < 0.95 d) the empty-umbrella scan of Marrone et al. 2010: i is on the
  surface when no neighbour j has |x_ij| < sqrt(2) s and |x_j - T| < s, with T = x_i + s n_i,
  n_i = -grad C_i / |grad C_i| and the scan radius s = dx (``numerics.free_surface_scan_radius`` x dx; Marrone's
  own radius is the smoothing length, 1.5 dx at h = 3 dx).  It catches particles a divergence threshold
  misses, such as the top row along a wall whose particles fill part of the support.  With s = dx it also
  flags interior particles of a lattice whose rows a strain has pulled more than ~1.4 dx apart.

A particle whose SPH density is at least 0.95 rho0 and whose support holds at least
``INTERIOR_MIN_FILL`` of a lattice's neighbour count is interior and never flagged: the cubic spline's
gradient vanishes at r -> 0, so a clump of particles has a small div r although it is dense, and making
it a p = 0 Dirichlet row would let the clump collapse further.  The count matters where a few particles
are squeezed together away from the bulk (the tip of a jet, a collapsing sheet): dense, but with no
surface neighbour such a clump is an island of interior rows that no Dirichlet value reaches, a singular
PPE (a 3D sheet's collapse jet blew up there: 11 particles 0.3 dx apart, CG to p ~ 1e26 Pa).
"""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_pair

wp.set_module_options({"enable_backward": False})

INTERIOR_MIN_FILL = 0.4  # of the lattice neighbour count: a flat free surface's particles have ~0.5


def _make_compute_free_surface(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_free_surface(
        particle_x: wp.array(dtype=wp.vec3),
        particle_divergence: wp.array(dtype=float),
        particle_density: wp.array(dtype=float),
        particle_color_grad: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        threshold: float,
        scan_radius: float,
        # outputs
        particle_free_surface: wp.array(dtype=wp.int32),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        div = particle_divergence[i]
        flag = int(0)
        scan = int(0)
        xi = particle_x[i]
        target = xi
        ratio = params.support / params.spacing
        lattice_count = 3.14159265 * ratio * ratio
        if params.dimension == 3:
            lattice_count = 4.18879020 * ratio * ratio * ratio
        full = float(neighbor_count[i]) >= INTERIOR_MIN_FILL * lattice_count
        if particle_density[i] >= 0.95 * params.rest_density and full:
            flag = 0
        elif div < threshold:
            flag = 1
        elif div < 0.95 * float(params.dimension):
            gc = particle_color_grad[i]
            gl = wp.length(gc)
            if gl > 1.0e-6 / params.spacing:
                target = xi - (scan_radius / gl) * gc
                scan = 1
        empty = int(1)
        if scan == 1:
            start = neighbor_start[i]
            k = start + lane * params.neighbor_stride
            end = start + neighbor_count[i] * params.neighbor_stride
            while k < end:
                xj = particle_x[neighbor_index[k]]
                if wp.length(xj - xi) < 1.41421356 * scan_radius:
                    if wp.length(xj - target) < scan_radius:
                        empty = 0
                k += stride * params.neighbor_stride
        if wp.static(rows):
            empty = wp.static(lane_ops.min)(empty)
        if lane == 0:
            if scan == 1 and empty == 1:
                flag = 1
            particle_free_surface[i] = flag

    return compute_free_surface


compute_free_surface, compute_free_surface_plain = row_kernel_pair(_make_compute_free_surface, "compute_free_surface")
