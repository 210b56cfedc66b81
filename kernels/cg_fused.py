"""The conjugate-gradient iteration in six launches (a GPU's PPE loop; dropsph_warp/pressure_solvers.py).

The plain iteration is twelve: the operator, three inner products of two passes each (tile sums, then their
sum), alpha, the step, the residual check, beta and the new direction.  On a GPU those small launches, not the
arithmetic, set an iteration's time below ~1e5 rows (session 23's profile of the impact at R/dx 16: the dots
alone 28% of the step's kernel time).  Here each inner product's first pass rides on the vector update that
produces its operands (r.r and r.z come with x += alpha d, r -= alpha A d, z = r / diag; d.Ad keeps
kernels/reductions.py's dot_tiles) and each second pass (reductions.py's sum_tile_sums) carries the scalar step
that reads the sum (alpha after d.Ad; the count, the residual test and beta after r.r, r.z), which lane 0 of the
one block runs (kernels/step.py's cg_*_of, the same float64 arithmetic as the plain loop).  Tiles of
``REDUCE_TILE`` elements, tile sums added in a fixed order: deterministic, so the host-driven and the captured
solve that both run these give the same iterates.  Arrays are passed as views of the solve's n rows (a tile past
the end reads zeros and stores nothing).
"""

import warp as wp

from .reductions import REDUCE_TILE, sum_tile_sums
from .step import cg_alpha_of, cg_beta_of, cg_check_of

wp.set_module_options({"enable_backward": False})


@wp.func
def _axpy(x: float, a: float, y: float):
    return x + a * y


@wp.func
def _axmy(x: float, a: float, y: float):
    return x - a * y


@wp.func
def _over(r: float, diag: float):
    # z = r / diag; a tile's padding past n reads diag = 0 and must add nothing to r.z
    if diag == 0.0:
        return 0.0
    return r / diag


@wp.kernel
def cg_alpha_from_partials(
    partials: wp.array(dtype=float),
    count: int,
    # outputs
    red: wp.array(dtype=float),
    ctrl: wp.array(dtype=wp.int32),
    cg: wp.array(dtype=wp.float64),
):
    # one block: d . A d into red[3], then alpha (or the breakdown flag)
    _k, lane = wp.tid()
    d_ad = sum_tile_sums(partials, count)
    if lane == 0:
        red[3] = d_ad
        cg_alpha_of(red, ctrl, cg)


@wp.kernel
def cg_step_partials(
    cg: wp.array(dtype=wp.float64),
    ctrl: wp.array(dtype=wp.int32),
    direction: wp.array(dtype=float),
    operator_direction: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    # outputs
    pressure: wp.array(dtype=float),
    residual: wp.array(dtype=float),
    z: wp.array(dtype=float),
    rr_partials: wp.array(dtype=float),
    rz_partials: wp.array(dtype=float),
):
    # x += alpha d, r -= alpha A d, z = r / diag (pressure.py's solve_cg_step_device), and the first passes of
    # r . r and r . z from the new r and z
    k, _lane = wp.tid()
    if ctrl[3] != 0:
        return  # broke down: keep the last iterate (every lane returns)
    o = k * REDUCE_TILE
    alpha = wp.tile_full(REDUCE_TILE, float(cg[0]), dtype=float)
    r = wp.tile_map(
        _axmy,
        wp.tile_load(residual, shape=REDUCE_TILE, offset=o),
        alpha,
        wp.tile_load(operator_direction, shape=REDUCE_TILE, offset=o),
    )
    zt = wp.tile_map(_over, r, wp.tile_load(ppe_diag, shape=REDUCE_TILE, offset=o))
    p = wp.tile_map(
        _axpy,
        wp.tile_load(pressure, shape=REDUCE_TILE, offset=o),
        alpha,
        wp.tile_load(direction, shape=REDUCE_TILE, offset=o),
    )
    wp.tile_store(pressure, p, offset=o)
    wp.tile_store(residual, r, offset=o)
    wp.tile_store(z, zt, offset=o)
    wp.tile_store(rr_partials, wp.tile_sum(wp.tile_map(wp.mul, r, r)), offset=k)
    wp.tile_store(rz_partials, wp.tile_sum(wp.tile_map(wp.mul, r, zt)), offset=k)


@wp.kernel
def cg_check_beta_from_partials(
    rr_partials: wp.array(dtype=float),
    rz_partials: wp.array(dtype=float),
    count: int,
    tolerance: wp.float64,
    max_iterations: int,
    # outputs
    red: wp.array(dtype=float),
    ctrl: wp.array(dtype=wp.int32),
    rel: wp.array(dtype=wp.float64),
    cg: wp.array(dtype=wp.float64),
):
    # one block: r . r and r . z into red[1] / red[4]; count the iteration, test the residual, and beta when
    # the loop goes on (kernels/step.py's cg_check and cg_beta)
    _k, lane = wp.tid()
    rr = sum_tile_sums(rr_partials, count)
    rz = sum_tile_sums(rz_partials, count)
    if lane == 0 and ctrl[3] == 0:
        red[1] = rr
        red[4] = rz
        cg_check_of(red, tolerance, max_iterations, ctrl, rel)
        if ctrl[0] != 0:
            cg_beta_of(red, cg)
