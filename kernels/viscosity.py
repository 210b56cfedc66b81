"""Laminar viscosity of Morris et al. 1997 with no-slip walls: wall particles at rest, or (``params.wall_velocity_cap``
> 0, ``numerics.wall_velocity = "morris"``) Morris et al.'s artificial wall velocity u_w = -(d_w / d_i) u_i, so that
the velocity vanishes on the wall surface rather than at the wall particles: d_w is the wall particle's depth below
the surface, d_i the fluid particle's height above it, and u_i - u_w = beta u_i with beta = min(1 + d_w / d_i, cap)."""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_pair
from .sph_kernels import laplacian_factor

wp.set_module_options({"enable_backward": False})


def _make_eval_viscosity_morris(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def eval_viscosity_morris(
        particle_x: wp.array(dtype=wp.vec3),
        particle_v: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        wall_normal: wp.array(dtype=wp.vec3),
        wall_depth: wp.array(dtype=float),
        # outputs
        particle_acc: wp.array(dtype=wp.vec3),
    ):
        # a_i = sum_j m_j (mu_i + mu_j) / (rho_i rho_j) F_ij (u_i - u_j), with rho = rho0 (incompressible)
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        xi = particle_x[i]
        vi = particle_v[i]
        coeff = 2.0 * params.viscosity * params.volume / params.rest_density
        acc = wp.vec3(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            rij = xi - particle_x[j]
            r = wp.length(rij)
            vj = wp.vec3(0.0)
            if j < params.fluid_count:
                vj = particle_v[j]
            elif params.wall_velocity_cap > 0.0:
                w = j - params.fluid_count
                depth = wall_depth[w]
                height = wp.max(wp.dot(rij, wall_normal[w]) - depth, 1.0e-3 * params.spacing)
                vj = (1.0 - wp.min(1.0 + depth / height, params.wall_velocity_cap)) * vi
            acc += coeff * laplacian_factor(rij, r, params.support, params.kernel_norm, params.eta2) * (vi - vj)
            k += stride * params.neighbor_stride
        if wp.static(rows):
            acc = wp.static(lane_ops.sum)(acc)
        if lane == 0:
            particle_acc[i] = particle_acc[i] + acc

    return eval_viscosity_morris


eval_viscosity_morris, eval_viscosity_morris_plain = row_kernel_pair(
    _make_eval_viscosity_morris, "eval_viscosity_morris"
)
