"""The stress grid's cases and how one case is run and measured.

Every case is the base scene (``stress_2d.toml`` / ``stress_3d.toml``: a 2 mm water drop, R/dx = 8, over a
plate) with overrides, run for a number of solver steps (adaptive, or a forced dt) through the
:class:`~dropsph_warp.Simulation` API, with the step guard on unless the case switches it off. Measured per
case (see :func:`run_case`):

- outcome: ``finished``, ``stopped`` (the simulation raised SimulationError; the reason is kept) or
  ``budget`` (the wall-time budget of the case ran out first);
- ``nan``: non-finite values in every sampled accepted state (x, v, p, rho); must be 0;
- ``volume_drift``: max |V(t)/V(0) - 1| with V = particle count x dx^d (the metrics module's droplet volumes
  summed) plus the particles removed at the domain boundary (``left_domain``, their share, is reported on its own):
  liquid that vanished any other way; ``density_error``: max |mean rho/rho0 - 1| of the deep bulk (no
  free-surface particle within h; None while there are fewer than MIN_BULK such particles): the compression
  that a count cannot see;
- ``energy_growth``: the largest rise of E above its running minimum, max_t (E(t) - min_{s<=t} E(s)) / E(1),
  from step 1 on (the state before the first step has no free-surface flags, so no surface energy yet),
  with E = kinetic + gravitational potential (heights above the plate, so the work of gravity is in it) +
  sigma x liquid-gas area (metrics ``surface_area_estimate``, from the free-surface particles, as
  ``surface_energy_area``):
  nothing feeds energy in, so E must never rise (viscosity and the projection only dissipate; particles
  removed at the domain boundary take their energy with them, which lowers E);
- PPE: share of accepted steps whose PPE converged, mean and max iterations; the guard's retries per reason.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RHO, SIGMA_WATER, MU_WATER, D = 1000.0, 0.072, 1.0e-3, 0.002  # kg/m^3, N/m, Pa s, drop diameter [m]
DX = 1.25e-4  # m, the base scenes' spacing
CFL = 0.25
MIN_BULK = 20  # particles of deep bulk needed to report its density


@dataclass(frozen=True)
class Case:
    """One cell of the grid: a group, a label, scene overrides, an optional forced dt factor (x the CFL limit
    of the impact speed), the steps to run and whether it belongs to the quick CI subset."""

    group: str
    name: str
    overrides: tuple[str, ...] = ()
    dt_factor: float | None = None
    speed: float = 1.0  # m/s, impact speed (sets the forced dt's CFL limit)
    steps: int | None = None  # None: the grid's default
    quick: bool = False
    second_drop: tuple[float, float] | None = None  # centre [m] of a second drop (x, y), same radius


def _vec(x: float, y: float, dim: int) -> str:
    return f"[{x!r}, {y!r}]" if dim == 2 else f"[{x!r}, {y!r}, 0.0]"


def weber_speed(we: float, sigma: float = SIGMA_WATER) -> float:
    """Impact speed [m/s] of We = rho U^2 D / sigma."""
    return math.sqrt(we * sigma / (RHO * D))


def _impact(u: float, dim: int) -> tuple[str, ...]:
    return (f"fluid.0.velocity={_vec(0.0, -u, dim)}",)


def _rest(y: float, dim: int, x: float = 0.0) -> tuple[str, ...]:
    return (f"fluid.0.center={_vec(x, y, dim)}", f"fluid.0.velocity={_vec(0.0, 0.0, dim)}")


def grid(dim: int = 2, full: bool = False) -> list[Case]:
    """The cases, in table order; ``full`` adds the 20 000-step runs."""
    st = ("physics.surface_tension=0.072",)
    cases = [
        # forced time steps: 1x, 3x, 10x the CFL limit cfl dx / U of the 1 m/s impact, and 10x without the guard
        Case("dt", "dt = 1x CFL", dt_factor=1.0, quick=True),
        Case("dt", "dt = 3x CFL", dt_factor=3.0),
        Case("dt", "dt = 10x CFL", dt_factor=10.0, quick=True),
        Case("dt", "dt = 10x CFL, no guard", ("numerics.step_retries=0",), dt_factor=10.0, quick=True),
    ]
    for we in (1, 10, 100, 1000):
        u = weber_speed(we)
        cases.append(Case("We", f"We = {we} (water)", st + _impact(u, dim), speed=u, quick=we == 100))
    u100 = weber_speed(100)
    cases.append(
        Case("We", "We = 100, mu = 20x water", (*st, "physics.viscosity=0.02", *_impact(u100, dim)), speed=u100)
    )
    u = 0.3
    for sigma in (0.0, 0.072, 1.0, 10.0):
        cases.append(
            Case("sigma", f"sigma = {sigma:g} N/m", (f"physics.surface_tension={sigma!r}", *_impact(u, dim)), speed=u)
        )
    for mult in (1, 10, 100, 1000):
        cases.append(
            Case("viscosity", f"mu = {mult}x water", (f"physics.viscosity={MU_WATER * mult!r}",), quick=mult == 1000)
        )
    for theta in (5.0, 90.0, 175.0):
        cases.append(
            Case(
                "contact angle",
                f"theta = {theta:g} deg",
                (*st, 'physics.wetting="contact_force"', f"solid.0.contact_angle={theta!r}", *_rest(0.001, dim)),
                speed=0.1,
            )
        )
    cases += [
        Case("start", "resting on the plate", _rest(0.001, dim), speed=0.1, quick=True),
        Case(
            "start",
            "two drops touching",
            (*_rest(0.001, dim, x=-0.001),),
            speed=0.1,
            second_drop=(0.001, 0.001),
            quick=True,
        ),
        Case(
            "start",
            "overlapping the plate by R/2",
            ('numerics.initial_overlap="remove"', *_rest(0.0005, dim)),
            speed=0.1,
            quick=True,
        ),
        Case(
            "start",
            "two drops overlapping by R/4",
            ('numerics.initial_overlap="remove"', *_rest(0.001, dim, x=-0.000875)),
            speed=0.1,
            second_drop=(0.000875, 0.001),
        ),
    ]
    if full:
        # the Laplace-pressure model at water viscosity (mu / sqrt(rho sigma dx) = 0.01) over a long run
        u10 = weber_speed(10)
        cases.append(Case("long", "20k steps: We = 10 (water)", st + _impact(u10, dim), speed=u10, steps=20_000))
        # and on the stable side (mu / sqrt(rho sigma dx) = 0.21): a drop resting on the plate
        rest = (*st, "physics.viscosity=0.02", *_rest(0.001, dim))
        cases.append(Case("long", "20k steps: resting, mu = 20x water", rest, speed=0.1, steps=20_000))
    return cases


def warm_up(dim: int, device: str) -> None:
    """Compile every kernel module the grid uses (surface tension, wetting, viscosity, guard) outside the timing."""
    case = Case("warm-up", "warm-up", ("physics.surface_tension=0.072", 'physics.wetting="contact_force"'))
    sim = build(case, dim, device)
    for _ in range(2):
        sim.step()


@dataclass
class CaseResult:
    group: str
    name: str
    dimension: int
    outcome: str
    reason: str
    steps: int
    simulated_time: float
    wall_time: float
    particles: int
    nan: int
    volume_drift: float
    left_domain: float
    density_error: float | None
    energy_growth: float
    ppe_converged: float
    ppe_iterations_mean: float
    ppe_iterations_max: int
    retries: dict = field(default_factory=dict)
    accepted_failing: dict = field(default_factory=dict)
    removed: int = 0
    overlap_removed: int = 0
    series: dict = field(default_factory=dict)


def build(case: Case, dim: int, device: str):
    """The Simulation of a case (a second drop is added to the parsed scene when the case has one)."""
    from dataclasses import replace

    import dropsph_warp as dw

    spec = dw.SceneSpec.from_toml(HERE / f"stress_{dim}d.toml", list(case.overrides))
    if case.second_drop is not None:
        c = (*case.second_drop, 0.0)
        spec = replace(spec, fluids=(*spec.fluids, replace(spec.fluids[0], name="drop2", center=c)))
    return dw.Simulation(spec, device)


def _sample(sim):
    from dropsph_warp.metrics import kinetic_energy, surface_area_estimate

    spec = sim.spec
    x, v, fs = sim.positions(), sim.velocities(), sim.free_surface()
    rho, p = sim.density(), sim.pressure()
    nan = int(sum(np.count_nonzero(~np.isfinite(a)) for a in (x, v, rho, p)))
    x, v = np.nan_to_num(x), np.nan_to_num(v)
    plane = spec.solids[0]
    sigma = spec.physics.surface_tension
    dx, dim = spec.numerics.particle_spacing, spec.dimension
    surface = 0.0
    if sigma > 0.0 and len(x):
        surface = sigma * surface_area_estimate(x, fs, dx, dim, wall_point=plane.point, wall_normal=plane.normal)
    g = np.asarray(spec.physics.gravity)
    mass = sim.model.params.mass
    pe = -mass * float(np.sum((x - np.asarray(plane.point)) @ g))
    energy = kinetic_energy(v, mass) + pe + surface
    # compression: mean density of the deep bulk (no free-surface particle within h, whose truncated support
    # would bias it), when there is one of at least MIN_BULK particles
    dens = None
    if fs.any() and (~fs).sum() >= MIN_BULK:
        from scipy.spatial import cKDTree

        far = cKDTree(x[fs]).query(x, distance_upper_bound=spec.support_radius)[0]
        deep = ~fs & ~np.isfinite(far)
        if deep.sum() >= MIN_BULK:
            dens = float(rho[deep].mean() / spec.physics.density - 1.0)
    # volume as particle count x dx^d (metrics), with the particles removed at the domain boundary added back:
    # what it loses is liquid that vanished some other way
    volume = (len(x) + sim.removed_count) * dx**dim
    return {"nan": nan, "volume": volume, "energy": energy, "density_error": dens, "removed": sim.removed_count}


def run_case(
    case: Case, dim: int = 2, device: str = "cpu", steps: int = 400, samples: int = 50, budget: float = math.inf
):
    """Run one case and measure it (see the module docstring). ``budget``: wall seconds for the case."""
    from dropsph_warp.frame_graph import SimulationError

    n_steps = case.steps or steps
    sim = build(case, dim, device)
    s0 = _sample(sim)
    series = {"step": [0], "energy": [s0["energy"]], "volume": [s0["volume"]], "particles": [sim.fluid_count]}
    nan = s0["nan"]
    dens_err = abs(s0["density_error"]) if s0["density_error"] is not None else None
    forced = None
    if case.dt_factor is not None:
        forced = case.dt_factor * sim.spec.numerics.cfl * sim.spec.numerics.particle_spacing / case.speed
    every = max(n_steps // samples, 1)
    outcome, reason = "finished", ""
    converged = iters = iters_max = 0
    t0 = time.perf_counter()
    while sim.steps < n_steps:
        sample = False
        try:
            info = sim.step(dt=forced)
            converged += info.ppe_converged
            iters += info.ppe_iterations
            iters_max = max(iters_max, info.ppe_iterations)
            sample = sim.steps % every == 0 or sim.steps in (1, n_steps)
            if sample:
                sim.remove_escaped()  # a non-finite particle stops the run here too
        except SimulationError as exc:
            outcome, reason = "stopped", str(exc)
            break
        if sample:
            s = _sample(sim)
            nan += s["nan"]
            if s["density_error"] is not None:
                dens_err = max(dens_err or 0.0, abs(s["density_error"]))
            series["step"].append(sim.steps)
            series["energy"].append(s["energy"])
            series["volume"].append(s["volume"])
            series["particles"].append(sim.fluid_count)
            if time.perf_counter() - t0 > budget:
                outcome, reason = "budget", f"wall-time budget {budget:.0f} s used up"
                break
    wall = time.perf_counter() - t0
    vol = np.asarray(series["volume"])
    # energy from step 1 on: the free-surface flags, hence the surface energy, exist only after one step
    e = np.asarray(series["energy"][1:] or series["energy"])
    taken = max(sim.steps, 1)
    counters = sim.guard.counters if sim.guard is not None else None
    return CaseResult(
        group=case.group,
        name=case.name,
        dimension=dim,
        outcome=outcome,
        reason=reason,
        steps=sim.steps,
        simulated_time=sim.time,
        wall_time=wall,
        particles=sim.fluid_count,
        nan=nan,
        volume_drift=float(np.max(np.abs(vol / vol[0] - 1.0))),
        left_domain=sim.removed_count / max(sim.removed_count + sim.fluid_count, 1),
        density_error=dens_err,
        energy_growth=float(np.max(e - np.minimum.accumulate(e)) / e[0]) if e[0] > 0 else float("nan"),
        ppe_converged=converged / taken,
        ppe_iterations_mean=iters / taken,
        ppe_iterations_max=iters_max,
        retries=dict(counters.rejected) if counters else {},
        accepted_failing=dict(counters.accepted_failing) if counters else {},
        removed=sim.removed_count,
        overlap_removed=sim.initial_overlap_removed,
        series=series,
    )
