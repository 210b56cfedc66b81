"""The ISPH step (projection method with a free-surface PPE), in one place.

Per step, on the device:
 1. neighbour list (hash grid) of every fluid particle among fluid and boundary particles;
 2. geometry: density, position divergence, colour gradient, gradient renormalisation;
 3. free-surface flags (position divergence < threshold x dimension);
 4. non-pressure accelerations: gravity, then each active term (viscosity, surface tension, wetting);
 5. adaptive dt (CFL, viscous, force and term limits), computed on the device (kernels/step.py);
 6. predict u* = u + dt a;
 7. PPE (Dirichlet p = 0 on the free surface, Neumann walls by mirrored ghosts), Jacobi or CG;
 8. correct u = u* - dt grad p / rho0, move x = x + dt u (with a wall guard);
 9. particle shifting (Lind et al. 2012), if on.

Two ways to run it.  :meth:`Solver.step` launches the passes one by one and reads dt, the NaN guard
and the PPE residual back on the host (CPU, and CUDA by default).  On CUDA, :meth:`Solver.run_frame`
replays the same passes as one CUDA graph per frame (the step loop in ``wp.capture_while``): dt, the
clock and the error checks stay on the device and the host synchronises once per frame.  The PPE's
convergence loop runs there too (``wp.capture_while``: CG with its inner products, alpha and beta in
device arrays; Jacobi with the residual checked in ``wp.capture_if``), or Jacobi runs a fixed number of
sweeps (``fixed_ppe_iterations``).  The graph path reproduces the host path bit for bit
(tests/test_speed_parity.py, benchmarks/bench_gpu_speed.py).  Warp's API capture runs the same graphs on
the CPU device.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .frame_graph import FrameGraphSolver, StepInfo
from .kernels import integrate as ik
from .kernels import pressure as pk
from .kernels import step as stk
from .kernels.lanes import THREADS, TILES, WARPS
from .model import Model, State
from .pressure_solvers import PressureOperator, SolveResult, launch_rows, make_pressure_solver
from .terms import StepContext, active_terms


class Solver(FrameGraphSolver):
    """Advances a :class:`State` of a :class:`Model` by one ISPH step. Owns all scratch buffers.

    fixed_ppe_iterations: if set, the Jacobi PPE solve runs exactly this many sweeps with no residual
    check (comparable timings).
    row_kernels: the neighbour passes' form (kernels/lanes.py): THREADS (False, a thread per particle), TILES
    (True, a block of ROW_LANES threads per particle, kernels/params.py) or WARPS (a warp per particle, several
    particles a block; CUDA only); None picks ``DEFAULT_ROW_FORM`` on a GPU below ``ROW_KERNEL_MAX_PARTICLES``
    fluid particles (benchmarks/bench_gpu_speed.py) and threads on the CPU.
    sliced_neighbors: lay the neighbour rows out in warp-wide slices (:class:`NeighborList`); None: on a GPU
    with thread kernels (coalesced row reads), compact rows otherwise.  The same sums either way.
    cache_ppe_coefficients: store a_ij per neighbour once per step for the PPE operator and sweeps (4 bytes
    per list entry); None: on (the CPU's arithmetic-bound passes; on a GPU read like the list, coalesced with
    slices or by a row kernel's lanes: the row form with the cache was the fastest graph form at 1e4 particles on
    an H200 in session 25, 1.197 against 1.238 ms a step; unsliced thread kernels are the one form it slows).
    """

    # H100, session 2: rows win at 1e4 (1.23 vs 1.90 ms), threads at 1e5 (3.31 vs 3.88). Session 4 timed sliced
    # threads with the a_ij cache at 0.58 ms at 1e4, but on a drop that earlier forms had spread (half the
    # neighbours), so that is no evidence against rows there; at 1e6 (16.8 vs 39.5 ms) it is
    ROW_KERNEL_MAX_PARTICLES = 30_000
    # H200, session 27 (gpu_speed_gpu-s27a): WARPS 0.705 ms a step graph against TILES 0.794 at 1e4 (cached a_ij);
    # from 1e5 the sliced thread kernels win (2.04 ms against 2.51 for WARPS, 22.0 against 11.3 at 1e6)
    DEFAULT_ROW_FORM = WARPS  # the row form a CUDA device takes below ROW_KERNEL_MAX_PARTICLES

    def __init__(
        self,
        model: Model,
        record_launches: bool = False,
        fixed_ppe_iterations: int | None = None,
        row_kernels: bool | int | None = None,
        cache_ppe_coefficients: bool | None = None,
        sliced_neighbors: bool | None = None,
    ):
        self.model = model
        self.spec = model.spec
        self.device = model.device
        num = self.spec.numerics
        self.neighbors = self._neighbor_list()
        self.terms = [t(model) for t in active_terms(self.spec)]
        self.fixed_ppe_iterations = fixed_ppe_iterations
        self.pressure_solver = make_pressure_solver(num, self.device, fixed_iterations=fixed_ppe_iterations)
        self.operator = PressureOperator(self.device)
        self.has_gravity = any(g != 0.0 for g in self.spec.physics.gravity)
        self.has_solids = bool(self.spec.solids)
        self.shifting = num.shifting > 0.0
        self.launched: list[str] = [] if record_launches else None
        self.row_kernels = row_kernels
        self.sliced_neighbors = sliced_neighbors
        self._auto_cache = cache_ppe_coefficients is None
        self.cache_ppe_coefficients = bool(cache_ppe_coefficients)
        self.ppe_coefficients = None
        self._init_frame_graph()
        self._allocate(model.fluid_count)

    def _allocate(self, n: int) -> None:
        d = self.device
        self.divergence = wp.zeros(n, dtype=float, device=d)
        self.color_grad = wp.zeros(n, dtype=wp.vec3, device=d)
        self.renorm = wp.zeros(n, dtype=wp.mat33, device=d)
        self.acc = wp.zeros(n, dtype=wp.vec3, device=d)
        self.v_star = wp.zeros(n, dtype=wp.vec3, device=d)
        self.rhs = wp.zeros(n, dtype=float, device=d)
        self.diag = wp.zeros(n, dtype=float, device=d)
        # the air weights g_i of ghost-filled surface rows (numerics.free_surface_condition), else none
        self.ppe_ghost = wp.zeros(n, dtype=float, device=d) if self.model.params.ghost_fill else None
        self.ppe_ghost_scale = wp.zeros(n, dtype=float, device=d) if self.model.params.ghost_fill else None
        self.grad_p = wp.zeros(n, dtype=wp.vec3, device=d)
        self.grad_p_saved = None  # graph path only: grad p before the step, restored if the step fails
        self.maxima = wp.zeros(2, dtype=float, device=d)
        self.allocated_for = n
        self._graphs.clear()
        if self.row_kernels is None:
            self.rows = (
                self.DEFAULT_ROW_FORM if wp.get_device(d).is_cuda and n < self.ROW_KERNEL_MAX_PARTICLES else False
            )
        else:
            self.rows = self._row_form(self.row_kernels)
        self._choose_neighbor_layout()

    def _choose_neighbor_layout(self) -> None:
        cuda = wp.get_device(self.device).is_cuda
        sliced = self.sliced_neighbors
        if sliced is None:
            sliced = cuda and not self.rows
        self.neighbors.sliced = sliced
        self.neighbors.row_kernels = self.rows  # the CellGrid build's row kernels with the passes'
        if self._auto_cache:
            self.cache_ppe_coefficients = not cuda or sliced or self.rows
        if not self.cache_ppe_coefficients:
            self.ppe_coefficients = None

    def _row_form(self, rows: bool | int) -> int:
        form = int(rows)
        if form not in (THREADS, TILES, WARPS):
            raise ValueError(f"row_kernels = {rows!r}: allowed are False / THREADS, True / TILES and WARPS (0, 1, 2)")
        if form == WARPS and not wp.get_device(self.device).is_cuda:
            raise ValueError(
                f"row_kernels = WARPS (a warp of shuffling lanes per particle) needs a CUDA device, not {self.device}: "
                "use TILES or THREADS there"
            )
        return form

    def set_row_kernels(self, rows: bool | int) -> None:
        """Switch the particle passes' form (drops captured graphs): THREADS (False, a thread per particle), TILES
        (True, a block of ROW_LANES lanes per particle) or WARPS (a warp of lanes per particle, several a block; CUDA
        only), see kernels/lanes.py."""
        self.row_kernels = self.rows = self._row_form(rows)
        self._choose_neighbor_layout()
        self._graphs.clear()

    def set_sliced_neighbors(self, sliced: bool | None) -> None:
        """Force the sliced (True) or compact (False) neighbour layout, or None for automatic (drops graphs)."""
        self.sliced_neighbors = sliced
        self._choose_neighbor_layout()
        self._graphs.clear()

    def set_coefficient_cache(self, on: bool) -> None:
        """Switch the a_ij cache of the PPE on or off (drops captured graphs)."""
        self._auto_cache = False
        self.cache_ppe_coefficients = on
        if not on:
            self.ppe_coefficients = None
        self._graphs.clear()

    def _launch(self, kernel, dim, inputs, outputs=()):
        if self.launched is not None:
            self.launched.append(kernel.key)
        launch_rows(kernel, dim, inputs, list(outputs), self.device, self.rows)

    # -- time step ------------------------------------------------------------------------------
    def time_step_limit(self, max_speed: float, max_acc: float) -> float:
        """dt [s] = min(cfl dx/|u|, C_a sqrt(dx/|a|), C_nu dx^2/nu, term limits, dt_max), length scale dx.

        Host twin of kernels/step.py ``compute_time_step`` (which the step uses)."""
        num = self.spec.numerics
        dx = num.particle_spacing
        limits = [num.dt_max]
        if max_speed > 0.0:
            limits.append(num.cfl * dx / max_speed)
        if max_acc > 0.0:
            limits.append(num.force_number * math.sqrt(dx / max_acc))
        limits.append(self._fixed_limit())
        return min(limits)

    # -- the step -------------------------------------------------------------------------------
    def step(
        self,
        state_in: State,
        state_out: State,
        dt: float | None = None,
        dt_cap: float = math.inf,
        dt_scale: float = 1.0,
    ) -> StepInfo:
        """Advance ``state_in`` by one step into ``state_out``; ``state_in`` is only read (a step can be retried).

        dt: step [s], or None for the adaptive one times ``dt_scale`` (a retry's back-off, in (0, 1]), never
        above ``dt_cap`` [s] (used to land on frames).
        """
        n = self.model.fluid_count
        if n != self.allocated_for:
            self._allocate(n)
        ctx, scalars = self._host_forces(state_in, state_out, dt, dt_cap, dt_scale)
        self._ensure_coefficients()
        result = self._projection(state_in, state_out, ctx, captured=False)
        guard_hits = int(self.flags.numpy()[stk.STEP_GUARD_HITS])
        return StepInfo(
            float(scalars[stk.DT]),
            result.iterations,
            result.residual,
            result.converged,
            float(scalars[stk.MAX_SPEED]),
            guard_hits,
        )

    def _summation_density(self, state_out: State) -> wp.array:
        return state_out.particle_density  # the ISPH state's density is the summation density

    def _projection(self, state_in: State, state_out: State, ctx: StepContext, captured: bool) -> SolveResult:
        """Predict, PPE, pressure correction, move, shift (dt read from ``self.scalars``)."""
        model = self.model
        n = model.fluid_count
        p = model.params
        nb = self.neighbors
        lists = [nb.start, nb.count, nb.index]
        self._launch(ik.integrate_velocity, n, [state_in.particle_v, self.acc, self.scalars], [self.v_star])
        self._launch(
            pk.compute_ppe_system,
            n,
            [
                state_in.particle_x,
                self.v_star,
                state_out.particle_density,
                state_out.particle_free_surface,
                self.grad_p,
                *self._surface_pressure(ctx),
                model.wall_normal,
                *lists,
                p,
                self.scalars,
                self.spec.numerics.density_relaxation,
                int(self.ppe_coefficients is not None),
            ],
            [
                self.rhs,
                self.diag,
                self._or_placeholder(self.ppe_coefficients),
                self._or_placeholder(self.ppe_ghost),
                self._or_placeholder(self.ppe_ghost_scale),
            ],
        )
        fs = state_out.particle_free_surface
        self.operator.bind(
            state_in.particle_x, fs, nb, p, n, self.rows, self.ppe_coefficients, self._or_placeholder(self.ppe_ghost)
        )
        if state_out.particle_pressure is not state_in.particle_pressure:
            wp.copy(state_out.particle_pressure, state_in.particle_pressure)
        if captured:
            result = self.pressure_solver.solve_captured(
                self.operator, self.rhs, self.diag, state_out.particle_pressure, self.scalars, self.flags
            )
        else:
            result = self.pressure_solver.solve(self.operator, self.rhs, self.diag, state_out.particle_pressure)
        if self.launched is not None:
            self.launched += self._solver_kernel_names()
        self._launch(
            pk.apply_pressure_correction,
            n,
            [
                state_in.particle_x,
                self.v_star,
                self.renorm,
                state_out.particle_free_surface,
                model.wall_normal,
                *lists,
                p,
                state_out.particle_pressure,
                self.scalars,
                *self._surface_pressure(ctx),
                self._or_placeholder(self.ppe_ghost_scale),
            ],
            [state_out.particle_v, self.grad_p],
        )
        if self.has_solids:
            self._launch(
                ik.integrate_positions,
                n,
                [state_in.particle_x, state_out.particle_v, model.wall_normal, model.wall_depth, *lists, p]
                + [self.scalars],
                [state_out.particle_x, state_out.particle_v, self.flags[stk.STEP_GUARD_HITS :]],
            )
        else:
            self._launch(
                ik.advect_positions,
                n,
                [state_in.particle_x, state_out.particle_v, self.scalars],
                [state_out.particle_x, state_out.particle_v],
            )
        self._shift_particles(state_in, state_out, lists, p)
        return result

    def _ensure_coefficients(self) -> None:
        """Size the a_ij cache to the neighbour list (outside any capture)."""
        if self.cache_ppe_coefficients:
            cap = self.neighbors.index.shape[0]
            if self.ppe_coefficients is None or self.ppe_coefficients.shape[0] != cap:
                self.ppe_coefficients = wp.zeros(max(cap, 1), dtype=float, device=self.device)

    def _or_placeholder(self, array: wp.array | None) -> wp.array:
        # an optional float buffer (the a_ij cache, the ghost rows' air weights and extrapolation factors), or any
        # float array in its place when the option is off: the kernels neither write nor read it then
        return array if array is not None else self.rhs

    # -- the graph path (CUDA) ------------------------------------------------------------------
    def _prepare_capture(self, n: int) -> None:
        if self.grad_p_saved is None:
            self.grad_p_saved = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self._ensure_coefficients()
        prepare = getattr(self.pressure_solver, "prepare_capture", None)
        if prepare is not None:
            prepare(n)  # the captured solve's buffers: a conditional graph body cannot allocate

    def _frame_residual(self, scalars) -> float:
        return math.nan if self.fixed_ppe_iterations is not None else float(scalars[stk.PPE_RESIDUAL])

    def _ppe_check(self):
        """(device array of this step's final PPE residual, tolerance) for the step guard; (None, 0) for the
        fixed-sweep Jacobi, whose solve always counts as converged."""
        if self.fixed_ppe_iterations is not None:
            return None, 0.0
        return self.pressure_solver.final_residual, float(self.pressure_solver.tolerance)

    def _step_body(self, a: State, b: State, limits) -> None:
        """One step a -> b and its commit back into a, with no host synchronisation (captured)."""
        n = self.model.fluid_count
        wp.copy(self.grad_p_saved, self.grad_p)
        self._launch(stk.set_frame_cap, 1, [], [self.scalars])
        ctx = self._forces(a, b, limits, check=(self.neighbors_needed, self.flags))
        result = self._projection(a, b, ctx, captured=True)
        self._check_and_commit(a, b)
        self._launch(stk.restore_vec3, n, [self.grad_p_saved, self.flags], [self.grad_p])
        self._launch(stk.finish_step, 1, [limits, result.iterations], [self.scalars, self.flags])

    def persistent_arrays(self) -> dict[str, wp.array]:
        """Scratch arrays a step reads from the previous one (lagged fields) and overwrites: what a retried
        step must restore and a checkpoint must store, besides the :class:`State`. ``grad_p``: the previous
        step's pressure gradient [Pa/m], shape [fluid_count] (lagged wall tangential gradient and truncation
        correction)."""
        return {"grad_p": self.grad_p}

    def _surface_pressure(self, ctx: StepContext):
        """(Dirichlet values, flag) for the free-surface rows: a term's Laplace pressure, or none (p = 0)."""
        values = ctx.buffers.get("surface_pressure")
        if values is None:
            return self.rhs, 0  # any float array of the right device; not read when the flag is 0
        return values, 1

    def _solver_kernel_names(self) -> list[str]:
        from .plan import solver_kernels

        solver = self.pressure_solver
        return list(solver_kernels(solver.name, fused=getattr(solver, "fused", False)))

    def _nonfinite_message(self, state: State) -> str:
        """Name the particles whose own position or velocity is non-finite (the cause), else those whose
        acceleration is (a neighbour's bad value spreads into every acceleration within a support)."""
        n = self.model.fluid_count
        x = state.particle_x.numpy()[:n]
        v = state.particle_v.numpy()[:n]
        # |v| and |a| as the kernel computes them (float32): finite components can overflow the length
        with np.errstate(over="ignore", invalid="ignore"):
            own = np.nonzero(~(np.isfinite(x).all(axis=1) & np.isfinite(np.linalg.norm(v, axis=1))))[0]
            what = "position or velocity"
            if len(own) == 0:
                own = np.nonzero(~np.isfinite(np.linalg.norm(self.acc.numpy()[:n], axis=1)))[0]
                what = "acceleration"
        ids = self.model.particle_ids[own[:10]].tolist()
        return f"non-finite {what} in {len(own)} particle(s); first ids {ids}"
