"""Step guard: reject a step whose result is unusable and retry it from the untouched input at a smaller dt.

A step is rejected when its PPE did not converge, when its output holds non-finite positions, velocities
(|u| beyond float32 included), densities or pressures, or when the output velocity jumps: max |u_out| dt
> ``MAX_STEP_DISPLACEMENT`` dx (a particle would cross more than one spacing in the step, 4x the default
CFL number of 0.25). A rejected step is retried from the same input state (the solver only reads
``state_in``; its lagged arrays, see :meth:`~dropsph_warp.solver.Solver.persistent_arrays`, are
restored) with dt times ``BACKOFF``, at most ``numerics.step_retries`` times. The controller keeps the
reduced scale for the next steps and lets it grow back by ``RECOVERY`` per accepted step. When the
retries are used up, a step with non-finite output stops the run
(:class:`~dropsph_warp.frame_graph.SimulationError` naming the particles); an unconverged PPE or a jump is
accepted and counted.

The policy lives here, outside the kernels; ``numerics.step_retries = 0`` switches it off (no check
kernel, no copies: the non-finite check at the start of the next step, and the domain check at the end
of ``advance()``, still stop the run).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .kernels import guards as gk

BACKOFF = 0.5  # dt factor per retry
RECOVERY = 1.25  # growth of the dt scale per accepted step, back up to 1
MAX_STEP_DISPLACEMENT = 1.0  # [dx] largest max|u_out| dt accepted
REASONS = ("ppe_not_converged", "non_finite", "velocity_jump")


@dataclass
class GuardCounters:
    """What the guard did over a run: retries per rejection reason, and steps accepted despite a failure."""

    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    accepted_failing: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))

    @property
    def retries(self) -> int:
        return sum(self.rejected.values())

    def to_dict(self) -> dict:
        return {
            "retries": self.retries,
            "rejected": dict(self.rejected),
            "accepted_failing": dict(self.accepted_failing),
        }


class StepGuard:
    """Checks a step's result and holds the dt controller state (``scale`` in (0, 1]) between steps."""

    def __init__(self, model, retries: int):
        self.model = model
        self.retries = int(retries)
        self.scale = 1.0
        self.counters = GuardCounters()
        self._max_speed = wp.zeros(1, dtype=float, device=model.device)
        self._nonfinite = wp.zeros(1, dtype=wp.int32, device=model.device)
        self._saved: dict[str, wp.array] = {}

    # -- lagged solver arrays -------------------------------------------------------------------------
    def save(self, solver) -> None:
        """Copy the solver's lagged arrays before a step (a retry must start from the same ones)."""
        for name, arr in solver.persistent_arrays().items():
            keep = self._saved.get(name)
            if keep is None or keep.shape != arr.shape or keep.dtype != arr.dtype:
                keep = wp.empty_like(arr)
                self._saved[name] = keep
            wp.copy(keep, arr)

    def restore(self, solver) -> None:
        for name, arr in solver.persistent_arrays().items():
            saved = self._saved[name]
            if saved.shape == arr.shape:
                wp.copy(arr, saved)
            else:
                # the failed step reallocated the solver's scratch for a new particle count (particles were
                # removed before it) and so started from zeros: so does the retry
                arr.zero_()

    # -- the check --------------------------------------------------------------------------------------
    def check(self, state_out, info, solver_launched: list | None = None) -> tuple[str | None, float]:
        """(reason or None, max |u_out| [m/s]) for the step that wrote ``state_out``."""
        n = self.model.fluid_count
        self._max_speed.zero_()
        self._nonfinite.zero_()
        if solver_launched is not None:
            solver_launched.append("compute_state_check")
        wp.launch(
            gk.compute_state_check,
            dim=n,
            inputs=[
                state_out.particle_x,
                state_out.particle_v,
                state_out.particle_density,
                state_out.particle_pressure,
            ],
            outputs=[self._max_speed, self._nonfinite],
            device=self.model.device,
        )
        speed = float(self._max_speed.numpy()[0])
        if int(self._nonfinite.numpy()[0]) > 0:
            return "non_finite", speed
        if not info.ppe_converged:
            return "ppe_not_converged", speed
        if speed * info.dt > MAX_STEP_DISPLACEMENT * self.model.spec.numerics.particle_spacing:
            return "velocity_jump", speed
        return None, speed

    def reject(self, reason: str) -> None:
        self.counters.rejected[reason] += 1

    def accept(self, scale: float, failing: str | None = None) -> None:
        if failing is not None:
            self.counters.accepted_failing[failing] += 1
        self.scale = min(1.0, scale * RECOVERY)

    # -- checkpoints ------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"scale": self.scale, **self.counters.to_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.scale = float(d["scale"])
        self.counters = GuardCounters(dict(d["rejected"]), dict(d["accepted_failing"]))


def nonfinite_mask(x: np.ndarray, v: np.ndarray, *scalars: np.ndarray) -> np.ndarray:
    """Particles whose position, |v| (float32, as the kernels compute it) or any of ``scalars`` is not finite."""
    with np.errstate(over="ignore", invalid="ignore"):
        ok = np.isfinite(x).all(axis=1) & np.isfinite(np.linalg.norm(v.astype(np.float32), axis=1))
    for a in scalars:
        ok &= np.isfinite(a)
    return ~ok


def nonfinite_message(state, model) -> str:
    """Name the fluid particles whose position, velocity, density or pressure is non-finite (first ten ids)."""
    n = model.fluid_count
    bad = np.nonzero(
        nonfinite_mask(
            state.particle_x.numpy()[:n],
            state.particle_v.numpy()[:n],
            state.particle_density.numpy()[:n],
            state.particle_pressure.numpy()[:n],
        )
    )[0]
    ids = model.particle_ids[bad[:10]].tolist()
    return f"non-finite position, velocity or pressure in {len(bad)} particle(s) after the step; first ids {ids}"


# -- overlaps at the start ------------------------------------------------------------------------------
OVERLAP_TOLERANCE = 0.5  # [dx] fluid particles closer than this to a wall or fluid particle overlap it


@dataclass
class OverlapReport:
    """Fluid particles that overlap at the start: inside a solid, closer than ``OVERLAP_TOLERANCE`` dx to a
    wall particle, or to an earlier fluid particle (the later one of each pair is the one reported)."""

    inside_solid: np.ndarray  # (N,) bool over the fluid particles
    near_wall: np.ndarray
    near_fluid: np.ndarray
    closest: float  # [m] smallest fluid-fluid or fluid-wall distance among the overlapping ones

    @property
    def mask(self) -> np.ndarray:
        return self.inside_solid | self.near_wall | self.near_fluid

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    def describe(self, ids: np.ndarray, dx: float) -> str:
        parts = [
            f"{int(m.sum())} {what}"
            for m, what in (
                (self.inside_solid, "inside a solid"),
                (self.near_wall, f"within {OVERLAP_TOLERANCE:g} dx of a wall particle"),
                (self.near_fluid, f"within {OVERLAP_TOLERANCE:g} dx of another fluid particle"),
            )
            if m.any()
        ]
        first = ids[np.nonzero(self.mask)[0][:10]].tolist()
        return f"{self.count} fluid particle(s) overlap at the start ({', '.join(parts)}; first ids {first})"


def find_initial_overlaps(model) -> OverlapReport:
    """The fluid particles of a freshly built model that overlap solids or each other (numpy, host)."""
    from scipy.spatial import cKDTree

    spec = model.spec
    dims = spec.dimension
    dx = spec.numerics.particle_spacing
    tol = OVERLAP_TOLERANCE * dx
    x = np.asarray(model.initial_fluid_x, dtype=np.float64)
    n = len(x)
    inside = np.zeros(n, dtype=bool)
    for s in spec.solids:
        if s.shape == "plane":
            nrm = np.asarray(s.normal, dtype=np.float64)
            inside |= (x - np.asarray(s.point)) @ (nrm / np.linalg.norm(nrm)) < 0.0
        elif s.shape == "mesh":
            from .mesh_solids import inside_mesh_solid

            inside |= inside_mesh_solid(s, x, dx, spec.support_radius)
        else:
            lo, hi = np.asarray(s.lower)[:dims], np.asarray(s.upper)[:dims]
            inside |= np.all((x[:, :dims] > lo) & (x[:, :dims] < hi), axis=1)
    closest = np.inf
    near_wall = np.zeros(n, dtype=bool)
    if model.boundary_count and n:
        dist, _ = cKDTree(model.boundary.positions).query(x, distance_upper_bound=tol)
        near_wall = dist < tol
        if near_wall.any():
            closest = float(dist[near_wall].min())
    near_fluid = np.zeros(n, dtype=bool)
    if n > 1:
        tree = cKDTree(x)
        pairs = tree.query_pairs(tol, output_type="ndarray")
        if len(pairs):
            # drop the later particle of each pair unless its partner is dropped already (overlaps of many)
            dropped = inside | near_wall
            for i, j in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]:
                if not dropped[i] and not dropped[j]:
                    dropped[j] = near_fluid[j] = True
            d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
            closest = min(closest, float(d.min()))
    return OverlapReport(inside, near_wall & ~inside, near_fluid, closest)
