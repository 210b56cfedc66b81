"""Free-surface detection from the position divergence (Lee et al. 2008): div r = d in the bulk."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def compute_free_surface(
    particle_divergence: wp.array(dtype=float),
    threshold: float,
    # outputs
    particle_free_surface: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    flag = int(0)
    if particle_divergence[i] < threshold:
        flag = 1
    particle_free_surface[i] = flag
