"""Pressure Poisson equation (PPE) of the projection step, assembly-free.

For every fluid particle i that is not on the free surface (Cummins & Rudman 1999 Laplacian):

    sum_j a_ij (p_i - p_j) = b_i,      a_ij = -2 V F_ij >= 0,   F_ij = r_ij.grad W_ij / (r^2 + eta^2)

    b_i = -rho0 (div u*)_i / dt  +  alpha rho0 (rho_i / rho0 - 1) / (dt dt_a)  +  sum_w a_iw D_iw

with the velocity divergence (div u*)_i = sum_j V (u*_j - u*_i).grad W_ij over fluid neighbours and a
density-invariance share alpha that stops volume drift (two-sided where the support is full, i.e. no
free-surface neighbour; compression only next to the surface, where the truncated support lowers rho).
dt_a >= dt is the adaptive step: a step shortened to land on a frame must not turn a fixed density
error into a velocity ~ 1/dt.  Free-surface particles are Dirichlet rows p = p_D (identity rows, and
left out of their neighbours' rows, their a_ij p_D moved to b, so the matrix stays symmetric); p_D = 0,
or sigma kappa_i when surface tension is a Laplace-pressure boundary condition.

Walls are a Neumann condition through mirrored ghost pressures: a wall neighbour w of i carries
p_w = p_i + D_iw with D_iw = (rho0 / dt) (u*_i . n_w) (n_w . (x_w - x_i)) + G_t . (x_w - x_i): along
the normal the pressure gradient that cancels the normal velocity at the wall (hydrostatic:
rho0 |g| depth), along the wall the previous step's tangential gradient G_t = (I - n n) grad p^{n-1}
(so a side wall continues the hydrostatic profile instead of flattening it).  The p_i part cancels
in (p_i - p_w), so walls only enter b, and the same D is used by the gradient correction.  Bulk
particles get the two-sided condition u.n = 0; free-surface particles (the contact line, a drop about
to touch) only the one-sided one (min(u*.n, 0)), so liquid can leave a wall where its surface meets it.

With ``numerics.free_surface_condition = "ghost_fill"`` (``params.ghost_fill``; Nair & Tomar 2014, the "improved
free surface ISPH" of the seed's [RNM*19]) a free-surface particle keeps its own row instead: the missing part of
its support is air at p0 = p_D, of weight g_i = K - sum_fluid a_ij - sum_wall a_iw with K the full-lattice sum,

    sum_j a_ij (p_i - p_j) + lambda_i g_i (p_i - p0) = b_i    (lambda g p_i joins the operator, lambda g p0 the source),

so a sheet made only of surface particles still resists stretching.  p0 holds at the free surface, d_s = dx / 2
beyond the particle, while the air's weight sits at the centroid of the missing support, d_a = |m_i| / g_i (~h / 2)
out: the air's pressure there is the linear extrapolation p_i + (p0 - p_i) d_a / d_s, hence lambda_i = d_a / d_s
(at least 1, so lambda g = max(g, |m_i| / d_s); implicit in p_i, so it only adds to the diagonal).  Without it the
air acted ~h / 2 out and a drop's n = 2 period came out 8% long at R/dx = 20.  Its pressure gradient counts that air,
sum_j V (p_j - p_i + lambda_i (p_i - p0)) grad W_ij over the particles present (unrenormalised: the support is full).

Near the free surface the support is truncated and the Laplacian is no longer exact for a linear
field: sum_j a_ij (p_i - p_j) = -m_i . grad p with the first moment m_i = sum_j a_ij (x_j - x_i).
The lagged correction  b_i -= m_i . (grad p)_i^{n-1}  restores it (m_i = 0 for a full support, walls
counted as present because their ghosts continue the field linearly).  A ghost-filled surface row takes it at half
weight (``GHOST_LAGGED_WEIGHT``): its pressure is free (not a Dirichlet value), so the explicit lag feeds the row's
own previous gradient back with a gain of order |m_i| / (a_ii dx) > 1 for a mode alternating between neighbours, and
the pressure of a spreading ghost-filled sheet rang from step to step (2D cylinder impact: 98-100% of the large
pressures changed sign every step from 2 ms on, |p| up to 11 kPa; 3D impact at R/dx 16: 78%, and the time-step
collapses of the ghost-filled impacts).  At half weight: no ringing (0-0.8%), the 2D ghost-filled drop unchanged
(Laplace 0.9934, T/T_R 1.046 at R/dx 20); without the term at all the 2D impact sheet sheds particles.
"""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_forms, row_kernel_pair
from .sph_kernels import cubic_grad, laplacian_factor
from .step import DENSITY_DT, DT

wp.set_module_options({"enable_backward": False})

# depth d_s of the free surface beyond a ghost-filled surface particle [spacings]: where the air's pressure p0 holds
GHOST_SURFACE_DEPTH = wp.constant(0.5)
# weight of the lagged truncation correction in a ghost-filled surface row (module docstring: at 1 it rings)
GHOST_LAGGED_WEIGHT = wp.constant(0.5)


@wp.func
def wall_ghost_offset(
    xi: wp.vec3,
    ui: wp.vec3,
    grad_prev: wp.vec3,
    xw: wp.vec3,
    nw: wp.vec3,
    rest_density: float,
    dt: float,
    two_sided: bool,
    gravity: wp.vec3,
):
    """p_w - p_i: Neumann part along the wall normal, lagged tangential gradient along the wall."""
    normal_speed = wp.dot(ui, nw)
    if not two_sided:
        normal_speed = wp.min(normal_speed, 0.0)
    d = xw - xi
    tangential = grad_prev - wp.dot(grad_prev, nw) * nw
    if not two_sided:
        # A free-surface particle's own lagged gradient feeds back into itself through its ghosts: a lone
        # particle on a wall kept its gradient and slid at constant speed for ever.  The only tangential
        # gradient a free surface at a wall sustains is hydrostatic, rho0 g along the wall, so it is capped at
        # 2 rho0 |g_t| with g_t the gravity along this wall (a side wall's hydrostatic profile passes; a floor
        # or a zero-gravity drop gets none: capped at |g|, a drop resting on a floor gained energy through
        # this loop and burst after ~17 000 steps).
        limit = 2.0 * rest_density * wp.length(gravity - wp.dot(gravity, nw) * nw)
        tl = wp.length(tangential)
        if tl > limit:
            tangential = tangential * (limit / tl)
    return rest_density / dt * normal_speed * wp.dot(nw, d) + wp.dot(tangential, d)


@wp.func
def ppe_coefficient(rij: wp.vec3, r: float, params: SphParams):
    """a_ij = -2 V F_ij >= 0, the PPE matrix coupling of a pair (the same for the source, A and Jacobi)."""
    return -2.0 * params.volume * laplacian_factor(rij, r, params.support, params.kernel_norm, params.eta2)


def _make_compute_ppe_system(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_ppe_system(
        particle_x: wp.array(dtype=wp.vec3),
        particle_v_star: wp.array(dtype=wp.vec3),
        particle_density: wp.array(dtype=float),
        particle_free_surface: wp.array(dtype=wp.int32),
        particle_pressure_grad_prev: wp.array(dtype=wp.vec3),
        surface_pressure: wp.array(dtype=float),
        has_surface_pressure: int,
        wall_normal: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        scalars: wp.array(dtype=wp.float64),
        density_relaxation: float,
        store_coefficients: int,
        # outputs
        ppe_rhs: wp.array(dtype=float),
        ppe_diag: wp.array(dtype=float),
        ppe_coefficient_cache: wp.array(dtype=float),
        ppe_ghost: wp.array(dtype=float),
        ppe_ghost_scale: wp.array(dtype=float),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        surface = particle_free_surface[i] != 0
        ghost_row = surface and params.ghost_fill != 0
        dt = float(scalars[DT])
        density_dt = float(scalars[DENSITY_DT])
        xi = particle_x[i]
        ui = particle_v_star[i]
        grad_prev = particle_pressure_grad_prev[i]
        h = params.support
        norm = params.kernel_norm
        vol = params.volume
        rho0 = params.rest_density
        div = float(0.0)
        diag = float(0.0)
        wall = float(0.0)
        moment = wp.vec3(0.0)
        near_surface = int(0)
        dirichlet = float(0.0)
        wall_weight = float(0.0)
        if not surface or ghost_row:
            start = neighbor_start[i]
            k = start + lane * params.neighbor_stride
            end = start + neighbor_count[i] * params.neighbor_stride
            while k < end:
                j = neighbor_index[k]
                xj = particle_x[j]
                rij = xi - xj
                r = wp.length(rij)
                a = ppe_coefficient(rij, r, params)
                moment -= a * rij
                if j < params.fluid_count:
                    if store_coefficients != 0:
                        ppe_coefficient_cache[k] = a  # a_ij for the operator/sweeps of the CPU path
                    div += vol * wp.dot(particle_v_star[j] - ui, cubic_grad(rij, r, h, norm))
                    diag += a
                    near_surface = wp.max(near_surface, particle_free_surface[j])
                    if has_surface_pressure != 0 and params.ghost_fill == 0:
                        if particle_free_surface[j] != 0:
                            dirichlet += a * surface_pressure[j]
                else:
                    wall_weight += a
                    wn = wall_normal[j - params.fluid_count]
                    wall += a * wall_ghost_offset(xi, ui, grad_prev, xj, wn, rho0, dt, not surface, params.gravity)
                k += stride * params.neighbor_stride
        if wp.static(rows):
            div = wp.static(lane_ops.sum)(div)
            diag = wp.static(lane_ops.sum)(diag)
            wall = wp.static(lane_ops.sum)(wall)
            moment = wp.static(lane_ops.sum)(moment)
            near_surface = wp.static(lane_ops.max)(near_surface)
            dirichlet = wp.static(lane_ops.sum)(dirichlet)
            wall_weight = wp.static(lane_ops.sum)(wall_weight)
        if lane == 0:
            if ghost_row:
                p_air = float(0.0)
                if has_surface_pressure != 0:
                    p_air = surface_pressure[i]
                g = wp.max(params.ghost_diag - diag - wall_weight, 0.0)
                scale = float(1.0)
                if g > 0.0:  # the air's pressure extrapolated from p0 at the surface to the air's centroid
                    scale = wp.max(wp.length(moment) / (g * GHOST_SURFACE_DEPTH * params.spacing), 1.0)
                g = scale * g
                ppe_ghost_scale[i] = scale
                # the truncated density of a surface particle is no compression; the lagged moment term keeps
                # p_i = p_air for a linear pressure field, as in the interior rows near the surface (at half weight)
                compression = wp.max(particle_density[i] / rho0 - 1.0, 0.0)
                ppe_rhs[i] = (
                    -rho0 * div / dt
                    + density_relaxation * rho0 * compression / (dt * density_dt)
                    + wall
                    - GHOST_LAGGED_WEIGHT * wp.dot(moment, grad_prev)
                    + g * p_air
                )
                ppe_diag[i] = wp.max(diag + g, 1.0e-30)
                ppe_ghost[i] = g
            elif surface:
                p_dirichlet = float(0.0)
                if has_surface_pressure != 0:
                    p_dirichlet = surface_pressure[i]
                ppe_rhs[i] = p_dirichlet
                ppe_diag[i] = 1.0
            else:
                compression = particle_density[i] / rho0 - 1.0
                if near_surface != 0:
                    compression = wp.max(compression, 0.0)
                truncation = wp.dot(moment, grad_prev)
                ppe_rhs[i] = (
                    -rho0 * div / dt
                    + density_relaxation * rho0 * compression / (dt * density_dt)
                    + wall
                    - truncation
                    + dirichlet
                )
                ppe_diag[i] = wp.max(diag, 1.0e-30)
                if params.ghost_fill != 0:
                    ppe_ghost[i] = 0.0

    return compute_ppe_system


compute_ppe_system, compute_ppe_system_plain = row_kernel_pair(_make_compute_ppe_system, "compute_ppe_system")


# The operator and the Jacobi sweep are the PPE's inner loop (20+ passes a step): row kernels (params.py).
def _make_apply_ppe_operator(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def apply_ppe_operator(
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        ppe_ghost: wp.array(dtype=float),
        pressure: wp.array(dtype=float),
        # outputs
        result: wp.array(dtype=float),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        pi = pressure[i]
        ghost = params.ghost_fill != 0  # no Dirichlet rows: surface particles are unknowns like the others
        surface = particle_free_surface[i] != 0 and not ghost
        acc = float(0.0)
        if not surface:
            xi = particle_x[i]
            start = neighbor_start[i]
            k = start + lane * params.neighbor_stride
            end = start + neighbor_count[i] * params.neighbor_stride
            while k < end:
                j = neighbor_index[k]
                if j < params.fluid_count:  # p_j = 0 on a Dirichlet row (the solvers keep it there): no flag
                    rij = xi - particle_x[j]
                    r = wp.length(rij)
                    acc += ppe_coefficient(rij, r, params) * (pi - pressure[j])
                k += stride * params.neighbor_stride
        if wp.static(rows):
            acc = wp.static(lane_ops.sum)(acc)
        if lane == 0:
            if surface:
                result[i] = pi
            elif ghost:
                result[i] = acc + ppe_ghost[i] * pi
            else:
                result[i] = acc

    return apply_ppe_operator


apply_ppe_operator, apply_ppe_operator_plain = row_kernel_pair(_make_apply_ppe_operator, "apply_ppe_operator")


def _make_solve_jacobi_sweep(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def solve_jacobi_sweep(
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        ppe_rhs: wp.array(dtype=float),
        ppe_diag: wp.array(dtype=float),
        relaxation: float,
        pressure_in: wp.array(dtype=float),
        # outputs
        pressure_out: wp.array(dtype=float),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        ghost = params.ghost_fill != 0
        surface = particle_free_surface[i] != 0 and not ghost
        off = float(0.0)
        if not surface:
            xi = particle_x[i]
            start = neighbor_start[i]
            k = start + lane * params.neighbor_stride
            end = start + neighbor_count[i] * params.neighbor_stride
            while k < end:
                j = neighbor_index[k]
                if j < params.fluid_count:
                    # a Dirichlet neighbour's p_j is 0 (the solvers keep it there): skip its a_ij's arithmetic
                    if particle_free_surface[j] == 0 or ghost:
                        rij = xi - particle_x[j]
                        r = wp.length(rij)
                        a = ppe_coefficient(rij, r, params)
                        off += a * pressure_in[j]
                k += stride * params.neighbor_stride
        if wp.static(rows):
            off = wp.static(lane_ops.sum)(off)
        if lane == 0:
            if surface:
                pressure_out[i] = 0.0  # a Dirichlet row: p_D (0, or the Laplace pressure) is written after the solve
            else:
                p_jacobi = (ppe_rhs[i] + off) / ppe_diag[i]
                pressure_out[i] = (1.0 - relaxation) * pressure_in[i] + relaxation * p_jacobi

    return solve_jacobi_sweep


solve_jacobi_sweep, solve_jacobi_sweep_plain = row_kernel_pair(_make_solve_jacobi_sweep, "solve_jacobi_sweep")


# With the pair coefficients stored by compute_ppe_system (``store_coefficients``): the same sums without
# recomputing a_ij in every pass; faster where arithmetic, not memory, bounds a pass (the CPU device).
#
# The solvers keep the Dirichlet rows of the vector they iterate at zero (``zero_dirichlet_rows`` at the start, the
# sweeps and CG's zero direction keep them there, ``set_dirichlet_rows`` writes p_D at the end), so the operators
# read p_j of every fluid neighbour without its free-surface flag (session 24's masked loops' sums bit for bit, one
# gather a pair fewer: 2x on the CPU device, 1.2x on an H200; bench_ppe_operator.py).  The cached thread forms issue
# four entries' loads before their adds (the same order of adds), for more loads in flight per thread.


@wp.func
def _gather_fluid(values: wp.array(dtype=float), j: int, last: int):
    # a fluid neighbour's value; a wall entry (j > last) reads the last fluid row and is not added
    return values[wp.min(j, last)]


@wp.kernel
def apply_ppe_operator_cached_plain(
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    ppe_coefficient_cache: wp.array(dtype=float),
    params: SphParams,
    ppe_ghost: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    # outputs
    result: wp.array(dtype=float),
):
    # A p for a p that is zero on the Dirichlet rows
    i = wp.tid()
    pi = pressure[i]
    ghost = params.ghost_fill != 0
    if particle_free_surface[i] != 0 and not ghost:
        result[i] = pi
        return
    nf = params.fluid_count
    last = nf - 1
    s = params.neighbor_stride
    acc = float(0.0)
    k = neighbor_start[i]
    m = neighbor_count[i]
    quads = k + (m / 4) * 4 * s
    end = k + m * s
    while k < quads:
        j0 = neighbor_index[k]
        j1 = neighbor_index[k + s]
        j2 = neighbor_index[k + 2 * s]
        j3 = neighbor_index[k + 3 * s]
        a0 = ppe_coefficient_cache[k]
        a1 = ppe_coefficient_cache[k + s]
        a2 = ppe_coefficient_cache[k + 2 * s]
        a3 = ppe_coefficient_cache[k + 3 * s]
        p0 = _gather_fluid(pressure, j0, last)
        p1 = _gather_fluid(pressure, j1, last)
        p2 = _gather_fluid(pressure, j2, last)
        p3 = _gather_fluid(pressure, j3, last)
        if j0 < nf:
            acc += a0 * (pi - p0)
        if j1 < nf:
            acc += a1 * (pi - p1)
        if j2 < nf:
            acc += a2 * (pi - p2)
        if j3 < nf:
            acc += a3 * (pi - p3)
        k += 4 * s
    while k < end:
        j = neighbor_index[k]
        if j < nf:
            acc += ppe_coefficient_cache[k] * (pi - pressure[j])
        k += s
    if ghost:
        acc += ppe_ghost[i] * pi
    result[i] = acc


@wp.kernel
def solve_jacobi_sweep_cached_plain(
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    ppe_coefficient_cache: wp.array(dtype=float),
    params: SphParams,
    ppe_rhs: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    relaxation: float,
    pressure_in: wp.array(dtype=float),
    # outputs
    pressure_out: wp.array(dtype=float),
):
    # one sweep of a pressure that is zero on the Dirichlet rows, which it keeps at zero
    i = wp.tid()
    ghost = params.ghost_fill != 0
    if particle_free_surface[i] != 0 and not ghost:
        pressure_out[i] = 0.0
        return
    nf = params.fluid_count
    last = nf - 1
    s = params.neighbor_stride
    off = float(0.0)
    k = neighbor_start[i]
    m = neighbor_count[i]
    quads = k + (m / 4) * 4 * s
    end = k + m * s
    while k < quads:
        j0 = neighbor_index[k]
        j1 = neighbor_index[k + s]
        j2 = neighbor_index[k + 2 * s]
        j3 = neighbor_index[k + 3 * s]
        a0 = ppe_coefficient_cache[k]
        a1 = ppe_coefficient_cache[k + s]
        a2 = ppe_coefficient_cache[k + 2 * s]
        a3 = ppe_coefficient_cache[k + 3 * s]
        p0 = _gather_fluid(pressure_in, j0, last)
        p1 = _gather_fluid(pressure_in, j1, last)
        p2 = _gather_fluid(pressure_in, j2, last)
        p3 = _gather_fluid(pressure_in, j3, last)
        if j0 < nf:
            off += a0 * p0
        if j1 < nf:
            off += a1 * p1
        if j2 < nf:
            off += a2 * p2
        if j3 < nf:
            off += a3 * p3
        k += 4 * s
    while k < end:
        j = neighbor_index[k]
        if j < nf:
            off += ppe_coefficient_cache[k] * pressure_in[j]
        k += s
    p_jacobi = (ppe_rhs[i] + off) / ppe_diag[i]
    pressure_out[i] = (1.0 - relaxation) * pressure_in[i] + relaxation * p_jacobi


def _make_apply_ppe_operator_cached(rows: int):
    # the row forms (TILES, WARPS) only: apply_ppe_operator_cached_plain is written apart (four loads in flight)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def apply_ppe_operator_cached(
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        ppe_coefficient_cache: wp.array(dtype=float),
        params: SphParams,
        ppe_ghost: wp.array(dtype=float),
        pressure: wp.array(dtype=float),
        # outputs
        result: wp.array(dtype=float),
    ):
        # apply_ppe_operator_cached_plain as a row kernel: the lanes split the row as apply_ppe_operator's row form
        # does, so with the a_ij it stored it gives that form's sums bit for bit (a row's lanes return together)
        i, lane = wp.tid()
        pi = pressure[i]
        ghost = params.ghost_fill != 0
        if particle_free_surface[i] != 0 and not ghost:
            if lane == 0:
                result[i] = pi
            return
        s = params.neighbor_stride
        step = wp.static(lane_ops.lanes)() * s
        acc = float(0.0)
        k = neighbor_start[i] + lane * s
        end = neighbor_start[i] + neighbor_count[i] * s
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                acc += ppe_coefficient_cache[k] * (pi - pressure[j])
            k += step
        acc = wp.static(lane_ops.sum)(acc)
        if lane == 0:
            if ghost:
                acc += ppe_ghost[i] * pi
            result[i] = acc

    return apply_ppe_operator_cached


apply_ppe_operator_cached = row_kernel_forms(
    _make_apply_ppe_operator_cached, "apply_ppe_operator_cached", apply_ppe_operator_cached_plain
)


def _make_solve_jacobi_sweep_cached(rows: int):
    # the row forms (TILES, WARPS) only: solve_jacobi_sweep_cached_plain is written apart (four loads in flight)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def solve_jacobi_sweep_cached(
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        ppe_coefficient_cache: wp.array(dtype=float),
        params: SphParams,
        ppe_rhs: wp.array(dtype=float),
        ppe_diag: wp.array(dtype=float),
        relaxation: float,
        pressure_in: wp.array(dtype=float),
        # outputs
        pressure_out: wp.array(dtype=float),
    ):
        # solve_jacobi_sweep_cached_plain as a row kernel (the lanes split the row as solve_jacobi_sweep's row form)
        i, lane = wp.tid()
        ghost = params.ghost_fill != 0
        if particle_free_surface[i] != 0 and not ghost:
            if lane == 0:
                pressure_out[i] = 0.0
            return
        s = params.neighbor_stride
        step = wp.static(lane_ops.lanes)() * s
        off = float(0.0)
        k = neighbor_start[i] + lane * s
        end = neighbor_start[i] + neighbor_count[i] * s
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                off += ppe_coefficient_cache[k] * pressure_in[j]
            k += step
        off = wp.static(lane_ops.sum)(off)
        if lane == 0:
            p_jacobi = (ppe_rhs[i] + off) / ppe_diag[i]
            pressure_out[i] = (1.0 - relaxation) * pressure_in[i] + relaxation * p_jacobi

    return solve_jacobi_sweep_cached


solve_jacobi_sweep_cached = row_kernel_forms(
    _make_solve_jacobi_sweep_cached, "solve_jacobi_sweep_cached", solve_jacobi_sweep_cached_plain
)


@wp.func
def is_dirichlet_row(particle_free_surface: wp.array(dtype=wp.int32), i: int, params: SphParams):
    """Whether row i is a Dirichlet row p_i = p_D (a free-surface particle, unless ghost-filled)."""
    return particle_free_surface[i] != 0 and params.ghost_fill == 0


@wp.kernel
def zero_dirichlet_rows(
    particle_free_surface: wp.array(dtype=wp.int32),
    params: SphParams,
    # outputs
    pressure: wp.array(dtype=float),
):
    # the solve's start: its vector is zero on the Dirichlet rows (their p_D is in b of the rows beside them)
    i = wp.tid()
    if is_dirichlet_row(particle_free_surface, i, params):
        pressure[i] = 0.0


@wp.kernel
def set_dirichlet_rows(
    particle_free_surface: wp.array(dtype=wp.int32),
    params: SphParams,
    ppe_rhs: wp.array(dtype=float),
    # outputs
    pressure: wp.array(dtype=float),
):
    # the solve's end: a Dirichlet row's pressure is its value p_D (its b)
    i = wp.tid()
    if is_dirichlet_row(particle_free_surface, i, params):
        pressure[i] = ppe_rhs[i]


@wp.kernel
def solve_residual(
    particle_free_surface: wp.array(dtype=wp.int32),
    params: SphParams,
    ppe_rhs: wp.array(dtype=float),
    operator_result: wp.array(dtype=float),
    # outputs
    residual: wp.array(dtype=float),
):
    # r = b - A p of the rows solved for; a Dirichlet row's is 0 (it holds p_D, written after the solve)
    i = wp.tid()
    if is_dirichlet_row(particle_free_surface, i, params):
        residual[i] = 0.0
    else:
        residual[i] = ppe_rhs[i] - operator_result[i]


@wp.kernel
def solve_cg_precondition(
    residual: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    # outputs
    z: wp.array(dtype=float),
):
    i = wp.tid()
    z[i] = residual[i] / ppe_diag[i]


@wp.kernel
def solve_cg_step(
    alpha: float,
    direction: wp.array(dtype=float),
    operator_direction: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    # outputs
    pressure: wp.array(dtype=float),
    residual: wp.array(dtype=float),
    z: wp.array(dtype=float),
):
    # x += alpha d, r -= alpha A d, and the next preconditioned residual z = r / diag in the same pass
    # (solve_cg_precondition's arithmetic; unused after the last iteration)
    i = wp.tid()
    pressure[i] = pressure[i] + alpha * direction[i]
    r = residual[i] - alpha * operator_direction[i]
    residual[i] = r
    z[i] = r / ppe_diag[i]


@wp.kernel
def solve_cg_step_device(
    cg: wp.array(dtype=wp.float64),
    ctrl: wp.array(dtype=wp.int32),
    direction: wp.array(dtype=float),
    operator_direction: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    # outputs
    pressure: wp.array(dtype=float),
    residual: wp.array(dtype=float),
    z: wp.array(dtype=float),
):
    # solve_cg_step with alpha (cg[0], rounded to float32 as a kernel argument would be) from the device
    if ctrl[3] != 0:
        return
    i = wp.tid()
    alpha = float(cg[0])
    pressure[i] = pressure[i] + alpha * direction[i]
    r = residual[i] - alpha * operator_direction[i]
    residual[i] = r
    z[i] = r / ppe_diag[i]


@wp.kernel
def solve_cg_direction_device(
    z: wp.array(dtype=float),
    cg: wp.array(dtype=wp.float64),
    # outputs
    direction: wp.array(dtype=float),
):
    i = wp.tid()
    beta = float(cg[1])
    direction[i] = z[i] + beta * direction[i]


@wp.kernel
def solve_cg_direction(
    z: wp.array(dtype=float),
    beta: float,
    # outputs
    direction: wp.array(dtype=float),
):
    i = wp.tid()
    direction[i] = z[i] + beta * direction[i]


def _make_apply_pressure_correction(rows: bool):
    row_wp = wp if rows else None  # the row form's 2D wp.tid() (see row_kernel_pair)
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def apply_pressure_correction(
        particle_x: wp.array(dtype=wp.vec3),
        particle_v_star: wp.array(dtype=wp.vec3),
        particle_renorm: wp.array(dtype=wp.mat33),
        particle_free_surface: wp.array(dtype=wp.int32),
        wall_normal: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        pressure: wp.array(dtype=float),
        scalars: wp.array(dtype=wp.float64),
        surface_pressure: wp.array(dtype=float),
        has_surface_pressure: int,
        ppe_ghost_scale: wp.array(dtype=float),
        # outputs
        particle_v: wp.array(dtype=wp.vec3),
        particle_pressure_grad: wp.array(dtype=wp.vec3),
    ):
        # particle_pressure_grad holds the previous step's gradient on entry (for the wall ghosts).
        # u^{n+1} = u* - dt / rho0 L_i sum_j V (p_j - p_i) grad W_ij  (renormalised, first-order consistent)
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        dt = float(scalars[DT])
        xi = particle_x[i]
        ui = particle_v_star[i]
        pi = pressure[i]
        rho0 = params.rest_density
        two_sided = particle_free_surface[i] == 0
        # a ghost-filled surface row: the air's share sum_air V (p_air - p_i) grad W = lambda (p_i - p0) sum_present V
        # grad W, added pair by pair as a shift of p_j - p_i (0 otherwise, which leaves the sums' bits alone)
        ghost_row = params.ghost_fill != 0 and not two_sided
        shift = float(0.0)
        if ghost_row:
            shift = pi
            if has_surface_pressure != 0:
                shift = pi - surface_pressure[i]
            shift = ppe_ghost_scale[i] * shift
        grad_prev = particle_pressure_grad[i]
        g = wp.vec3(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            xj = particle_x[j]
            rij = xi - xj
            r = wp.length(rij)
            dp = float(0.0)
            if j < params.fluid_count:
                dp = pressure[j] - pi
            else:
                wn = wall_normal[j - params.fluid_count]
                dp = wall_ghost_offset(xi, ui, grad_prev, xj, wn, rho0, dt, two_sided, params.gravity)
            g += params.volume * (dp + shift) * cubic_grad(rij, r, params.support, params.kernel_norm)
            k += stride * params.neighbor_stride
        if wp.static(rows):
            g = wp.static(lane_ops.sum)(g)
        if lane == 0:
            grad_p = g  # a ghost row's support is full: no renormalisation
            if not ghost_row:
                grad_p = particle_renorm[i] * g
            particle_pressure_grad[i] = grad_p
            particle_v[i] = ui - (dt / rho0) * grad_p

    return apply_pressure_correction


apply_pressure_correction, apply_pressure_correction_plain = row_kernel_pair(
    _make_apply_pressure_correction, "apply_pressure_correction"
)
