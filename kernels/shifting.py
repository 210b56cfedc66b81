"""Fickian particle shifting (Lind et al. 2012): dr = -A h U dt grad C_i, with the normal component
removed for particles on or next to the free surface, and |dr| capped at 0.1 dx.

U is the step's maximum speed (as Xu et al. 2009), not the particle's own: stagnation points, where
|u_i| -> 0, are where particles pile up along streamlines and shifting is needed most."""

import warp as wp

from .params import SphParams

wp.set_module_options({"enable_backward": False})


@wp.kernel
def apply_shifting(
    particle_v: wp.array(dtype=wp.vec3),
    particle_color_grad: wp.array(dtype=wp.vec3),
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    coefficient: float,
    max_speed: float,
    dt: float,
    # outputs
    particle_x: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    grad_c = particle_color_grad[i]
    dr = -coefficient * params.support * max_speed * dt * grad_c
    near_surface = particle_free_surface[i] != 0
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i]):
        j = neighbor_index[k]
        if j < params.fluid_count:
            if particle_free_surface[j] != 0:
                near_surface = True
    if near_surface:
        gl = wp.length(grad_c)
        if gl > 0.0:
            n = grad_c / gl
            dr = dr - wp.dot(dr, n) * n
    cap = 0.1 * params.spacing
    dl = wp.length(dr)
    if dl > cap:
        dr = dr * (cap / dl)
    particle_x[i] = particle_x[i] + dr
