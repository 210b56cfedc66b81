"""Running whole frames on the device: one graph per frame (the step loop in ``wp.capture_while``), one per
step where the driver has no conditional graph nodes, or host-driven steps as the last resort.

:class:`FrameGraphSolver` is the part the ISPH (:class:`~dropsph_warp.solver.Solver`) and the weakly
compressible (:class:`~dropsph_warp.wcsph_solver.WcsphSolver`) steps share: the graphs, the clock and the
error flags on the device (``kernels/step.py``), the neighbour grid a CUDA frame loop can capture, and the
first half of every step (``_forces``: neighbours to dt).  A solver provides ``_summation_density(state_out)``
(where the step's summation density goes), ``_step_body(a, b, limits)`` (one step a -> b and its commit back
into a, no host synchronisation),
``_limits()``, ``_prepare_capture(n)`` (what must exist before a capture: a conditional body cannot allocate),
``_frame_residual(scalars)``, ``_ppe_check()``, ``_nonfinite_message(state)`` and the host-driven ``step``.

The step guard (:class:`~dropsph_warp.guards.StepGuard`, ``numerics.step_retries``) runs inside the graph too:
``guard_decide`` (kernels/guards.py) takes the host guard's decisions on the device, a rejected attempt is not
committed and the loop redoes the step from the same state at the backed-off dt, so a guarded frame graph takes
the same steps as guarded host-driven stepping.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from .guards import BACKOFF, MAX_STEP_DISPLACEMENT, RECOVERY, nonfinite_message
from .kernels import density as dk
from .kernels import free_surface as fk
from .kernels import guards as gk
from .kernels import shifting as sk
from .kernels import step as stk
from .model import State
from .neighbors import NeighborList, grid_dim_for
from .terms import StepContext, accumulate_accelerations


class SimulationError(RuntimeError):
    """The simulation cannot continue (non-finite values, time step collapse)."""


@dataclass
class StepInfo:
    """What one step did: dt [s], PPE iterations and relative residual, wall-guard activations."""

    dt: float
    ppe_iterations: int
    ppe_residual: float
    ppe_converged: bool
    max_speed: float
    guard_hits: int


class FrameGraphSolver:
    """The device clock and frame graphs of a solver (see the module docstring for what a solver provides)."""

    def _init_frame_graph(self) -> None:
        d = self.device
        self.scalars = wp.zeros(stk.SCALAR_COUNT, dtype=wp.float64, device=d)
        self.flags = wp.zeros(stk.FLAG_COUNT, dtype=wp.int32, device=d)
        self.neighbors_needed = wp.zeros(1, dtype=wp.int32, device=d)
        self._host_scalars = np.zeros(stk.SCALAR_COUNT, dtype=np.float64)
        self._graphs: dict = {}
        self.graph_mode: str | None = None  # run_frame's: "loop" (capture_while), "step" or "eager" (fallbacks)
        self._guard_params = None  # gk.GuardParams of the graph being captured, None without a guard
        self._guard_speed = wp.zeros(1, dtype=float, device=d)
        self._guard_nonfinite = wp.zeros(1, dtype=wp.int32, device=d)

    def set_cell_grid(self, on: bool) -> None:
        """Bin the neighbour search with :class:`~dropsph_warp.cell_grid.CellGrid` (True) or ``wp.HashGrid``
        (False): the same rows in the same order, so the same results; the cell grid is built by launches
        alone, which a CUDA frame loop needs (drops captured graphs)."""
        nb = self.neighbors
        if nb.cell_grid == on:
            return
        new = self._neighbor_list(sliced=nb.sliced, cell_grid=on, fixed_width=nb.fixed_width)
        new.row_kernels = nb.row_kernels
        new.reserve(self.model.particle_count, nb.index.shape[0])
        self.neighbors = new
        self._graphs.clear()

    def _neighbor_list(self, **layout) -> NeighborList:
        # the one-pass fixed-width build where the build runs in parallel (a GPU), unless told otherwise
        layout.setdefault("fixed_width", wp.get_device(self.device).is_cuda)
        return NeighborList(
            self.spec.support_radius, self.spec.dimension, self.device, grid_dim=grid_dim_for(self.spec), **layout
        )

    def set_fixed_width_neighbors(self, on: bool) -> None:
        """Build the neighbour list in one pass at fixed row places (True) or count -> scan -> fill (False): the
        same rows in the same order, so the same results (drops captured graphs)."""
        nb = self.neighbors
        if nb.fixed_width != on:
            nb.fixed_width = on
            nb.total = 0
            self._graphs.clear()

    def graph_supported(self) -> str | None:
        """None if :meth:`run_frame` can run this scene, else why not (CUDA graphs on the GPU; Warp's API
        capture replays the same launches on the CPU device)."""
        return None

    def _check_and_commit(self, a: State, b: State) -> None:
        """Graph mode: the step guard's check of b (if the frame has one), then b copied back into a unless
        the step failed or was rejected (``flags``)."""
        n = self.model.fluid_count
        gp = self._guard_params
        if gp is not None:
            self._guard_speed.zero_()
            self._guard_nonfinite.zero_()
            self._launch(
                gk.compute_state_check,
                n,
                [b.particle_x, b.particle_v, b.particle_density, b.particle_pressure],
                [self._guard_speed, self._guard_nonfinite],
            )
            residual, _ = self._ppe_check()
            inputs = [self._guard_speed, self._guard_nonfinite, self.scalars if residual is None else residual, gp]
            self._launch(gk.guard_decide, 1, inputs, [self.scalars, self.flags])
        # x holds the boundary particles too, but only the fluid part moves
        fields = ("particle_x", "particle_v", "particle_density", "particle_pressure", "particle_free_surface")
        self._launch(
            stk.commit_state, n, [self.flags, *(getattr(b, f) for f in fields)], [getattr(a, f) for f in fields]
        )

    def _make_guard_params(self, guard) -> gk.GuardParams:
        gp = gk.GuardParams()
        gp.retries = guard.retries
        gp.backoff = BACKOFF
        gp.recovery = RECOVERY
        gp.max_displacement = MAX_STEP_DISPLACEMENT * self.spec.numerics.particle_spacing
        residual, tolerance = self._ppe_check()
        gp.tolerance = tolerance
        gp.has_residual = int(residual is not None)
        return gp

    sound_speed = 0.0  # c0 [m/s] of an acoustic CFL limit (the WCSPH scheme's); 0: the advective one

    # -- time step --------------------------------------------------------------------------------
    def _fixed_limit(self) -> float:
        """The state-independent limits: viscous C_nu dx^2 / nu and the terms' own [s]."""
        num = self.spec.numerics
        dx = num.particle_spacing
        limits = [math.inf]
        nu = self.spec.physics.viscosity / self.spec.physics.density
        if nu > 0.0:
            limits.append(num.viscous_number * dx * dx / nu)
        limits.extend(t.dt_limit() for t in self.terms)
        return min(limits)

    def _limits(self) -> stk.StepLimits:
        """What kernels/step.py ``compute_time_step`` needs for the adaptive dt."""
        num = self.spec.numerics
        lim = stk.StepLimits()
        lim.dt_max = num.dt_max
        lim.cfl_dx = num.cfl * num.particle_spacing
        lim.force_number = num.force_number
        lim.dx = num.particle_spacing
        lim.fixed_limit = self._fixed_limit()
        lim.dt_min = num.dt_min
        lim.eps = 1e-9 / self.spec.output.fps
        lim.sound_speed = self.sound_speed
        return lim

    def _forces(self, state_in: State, state_out: State, limits, check) -> StepContext:
        """Neighbours, geometry, free surface, non-pressure accelerations, dt (all on the device); the
        summation density goes to ``_summation_density(state_out)``."""
        model = self.model
        n = model.fluid_count
        p = model.params
        nb = self.neighbors
        p.neighbor_stride = nb.stride  # every neighbour pass of this step reads the list's layout from here
        nb.build(state_in.particle_x, n, check)
        if self.launched is not None:
            self.launched += nb.kernel_names()
            if check is not None and nb.check_kernel_name() is not None:
                self.launched.append(nb.check_kernel_name())
        lists = [nb.start, nb.count, nb.index]
        density = self._summation_density(state_out)
        self._launch(
            dk.compute_geometry,
            n,
            [state_in.particle_x, *lists, p],
            [density, self.divergence, self.color_grad, self.renorm],
        )
        threshold = self.spec.free_surface_divergence
        self._launch(
            fk.compute_free_surface,
            n,
            [
                state_in.particle_x,
                self.divergence,
                density,
                self.color_grad,
                *lists,
                p,
                threshold,
                self.spec.free_surface_scan_distance,
            ],
            [state_out.particle_free_surface],
        )

        buffers = {
            "free_surface": state_out.particle_free_surface,
            "density": density,
            "color_grad": self.color_grad,
        }
        ctx = accumulate_accelerations(
            self._launch, model, state_in, nb, self.acc, self.terms, buffers, self.has_gravity
        )

        self.maxima.zero_()
        blocks = stk.step_maxima_blocks(n)
        inputs = [state_in.particle_v, self.acc, n, blocks]
        self._launch(stk.compute_step_maxima, blocks, inputs, [self.maxima, self.flags])
        self._launch(stk.compute_time_step, 1, [self.maxima, limits], [self.scalars, self.flags])
        return ctx

    def _shift_particles(self, state_in: State, state_out: State, lists: list, p) -> None:
        """Particle shifting (kernels/shifting.py), the last stage of an ISPH and a WCSPH step, if on."""
        if not self.shifting:
            return
        num = self.spec.numerics
        self._launch(
            sk.apply_shifting,
            self.model.fluid_count,
            [
                state_in.particle_x,
                state_out.particle_v,
                self.color_grad,
                state_out.particle_free_surface,
                *lists,
                p,
                num.shifting,
                self.spec.shifting_surface_distance,
                num.shifting_repulsion,
                int(num.shifting_surface_normal == "surface"),
                self.scalars,
            ],
            [state_out.particle_x],
        )

    def _host_forces(self, state_in: State, state_out: State, dt: float | None, dt_cap: float, dt_scale: float):
        """A host-driven step up to its dt: the requested dt, cap and back-off into ``scalars``, the solver's
        ``_forces`` (neighbours to dt, on the device), then dt and the checks read back. Returns (the forces'
        context, the scalars); raises SimulationError for a non-finite input or a dt below dt_min."""
        hs = self._host_scalars
        hs[:] = 0.0
        hs[stk.DT_REQUEST] = 0.0 if dt is None else dt
        hs[stk.DT_CAP] = dt_cap
        hs[stk.DT_SCALE] = dt_scale
        self.scalars.assign(hs)
        self.flags.zero_()
        ctx = self._forces(state_in, state_out, self._limits(), check=None)
        scalars = self.scalars.numpy()
        flags = self.flags.numpy()
        if flags[stk.NONFINITE] > 0:
            raise SimulationError(self._nonfinite_message(state_in))
        if flags[stk.ERROR] == stk.ERROR_DT_MIN:
            raise SimulationError(self._dt_min_message(scalars))
        return ctx, scalars

    def _graph(self, a: State, b: State, loop: bool, guard=None):
        key = (id(a), id(b), self.model.fluid_count, self.neighbors.index.shape[0], loop, guard is not None)
        graph = self._graphs.get(key)
        if graph is None:
            n = self.model.fluid_count
            nb = self.neighbors
            nb.reserve(self.model.particle_count, max(nb.index.shape[0], int(nb.total * 1.15) + 1024))
            nb.reserve_rows(n)
            self._prepare_capture(n)
            nb.check_row_build(a.particle_x, n)  # once, outside the capture: the row kernels' lists or the threads'
            key = (id(a), id(b), n, nb.index.shape[0], loop, guard is not None)
            limits = self._limits()
            running = self.flags[stk.RUNNING : stk.RUNNING + 1]
            self._guard_params = None if guard is None else self._make_guard_params(guard)
            try:
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    if loop:
                        wp.capture_while(running, lambda: self._step_body(a, b, limits))
                    else:
                        self._step_body(a, b, limits)
            finally:
                self._guard_params = None
            graph = capture.graph
            self._graphs[key] = graph
        return graph

    def _set_clock(self, time: float, target: float, dt_scale: float = 1.0, attempt: int = 0) -> None:
        """The device clock for a launch: time and target [s], the guard's dt scale and the attempt of the
        step in progress (carried between the launches of the per-step graphs)."""
        hs = self._host_scalars
        hs[:] = 0.0
        hs[stk.TIME] = time
        hs[stk.TARGET] = target
        hs[stk.DT_CAP] = math.inf
        hs[stk.DT_SCALE] = dt_scale
        self.scalars.assign(hs)
        flags = np.zeros(stk.FLAG_COUNT, dtype=np.int32)
        flags[stk.RUNNING] = 1
        flags[stk.ATTEMPT] = attempt
        self.flags.assign(flags)

    def _continue_clock(self, scalars, flags, target: float) -> None:
        """The next launch of the same frame: from the time reached, with the guard's dt scale and attempt."""
        self._set_clock(float(scalars[stk.TIME]), target, float(scalars[stk.DT_SCALE]), int(flags[stk.ATTEMPT]))

    def run_frame(self, a: State, b: State, time: float, target: float, guard=None) -> tuple[StepInfo, int] | None:
        """Steps from ``time`` to ``target`` [s] on the device, state in ``a`` (``b`` is scratch).

        guard: the :class:`~dropsph_warp.guards.StepGuard` whose policy the graph applies (its dt scale is
        read at the start and written back, its counters grow), or None (no step is ever rejected).
        Needs a prior :meth:`step`, and one after the particle count changed (it allocates the terms' buffers,
        compiles the kernels and gives a changed count fresh scratch, as the host path does).
        Returns (the frame's StepInfo: last dt, summed PPE iterations and guard hits, max speed; steps), or
        None where no graph can be made and a guard is given: the caller then steps on the host.
        One CUDA graph launch and one host synchronisation per frame (one per step where the driver
        has no conditional graph nodes).
        """
        why = self.graph_supported()
        if why is not None:
            raise RuntimeError(why)
        if self.allocated_for != self.model.fluid_count:
            # the host step reallocates (zeroed) scratch for a changed count; a graph would replay stale buffers
            raise RuntimeError(
                f"run_frame after the particle count changed ({self.allocated_for} -> {self.model.fluid_count}) "
                "needs one host step first (Simulation.advance does that)"
            )
        if self.graph_mode is None:
            self.graph_mode = "loop" if wp.is_conditional_graph_supported() else "step"
            if self.graph_mode == "loop" and wp.get_device(self.device).is_cuda:
                # wp.HashGrid.build copies from pageable host memory: not allowed in a conditional body
                self.set_cell_grid(True)
        while self.graph_mode != "eager":
            try:
                graph = self._graph(a, b, self.graph_mode == "loop", guard)
                break
            except Exception as exc:  # noqa: BLE001  a driver or Warp that cannot capture this: a simpler graph
                fallback = "step" if self.graph_mode == "loop" else "eager"
                warnings.warn(f"{self.graph_mode} graph capture failed ({exc}); using {fallback} mode", stacklevel=2)
                self.graph_mode = fallback
                self.set_cell_grid(False)
        if self.graph_mode == "eager":
            return None if guard is not None else self._run_frame_eager(a, b, time, target)
        loop = self.graph_mode == "loop"
        self._set_clock(time, target, 1.0 if guard is None else guard.scale)
        steps = iterations = hits = unconverged = 0
        max_speed = 0.0
        while True:
            try:
                wp.capture_launch(graph)
            except RuntimeError as exc:
                # CUDA instantiates a graph at its first launch, before anything runs: the H100 (Warp 1.19,
                # CUDA 13.4) captured the frame loop but refused to instantiate it ("invalid argument").
                # Nothing has moved yet, so a simpler graph can take the frame over.
                if steps > 0:
                    raise
                fallback = "step" if loop else "eager"
                warnings.warn(f"{self.graph_mode} graph launch failed ({exc}); using {fallback} mode", stacklevel=2)
                self.graph_mode = fallback
                self.set_cell_grid(False)
                self._graphs.clear()
                return self.run_frame(a, b, time, target, guard)
            scalars = self.scalars.numpy()
            flags = self.flags.numpy()
            steps += int(flags[stk.STEPS])
            iterations += int(flags[stk.PPE_ITERATIONS])
            hits += int(flags[stk.GUARD_HITS])
            max_speed = max(max_speed, float(scalars[stk.MAX_SPEED_SEEN]))
            unconverged += int(flags[stk.PPE_UNCONVERGED])
            if guard is not None:
                _absorb_guard_flags(guard, scalars, flags)
            error = int(flags[stk.ERROR])
            if error == stk.ERROR_NEIGHBORS:
                # grow the list (a step that did not fit left the state untouched) and carry on
                needed = int(self.neighbors_needed.numpy()[0])
                self.neighbors.reserve(self.model.particle_count, int(needed * 1.25) + 16)
                self._continue_clock(scalars, flags, target)
                graph = self._graph(a, b, loop, guard)
                continue
            if error == stk.ERROR_NONFINITE:
                raise SimulationError(self._nonfinite_message(a))
            if error == stk.ERROR_NONFINITE_OUTPUT:
                raise SimulationError(
                    f"{nonfinite_message(b, self.model)} (also after {guard.retries} retries down to "
                    f"dt = {float(scalars[stk.DT]):.3e} s)"
                )
            if error == stk.ERROR_DT_MIN:
                raise SimulationError(self._dt_min_message(scalars))
            if loop or flags[stk.RUNNING] == 0:
                break
            self._continue_clock(scalars, flags, target)
        residual = self._frame_residual(scalars)
        info = StepInfo(float(scalars[stk.DT]), iterations, residual, unconverged == 0, max_speed, hits)
        return info, steps

    def _run_frame_eager(self, a: State, b: State, time: float, target: float) -> tuple[StepInfo, int]:
        """run_frame's last resort: host-driven steps, each copied back into ``a``."""
        eps = 1e-9 / self.spec.output.fps
        steps = iterations = guard = 0
        info = None
        while target - time > eps:
            info = self.step(a, b, None, target - time)
            for name in ("particle_x", "particle_v", "particle_density", "particle_pressure", "particle_free_surface"):
                wp.copy(getattr(a, name), getattr(b, name))
            time += info.dt
            steps += 1
            iterations += info.ppe_iterations
            guard += info.guard_hits
        if info is None:
            return StepInfo(0.0, 0, 0.0, True, 0.0, 0), 0
        return StepInfo(info.dt, iterations, info.ppe_residual, info.ppe_converged, info.max_speed, guard), steps

    def launch_steps(self, a: State, b: State, count: int) -> None:
        """Replay ``count`` single-step graphs (adaptive dt, no frame landing) without synchronising:
        the benchmark's timed loop."""
        graph = self._graph(a, b, loop=False)
        self._set_clock(0.0, math.inf)
        for _ in range(count):
            wp.capture_launch(graph)

    def _dt_min_message(self, scalars) -> str:
        dt = float(scalars[stk.DT])
        return (
            f"time step {dt:.3e} s fell below numerics.dt_min = {self.spec.numerics.dt_min:.3e} s "
            f"(max speed {float(scalars[stk.MAX_SPEED]):.3e} m/s, "
            f"max acceleration {float(scalars[stk.MAX_ACC]):.3e} m/s^2)"
        )


def _absorb_guard_flags(guard, scalars, flags) -> None:
    """The device guard's dt scale and the counts of one graph launch into the host :class:`StepGuard`."""
    guard.scale = float(scalars[stk.DT_SCALE])
    c = guard.counters
    c.rejected["ppe_not_converged"] += int(flags[stk.REJECTED_PPE])
    c.rejected["non_finite"] += int(flags[stk.REJECTED_NONFINITE])
    c.rejected["velocity_jump"] += int(flags[stk.REJECTED_JUMP])
    c.accepted_failing["ppe_not_converged"] += int(flags[stk.ACCEPTED_PPE])
    c.accepted_failing["velocity_jump"] += int(flags[stk.ACCEPTED_JUMP])
