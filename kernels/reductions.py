"""Per-step maxima for the adaptive time step and the NaN guard."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def compute_step_maxima(
    particle_v: wp.array(dtype=wp.vec3),
    particle_acc: wp.array(dtype=wp.vec3),
    # outputs
    maxima: wp.array(dtype=float),
    nonfinite_count: wp.array(dtype=wp.int32),
):
    # maxima[0] = max |u|, maxima[1] = max |a|
    i = wp.tid()
    v = particle_v[i]
    a = particle_acc[i]
    sv = wp.length(v)
    sa = wp.length(a)
    if wp.isfinite(sv) and wp.isfinite(sa):
        wp.atomic_max(maxima, 0, sv)
        wp.atomic_max(maxima, 1, sa)
    else:
        wp.atomic_add(nonfinite_count, 0, 1)
