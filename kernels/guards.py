"""Checks of a step's output state for the step guard (non-finite values, largest speed)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def compute_state_check(
    particle_x: wp.array(dtype=wp.vec3),
    particle_v: wp.array(dtype=wp.vec3),
    particle_density: wp.array(dtype=float),
    particle_pressure: wp.array(dtype=float),
    # outputs
    max_speed: wp.array(dtype=float),
    nonfinite_count: wp.array(dtype=wp.int32),
):
    # max |u| over the fluid particles whose position, |u|, density and pressure are finite; the others are
    # counted (|u| rather than its components: a finite velocity whose length overflows float32 is as bad)
    i = wp.tid()
    x = particle_x[i]
    s = wp.length(particle_v[i])
    ok = wp.isfinite(s) and wp.isfinite(x[0]) and wp.isfinite(x[1]) and wp.isfinite(x[2])
    if ok and wp.isfinite(particle_density[i]) and wp.isfinite(particle_pressure[i]):
        wp.atomic_max(max_speed, 0, s)
    else:
        wp.atomic_add(nonfinite_count, 0, 1)
