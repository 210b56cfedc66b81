"""The step guard on the device: checks of a step's output state (non-finite values, largest speed) and, in a
frame graph, the guard's decision (``guard_decide``: accept, retry at the backed-off dt, or stop), the policy of
``dropsph_warp.guards`` in the same order and float64 arithmetic as the host guard."""

import warp as wp

from . import step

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


@wp.struct
class GuardParams:
    retries: int  # numerics.step_retries
    backoff: wp.float64  # dt factor per retry
    recovery: wp.float64  # growth of the dt scale per accepted step, back up to 1
    max_displacement: wp.float64  # largest accepted max|u_out| dt [m]
    tolerance: wp.float64  # PPE relative residual above which a solve did not converge
    has_residual: int  # 1: ppe_residual holds this step's final relative residual (a converging PPE solve)


@wp.kernel
def guard_decide(
    max_speed: wp.array(dtype=float),
    nonfinite_count: wp.array(dtype=wp.int32),
    ppe_residual: wp.array(dtype=wp.float64),
    gp: GuardParams,
    # outputs
    scalars: wp.array(dtype=wp.float64),
    flags: wp.array(dtype=wp.int32),
):
    # The step guard of a frame graph: dropsph_warp.Simulation._guarded_step's decisions, in the same order
    # and float64 arithmetic, on the device. Reasons: 1 PPE not converged, 2 non-finite output, 3 velocity jump.
    if flags[step.ERROR] != 0:
        return  # the step failed before its output existed (input non-finite, dt collapse, list overflow)
    reason = int(0)
    if nonfinite_count[0] > 0:
        reason = 2
    elif gp.has_residual != 0 and not (ppe_residual[0] <= gp.tolerance):
        reason = 1
    elif wp.float64(max_speed[0]) * scalars[step.DT] > gp.max_displacement:
        reason = 3
    scale = scalars[step.DT_SCALE]
    one = wp.float64(1.0)
    if reason == 0:
        scalars[step.DT_SCALE] = wp.min(one, scale * gp.recovery)
        flags[step.ATTEMPT] = 0
        return
    if flags[step.ATTEMPT] < gp.retries:
        flags[step.RETRY] = 1
        flags[step.ATTEMPT] = flags[step.ATTEMPT] + 1
        scalars[step.DT_SCALE] = scale * gp.backoff
        if reason == 1:
            flags[step.REJECTED_PPE] = flags[step.REJECTED_PPE] + 1
        elif reason == 2:
            flags[step.REJECTED_NONFINITE] = flags[step.REJECTED_NONFINITE] + 1
        else:
            flags[step.REJECTED_JUMP] = flags[step.REJECTED_JUMP] + 1
        return
    if reason == 2:
        flags[step.ERROR] = step.ERROR_NONFINITE_OUTPUT
        return
    if reason == 1:
        flags[step.ACCEPTED_PPE] = flags[step.ACCEPTED_PPE] + 1
    else:
        flags[step.ACCEPTED_JUMP] = flags[step.ACCEPTED_JUMP] + 1
    scalars[step.DT_SCALE] = wp.min(one, scale * gp.recovery)
    flags[step.ATTEMPT] = 0
