"""The scripting API: a scene on a device, advanced by steps, by a time, or by frames.

import dropsph_warp as dw
sim = dw.Simulation.from_scene("scenes/droplet_on_plate.toml", device="cpu",
                               overrides=["physics.surface_tension=0.07"])
sim.advance_frame()
x = sim.positions()        # (N, 3) float32 [m]
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .frame_graph import SimulationError, StepInfo
from .guards import BACKOFF, StepGuard, find_initial_overlaps, nonfinite_mask, nonfinite_message
from .model import Model, build_model, make_params
from .resources import check_memory
from .solver import Solver
from .spec import SceneSpec


def make_solver(model: Model, record_launches: bool = False, **options):
    """The step of the scene's ``numerics.scheme``: :class:`Solver` (ISPH, with its speed ``options``) or the
    WCSPH baseline."""
    if model.spec.numerics.scheme == "wcsph":
        from .wcsph_solver import WcsphSolver

        return WcsphSolver(model, record_launches=record_launches)
    return Solver(model, record_launches=record_launches, **options)


class Simulation:
    """A running simulation of one scene on one Warp device.

    Attributes: ``time`` [s] simulated so far, ``frame`` (frames completed), ``steps`` taken,
    ``last_step`` (:class:`~dropsph_warp.frame_graph.StepInfo` of the latest step), ``removed_count``
    (fluid particles removed after leaving the domain), ``initial_overlap_removed`` (fluid particles
    dropped before the first step because they overlapped, ``numerics.initial_overlap = "remove"``),
    ``guard`` (the :class:`~dropsph_warp.guards.StepGuard` with its retry counters; None when
    ``numerics.step_retries = 0``).
    """

    def __init__(
        self,
        spec: SceneSpec,
        device: str | None = None,
        record_launches: bool = False,
        graph: bool | None = None,
        fixed_ppe_iterations: int | None = None,
        row_kernels: bool | None = None,
        sliced_neighbors: bool | None = None,
    ):
        """graph: advance frames as one device graph each
        (:meth:`~dropsph_warp.frame_graph.FrameGraphSolver.run_frame`, the step guard applied on the device;
        None: the scene's ``numerics.frame_graph``): ``advance``'s callback is then called once per frame with
        the frame's StepInfo, and ``step()`` stays the host-driven step.
        fixed_ppe_iterations, row_kernels, sliced_neighbors: see :class:`~dropsph_warp.solver.Solver`
        (ISPH only; None picks the fastest form for the device)."""
        wp.init()
        self.spec = spec
        graph = spec.numerics.frame_graph if graph is None else graph
        check_memory(spec, wp.get_device(device))  # refuse before allocating what cannot fit
        self.model: Model = build_model(spec, device)
        self.initial_overlap_removed = self._resolve_initial_overlaps()
        retries = spec.numerics.step_retries
        self.guard: StepGuard | None = StepGuard(self.model, retries) if retries > 0 else None
        self.solver = make_solver(
            self.model,
            record_launches=record_launches,
            fixed_ppe_iterations=fixed_ppe_iterations,
            row_kernels=row_kernels,
            **({} if sliced_neighbors is None else {"sliced_neighbors": sliced_neighbors}),
        )
        if graph:
            why = self.solver.graph_supported()
            if why is not None:
                raise ValueError(f"graph=True: {why}")
        self.graph = graph
        self._state = self.model.state()
        self._next = self.model.state()
        initialize = getattr(self.solver, "initialize_state", None)  # the WCSPH scheme's hydrostatic start
        if initialize is not None:
            initialize(self._state)
        self.time = 0.0
        self.frame = 0
        self.steps = 0
        self.removed_count = 0
        self._reorder = None  # CellReorder, made on first use (numerics.reorder_particles)
        self.last_step: StepInfo | None = None
        self.ppe_iterations_total = 0
        self._graph_primed = False  # a host step has run since construction / the last load_state_dict

    @classmethod
    def from_scene(cls, path, device: str | None = None, overrides=None, **kwargs) -> Simulation:
        """Load a scene file (with ``"section.key=value"`` overrides) and build it on ``device``."""
        return cls(SceneSpec.from_toml(path, overrides), device, **kwargs)

    @property
    def device(self) -> str:
        return self.model.device

    @property
    def frame_duration(self) -> float:
        """Seconds between output frames (1 / fps)."""
        return 1.0 / self.spec.output.fps

    # -- advancing ------------------------------------------------------------------------------
    def step(self, dt: float | None = None, dt_cap: float = float("inf")) -> StepInfo:
        """One solver step of ``dt`` [s] (adaptive when None, capped at ``dt_cap``).

        Raises :class:`~dropsph_warp.frame_graph.SimulationError` naming the step and time when the state
        turns non-finite or the time step collapses; the state before the failed step is kept.
        """
        if self.guard is None:
            info = self._solve(dt, dt_cap, 1.0)
        else:
            info = self._guarded_step(dt, dt_cap)
        self._state, self._next = self._next, self._state
        self.time += info.dt
        self.steps += 1
        self.last_step = info
        self.ppe_iterations_total += info.ppe_iterations
        return info

    def _solve(self, dt, dt_cap, dt_scale) -> StepInfo:
        try:
            return self.solver.step(self._state, self._next, dt, dt_cap, dt_scale)
        except SimulationError as exc:
            raise SimulationError(f"step {self.steps + 1} at t = {self.time:.6g} s: {exc}") from None

    def _guarded_step(self, dt, dt_cap) -> StepInfo:
        """Solve into ``_next``; on a rejected result retry from the untouched ``_state`` at BACKOFF x dt."""
        guard = self.guard
        guard.save(self.solver)
        scale = guard.scale
        for attempt in range(guard.retries + 1):
            info = self._solve(None if dt is None else dt * scale, dt_cap, scale if dt is None else 1.0)
            reason, _ = guard.check(self._next, info, self.solver.launched)
            if reason is None:
                guard.accept(scale)
                return info
            if attempt == guard.retries:
                break
            guard.reject(reason)
            guard.restore(self.solver)
            scale *= BACKOFF
        if reason == "non_finite":
            raise SimulationError(
                f"step {self.steps + 1} at t = {self.time:.6g} s: {nonfinite_message(self._next, self.model)} "
                f"(also after {guard.retries} retries down to dt = {info.dt:.3e} s)"
            )
        guard.accept(scale, failing=reason)
        return info

    def advance(self, duration: float, callback=None) -> int:
        """Advance by ``duration`` [s]; the last step is shortened to land on the target time. Returns steps."""
        target = self.time + duration
        taken = 0
        if self.graph and target - self.time > 1e-9 * self.frame_duration:
            if self._host_step_first():
                info = self.step(dt_cap=target - self.time)
                self._graph_primed = True
                taken += 1
                if callback is not None:
                    callback(self, info)
            if target - self.time > 1e-9 * self.frame_duration:
                taken += self._advance_graph(target, callback)
        while target - self.time > 1e-9 * self.frame_duration:
            info = self.step(dt_cap=target - self.time)
            taken += 1
            if callback is not None:
                callback(self, info)
        self.time = target  # dt was capped at the remaining time: only round-off is left
        self.remove_escaped()
        if self.spec.numerics.reorder_particles:
            self.reorder_particles()
        return taken

    def _host_step_first(self) -> bool:
        """Whether the next graph frame starts with a host step: the first one, the first after a checkpoint load,
        and the first after the particle count changed (particles left the domain) run on the host, where the step
        compiles and allocates what the graph replays (the terms' buffers for the count). Construction,
        ``load_state_dict`` and ``_keep_fluid`` unprime."""
        return not self._graph_primed

    def _advance_graph(self, target: float, callback) -> int:
        """The whole way to ``target`` on the device (state stays in ``self._state``), the step guard applied
        there; 0 where no graph can be made with the guard (``advance`` then steps on the host)."""
        try:
            done = self.solver.run_frame(self._state, self._next, self.time, target, self.guard)
        except SimulationError as exc:
            raise SimulationError(f"after step {self.steps} at t = {self.time:.6g} s: {exc}") from None
        if done is None:
            return 0
        info, taken = done
        self.time = target
        self.steps += taken
        self.last_step = info
        self.ppe_iterations_total += info.ppe_iterations
        if callback is not None:
            callback(self, info)
        return taken

    def advance_frame(self, callback=None) -> int:
        """Advance to the next output frame time. Returns the steps taken."""
        steps = self.advance((self.frame + 1) * self.frame_duration - self.time, callback)
        self.frame += 1
        return steps

    def _resolve_initial_overlaps(self) -> int:
        """Report (``numerics.initial_overlap = "error"``: an InputError) or drop overlapping fluid particles."""
        m = self.model
        report = find_initial_overlaps(m)
        if report.count == 0:
            return 0
        dx = self.spec.numerics.particle_spacing
        if self.spec.numerics.initial_overlap == "error":
            where = self.spec.source if self.spec.source is not None else self.spec.name
            raise InputError(
                f'{where}: numerics.initial_overlap = "error": {report.describe(m.particle_ids, dx)}, closest '
                f"{report.closest:.3g} m = {report.closest / dx:.2f} dx; move the bodies apart or set "
                'numerics.initial_overlap = "remove" to drop those particles before the first step'
            )
        keep = ~report.mask
        m.initial_fluid_x = m.initial_fluid_x[keep]
        m.initial_fluid_v = m.initial_fluid_v[keep]
        m.particle_ids = m.particle_ids[keep]
        m.fluid_count = int(keep.sum())
        m.params = make_params(self.spec, m.fluid_count)
        return report.count

    def remove_escaped(self) -> int:
        """Remove fluid particles outside the domain (counted in ``removed_count``). Returns how many.

        A non-finite position or velocity is not a particle that left: it raises SimulationError naming them."""
        x = self.positions()
        lo = np.asarray(self.spec.domain.lower, dtype=np.float32)
        hi = np.asarray(self.spec.domain.upper, dtype=np.float32)
        dims = self.spec.dimension
        bad = nonfinite_mask(x, self.velocities())
        if bad.any():
            # never "remove" a broken particle as if it had left the domain: that would hide a NaN
            ids = self.model.particle_ids[np.nonzero(bad)[0][:10]].tolist()
            raise SimulationError(
                f"step {self.steps} at t = {self.time:.6g} s: non-finite position or velocity in "
                f"{int(bad.sum())} particle(s); first ids {ids}"
            )
        inside = np.all((x[:, :dims] >= lo[:dims]) & (x[:, :dims] <= hi[:dims]), axis=1)
        removed = int((~inside).sum())
        if removed:
            self._keep_fluid(inside)
            self.removed_count += removed
        return removed

    def reorder_particles(self) -> None:
        """Sort the fluid particles into cell order (both states, the solver's lagged fields, the ids)."""
        from .reorder import CellReorder

        if self._reorder is None:
            self._reorder = CellReorder(self.model)  # sized per call: removals change fluid_count, not the model
        perm = self._reorder.apply([self._state, self._next], self.solver.persistent_arrays())
        if perm is not None:
            self.model.particle_ids = self.model.particle_ids[perm]

    def _keep_fluid(self, keep: np.ndarray) -> None:
        m = self.model
        st = self._state
        fx = st.particle_x.numpy()[: m.fluid_count][keep]
        fields = {
            "v": st.particle_v.numpy()[keep],
            "rho": st.particle_density.numpy()[keep],
            "p": st.particle_pressure.numpy()[keep],
            "fs": st.particle_free_surface.numpy()[keep],
        }
        # the survivors keep their lagged solver arrays (the previous pressure gradient, read by the wall rows and the
        # truncation correction): before session 23 the next step reallocated them as zeros, a kick at the walls
        # every frame that particles left
        lagged = {
            name: arr.numpy()[keep] if arr.shape[0] == len(keep) else None
            for name, arr in self.solver.persistent_arrays().items()
        }
        m.fluid_count = int(keep.sum())
        m.particle_ids = m.particle_ids[keep]
        m.params = make_params(self.spec, m.fluid_count)
        self.solver._allocate(m.fluid_count)
        for name, arr in self.solver.persistent_arrays().items():
            if lagged.get(name) is not None:
                arr.assign(lagged[name])
        self._graph_primed = False  # the next graph frame starts with a host step (the terms' buffers, a capture)
        m.initial_fluid_x = fx
        m.initial_fluid_v = fields["v"]
        self._state = m.state()
        self._next = m.state()
        wp.copy(self._state.particle_density, wp.array(fields["rho"], dtype=float, device=m.device))
        wp.copy(self._state.particle_pressure, wp.array(fields["p"], dtype=float, device=m.device))
        wp.copy(self._state.particle_free_surface, wp.array(fields["fs"], dtype=wp.int32, device=m.device))

    def set_velocities(self, velocities: np.ndarray) -> None:
        """Replace the fluid velocities [m/s], shape (fluid_count, 3) (e.g. an initial velocity field)."""
        v = np.asarray(velocities, dtype=np.float32)
        if v.shape != (self.model.fluid_count, 3) or not np.isfinite(v).all():
            raise ValueError(f"velocities must be finite with shape ({self.model.fluid_count}, 3), got {v.shape}")
        self._state.particle_v.assign(v)

    # -- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue this run exactly: numpy arrays and plain values (see
        :mod:`dropsph_warp.checkpoint`)."""
        n = self.model.fluid_count
        st = self._state
        out = {
            "x": st.particle_x.numpy()[:n].copy(),
            "v": st.particle_v.numpy().copy(),
            "rho": st.particle_density.numpy().copy(),
            "p": st.particle_pressure.numpy().copy(),
            "fs": st.particle_free_surface.numpy().copy(),
            "ids": self.model.particle_ids.copy(),
            "solver_allocated_for": int(self.solver.allocated_for),
            "time": self.time,
            "frame": self.frame,
            "steps": self.steps,
            "removed_count": self.removed_count,
            "initial_overlap_removed": self.initial_overlap_removed,
            "ppe_iterations_total": self.ppe_iterations_total,
            "last_step": None if self.last_step is None else dict(vars(self.last_step)),
            "guard": None if self.guard is None else self.guard.state_dict(),
        }
        for name, arr in self.solver.persistent_arrays().items():
            out[f"solver_{name}"] = arr.numpy().copy()
        return out

    def load_state_dict(self, d: dict) -> None:
        """Continue from :meth:`state_dict` output (of a Simulation of the same scene)."""
        m = self.model
        n = len(d["ids"])
        m.fluid_count = n
        m.particle_ids = np.asarray(d["ids"], dtype=np.int64).copy()
        m.params = make_params(self.spec, n)
        m.initial_fluid_x = np.asarray(d["x"], dtype=np.float64)
        m.initial_fluid_v = np.asarray(d["v"], dtype=np.float64)
        self._state = m.state()
        self._next = m.state()
        st = self._state
        # the float32 arrays go back verbatim (initial_fluid_x is float64 only for model.state())
        x = st.particle_x.numpy()
        x[:n] = d["x"]
        st.particle_x.assign(x)
        st.particle_v.assign(np.asarray(d["v"], dtype=np.float32))
        st.particle_density.assign(np.asarray(d["rho"], dtype=np.float32))
        st.particle_pressure.assign(np.asarray(d["p"], dtype=np.float32))
        st.particle_free_surface.assign(np.asarray(d["fs"], dtype=np.int32))
        # the solver reallocates (zeroed) scratch when the count changes: restore the size it had, then its lags
        self.solver._allocate(int(d["solver_allocated_for"]))
        for name, arr in self.solver.persistent_arrays().items():
            arr.assign(np.asarray(d[f"solver_{name}"]))
        self.time = float(d["time"])
        self.frame = int(d["frame"])
        self.steps = int(d["steps"])
        self.removed_count = int(d["removed_count"])
        self.initial_overlap_removed = int(d["initial_overlap_removed"])
        self.ppe_iterations_total = int(d["ppe_iterations_total"])
        self.last_step = None if d.get("last_step") is None else StepInfo(**d["last_step"])
        if self.guard is not None and d.get("guard") is not None:
            self.guard.load_state_dict(d["guard"])
        self._graph_primed = False

    # -- reading back ---------------------------------------------------------------------------
    @property
    def fluid_count(self) -> int:
        return self.model.fluid_count

    def positions(self) -> np.ndarray:
        """Fluid particle positions [m], (N, 3) float32."""
        return self._state.particle_x.numpy()[: self.model.fluid_count].copy()

    def velocities(self) -> np.ndarray:
        """Fluid particle velocities [m/s], (N, 3) float32."""
        return self._state.particle_v.numpy().copy()

    def density(self) -> np.ndarray:
        """SPH density [kg/m^3] (N,), evaluated at the start of the last step."""
        return self._state.particle_density.numpy().copy()

    def pressure(self) -> np.ndarray:
        """Pressure [Pa] (N,) of the last step's projection."""
        return self._state.particle_pressure.numpy().copy()

    def free_surface(self) -> np.ndarray:
        """Free-surface flags (N,) bool of the last step."""
        return self._state.particle_free_surface.numpy().astype(bool)

    def ids(self) -> np.ndarray:
        """Stable particle ids (N,) int64."""
        return self.model.particle_ids.copy()

    def solid_positions(self) -> np.ndarray:
        """Boundary particle positions [m], (M, 3)."""
        return self.model.boundary.positions.astype(np.float32)
