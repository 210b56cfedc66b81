"""Time integration: gravity, velocity prediction, position update with a wall guard."""

import warp as wp

from .params import SphParams
from .step import DT

wp.set_module_options({"enable_backward": False})


@wp.kernel
def apply_gravity(
    params: SphParams,
    # outputs
    particle_acc: wp.array(dtype=wp.vec3),
):
    particle_acc[wp.tid()] = params.gravity


@wp.kernel
def clear_vec3(
    # outputs
    values: wp.array(dtype=wp.vec3),
):
    values[wp.tid()] = wp.vec3(0.0)


@wp.kernel
def integrate_velocity(
    particle_v: wp.array(dtype=wp.vec3),
    particle_acc: wp.array(dtype=wp.vec3),
    scalars: wp.array(dtype=wp.float64),
    # outputs
    particle_v_star: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    dt = float(scalars[DT])
    particle_v_star[i] = particle_v[i] + dt * particle_acc[i]


@wp.kernel
def integrate_positions(
    particle_x: wp.array(dtype=wp.vec3),
    particle_v: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    wall_depth: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    scalars: wp.array(dtype=wp.float64),
    # outputs
    particle_x_out: wp.array(dtype=wp.vec3),
    particle_v_out: wp.array(dtype=wp.vec3),
    guard_count: wp.array(dtype=wp.int32),
):
    # Safety net, not the boundary condition: a particle that would end up behind the surface of a
    # first-layer wall particle it neighbours is put back on it and loses its inward velocity.
    i = wp.tid()
    dt = float(scalars[DT])
    xi = particle_x[i]
    vi = particle_v[i]
    x_new = xi + dt * vi
    half = 0.5 * params.spacing
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        if j >= params.fluid_count:
            w = j - params.fluid_count
            if wall_depth[w] < params.spacing:
                nw = wall_normal[w]
                xw = particle_x[j]
                surface = xw + wall_depth[w] * nw
                d = x_new - surface
                lateral = d - wp.dot(d, nw) * nw
                if wp.length(lateral) < half:
                    s = wp.dot(d, nw)
                    if s < 0.0:
                        x_new = x_new - s * nw
                        vn = wp.dot(vi, nw)
                        if vn < 0.0:
                            vi = vi - vn * nw
                        wp.atomic_add(guard_count, 0, 1)
    particle_x_out[i] = x_new
    particle_v_out[i] = vi


@wp.kernel
def advect_positions(
    particle_x: wp.array(dtype=wp.vec3),
    particle_v: wp.array(dtype=wp.vec3),
    scalars: wp.array(dtype=wp.float64),
    # outputs
    particle_x_out: wp.array(dtype=wp.vec3),
    particle_v_out: wp.array(dtype=wp.vec3),
):
    # x = x + dt u for a scene without solids: no wall guard, no neighbour loop
    i = wp.tid()
    dt = float(scalars[DT])
    particle_x_out[i] = particle_x[i] + dt * particle_v[i]
    particle_v_out[i] = particle_v[i]
