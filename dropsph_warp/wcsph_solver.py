"""The weakly compressible SPH step (``numerics.scheme = "wcsph"``): the baseline the ISPH solver is
measured against, with the same kernels, wall particles, force terms and output as ``solver.py``.

Per step, on the device:
 1. neighbour list (hash grid), as ISPH;
 2. geometry (summation density for the free-surface guard and the terms, div r, colour gradient);
 3. free-surface flags (read by the surface-tension and wetting terms, the metrics and shifting);
 4. non-pressure accelerations: gravity, then each active term (viscosity, surface tension, wetting);
 5. dt from the acoustic CFL, min(cfl dx / (c0 + |u|max), force, viscous, term limits, dt_max);
 6. one pass: Tait pressure, symmetric pressure force and continuity density with a delta-SPH term
    (``kernels/eos.py``; walls by mirrored pressure);
 7. symplectic Euler: u and rho, then x = x + dt u (with the wall guard);
 8. particle shifting (Lind et al. 2012), if on.
No pressure Poisson equation is solved: the density is a state variable and pressure follows from it.

Sound speed c0 = ``numerics.sound_speed_factor`` x U_ref (default 10, so the density varies by about
1 %: Mach^2 ~ 0.01), fixed at start-up from the scene (:func:`reference_velocity`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .frame_graph import FrameGraphSolver, StepInfo
from .kernels import eos as ek
from .kernels import integrate as ik
from .kernels import step as stk
from .model import Model, State
from .pressure_solvers import launch_rows
from .sampling import sample_fluid_body
from .spec import SceneSpec
from .terms import active_terms


@dataclass(frozen=True)
class ReferenceVelocity:
    """The velocity scales of a scene [m/s] and the largest, U_ref, that sets c0 = factor x U_ref."""

    impact: float  # max over bodies of sqrt(|v0|^2 + 2 |g| fall height), fall height to the domain floor
    gravity_wave: float  # sqrt(|g| H), H the liquid's depth along g (shallow-water wave speed)
    capillary: float  # sqrt((d - 1) sigma / (rho R_min)): the speed whose dynamic pressure is Laplace's

    @property
    def value(self) -> float:
        return max(self.impact, self.gravity_wave, self.capillary, 1.0e-6)


def reference_velocity(spec: SceneSpec) -> ReferenceVelocity:
    """The velocity scale of a scene, from its initial conditions (see :class:`ReferenceVelocity`).

    - impact: each body's initial speed, raised by free fall from its lowest point to the domain's lower
      bound along g (an upper bound on the speed it can reach by falling);
    - gravity_wave: sqrt(|g| H) with H the vertical extent of all liquid (hydrostatic columns, sloshing);
    - capillary: sqrt((d - 1) sigma / (rho R_min)), R_min the smallest body radius (a box: half its
      smallest edge) - c0 above 10x this keeps the compression by the Laplace pressure below 1 %
      (Morris 2000: c0^2 >= sigma kappa / (rho delta)).
    """
    d = spec.dimension
    g = np.asarray(spec.physics.gravity[:d], dtype=float)
    gn = float(np.linalg.norm(g))
    ghat = g / gn if gn > 0 else np.zeros(d)
    lo_dom = np.asarray(spec.domain.lower[:d])
    hi_dom = np.asarray(spec.domain.upper[:d])
    # the domain corner furthest along g: how far anything can fall
    floor = float(np.where(ghat > 0, hi_dom, lo_dom) @ ghat) if gn > 0 else 0.0
    impact, tops, bottoms, radii = 0.0, [], [], []
    for b in spec.fluids:
        if b.shape == "sphere":
            c = np.asarray(b.center[:d])
            lo_b, hi_b = c - b.radius, c + b.radius
            radii.append(b.radius)
        else:
            lo_b, hi_b = np.asarray(b.lower[:d]), np.asarray(b.upper[:d])
            radii.append(0.5 * float(np.min(hi_b - lo_b)))
        # extent along g: depth = (most-along-g point) - (least-along-g point)
        along = [float(np.where(ghat > 0, hi_b, lo_b) @ ghat), float(np.where(ghat > 0, lo_b, hi_b) @ ghat)]
        bottoms.append(along[0])
        tops.append(along[1])
        fall = max(floor - along[0], 0.0) if gn > 0 else 0.0
        v0 = float(np.linalg.norm(b.velocity[:d]))
        impact = max(impact, math.sqrt(v0 * v0 + 2.0 * gn * fall))
    depth = max(bottoms) - min(tops) if gn > 0 else 0.0
    sigma = spec.physics.surface_tension
    capillary = math.sqrt((d - 1) * sigma / (spec.physics.density * min(radii))) if sigma > 0 else 0.0
    return ReferenceVelocity(impact=impact, gravity_wave=math.sqrt(gn * max(depth, 0.0)), capillary=capillary)


def sound_speed(spec: SceneSpec) -> float:
    """c0 [m/s] = numerics.sound_speed_factor x U_ref."""
    return spec.numerics.sound_speed_factor * reference_velocity(spec).value


class WcsphSolver(FrameGraphSolver):
    """Advances a :class:`State` by one weakly compressible step. Same interface as :class:`Solver`,
    ``run_frame`` included (the frame as one device graph: :class:`~dropsph_warp.frame_graph.FrameGraphSolver`).

    ``state.particle_density`` is the continuity density (a state variable here, initially rho0);
    ``state.particle_pressure`` the Tait pressure of the density at the start of the step.
    """

    scheme = "wcsph"

    def __init__(self, model: Model, record_launches: bool = False):
        self.model = model
        self.spec = model.spec
        self.device = model.device
        num = self.spec.numerics
        self.neighbors = self._neighbor_list()
        self.terms = [t(model) for t in active_terms(self.spec)]
        self.has_gravity = any(g != 0.0 for g in self.spec.physics.gravity)
        self.shifting = num.shifting > 0.0
        self.sound_speed = sound_speed(self.spec)
        wc = ek.WcsphParams()
        wc.sound_speed = self.sound_speed
        wc.eos_b = self.spec.physics.density * self.sound_speed**2 / ek.TAIT_GAMMA
        wc.delta = num.delta_sph
        wc.alpha = num.artificial_viscosity
        wc.has_surface_pressure = 0
        self.wc = wc
        self.launched: list[str] = [] if record_launches else None
        self._init_frame_graph()
        self._allocate(model.fluid_count)

    def initialize_state(self, state: State) -> None:
        """Start bodies at rest in mechanical equilibrium: p = rho0 |g| d_i + (d - 1) sigma / R.

        A weakly compressible liquid at rest needs rho_i = rho0 (1 + p_i / B)^(1/7) for its pressure p_i:
        the hydrostatic one at depth d_i below its body's top, plus the Laplace pressure of a sphere
        (circle) of radius R when surface tension is on.  Started at rho0 it would ring with an acoustic
        oscillation of the whole body of the size of that pressure, which only the delta and artificial
        viscosity terms damp (over many acoustic periods).  Moving bodies (drops in flight) start at rho0.
        """
        spec = self.spec
        d = spec.dimension
        rho0 = spec.physics.density
        sigma = spec.physics.surface_tension
        g = np.asarray(spec.physics.gravity[:d], dtype=float)
        gn = float(np.linalg.norm(g))
        ghat = g / gn if gn > 0 else np.zeros(d)
        x = self.model.initial_fluid_x[:, :d]
        dx = spec.numerics.particle_spacing
        counts = [len(sample_fluid_body(b, dx, d)) for b in spec.fluids]  # bodies are sampled in order
        if len(x) != sum(counts):
            return  # particles were removed: the scene's body layout no longer applies
        pressure = np.zeros(len(x))
        start = 0
        for body, count in zip(spec.fluids, counts, strict=True):
            sl = slice(start, start + count)
            start += count
            if any(body.velocity):
                continue
            if gn > 0:
                pressure[sl] += rho0 * gn * (x[sl] @ ghat - (x[sl] @ ghat).min() + 0.5 * dx)
            if sigma > 0 and body.shape == "sphere":
                pressure[sl] += (d - 1) * sigma / body.radius
        if not pressure.any():
            return
        b = rho0 * self.sound_speed**2 / ek.TAIT_GAMMA
        state.particle_density.assign((rho0 * (1.0 + pressure / b) ** (1.0 / ek.TAIT_GAMMA)).astype(np.float32))
        wp.launch(
            ek.compute_tait_pressure,
            dim=self.model.fluid_count,
            inputs=[state.particle_density, self.model.params, self.wc],
            outputs=[state.particle_pressure],
            device=self.device,
        )

    def _allocate(self, n: int) -> None:
        d = self.device
        self.summation_density = wp.zeros(n, dtype=float, device=d)
        self.divergence = wp.zeros(n, dtype=float, device=d)
        self.color_grad = wp.zeros(n, dtype=wp.vec3, device=d)
        self.renorm = wp.zeros(n, dtype=wp.mat33, device=d)
        self.acc = wp.zeros(n, dtype=wp.vec3, device=d)
        self.acc_total = wp.zeros(n, dtype=wp.vec3, device=d)
        self.density_rate = wp.zeros(n, dtype=float, device=d)
        self.maxima = wp.zeros(2, dtype=float, device=d)
        self.allocated_for = n
        self._graphs.clear()

    def _launch(self, kernel, dim, inputs, outputs=()):
        if self.launched is not None:
            self.launched.append(kernel.key)
        launch_rows(kernel, dim, inputs, outputs, self.device, rows=False)

    def time_step_limit(self, max_speed: float, max_acc: float) -> float:
        """dt [s] = min(cfl dx / (c0 + |u|), C_a sqrt(dx/|a|), C_nu dx^2/nu, term limits, dt_max).

        Host twin of kernels/step.py ``compute_time_step`` with ``_limits()`` (which the step uses).

        The acoustic CFL with the same length dx as the ISPH advective one (cfl = 0.25 is 0.17 h'/c0 for
        the smoothing length h' = h/2 = 1.5 dx at support_ratio 3; 0.375 dx/c0 was unstable).
        """
        num = self.spec.numerics
        dx = num.particle_spacing
        limits = [num.dt_max, num.cfl * dx / (self.sound_speed + max_speed)]
        if max_acc > 0.0:
            limits.append(num.force_number * math.sqrt(dx / max_acc))
        nu = self.spec.physics.viscosity / self.spec.physics.density
        if nu > 0.0:
            limits.append(num.viscous_number * dx * dx / nu)
        limits.extend(t.dt_limit() for t in self.terms)
        return min(limits)

    def persistent_arrays(self) -> dict[str, wp.array]:
        """No lagged scratch arrays: the continuity density lives in the :class:`State`."""
        return {}

    def step(
        self,
        state_in: State,
        state_out: State,
        dt: float | None = None,
        dt_cap: float = math.inf,
        dt_scale: float = 1.0,
    ) -> StepInfo:
        """Advance ``state_in`` by one step into ``state_out``; ``state_in`` is only read (a step can be retried).

        dt: step [s], or None for the adaptive one times ``dt_scale`` (a retry's back-off), never above ``dt_cap``.
        """
        n = self.model.fluid_count
        if n != self.allocated_for:
            self._allocate(n)
        ctx, scalars = self._host_forces(state_in, state_out, dt, dt_cap, dt_scale)
        self._advance(state_in, state_out, ctx)
        guard_hits = int(self.flags.numpy()[stk.STEP_GUARD_HITS])
        return StepInfo(float(scalars[stk.DT]), 0, 0.0, True, float(scalars[stk.MAX_SPEED]), guard_hits)

    def _summation_density(self, state_out: State) -> wp.array:
        return self.summation_density  # the state holds the continuity density

    def _advance(self, state_in: State, state_out: State, ctx) -> None:
        """Pressure force and continuity, then u, rho and x (dt read from ``self.scalars``)."""
        n = self.model.fluid_count
        p = self.model.params
        nb = self.neighbors
        lists = [nb.start, nb.count, nb.index]
        surface = ctx.buffers.get("surface_pressure")
        self.wc.has_surface_pressure = 0 if surface is None else 1
        self._launch(
            ek.eval_wcsph_rates,
            n,
            [
                state_in.particle_x,
                state_in.particle_v,
                state_in.particle_density,
                self.acc,
                state_out.particle_free_surface,
                self.density_rate if surface is None else surface,  # not read when has_surface_pressure = 0
                *lists,
                p,
                self.wc,
            ],
            [self.acc_total, self.density_rate, state_out.particle_pressure],
        )
        self._launch(
            ek.integrate_wcsph_state,
            n,
            [state_in.particle_v, self.acc_total, state_in.particle_density, self.density_rate, self.scalars],
            [state_out.particle_v, state_out.particle_density],
        )
        self._launch(
            ik.integrate_positions,
            n,
            [
                state_in.particle_x,
                state_out.particle_v,
                self.model.wall_normal,
                self.model.wall_depth,
                *lists,
                p,
                self.scalars,
            ],
            [state_out.particle_x, state_out.particle_v, self.flags[stk.STEP_GUARD_HITS :]],
        )
        self._shift_particles(state_in, state_out, lists, p)

    # -- the graph path -------------------------------------------------------------------------
    def _step_body(self, a: State, b: State, limits) -> None:
        """One step a -> b and its commit back into a, with no host synchronisation (captured)."""
        self._launch(stk.set_frame_cap, 1, [], [self.scalars])
        ctx = self._forces(a, b, limits, check=(self.neighbors_needed, self.flags))
        self._advance(a, b, ctx)
        self._check_and_commit(a, b)
        self._launch(stk.finish_step, 1, [limits, 0], [self.scalars, self.flags])

    def _prepare_capture(self, n: int) -> None:
        """Nothing to allocate: the step keeps no lagged scratch arrays and solves no PPE."""

    def _frame_residual(self, scalars) -> float:
        return 0.0  # no pressure solve

    def _ppe_check(self):
        return None, 0.0  # no pressure solve: the guard checks the output state only

    def _nonfinite_message(self, state: State) -> str:
        n = self.model.fluid_count
        x = state.particle_x.numpy()[:n]
        v = state.particle_v.numpy()
        own = np.nonzero(~(np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1)))[0]
        what = "position or velocity"
        if len(own) == 0:
            own = np.nonzero(~np.isfinite(self.acc.numpy()).all(axis=1))[0]
            what = "acceleration"
        ids = self.model.particle_ids[own[:10]].tolist()
        return f"non-finite {what} in {len(own)} particle(s); first ids {ids}"
