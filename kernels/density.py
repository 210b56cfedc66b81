"""One neighbour pass for the particle geometry: density, position divergence, colour gradient and the
kernel-gradient renormalisation matrix (Bonet & Lok 1999), counting wall particles as neighbours."""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_pair
from .sph_kernels import cubic_grad, cubic_w

wp.set_module_options({"enable_backward": False})


def _make_compute_geometry(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_geometry(
        particle_x: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        # outputs
        particle_density: wp.array(dtype=float),
        particle_divergence: wp.array(dtype=float),
        particle_color_grad: wp.array(dtype=wp.vec3),
        particle_renorm: wp.array(dtype=wp.mat33),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        xi = particle_x[i]
        h = params.support
        norm = params.kernel_norm
        vol = params.volume
        rho = float(0.0)
        if lane == 0:
            rho = params.mass * cubic_w(0.0, h, norm)
        div = float(0.0)
        grad_c = wp.vec3(0.0)
        m = wp.mat33(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            rij = xi - particle_x[j]
            r = wp.length(rij)
            rho += params.mass * cubic_w(r, h, norm)
            gw = cubic_grad(rij, r, h, norm)
            div -= vol * wp.dot(rij, gw)
            grad_c += vol * gw
            m += vol * wp.outer(gw, -rij)
            k += stride * params.neighbor_stride
        if wp.static(rows):
            rho = wp.static(lane_ops.sum)(rho)
            div = wp.static(lane_ops.sum)(div)
            grad_c = wp.static(lane_ops.sum)(grad_c)
            m = wp.static(lane_ops.sum)(m)
        if lane == 0:
            if params.dimension == 2:
                m[2, 2] = 1.0
            # Fall back to the plain gradient where the support is too empty to invert (isolated particles).
            renorm = wp.identity(3, dtype=float)
            det = wp.determinant(m)
            if det > 0.05:
                renorm = wp.inverse(m)
            particle_density[i] = rho
            particle_divergence[i] = div
            particle_color_grad[i] = grad_c
            particle_renorm[i] = renorm

    return compute_geometry


compute_geometry, compute_geometry_plain = row_kernel_pair(_make_compute_geometry, "compute_geometry")
