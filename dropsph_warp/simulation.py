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

from .model import Model, build_model
from .solver import SimulationError, Solver, StepInfo
from .spec import SceneSpec


class Simulation:
    """A running simulation of one scene on one Warp device.

    Attributes: ``time`` [s] simulated so far, ``frame`` (frames completed), ``steps`` taken,
    ``last_step`` (:class:`~dropsph_warp.solver.StepInfo` of the latest step), ``removed_count``
    (fluid particles removed after leaving the domain).
    """

    def __init__(self, spec: SceneSpec, device: str | None = None, record_launches: bool = False):
        wp.init()
        self.spec = spec
        self.model: Model = build_model(spec, device)
        self.solver = Solver(self.model, record_launches=record_launches)
        self._state = self.model.state()
        self._next = self.model.state()
        self.time = 0.0
        self.frame = 0
        self.steps = 0
        self.removed_count = 0
        self.last_step: StepInfo | None = None
        self.ppe_iterations_total = 0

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

        Raises :class:`~dropsph_warp.solver.SimulationError` naming the step and time when the state
        turns non-finite or the time step collapses; the state before the failed step is kept.
        """
        try:
            info = self.solver.step(self._state, self._next, dt, dt_cap)
        except SimulationError as exc:
            raise SimulationError(f"step {self.steps + 1} at t = {self.time:.6g} s: {exc}") from None
        self._state, self._next = self._next, self._state
        self.time += info.dt
        self.steps += 1
        self.last_step = info
        self.ppe_iterations_total += info.ppe_iterations
        return info

    def advance(self, duration: float, callback=None) -> int:
        """Advance by ``duration`` [s]; the last step is shortened to land on the target time. Returns steps."""
        target = self.time + duration
        taken = 0
        while target - self.time > 1e-9 * self.frame_duration:
            info = self.step(dt_cap=target - self.time)
            taken += 1
            if callback is not None:
                callback(self, info)
        self.time = target  # dt was capped at the remaining time: only round-off is left
        self.remove_escaped()
        return taken

    def advance_frame(self, callback=None) -> int:
        """Advance to the next output frame time. Returns the steps taken."""
        steps = self.advance((self.frame + 1) * self.frame_duration - self.time, callback)
        self.frame += 1
        return steps

    def remove_escaped(self) -> int:
        """Remove fluid particles outside the domain (counted in ``removed_count``). Returns how many."""
        x = self.positions()
        lo = np.asarray(self.spec.domain.lower, dtype=np.float32)
        hi = np.asarray(self.spec.domain.upper, dtype=np.float32)
        dims = self.spec.dimension
        inside = np.all((x[:, :dims] >= lo[:dims]) & (x[:, :dims] <= hi[:dims]), axis=1)
        inside &= np.isfinite(x).all(axis=1)
        removed = int((~inside).sum())
        if removed:
            self._keep_fluid(inside)
            self.removed_count += removed
        return removed

    def _keep_fluid(self, keep: np.ndarray) -> None:
        from .model import make_params

        m = self.model
        st = self._state
        fx = st.particle_x.numpy()[: m.fluid_count][keep]
        fields = {
            "v": st.particle_v.numpy()[keep],
            "rho": st.particle_density.numpy()[keep],
            "p": st.particle_pressure.numpy()[keep],
            "fs": st.particle_free_surface.numpy()[keep],
        }
        m.fluid_count = int(keep.sum())
        m.particle_ids = m.particle_ids[keep]
        m.params = make_params(self.spec, m.fluid_count)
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
