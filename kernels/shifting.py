"""Fickian particle shifting (Lind et al. 2012): dr = -A h U dt grad C_i, with the normal component
removed for particles on the free surface and for those with a free-surface neighbour closer than
``surface_band`` (``numerics.shifting_surface_band``; by default the kernel support, i.e. every particle with a
surface neighbour), and |dr| capped at 0.1 dx.

Near a free surface grad C is mostly the truncated support (it points into the liquid and would push particles
out through the surface), hence the normal removal.  But a band as deep as the support also freezes the
lattice's spacing normal to the surface: under a large extensional strain (a 5:1 rectangle relaxing to a
disk) the lattice's rows separate to ~2.2 dx, interior particles in the gaps are flagged free surface and
take curvature values of 5-20 sigma / R as their Dirichlet pressure, and the surface row peels off as a
one-particle skin (benchmarks/energy_budget.py case ``rect``; README "Free rectangles").  A band of 1.5 dx
keeps the removal on the first row under the surface only.

``repulsion`` (``numerics.shifting_repulsion``, C; 0 by default) adds the shift of Xu et al. 2009,
C U dt rbar^2 sum_j x_ij / |x_ij|^3 over the fluid and wall neighbours (rbar their mean distance), before the
normal removal and the cap: unlike grad C it grows without bound for close pairs, so rows squeezed to ~0.5 dx
along buckle into the gaps between them.

``surface_normal`` (``numerics.shifting_surface_normal``) picks the normal that is removed.  0 (``"own"``, the
default): the particle's own grad C.  The Fickian shift is -grad C itself, so that removal leaves nothing: within
the band (by default every particle with a free-surface neighbour in its support, ~45% of a drop of R = 12 dx)
only the close-pair shift acts.  1 (``"surface"``, Lind et al. 2012's tangential shift): the free surface's own
normal, the kernel-weighted mean of the unit grad C of the free-surface particles within the band (the particle's
own included when it is one), so a particle under the surface keeps the part of -grad C along the surface -- a
row lifted off a wall or squeezed along it is evened out there too.

U is the step's maximum speed (as Xu et al. 2009), not the particle's own: stagnation points, where
|u_i| -> 0, are where particles pile up along streamlines and shifting is needed most."""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_pair
from .sph_kernels import cubic_w
from .step import DT, MAX_SPEED

wp.set_module_options({"enable_backward": False})


def _make_apply_shifting(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def apply_shifting(
        particle_x_start: wp.array(dtype=wp.vec3),
        particle_v: wp.array(dtype=wp.vec3),
        particle_color_grad: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        coefficient: float,
        surface_band: float,
        repulsion: float,
        surface_normal: int,
        scalars: wp.array(dtype=wp.float64),
        # outputs
        particle_x: wp.array(dtype=wp.vec3),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        near = int(0)
        if particle_free_surface[i] != 0:
            near = 1
        # distances from the step's start positions, the configuration grad C and the neighbour list belong to
        # (particle_x is being shifted in place by the other threads)
        xi = particle_x_start[i]
        surface_n = wp.vec3(0.0)  # surface_normal 1: kernel-weighted unit grad C of the free-surface neighbours
        push = wp.vec3(0.0)
        distance_sum = float(0.0)
        count = float(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                if particle_free_surface[j] != 0:
                    if surface_normal == 0 and surface_band >= params.support:  # the default: no position read
                        near = 1
                    else:
                        r_s = wp.length(xi - particle_x_start[j])
                        if r_s < surface_band:
                            near = 1
                            if surface_normal == 1:
                                gj = particle_color_grad[j]
                                gjl = wp.length(gj)
                                if gjl > 0.0:
                                    surface_n += cubic_w(r_s, params.support, params.kernel_norm) * gj / gjl
            if repulsion > 0.0:
                rij = xi - particle_x_start[j]
                r = wp.length(rij)
                if r > 1.0e-6 * params.spacing:
                    push += rij / (r * r * r)
                    distance_sum += r
                    count += 1.0
            k += stride * params.neighbor_stride
        if wp.static(rows):
            near = wp.static(lane_ops.max)(near)
            if surface_normal == 1:
                surface_n = wp.static(lane_ops.sum)(surface_n)
            if repulsion > 0.0:
                push = wp.static(lane_ops.sum)(push)
                distance_sum = wp.static(lane_ops.sum)(distance_sum)
                count = wp.static(lane_ops.sum)(count)
        if lane == 0:
            max_speed = float(scalars[MAX_SPEED])
            dt = float(scalars[DT])
            grad_c = particle_color_grad[i]
            dr = -coefficient * params.support * max_speed * dt * grad_c
            if repulsion > 0.0 and count > 0.0:
                # Xu et al. 2009: C U dt rbar^2 sum_j x_ij / r_ij^3 (fluid and wall neighbours): strongest
                # between the closest pairs, so it also breaks up a lattice that a strain has pulled into rows
                mean_distance = distance_sum / count
                dr = dr + repulsion * max_speed * dt * mean_distance * mean_distance * push
            if near != 0:
                normal = grad_c
                if surface_normal == 1:
                    gl = wp.length(grad_c)
                    if particle_free_surface[i] != 0 and gl > 0.0:
                        surface_n += cubic_w(0.0, params.support, params.kernel_norm) * grad_c / gl
                    normal = surface_n
                gl = wp.length(normal)
                if gl > 0.0:
                    n = normal / gl
                    dr = dr - wp.dot(dr, n) * n
            cap = 0.1 * params.spacing
            dl = wp.length(dr)
            if dl > cap:
                dr = dr * (cap / dl)
            particle_x[i] = particle_x[i] + dr

    return apply_shifting


apply_shifting, apply_shifting_plain = row_kernel_pair(_make_apply_shifting, "apply_shifting")
