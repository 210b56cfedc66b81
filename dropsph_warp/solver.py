"""The ISPH step (projection method with a free-surface PPE), in one place.

Per step, on the device:
 1. neighbour list (hash grid) of every fluid particle among fluid and boundary particles;
 2. geometry: density, position divergence, colour gradient, gradient renormalisation;
 3. free-surface flags (position divergence < threshold x dimension);
 4. non-pressure accelerations: gravity, then each active term (viscosity, surface tension, wetting);
 5. adaptive dt (CFL, viscous, force and term limits; one host read of max |u|, |a|);
 6. predict u* = u + dt a;
 7. PPE (Dirichlet p = 0 on the free surface, Neumann walls by mirrored ghosts), Jacobi or CG;
 8. correct u = u* - dt grad p / rho0, move x = x + dt u (with a wall guard);
 9. particle shifting (Lind et al. 2012), if on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels import density as dk
from .kernels import free_surface as fk
from .kernels import integrate as ik
from .kernels import pressure as pk
from .kernels import reductions as rk
from .kernels import shifting as sk
from .model import Model, State
from .neighbors import NeighborList
from .pressure_solvers import PressureOperator, SolveResult, make_pressure_solver
from .terms import StepContext, active_terms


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


class Solver:
    """Advances a :class:`State` of a :class:`Model` by one ISPH step. Owns all scratch buffers."""

    def __init__(self, model: Model, record_launches: bool = False):
        self.model = model
        self.spec = model.spec
        self.device = model.device
        num = self.spec.numerics
        self.neighbors = NeighborList(self.spec.support_radius, self.spec.dimension, self.device)
        self.terms = [t(model) for t in active_terms(self.spec)]
        self.pressure_solver = make_pressure_solver(num, self.device)
        self.operator = PressureOperator(self.device)
        self.has_gravity = any(g != 0.0 for g in self.spec.physics.gravity)
        self.shifting = num.shifting > 0.0
        self.launched: list[str] = [] if record_launches else None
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
        self.grad_p = wp.zeros(n, dtype=wp.vec3, device=d)
        self.maxima = wp.zeros(2, dtype=float, device=d)
        self.counters = wp.zeros(2, dtype=wp.int32, device=d)  # [non-finite, guard hits]
        self.allocated_for = n

    def _launch(self, kernel, dim, inputs, outputs=()):
        if self.launched is not None:
            self.launched.append(kernel.key)
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=list(outputs), device=self.device)

    # -- time step ------------------------------------------------------------------------------
    def time_step_limit(self, max_speed: float, max_acc: float) -> float:
        """dt [s] = min(cfl dx/|u|, C_a sqrt(dx/|a|), C_nu dx^2/nu, term limits, dt_max), length scale dx."""
        num = self.spec.numerics
        dx = num.particle_spacing
        limits = [num.dt_max]
        if max_speed > 0.0:
            limits.append(num.cfl * dx / max_speed)
        if max_acc > 0.0:
            limits.append(num.force_number * math.sqrt(dx / max_acc))
        nu = self.spec.physics.viscosity / self.spec.physics.density
        if nu > 0.0:
            limits.append(num.viscous_number * dx * dx / nu)
        limits.extend(t.dt_limit() for t in self.terms)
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
        model = self.model
        n = model.fluid_count
        if n != self.allocated_for:
            self._allocate(n)
        p = model.params
        nb = self.neighbors
        nb.build(state_in.particle_x, n)
        if self.launched is not None:
            self.launched += ["count_neighbors", "array_scan", "fill_neighbors"]
        lists = [nb.start, nb.count, nb.index]
        self._launch(
            dk.compute_geometry,
            n,
            [state_in.particle_x, *lists, p],
            [state_out.particle_density, self.divergence, self.color_grad, self.renorm],
        )
        threshold = self.spec.free_surface_divergence
        self._launch(
            fk.compute_free_surface,
            n,
            [state_in.particle_x, self.divergence, state_out.particle_density, self.color_grad, *lists, p, threshold],
            [state_out.particle_free_surface],
        )

        if self.has_gravity:
            self._launch(ik.apply_gravity, n, [p], [self.acc])
        else:
            self._launch(ik.clear_vec3, n, [], [self.acc])
        ctx = StepContext(
            model,
            state_in,
            nb,
            self.acc,
            lambda k, d, i, o: self._launch(k, d, i, o),
            {
                "free_surface": state_out.particle_free_surface,
                "density": state_out.particle_density,
                "color_grad": self.color_grad,
            },
        )
        for term in self.terms:
            term.prepare(ctx)
        for term in self.terms:
            term.apply(ctx)

        self.maxima.zero_()
        self.counters.zero_()
        self._launch(rk.compute_step_maxima, n, [state_in.particle_v, self.acc], [self.maxima, self.counters])
        max_speed, max_acc = (float(v) for v in self.maxima.numpy())
        if self.counters.numpy()[0] > 0:
            raise SimulationError(self._nonfinite_message(state_in))
        dt_adaptive = self.time_step_limit(max_speed, max_acc)
        if dt is None:
            dt = dt_scale * dt_adaptive
            if dt < self.spec.numerics.dt_min:
                raise SimulationError(
                    f"time step {dt:.3e} s fell below numerics.dt_min = {self.spec.numerics.dt_min:.3e} s "
                    f"(max speed {max_speed:.3e} m/s, max acceleration {max_acc:.3e} m/s^2)"
                )
            if dt_cap < dt:
                dt = dt_cap
            elif dt_cap < 2.0 * dt:
                dt = 0.5 * dt_cap  # two even steps to the frame instead of a full one and a sliver
        density_dt = max(dt, dt_adaptive)

        self._launch(ik.integrate_velocity, n, [state_in.particle_v, self.acc, dt], [self.v_star])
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
                dt,
                self.spec.numerics.density_relaxation,
                density_dt,
            ],
            [self.rhs, self.diag],
        )
        self.operator.bind(state_in.particle_x, state_out.particle_free_surface, nb, p, n)
        if state_out.particle_pressure is not state_in.particle_pressure:
            wp.copy(state_out.particle_pressure, state_in.particle_pressure)
        result: SolveResult = self.pressure_solver.solve(
            self.operator, self.rhs, self.diag, state_out.particle_pressure
        )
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
                dt,
            ],
            [state_out.particle_v, self.grad_p],
        )
        self._launch(
            ik.integrate_positions,
            n,
            [state_in.particle_x, state_out.particle_v, model.wall_normal, model.wall_depth, *lists, p, dt],
            [state_out.particle_x, state_out.particle_v, self.counters],
        )
        if self.shifting:
            self._launch(
                sk.apply_shifting,
                n,
                [
                    state_out.particle_v,
                    self.color_grad,
                    state_out.particle_free_surface,
                    *lists,
                    p,
                    self.spec.numerics.shifting,
                    max_speed,
                    dt,
                ],
                [state_out.particle_x],
            )
        guard_hits = int(self.counters.numpy()[1])
        return StepInfo(dt, result.iterations, result.residual, result.converged, max_speed, guard_hits)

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

        return list(solver_kernels(self.pressure_solver.name))

    def _nonfinite_message(self, state: State) -> str:
        """Name the particles whose own position or velocity is non-finite (the cause), else those whose
        acceleration is (a neighbour's bad value spreads into every acceleration within a support)."""
        n = self.model.fluid_count
        x = state.particle_x.numpy()[:n]
        v = state.particle_v.numpy()
        own = np.nonzero(~(np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1)))[0]
        what = "position or velocity"
        if len(own) == 0:
            # |a| as the kernel computes it (float32): finite components can overflow the length
            with np.errstate(over="ignore", invalid="ignore"):
                own = np.nonzero(~np.isfinite(np.linalg.norm(self.acc.numpy()[:n], axis=1)))[0]
            what = "acceleration"
        ids = self.model.particle_ids[own[:10]].tolist()
        return f"non-finite {what} in {len(own)} particle(s); first ids {ids}"
