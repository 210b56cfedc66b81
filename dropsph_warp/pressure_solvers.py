"""Matrix-free solvers of the pressure Poisson equation: relaxed Jacobi and Jacobi-preconditioned CG.

Both solve A p = b (see :mod:`dropsph_warp.kernels.pressure`) to a relative residual
||b - A p|| / ||b|| <= tolerance, warm-started from the previous step's pressure.  CG's dot products
use ``wp.utils.array_inner`` (fast on the CPU device, unlike warp.optim.linear's reductions there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from .kernels import pressure as pk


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

    def bind(self, particle_x, free_surface, neighbors, params, n: int):
        self.args = (particle_x, free_surface, neighbors.start, neighbors.count, neighbors.index, params)
        self.n = n

    def apply(self, p: wp.array, out: wp.array) -> None:
        wp.launch(pk.apply_ppe_operator, dim=self.n, inputs=[*self.args, p], outputs=[out], device=self.device)


class _Workspace:
    def __init__(self, device: str):
        self.device = device
        self.n = -1

    def ensure(self, n: int, names: tuple[str, ...]) -> None:
        if n != self.n:
            for name in names:
                setattr(self, name, wp.zeros(n, dtype=float, device=self.device))
            self.n = n


def _norm(a: wp.array) -> float:
    return math.sqrt(max(float(wp.utils.array_inner(a, a)), 0.0))


class JacobiSolver:
    """Relaxed Jacobi sweeps p <- (1-w) p + w (b + sum a_ij p_j) / a_ii, ping-pong buffers.

    The residual is checked every ``check_every`` sweeps (one extra operator application).
    """

    name = "jacobi"

    def __init__(self, device: str, tolerance: float, max_iterations: int, relaxation: float, check_every: int = 10):
        self.device = device
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.relaxation = relaxation
        self.check_every = check_every
        self.ws = _Workspace(device)

    def solve(self, op: PressureOperator, rhs: wp.array, diag: wp.array, pressure: wp.array) -> SolveResult:
        n = op.n
        self.ws.ensure(n, ("other", "ap", "res"))
        b_norm = _norm(rhs)
        if b_norm == 0.0:
            pressure.zero_()
            return SolveResult(0, 0.0, True)
        cur, nxt = pressure, self.ws.other
        it = 0
        rel = self._residual(op, rhs, cur) / b_norm
        while rel > self.tolerance and it < self.max_iterations:
            for _ in range(min(self.check_every, self.max_iterations - it)):
                wp.launch(
                    pk.solve_jacobi_sweep,
                    dim=n,
                    inputs=[*op.args, rhs, diag, self.relaxation, cur],
                    outputs=[nxt],
                    device=self.device,
                )
                cur, nxt = nxt, cur
                it += 1
            rel = self._residual(op, rhs, cur) / b_norm
        if cur is not pressure:
            wp.copy(pressure, cur)
        return SolveResult(it, rel, rel <= self.tolerance)

    def _residual(self, op, rhs, p) -> float:
        op.apply(p, self.ws.ap)
        wp.launch(pk.solve_residual, dim=op.n, inputs=[rhs, self.ws.ap], outputs=[self.ws.res], device=self.device)
        return _norm(self.ws.res)


class ConjugateGradientSolver:
    """Jacobi-preconditioned conjugate gradients on the symmetric positive definite PPE matrix."""

    name = "cg"

    def __init__(self, device: str, tolerance: float, max_iterations: int):
        self.device = device
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.ws = _Workspace(device)

    def solve(self, op: PressureOperator, rhs: wp.array, diag: wp.array, pressure: wp.array) -> SolveResult:
        n = op.n
        ws = self.ws
        ws.ensure(n, ("r", "z", "d", "ad"))
        b_norm = _norm(rhs)
        if b_norm == 0.0:
            pressure.zero_()
            return SolveResult(0, 0.0, True)
        op.apply(pressure, ws.ad)
        wp.launch(pk.solve_residual, dim=n, inputs=[rhs, ws.ad], outputs=[ws.r], device=self.device)
        rel = _norm(ws.r) / b_norm
        if rel <= self.tolerance:
            return SolveResult(0, rel, True)
        wp.launch(pk.solve_cg_precondition, dim=n, inputs=[ws.r, diag], outputs=[ws.z], device=self.device)
        wp.copy(ws.d, ws.z)
        rz = float(wp.utils.array_inner(ws.r, ws.z))
        it = 0
        while it < self.max_iterations:
            op.apply(ws.d, ws.ad)
            d_ad = float(wp.utils.array_inner(ws.d, ws.ad))
            if not d_ad > 0.0:
                break
            alpha = rz / d_ad
            wp.launch(
                pk.solve_cg_step, dim=n, inputs=[alpha, ws.d, ws.ad], outputs=[pressure, ws.r], device=self.device
            )
            it += 1
            rel = _norm(ws.r) / b_norm
            if rel <= self.tolerance:
                break
            wp.launch(pk.solve_cg_precondition, dim=n, inputs=[ws.r, diag], outputs=[ws.z], device=self.device)
            rz_new = float(wp.utils.array_inner(ws.r, ws.z))
            beta = rz_new / rz
            rz = rz_new
            wp.launch(pk.solve_cg_direction, dim=n, inputs=[ws.z, beta], outputs=[ws.d], device=self.device)
        return SolveResult(it, rel, rel <= self.tolerance)


def make_pressure_solver(numerics, device: str):
    """The solver a scene names in ``numerics.pressure_solver``."""
    if numerics.pressure_solver == "cg":
        return ConjugateGradientSolver(device, numerics.pressure_tolerance, numerics.pressure_max_iterations)
    if numerics.pressure_solver == "jacobi":
        return JacobiSolver(
            device, numerics.pressure_tolerance, numerics.pressure_max_iterations, numerics.jacobi_relaxation
        )
    raise ValueError(f"unknown pressure solver {numerics.pressure_solver!r}; allowed: 'cg', 'jacobi'")
