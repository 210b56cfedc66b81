"""Matrix-free solvers of the pressure Poisson equation: relaxed Jacobi and Jacobi-preconditioned CG.

Both solve A p = b (see :mod:`dropsph_warp.kernels.pressure`) to a relative residual
||b - A p|| / ||b|| <= tolerance, warm-started from the previous step's pressure.  Dot products use
``wp.utils.array_inner`` on the CPU device (fast there, unlike warp.optim.linear's reductions) and the
allocation-free :class:`~dropsph_warp.reductions.DeviceDot` on a GPU, in the host-driven and the captured
solves alike (the same sums, so graph and eager iterates agree; a conditional graph body cannot hold
array_inner's allocation). On a GPU, CG runs its fused iteration (kernels/cg_fused.py: six launches instead of
twelve, the scalars on the device) in both solves, with DeviceDot's tile sums in DeviceDot's order.

The Dirichlet (free-surface) rows are not iterated: a solve sets them to zero at its start, its sweeps and CG's
direction (r = 0 there, so z = d = 0) keep them there, and it writes their value p_D at its end.  So the cached
operator and sweep need no neighbour's flag (kernels/pressure.py), the residual counts only the rows solved for
(the warm start's stale value on a row that has just become a surface row no longer enters CG's Krylov space or
the residual), and Jacobi takes the same sweeps as when its Dirichlet rows held p_D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from .kernels import pressure as pk
from .kernels.lanes import WARP_ROWS_BLOCK, WARPS
from .reductions import make_dot, tile_count


@dataclass
class SolveResult:
    """Outcome of one PPE solve: iterations used, final relative residual, converged flag."""

    iterations: int
    residual: float
    converged: bool


class PressureOperator:
    """Binds the neighbour list and flags of one step so solvers can apply A and read diag(A)."""

    def __init__(self, device: str):
        self.device = device
        self.args = None
        self.n = 0
        self.rows = False
        self.cached = False
        self.ghost = None
        self.free_surface = None
        self.params = None

    def bind(
        self, particle_x, free_surface, neighbors, params, n: int, rows: bool = False, coefficients=None, ghost=None
    ):
        """coefficients: the a_ij stored by compute_ppe_system (one per list entry), or None to recompute;
        ghost: the air weights g_i of ghost-filled surface rows (read only with ``params.ghost_fill``)."""
        self.n = n
        self.ghost = ghost
        self.free_surface = free_surface
        self.params = params
        self.rows = rows
        self.cached = coefficients is not None
        if self.cached:
            self.args = (free_surface, neighbors.start, neighbors.count, neighbors.index, coefficients, params)
        else:
            self.args = (particle_x, free_surface, neighbors.start, neighbors.count, neighbors.index, params)

    def launch(self, kernel, inputs, outputs) -> None:
        """Launch the operator or sweep ``kernel`` (its cached form if coefficients are bound)."""
        if self.cached:  # the a_ij-reading pair of the same row and thread forms
            kernel = pk.apply_ppe_operator_cached if kernel is pk.apply_ppe_operator else pk.solve_jacobi_sweep_cached
        launch_rows(kernel, self.n, inputs, outputs, self.device, self.rows)

    def apply(self, p: wp.array, out: wp.array) -> None:
        """out = A p, for a p that is zero on the Dirichlet rows (the cached form reads no neighbour's flag)."""
        ghost = self.ghost if self.ghost is not None else p  # any float array when not read
        self.launch(pk.apply_ppe_operator, [*self.args, ghost, p], [out])

    def residual(self, rhs: wp.array, ap: wp.array, out: wp.array) -> None:
        """out = b - A p on the rows solved for, 0 on the Dirichlet rows."""
        inputs = [self.free_surface, self.params, rhs, ap]
        wp.launch(pk.solve_residual, dim=self.n, inputs=inputs, outputs=[out], device=self.device)

    def zero_dirichlet(self, p: wp.array) -> None:
        """A solve's start: p = 0 on the Dirichlet rows, which the iteration then keeps at zero."""
        wp.launch(
            pk.zero_dirichlet_rows, dim=self.n, inputs=[self.free_surface, self.params], outputs=[p], device=self.device
        )

    def set_dirichlet(self, rhs: wp.array, p: wp.array) -> None:
        """A solve's end: p = p_D (the row's b) on the Dirichlet rows."""
        inputs = [self.free_surface, self.params, rhs]
        wp.launch(pk.set_dirichlet_rows, dim=self.n, inputs=inputs, outputs=[p], device=self.device)


def launch_rows(kernel, n: int, inputs, outputs, device, rows: int) -> None:
    """Launch a particle kernel in row form ``rows`` (kernels/lanes.py): a row kernel (kernels/params.py) as a
    block of lanes per particle (TILES, or True), as a warp per particle in blocks of several particles (WARPS),
    else (THREADS, or False) its thread-per-particle twin."""
    lanes = getattr(kernel, "dropsph_row_lanes", None)
    if lanes is None:
        wp.launch(kernel, dim=n, inputs=inputs, outputs=list(outputs), device=device)
    elif rows == WARPS:
        if not wp.get_device(device).is_cuda:
            raise ValueError(f"{kernel.key}: the WARPS row form needs a CUDA device, not {device}")
        dim = (n, lanes)
        wp.launch(
            kernel.dropsph_warps,
            dim=dim,
            inputs=inputs,
            outputs=list(outputs),
            block_dim=WARP_ROWS_BLOCK,
            device=device,
        )
    elif rows:
        wp.launch_tiled(kernel, dim=[n], inputs=inputs, outputs=list(outputs), block_dim=lanes, device=device)
    else:
        wp.launch(kernel.dropsph_plain, dim=n, inputs=inputs, outputs=list(outputs), device=device)


class _CapturedSolve:
    """What the two solvers' graph-capturable solves share: their buffers allocated before a capture."""

    WORK: tuple[str, ...] = ()
    CONTROL: dict = {}

    def prepare_capture(self, n: int) -> None:
        """Allocate what ``solve_captured`` uses for ``n`` rows (a conditional graph body cannot)."""
        self.ws.ensure(n, self.WORK)
        self.dots.reserve(n)
        if self._ctrl is None:
            for name, (size, dtype) in self.CONTROL.items():
                setattr(self, name, wp.zeros(size, dtype=dtype, device=self.device))

    @property
    def final_residual(self) -> wp.array:
        """Device array [1] (float64): the relative residual the last captured solve stopped at (after
        :meth:`prepare_capture`); converged means ``<= tolerance``, as the host solve's ``SolveResult``."""
        return self._rel


class _Workspace:
    def __init__(self, device: str):
        self.device = device
        self.n = -1

    def ensure(self, n: int, names: tuple[str, ...]) -> None:
        if n != self.n:
            for name in names:
                setattr(self, name, wp.zeros(n, dtype=float, device=self.device))
            self.n = n


class _Dots:
    """The solvers' dot products: into a device array (capturable) or read back to the host."""

    def __init__(self, device: str):
        self.device = device
        self.into = make_dot(device)  # f(a, b, out): a . b into the one-element device array ``out``
        self.cpu = not wp.get_device(device).is_cuda
        self._scratch = wp.zeros(1, dtype=float, device=device)

    def reserve(self, n: int) -> None:
        """Size the GPU dot's buffers for ``n`` rows (before a capture)."""
        if hasattr(self.into, "reserve"):
            self.into.reserve(n)

    def host(self, a: wp.array, b: wp.array) -> float:
        if self.cpu:
            return float(wp.utils.array_inner(a, b))
        self.into(a, b, self._scratch)
        return float(self._scratch.numpy()[0])

    def norm(self, a: wp.array) -> float:
        return math.sqrt(max(self.host(a, a), 0.0))


class JacobiSolver(_CapturedSolve):
    """Relaxed Jacobi sweeps p <- (1-w) p + w (b + sum a_ij p_j) / a_ii, ping-pong buffers.

    The residual is checked every ``check_every`` sweeps (one extra operator application).
    """

    name = "jacobi"

    def __init__(
        self,
        device: str,
        tolerance: float,
        max_iterations: int,
        relaxation: float,
        check_every: int = 10,
        fixed_iterations: int | None = None,
    ):
        self.device = device
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.relaxation = relaxation
        self.check_every = check_every
        self.fixed_iterations = fixed_iterations
        self.ws = _Workspace(device)
        self.dots = _Dots(device)
        self._ctrl = None

    WORK = ("other", "ap", "res")  # scratch vectors of n rows
    # the captured solve's device scalars: inner products, loop control, sweep counter, relative residual
    CONTROL = {"_red": (2, float), "_ctrl": (3, wp.int32), "_check": (1, wp.int32), "_rel": (1, wp.float64)}

    def solve(self, op: PressureOperator, rhs: wp.array, diag: wp.array, pressure: wp.array) -> SolveResult:
        if self.fixed_iterations is not None:
            return self.solve_fixed(op, rhs, diag, pressure)
        n = op.n
        self.ws.ensure(n, self.WORK)
        b_norm = self.dots.norm(rhs)
        if b_norm == 0.0:
            pressure.zero_()
            return SolveResult(0, 0.0, True)
        op.zero_dirichlet(pressure)
        cur, nxt = pressure, self.ws.other
        it = 0
        rel = self._residual(op, rhs, cur) / b_norm
        while rel > self.tolerance and it < self.max_iterations:
            for _ in range(min(self.check_every, self.max_iterations - it)):
                op.launch(pk.solve_jacobi_sweep, [*op.args, rhs, diag, self.relaxation, cur], [nxt])
                cur, nxt = nxt, cur
                it += 1
            rel = self._residual(op, rhs, cur) / b_norm
        if cur is not pressure:
            wp.copy(pressure, cur)
        op.set_dirichlet(rhs, pressure)
        return SolveResult(it, rel, rel <= self.tolerance)

    def solve_captured(self, op: PressureOperator, rhs, diag, pressure, scalars, flags) -> SolveResult:
        """The same solve with no host read (graph-capturable): fixed sweeps, or the convergence loop in
        ``wp.capture_while`` with the residual checked in ``wp.capture_if`` every ``check_every`` sweeps (the
        host loop's decisions on the same values, so the same iterates).  Iterations, the final residual and
        unconverged solves are added to ``flags`` / ``scalars`` (kernels/step.py), not returned."""
        if self.fixed_iterations is not None:
            return self.solve_fixed(op, rhs, diag, pressure)
        from .kernels import step as stk

        n = op.n
        ws = self.ws
        self.prepare_capture(n)
        red, ctrl, check, rel = self._red, self._ctrl, self._check, self._rel
        tol, max_it = float(self.tolerance), int(self.max_iterations)

        def residual_norm():
            op.apply(pressure, ws.ap)
            op.residual(rhs, ws.ap, ws.res)
            self.dots.into(ws.res, ws.res, red[1:2])

        def check_residual():
            residual_norm()
            wp.launch(stk.jacobi_check, dim=1, inputs=[red, tol, max_it], outputs=[ctrl, rel], device=self.device)

        def sweep():
            # one sweep into the scratch buffer and back, so every loop pass is the same graph
            op.launch(pk.solve_jacobi_sweep, [*op.args, rhs, diag, self.relaxation, pressure], [ws.other])
            wp.copy(pressure, ws.other)
            wp.launch(stk.jacobi_count, dim=1, inputs=[self.check_every, max_it, ctrl, check], device=self.device)
            wp.capture_if(check, check_residual)

        self.dots.into(rhs, rhs, red[0:1])
        op.zero_dirichlet(pressure)
        residual_norm()
        wp.launch(stk.jacobi_start, dim=1, inputs=[red, tol, max_it], outputs=[ctrl, rel], device=self.device)
        wp.launch(stk.zero_if_flagged, dim=n, inputs=[ctrl, pressure], device=self.device)
        wp.capture_while(ctrl[0:1], sweep)
        op.set_dirichlet(rhs, pressure)
        wp.launch(stk.jacobi_finish, dim=1, inputs=[ctrl, rel, tol], outputs=[scalars, flags], device=self.device)
        return SolveResult(0, math.nan, True)

    def solve_fixed(self, op: PressureOperator, rhs: wp.array, diag: wp.array, pressure: wp.array) -> SolveResult:
        """Exactly ``fixed_iterations`` sweeps, no residual check and no host read (graph-capturable).
        The residual is not computed (NaN in the result)."""
        self.ws.ensure(op.n, self.WORK)
        op.zero_dirichlet(pressure)
        cur, nxt = pressure, self.ws.other
        for _ in range(self.fixed_iterations):
            op.launch(pk.solve_jacobi_sweep, [*op.args, rhs, diag, self.relaxation, cur], [nxt])
            cur, nxt = nxt, cur
        if cur is not pressure:
            wp.copy(pressure, cur)
        op.set_dirichlet(rhs, pressure)
        return SolveResult(self.fixed_iterations, math.nan, True)

    def _residual(self, op, rhs, p) -> float:
        op.apply(p, self.ws.ap)
        op.residual(rhs, self.ws.ap, self.ws.res)
        return self.dots.norm(self.ws.res)


class ConjugateGradientSolver(_CapturedSolve):
    """Jacobi-preconditioned conjugate gradients on the symmetric positive definite PPE matrix."""

    name = "cg"

    def __init__(self, device: str, tolerance: float, max_iterations: int, fused: bool | None = None):
        """fused: run the iteration in six launches with its scalars on the device (kernels/cg_fused.py), in
        the host-driven solve as in the captured one; default on a GPU (its small launches set an iteration's
        time there). The CPU keeps the host loop with ``array_inner`` (fastest there)."""
        self.device = device
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.fused = wp.get_device(device).is_cuda if fused is None else bool(fused)
        self.ws = _Workspace(device)
        self.dots = _Dots(device)
        self._ctrl = None
        self._partials = wp.zeros(0, dtype=float, device=device)

    WORK = ("r", "z", "d", "ad")  # scratch vectors of n rows
    # the captured solve's device scalars: inner products, loop control, alpha/beta, relative residual
    CONTROL = {"_red": (5, float), "_ctrl": (4, wp.int32), "_cg": (4, wp.float64), "_rel": (1, wp.float64)}

    def prepare_capture(self, n: int) -> None:
        super().prepare_capture(n)
        tiles = tile_count(n)
        if self.fused and self._partials.shape[0] < 3 * tiles:
            self._partials = wp.zeros(3 * tiles, dtype=float, device=self.device)  # d.Ad, r.r, r.z tile sums

    def solve(self, op: PressureOperator, rhs: wp.array, diag: wp.array, pressure: wp.array) -> SolveResult:
        if self.fused:
            self._solve_on_device(op, rhs, diag, pressure)
            ctrl, rel = self._ctrl.numpy(), float(self._rel.numpy()[0])
            return SolveResult(int(ctrl[1]), rel, rel <= self.tolerance)
        n = op.n
        ws = self.ws
        ws.ensure(n, self.WORK)
        b_norm = self.dots.norm(rhs)
        if b_norm == 0.0:
            pressure.zero_()
            return SolveResult(0, 0.0, True)
        op.zero_dirichlet(pressure)
        op.apply(pressure, ws.ad)
        op.residual(rhs, ws.ad, ws.r)
        rel = self.dots.norm(ws.r) / b_norm
        if rel <= self.tolerance:
            op.set_dirichlet(rhs, pressure)
            return SolveResult(0, rel, True)
        wp.launch(pk.solve_cg_precondition, dim=n, inputs=[ws.r, diag], outputs=[ws.z], device=self.device)
        wp.copy(ws.d, ws.z)
        rz = self.dots.host(ws.r, ws.z)
        it = 0
        while it < self.max_iterations:
            op.apply(ws.d, ws.ad)
            d_ad = self.dots.host(ws.d, ws.ad)
            if not d_ad > 0.0:
                break
            alpha = rz / d_ad
            step_inputs = [alpha, ws.d, ws.ad, diag]
            wp.launch(pk.solve_cg_step, dim=n, inputs=step_inputs, outputs=[pressure, ws.r, ws.z], device=self.device)
            it += 1
            rel = self.dots.norm(ws.r) / b_norm
            if rel <= self.tolerance:
                break
            rz_new = self.dots.host(ws.r, ws.z)
            beta = rz_new / rz
            rz = rz_new
            wp.launch(pk.solve_cg_direction, dim=n, inputs=[ws.z, beta], outputs=[ws.d], device=self.device)
        op.set_dirichlet(rhs, pressure)
        return SolveResult(it, rel, rel <= self.tolerance)

    def solve_captured(self, op: PressureOperator, rhs, diag, pressure, scalars, flags) -> SolveResult:
        """The same iteration with no host read (graph-capturable): the loop in ``wp.capture_while``, the
        inner products into device arrays and alpha, beta and the stopping test computed there in float64
        from the same float32 products as the host loop (so the same iterates).  Iterations, the residual
        and unconverged solves go to ``flags`` / ``scalars`` (kernels/step.py)."""
        from .kernels import step as stk

        if self.fused:
            self._solve_on_device(op, rhs, diag, pressure)
            wp.launch(
                stk.jacobi_finish, dim=1, inputs=[self._ctrl, self._rel, float(self.tolerance)],
                outputs=[scalars, flags], device=self.device,
            )  # fmt: skip
            return SolveResult(0, math.nan, True)
        n = op.n
        ws = self.ws
        self.prepare_capture(n)
        d = self.device
        red, ctrl, cg, rel = self._red, self._ctrl, self._cg, self._rel
        tol, max_it = float(self.tolerance), int(self.max_iterations)
        inner = self.dots.into

        def body():
            op.apply(ws.d, ws.ad)
            inner(ws.d, ws.ad, red[3:4])
            wp.launch(stk.cg_alpha, dim=1, inputs=[red, ctrl, cg], device=d)
            step_inputs = [cg, ctrl, ws.d, ws.ad, diag]
            wp.launch(pk.solve_cg_step_device, dim=n, inputs=step_inputs, outputs=[pressure, ws.r, ws.z], device=d)
            inner(ws.r, ws.r, red[1:2])
            wp.launch(stk.cg_check, dim=1, inputs=[red, tol, max_it], outputs=[ctrl, rel], device=d)
            wp.capture_if(ctrl[0:1], new_direction)

        def new_direction():
            inner(ws.r, ws.z, red[4:5])  # z = r / diag came with the step
            wp.launch(stk.cg_beta, dim=1, inputs=[red, cg], device=d)
            wp.launch(pk.solve_cg_direction_device, dim=n, inputs=[ws.z, cg], outputs=[ws.d], device=d)

        self._start_on_device(op, rhs, diag, pressure)
        wp.capture_while(ctrl[0:1], body)
        op.set_dirichlet(rhs, pressure)
        wp.launch(stk.jacobi_finish, dim=1, inputs=[ctrl, rel, tol], outputs=[scalars, flags], device=d)
        return SolveResult(0, math.nan, True)

    def _start_on_device(self, op: PressureOperator, rhs, diag, pressure) -> None:
        """The captured solves' start: b.b, p = 0 on the Dirichlet rows, r = b - A p, z = r / diag, d = z, r.z, then
        cg_start's loop control (and p = 0 for a zero right-hand side), all on the device."""
        from .kernels import step as stk

        n, ws, d, red, inner = op.n, self.ws, self.device, self._red, self.dots.into
        inner(rhs, rhs, red[0:1])
        op.zero_dirichlet(pressure)
        op.apply(pressure, ws.ad)
        op.residual(rhs, ws.ad, ws.r)
        inner(ws.r, ws.r, red[1:2])
        wp.launch(pk.solve_cg_precondition, dim=n, inputs=[ws.r, diag], outputs=[ws.z], device=d)
        wp.copy(ws.d, ws.z)
        inner(ws.r, ws.z, red[2:3])
        tol, max_it = float(self.tolerance), int(self.max_iterations)
        wp.launch(stk.cg_start, dim=1, inputs=[red, tol, max_it], outputs=[self._ctrl, self._cg, self._rel], device=d)
        wp.launch(stk.zero_if_flagged, dim=n, inputs=[self._ctrl, pressure], device=d)

    def _solve_on_device(self, op: PressureOperator, rhs, diag, pressure) -> None:
        """The fused iteration (kernels/cg_fused.py): :meth:`_start_on_device`, then per iteration
        the operator, d.Ad's tile sums, alpha, the step with r.r's and r.z's tile sums, the check with beta, the
        new direction. In a capture the loop is a ``capture_while`` node; outside one Warp runs the same loop
        reading the condition back once an iteration (the host-driven solve: the same launches, the same
        iterates); then p_D on the Dirichlet rows. Leaves the count in ``_ctrl[1]``, the relative residual in
        ``_rel``."""
        from .kernels import cg_fused as cf
        from .kernels import reductions as rk

        n = op.n
        ws = self.ws
        self.prepare_capture(n)
        d = self.device
        red, ctrl, cg, rel = self._red, self._ctrl, self._cg, self._rel
        tol, max_it = float(self.tolerance), int(self.max_iterations)
        tiles = tile_count(n)
        # views of this solve's rows and tiles only: a tile past n then reads zeros (the buffers may be longer)
        d_n, ad_n, diag_n, p_n, r_n, z_n = (a[:n] for a in (ws.d, ws.ad, diag, pressure, ws.r, ws.z))
        dad, rr, rz = (self._partials[k * tiles : (k + 1) * tiles] for k in range(3))

        def tiled(kernel, dim, inputs, outputs):
            wp.launch_tiled(kernel, dim=[dim], inputs=inputs, outputs=outputs, block_dim=rk.REDUCE_BLOCK, device=d)

        def body():
            op.apply(ws.d, ws.ad)
            tiled(rk.dot_tiles, tiles, [d_n, ad_n], [dad])
            tiled(cf.cg_alpha_from_partials, 1, [dad, tiles], [red, ctrl, cg])
            tiled(cf.cg_step_partials, tiles, [cg, ctrl, d_n, ad_n, diag_n], [p_n, r_n, z_n, rr, rz])
            tiled(cf.cg_check_beta_from_partials, 1, [rr, rz, tiles, tol, max_it], [red, ctrl, rel, cg])
            # unconditional: after the last iteration it only rewrites the scratch direction
            wp.launch(pk.solve_cg_direction_device, dim=n, inputs=[ws.z, cg], outputs=[ws.d], device=d)

        self._start_on_device(op, rhs, diag, pressure)
        wp.capture_while(ctrl[0:1], body)
        op.set_dirichlet(rhs, pressure)


def make_pressure_solver(numerics, device: str, fixed_iterations: int | None = None):
    """The solver a scene names in ``numerics.pressure_solver``; ``fixed_iterations`` (Jacobi only) runs that
    many sweeps with no convergence check."""
    if fixed_iterations is not None:
        if numerics.pressure_solver != "jacobi":
            raise ValueError("fixed PPE iterations need numerics.pressure_solver = 'jacobi'")
        if fixed_iterations < 1:
            raise ValueError(f"fixed PPE iterations must be >= 1, got {fixed_iterations}")
    if numerics.pressure_solver == "cg":
        return ConjugateGradientSolver(device, numerics.pressure_tolerance, numerics.pressure_max_iterations)
    if numerics.pressure_solver == "jacobi":
        return JacobiSolver(
            device,
            numerics.pressure_tolerance,
            numerics.pressure_max_iterations,
            numerics.jacobi_relaxation,
            fixed_iterations=fixed_iterations,
        )
    raise ValueError(f"unknown pressure solver {numerics.pressure_solver!r}; allowed: 'cg', 'jacobi'")
