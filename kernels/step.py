"""Per-step scalars kept on the device, so a step needs no host round trip (and can be a CUDA graph).

``scalars`` (float64) holds the step's time bookkeeping at the indices below; the kernels that need the
step size read ``scalars[DT]`` instead of taking dt as an argument, so one captured graph serves every
step.  The adaptive step is computed here with the same float64 operations, in the same order, as the
host formula it replaced (``Solver.time_step_limit``): the results are bit-for-bit those of the host path.

``flags`` (int32): [non-finite count, wall-guard hits, error code, loop condition, steps, PPE iterations,
unconverged PPE solves, then the step guard's retry flag, attempt and counters].
"""

import warp as wp

from .lanes import row_ops
from .params import ROW_LANES, row_kernel_pair

wp.set_module_options({"enable_backward": False})

# scalars (float64)
DT = wp.constant(0)  # step used [s]
DENSITY_DT = wp.constant(1)  # adaptive step, >= DT [s] (density-invariance source)
MAX_SPEED = wp.constant(2)  # max |u| at the start of the step [m/s]
MAX_ACC = wp.constant(3)  # max |a| of the non-pressure accelerations [m/s^2]
TIME = wp.constant(4)  # simulated time [s] (graph mode; the host keeps it in eager mode)
TARGET = wp.constant(5)  # time to land on [s] (graph mode)
DT_REQUEST = wp.constant(6)  # fixed dt [s] if > 0, else adaptive
DT_CAP = wp.constant(7)  # upper bound of the adaptive dt [s] (landing on frames)
MAX_SPEED_SEEN = wp.constant(8)  # max of MAX_SPEED over the steps of a frame
DT_SCALE = wp.constant(9)  # factor on the adaptive dt (a retried step's back-off), 1 otherwise
PPE_RESIDUAL = wp.constant(10)  # largest final relative PPE residual of the frame's steps (checked Jacobi)
SCALAR_COUNT = 11

# flags (int32)
NONFINITE = wp.constant(0)
GUARD_HITS = wp.constant(1)
ERROR = wp.constant(2)  # 0 ok, 1 non-finite state, 2 dt below dt_min, 3 neighbour list overflow
RUNNING = wp.constant(3)  # loop condition of the frame graph
STEPS = wp.constant(4)
PPE_ITERATIONS = wp.constant(5)
PPE_UNCONVERGED = wp.constant(6)  # steps whose PPE stopped above its tolerance
# the step guard in a frame graph (kernels/guards.py guard_decide; dropsph_warp/guards.py is the policy)
RETRY = wp.constant(7)  # 1: this attempt was rejected, the step is redone from the same input at a smaller dt
ATTEMPT = wp.constant(8)  # rejected attempts of the current step so far
REJECTED_PPE = wp.constant(9)  # rejections per reason over the frame ...
REJECTED_NONFINITE = wp.constant(10)
REJECTED_JUMP = wp.constant(11)
ACCEPTED_PPE = wp.constant(12)  # ... and steps accepted failing once the retries were used up
ACCEPTED_JUMP = wp.constant(13)
# this step's share, added to the totals above when the step is committed (a rejected attempt's is dropped)
STEP_GUARD_HITS = wp.constant(14)  # wall-guard hits (the host-driven step reads its own here)
STEP_PPE = wp.constant(15)  # PPE iterations of a converging captured solve
STEP_UNCONVERGED = wp.constant(16)  # 1 if that solve stopped above its tolerance
FLAG_COUNT = 17

ERROR_NONFINITE = 1
ERROR_DT_MIN = 2
ERROR_NEIGHBORS = 3
ERROR_NONFINITE_OUTPUT = 4  # the guard's retries ended with a non-finite output

# one atomic per thread instead of one per particle (same-address atomics serialise on the GPU)
REDUCE_THREADS = 16384


@wp.struct
class StepLimits:
    dt_max: wp.float64  # [s]
    cfl_dx: wp.float64  # cfl * dx [m]
    force_number: wp.float64  # [-]
    dx: wp.float64  # [m]
    fixed_limit: wp.float64  # min(viscous limit, term limits) [s] (inf if none)
    dt_min: wp.float64  # [s]
    eps: wp.float64  # landing tolerance [s] (1e-9 frame durations)
    sound_speed: wp.float64  # c0 [m/s] of the acoustic CFL cfl dx / (c0 + |u|max) (WCSPH); 0: cfl dx / |u|max


@wp.func
def _raise_max(maxima: wp.array(dtype=float), slot: int, value: float):
    # the stored max only grows, so a value at or below what is stored already cannot change it: most threads
    # skip their atomic (a float atomic max is a compare-and-swap loop, same-address ones serialise)
    if value > maxima[slot]:
        wp.atomic_max(maxima, slot, value)


def _make_compute_step_maxima(rows: bool):
    # grid-stride over the particles by all the launch's threads (``blocks`` rows of lanes, or ``blocks`` threads);
    # the row form takes the max over a block's lanes first, so one thread in 32 raises the stored maxima
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_step_maxima(
        particle_v: wp.array(dtype=wp.vec3),
        particle_acc: wp.array(dtype=wp.vec3),
        count: int,
        blocks: int,
        # outputs
        maxima: wp.array(dtype=float),
        nonfinite_count: wp.array(dtype=wp.int32),
    ):
        # maxima[0] = max |u|, maxima[1] = max |a| (max is order-free, so the result is exact in either form)
        if wp.static(rows):
            b, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            b = wp.tid()
            lane = int(0)
            lanes = int(1)
        stride = blocks * lanes
        sv_max = float(0.0)
        sa_max = float(0.0)
        bad = int(0)
        i = b * lanes + lane
        while i < count:
            sv = wp.length(particle_v[i])
            sa = wp.length(particle_acc[i])
            if wp.isfinite(sv) and wp.isfinite(sa):
                sv_max = wp.max(sv_max, sv)
                sa_max = wp.max(sa_max, sa)
            else:
                bad += 1
            i += stride
        if wp.static(rows):
            sv_max = wp.static(lane_ops.max)(sv_max)
            sa_max = wp.static(lane_ops.max)(sa_max)
            bad = wp.static(lane_ops.sum)(bad)
        if lane == 0:
            _raise_max(maxima, 0, sv_max)
            _raise_max(maxima, 1, sa_max)
            if bad > 0:
                wp.atomic_add(nonfinite_count, 0, bad)

    return compute_step_maxima


compute_step_maxima, compute_step_maxima_plain = row_kernel_pair(_make_compute_step_maxima, "compute_step_maxima")


def step_maxima_blocks(count: int) -> int:
    """Rows (or threads) of a compute_step_maxima launch for ``count`` particles: one per ROW_LANES particles, at most
    REDUCE_THREADS (then each strides over several)."""
    return max(1, min((count + ROW_LANES - 1) // ROW_LANES, REDUCE_THREADS))


@wp.kernel
def compute_time_step(
    maxima: wp.array(dtype=float),
    limits: StepLimits,
    # outputs
    scalars: wp.array(dtype=wp.float64),
    flags: wp.array(dtype=wp.int32),
):
    ms = wp.float64(maxima[0])
    ma = wp.float64(maxima[1])
    zero = wp.float64(0.0)
    lim = limits.dt_max
    if limits.sound_speed > zero:
        lim = wp.min(lim, limits.cfl_dx / (limits.sound_speed + ms))
    elif ms > zero:
        lim = wp.min(lim, limits.cfl_dx / ms)
    if ma > zero:
        lim = wp.min(lim, limits.force_number * wp.sqrt(limits.dx / ma))
    lim = wp.min(lim, limits.fixed_limit)
    dt = scalars[DT_REQUEST]
    if dt <= zero:
        dt = scalars[DT_SCALE] * lim
        cap = scalars[DT_CAP]
        if dt < limits.dt_min:
            flags[ERROR] = ERROR_DT_MIN
        elif cap < dt:
            dt = cap
        elif cap < wp.float64(2.0) * dt:
            dt = wp.float64(0.5) * cap  # two even steps to the frame instead of a full one and a sliver
    if flags[NONFINITE] > 0:
        flags[ERROR] = ERROR_NONFINITE
    scalars[DT] = dt
    scalars[DENSITY_DT] = wp.max(dt, lim)
    scalars[MAX_SPEED] = ms
    scalars[MAX_ACC] = ma


@wp.kernel
def set_frame_cap(scalars: wp.array(dtype=wp.float64)):
    # graph mode: the remaining time to the frame bounds the adaptive step
    scalars[DT_CAP] = scalars[TARGET] - scalars[TIME]


@wp.kernel
def finish_step(
    limits: StepLimits,
    ppe_iterations: int,
    # outputs
    scalars: wp.array(dtype=wp.float64),
    flags: wp.array(dtype=wp.int32),
):
    # graph mode: advance the clock of a committed step, decide whether the frame loop goes on
    if flags[ERROR] != 0:
        flags[RUNNING] = 0
        return
    if flags[RETRY] == 0:
        scalars[TIME] = scalars[TIME] + scalars[DT]
        scalars[MAX_SPEED_SEEN] = wp.max(scalars[MAX_SPEED_SEEN], scalars[MAX_SPEED])
        flags[STEPS] = flags[STEPS] + 1
        flags[PPE_ITERATIONS] = flags[PPE_ITERATIONS] + ppe_iterations + flags[STEP_PPE]
        flags[PPE_UNCONVERGED] = flags[PPE_UNCONVERGED] + flags[STEP_UNCONVERGED]
        flags[GUARD_HITS] = flags[GUARD_HITS] + flags[STEP_GUARD_HITS]
    flags[RETRY] = 0  # a rejected attempt: the same step again from the same state, clock unchanged
    flags[STEP_GUARD_HITS] = 0
    flags[STEP_PPE] = 0
    flags[STEP_UNCONVERGED] = 0
    if scalars[TARGET] - scalars[TIME] > limits.eps:
        flags[RUNNING] = 1
    else:
        flags[RUNNING] = 0


@wp.func
def step_kept(flags: wp.array(dtype=wp.int32)):
    # graph mode: the step neither failed nor was rejected by the guard
    return flags[ERROR] == 0 and flags[RETRY] == 0


@wp.kernel
def restore_vec3(saved: wp.array(dtype=wp.vec3), flags: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.vec3)):
    # graph mode: undo a failed or rejected step's update of solver state that lives across steps (lagged grad p)
    i = wp.tid()
    if not step_kept(flags):
        dst[i] = saved[i]


@wp.kernel
def commit_state(
    flags: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    density: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    free_surface: wp.array(dtype=wp.int32),
    # outputs
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    density_out: wp.array(dtype=float),
    pressure_out: wp.array(dtype=float),
    free_surface_out: wp.array(dtype=wp.int32),
):
    # graph mode: a kept step's fluid state into the state the next step starts from, one launch for the five fields
    # (a failed or rejected step leaves the last good state in place)
    i = wp.tid()
    if step_kept(flags):
        x_out[i] = x[i]
        v_out[i] = v[i]
        density_out[i] = density[i]
        pressure_out[i] = pressure[i]
        free_surface_out[i] = free_surface[i]


@wp.kernel
def check_neighbor_capacity(
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    last: int,
    capacity: int,
    # outputs
    needed: wp.array(dtype=wp.int32),
    flags: wp.array(dtype=wp.int32),
):
    total = neighbor_start[last] + neighbor_count[last]
    needed[0] = total
    if total > capacity:
        flags[ERROR] = ERROR_NEIGHBORS


@wp.kernel
def check_neighbor_total(
    needed: wp.array(dtype=wp.int32),
    capacity: int,
    # outputs
    flags: wp.array(dtype=wp.int32),
):
    # the CPU's one-pass build wrote its total into needed[0]
    if needed[0] > capacity:
        flags[ERROR] = ERROR_NEIGHBORS


# -- the Jacobi PPE with its convergence check on the device (graph path) ---------------------------
# ctrl (int32): [loop condition, sweeps done, right-hand side is zero]; red (float32): [b.b, r.r]


@wp.func
def _norm(inner: float):
    """The host path's _norm: sqrt(max(float(inner), 0)) in double."""
    return wp.sqrt(wp.max(wp.float64(inner), wp.float64(0.0)))


@wp.func
def _check_residual(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    """rel[0] = |r| / |b| from red [b.b, r.r]; go on (ctrl[0] = 1) while above tolerance and the count
    ctrl[1] is below max_iterations (shared by Jacobi and CG)."""
    rel[0] = _norm(red[1]) / _norm(red[0])
    if rel[0] > tolerance and ctrl[1] < max_iterations:
        ctrl[0] = 1
    else:
        ctrl[0] = 0


@wp.func
def _start_residual(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    """Count 0, flag a zero right-hand side (ctrl[2]: no solve, p = 0), else the first residual check."""
    ctrl[1] = 0
    if _norm(red[0]) == wp.float64(0.0):
        ctrl[0] = 0
        ctrl[2] = 1
        rel[0] = wp.float64(0.0)
    else:
        ctrl[2] = 0
        _check_residual(red, tolerance, max_iterations, ctrl, rel)


@wp.kernel
def jacobi_start(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    # outputs
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    _start_residual(red, tolerance, max_iterations, ctrl, rel)


@wp.kernel
def zero_if_flagged(ctrl: wp.array(dtype=wp.int32), values: wp.array(dtype=float)):
    if ctrl[2] != 0:
        values[wp.tid()] = 0.0


@wp.kernel
def jacobi_count(
    check_every: int, max_iterations: int, ctrl: wp.array(dtype=wp.int32), check: wp.array(dtype=wp.int32)
):
    # one sweep done; check the residual every check_every sweeps and at the last one (as the host loop)
    ctrl[1] = ctrl[1] + 1
    if ctrl[1] % check_every == 0 or ctrl[1] >= max_iterations:
        check[0] = 1
    else:
        check[0] = 0


@wp.kernel
def jacobi_check(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    # outputs
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    _check_residual(red, tolerance, max_iterations, ctrl, rel)


@wp.kernel
def jacobi_finish(
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
    tolerance: wp.float64,
    # outputs
    scalars: wp.array(dtype=wp.float64),
    flags: wp.array(dtype=wp.int32),
):
    flags[STEP_PPE] = ctrl[1]
    scalars[PPE_RESIDUAL] = wp.max(scalars[PPE_RESIDUAL], rel[0])
    if rel[0] > tolerance:
        flags[STEP_UNCONVERGED] = 1
    else:
        flags[STEP_UNCONVERGED] = 0


# -- CG with its loop on the device: ctrl [loop condition, iterations, rhs is zero, broke down (d.Ad <= 0)];
# red (float32 inner products) [b.b, r.r, r.z, d.Ad, r.z new]; cg (float64) [alpha, beta, r.z, rel]
@wp.kernel
def cg_start(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    # outputs
    ctrl: wp.array(dtype=wp.int32),
    cg: wp.array(dtype=wp.float64),
    rel: wp.array(dtype=wp.float64),
):
    ctrl[3] = 0
    cg[2] = wp.float64(red[2])
    _start_residual(red, tolerance, max_iterations, ctrl, rel)


@wp.func
def cg_alpha_of(red: wp.array(dtype=float), ctrl: wp.array(dtype=wp.int32), cg: wp.array(dtype=wp.float64)):
    """alpha = r.z / d.Ad into cg[0] from red[3] = d.Ad; d.Ad <= 0 is a breakdown (ctrl[3]) that stops the loop."""
    d_ad = wp.float64(red[3])
    if not (d_ad > wp.float64(0.0)):
        ctrl[3] = 1  # breakdown: stop with the last iterate (as the host loop's break)
        ctrl[0] = 0
        return
    cg[0] = cg[2] / d_ad


@wp.kernel
def cg_alpha(red: wp.array(dtype=float), ctrl: wp.array(dtype=wp.int32), cg: wp.array(dtype=wp.float64)):
    cg_alpha_of(red, ctrl, cg)


@wp.func
def cg_check_of(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    """One iteration done (unless it broke down): count it and test red[1] = r.r against the tolerance."""
    if ctrl[3] != 0:
        return
    ctrl[1] = ctrl[1] + 1
    _check_residual(red, tolerance, max_iterations, ctrl, rel)


@wp.kernel
def cg_check(
    red: wp.array(dtype=float),
    tolerance: wp.float64,
    max_iterations: int,
    # outputs
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
):
    cg_check_of(red, tolerance, max_iterations, ctrl, rel)


@wp.func
def cg_beta_of(red: wp.array(dtype=float), cg: wp.array(dtype=wp.float64)):
    """beta = (r.z)_new / r.z into cg[1] from red[4], and the new r.z into cg[2]."""
    rz_new = wp.float64(red[4])
    cg[1] = rz_new / cg[2]
    cg[2] = rz_new


@wp.kernel
def cg_beta(red: wp.array(dtype=float), cg: wp.array(dtype=wp.float64)):
    cg_beta_of(red, cg)
