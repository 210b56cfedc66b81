"""The frontier's validation cases: how one configuration of one case is run and what its error is.

Every case builds a scene from ``scenes/`` with overrides (the configuration's numerics and the level's
resolution), steps it through the :class:`~dropsph_warp.Simulation` API and compares a measured figure with
its reference (physics.md §5).  Wall time counts the stepping only (device synchronised around each
``advance``), not the host-side analysis between samples nor kernel compilation (see ``warm_up``).

Cases (level: H/dx, R/dx or R0/dx; error against the reference):

- hydrostatic (hydrostatic_column_2d, 2D): pressure L2 / (rho g H) against rho g (H - y), mean over 0.06-0.1 s;
- laplace (laplace_2d, 2D or 3D by override): core pressure / ((d-1) sigma/R), mean over 0.6-1.2 tau_c;
  error abs(ratio - 1);
- oscillation (laplace_2d, 2D): n = 2 period from a damped-sine fit over 1.5 periods; abs(T / T_Rayleigh - 1);
- sessile (sessile_2d, 2D, theta_eq = 60 deg): contact angle (circle fit) once a line moving at the Cox-Voinov speed
  would have settled (``sessile_duration``: 4/3 of its time to come within 2 deg, ~4.5 tau_c); abs(theta - theta_eq)
  in degrees;
- impact (droplet_on_plate, 3D, We = 50, Re = 200): beta_max = D_max / D0; abs(beta / band middle - 1).

Goals (issue 3): Laplace 5% (2D) / 3% (3D), period 5% / 3%, contact angle 5 / 3 deg, beta_max inside the
correlations' band; hydrostatic 2% (the engine-core test bound).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "scenes"
RHO, G, SIGMA = 1000.0, 9.81, 0.07
COLUMN_H = 0.1  # m
DROP_R = 0.005  # m, Laplace and oscillation drop
SESSILE_R0, SESSILE_THETA = 0.002, 60.0  # m, deg
IMPACT_D0, IMPACT_WE, IMPACT_RE = 0.004, 50.0, 200.0


@dataclass(frozen=True)
class Config:
    """One point of the sweep: scheme and its numerics (scene keys), as overrides."""

    name: str
    scheme: str = "isph"
    solver: str = "cg"
    tolerance: float = 1.0e-4
    support: float = 3.0
    cfl: float = 0.25
    frame_graph: bool = False  # each advance as one device graph (numerics.frame_graph; the same steps)
    artificial_viscosity: float | None = None  # WCSPH's alpha (numerics.artificial_viscosity); None: the scene's

    def overrides(self) -> list[str]:
        ov = [f'numerics.scheme="{self.scheme}"', f"numerics.support_ratio={self.support}", f"numerics.cfl={self.cfl}"]
        if self.scheme == "isph":
            ov += [f'numerics.pressure_solver="{self.solver}"', f"numerics.pressure_tolerance={self.tolerance}"]
        elif self.artificial_viscosity is not None:
            ov.append(f"numerics.artificial_viscosity={self.artificial_viscosity}")
        ov.append(f"numerics.frame_graph={str(self.frame_graph).lower()}")  # explicit: the scenes set true
        return ov

    def to_dict(self) -> dict:
        return {
            "config": self.name,
            "scheme": self.scheme,
            "solver": self.solver if self.scheme == "isph" else None,
            "tolerance": self.tolerance if self.scheme == "isph" else None,
            "support_ratio": self.support,
            "cfl": self.cfl,
            "frame_graph": self.frame_graph,
            "artificial_viscosity": self.artificial_viscosity if self.scheme == "wcsph" else None,
        }


class Timer:
    """Accumulates device-synchronised wall time [s] of the simulation's own work, and this process's CPU time
    over the same spans (Warp's CPU device runs kernels in the calling thread, so on a shared machine the
    process time is the wall time an idle one would show)."""

    def __init__(self, device: str):
        self.device = device
        self.seconds = 0.0
        self.cpu_seconds = 0.0

    def advance(self, sim, duration: float) -> None:
        wp.synchronize_device(self.device)
        t0, c0 = time.perf_counter(), time.process_time()
        sim.advance(duration)
        wp.synchronize_device(self.device)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.process_time() - c0


def _simulation(scene: str, overrides: list[str], device: str):
    from dropsph_warp import Simulation
    from dropsph_warp.spec import SceneSpec

    return Simulation(SceneSpec.from_toml(SCENES / scene, overrides), device)


def _result(sim, timer: Timer, error: float, **extra) -> dict:
    return {
        "error": float(error),
        "wall_s": timer.seconds,
        "cpu_s": timer.cpu_seconds,
        # the figure the frontier is drawn in: wall time on a GPU, process time on the (shared) CPU device
        "time_s": timer.seconds if wp.get_device(timer.device).is_cuda else timer.cpu_seconds,
        "steps": sim.steps,
        "ppe_iterations_mean": sim.ppe_iterations_total / max(sim.steps, 1),
        "particles": sim.fluid_count,
        "simulated_s": sim.time,
        # the step guard's work (retries by reason, steps accepted although they failed): a time step that
        # collapses under repeated retries shows here, not in the adaptive dt
        "guard": sim.guard.counters.to_dict() if sim.guard is not None else None,
        **extra,
    }


# -- hydrostatic column ------------------------------------------------------------------------------------
def hydrostatic(config: Config, level: float, device: str, dim: int = 2) -> dict:
    """2D column H = 0.1 m at H/dx = level, 0.1 s from rest; L2 pressure error averaged over 0.06-0.1 s."""
    dx = COLUMN_H / level
    sim = _simulation(
        f"hydrostatic_column_{dim}d.toml", [f"numerics.particle_spacing={dx}", *config.overrides()], device
    )
    timer = Timer(device)
    errors = []
    while sim.time < 0.1 - 1e-9:
        timer.advance(sim, 0.01)
        if sim.time > 0.06 - 1e-9:
            x, p = sim.positions(), sim.pressure()
            p_ref = RHO * G * (COLUMN_H - x[:, 1])
            errors.append(np.sqrt(np.mean((p - p_ref) ** 2)) / (RHO * G * COLUMN_H))
    return _result(sim, timer, float(np.mean(errors)), reference="rho g (H - y)", measured=float(np.mean(errors)))


# -- Laplace pressure and oscillation -----------------------------------------------------------------------
def _drop_overrides(dim: int, level: float) -> list[str]:
    ov = [f"numerics.particle_spacing={DROP_R / level}"]
    if dim == 3:
        ov += [
            "scene.dimension=3",
            "domain.lower=[-0.012, -0.012, -0.012]",
            "domain.upper=[0.012, 0.012, 0.012]",
            "physics.gravity=[0.0, 0.0, 0.0]",
            "fluid.0.center=[0.0, 0.0, 0.0]",
        ]
    return ov


def _volume_radius(sim, dim: int) -> float:
    dx = sim.spec.numerics.particle_spacing
    n = sim.fluid_count
    return math.sqrt(n * dx**2 / math.pi) if dim == 2 else (3 * n * dx**3 / (4 * math.pi)) ** (1 / 3)


def laplace(config: Config, level: float, device: str, dim: int = 2) -> dict:
    """Static drop R = 5 mm, no gravity: core pressure (particles > h from the free surface) / ((d-1) sigma/R),
    averaged over 0.6-1.2 tau_c (sampled every 0.05 tau_c: WCSPH rings acoustically around the mean)."""
    from scipy.spatial import cKDTree

    sim = _simulation("laplace_2d.toml", [*_drop_overrides(dim, level), *config.overrides()], device)
    tau = math.sqrt(RHO * DROP_R**3 / SIGMA)
    timer = Timer(device)
    ratios, ca = [], []
    ref = (dim - 1) * SIGMA / _volume_radius(sim, dim)
    while sim.time < 1.2 * tau * (1 - 1e-9):
        timer.advance(sim, 0.05 * tau)
        if sim.time > 0.6 * tau * (1 - 1e-9):
            x, p, fs = sim.positions(), sim.pressure(), sim.free_surface()
            dist, _ = cKDTree(x[fs]).query(x)
            ratios.append(p[dist > sim.spec.support_radius].mean() / ref)
            ca.append(sim.spec.physics.viscosity * np.linalg.norm(sim.velocities(), axis=1).max() / SIGMA)
    ratio = float(np.mean(ratios))
    return _result(sim, timer, abs(ratio - 1.0), measured=ratio, reference="(d-1) sigma / R", Ca=float(np.mean(ca)))


def oscillation(config: Config, level: float, device: str, dim: int = 2) -> dict:
    """n = 2 mode of the R = 5 mm drop (potential-flow start, surface amplitude rate 0.05 R omega), 1.5 periods;
    period from a damped-sine fit of the second-moment amplitude, against Rayleigh's."""
    from scipy.optimize import curve_fit

    sim = _simulation("laplace_2d.toml", [*_drop_overrides(dim, level), *config.overrides()], device)
    tau = math.sqrt(RHO * DROP_R**3 / SIGMA)
    period = (2.5651 if dim == 2 else 2.2214) * tau
    omega = 2 * math.pi / period
    x = sim.positions()
    a = 0.05 * omega / 2
    v = np.zeros_like(x)
    if dim == 2:
        v[:, 0], v[:, 1] = 2 * a * x[:, 0], -2 * a * x[:, 1]
    else:
        v[:, 0], v[:, 1], v[:, 2] = a * x[:, 0], a * x[:, 1], -2 * a * x[:, 2]
    sim.set_velocities(v)
    timer = Timer(device)
    ts, amp = [], []
    while sim.time < 1.5 * period * (1 - 1e-9):
        timer.advance(sim, period / 40)
        d = sim.positions() - sim.positions().mean(axis=0)
        m = (d**2).mean(axis=0)
        ts.append(sim.time)
        amp.append((m[0] - m[1]) / (m[0] + m[1]) if dim == 2 else (m[2] - 0.5 * (m[0] + m[1])) / m.sum())

    def f(t, c, g, w, ph, off):
        return c * np.exp(-g * t) * np.sin(w * t + ph) + off

    amp_arr = np.asarray(amp)
    try:
        p0 = [np.abs(amp_arr).max() * np.sign(amp_arr[0] or 1.0), 1.0, omega, 0.0, 0.0]
        (_, damping, w, _, _), _ = curve_fit(f, np.asarray(ts), amp_arr, p0=p0, maxfev=20000)
        ratio = (2 * math.pi / abs(w)) / period
    except (RuntimeError, ValueError):
        ratio, damping = float("nan"), float("nan")
    return _result(sim, timer, abs(ratio - 1.0), measured=ratio, reference="Rayleigh T", damping=float(damping))


# -- sessile drop -------------------------------------------------------------------------------------------
def sessile_duration(level: float, viscosity: float) -> float:
    """Run length [tau_c] of the sessile case at R0/dx = ``level``: 4/3 of the time the Cox-Voinov line (slip dx/2)
    takes from the half-disk to within 2 deg of theta_eq (``benchmarks.validate_wetting.auto_duration``), in quarter
    capillary times and at least 2 -- before it, the angle measures how far a no-slip line can have moved, not the
    model."""
    from benchmarks.validate_wetting import auto_duration

    return auto_duration(SESSILE_THETA, 90.0, 2, level, viscosity, minimum=2.0, step=0.25)


def sessile(config: Config, level: float, device: str, dim: int = 2) -> dict:
    """2D drop R0 = 2 mm on a plate with theta_eq = 60 deg (sessile_2d.toml: half-disk start, wall-image contact
    angle), no gravity, for ``sessile_duration`` capillary times; the contact angle of the
    largest wall-touching droplet (circle fit, else the height/base estimate; a drop that left the plate counts
    as 180 deg) against theta_eq.  This advancing case is one the wall images reach (README "Wetting")."""
    from dropsph_warp.metrics import connected_components, contact_angle_cap, contact_angle_fit, wall_heights

    dx = SESSILE_R0 / level
    sim = _simulation("sessile_2d.toml", [f"numerics.particle_spacing={dx}", *config.overrides()], device)
    tau = math.sqrt(RHO * SESSILE_R0**3 / SIGMA)
    duration = sessile_duration(level, sim.spec.physics.viscosity)
    timer = Timer(device)
    while sim.time < duration * tau * (1 - 1e-9):
        timer.advance(sim, 0.25 * tau)
    x, fs = sim.positions(), sim.free_surface()
    wall_p, wall_n = (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    labels, sizes = connected_components(x, 1.5 * dx)
    theta, how = 180.0, "no droplet on the plate"
    for label in np.argsort(sizes)[::-1]:
        mine = labels == label
        if wall_heights(x[mine], wall_p, wall_n, dim).min() < 1.5 * dx:
            fit = contact_angle_fit(x[mine], fs[mine], wall_p, wall_n, dx, sim.spec.support_radius, dim)
            if fit is not None:
                theta, how = fit.theta_deg, "circle fit"
            else:
                cap = contact_angle_cap(x[mine], wall_p, wall_n, dx, dim)
                theta, how = (cap.theta_deg, "height/base") if cap is not None else (180.0, "none")
            break
    return _result(
        sim,
        timer,
        abs(theta - SESSILE_THETA),
        measured=theta,
        reference=f"{SESSILE_THETA} deg",
        fit=how,
        duration_tc=duration,
    )


# -- droplet impact -----------------------------------------------------------------------------------------
def impact_parameters() -> dict:
    """U [m/s] and mu [Pa s] of the impact (We = rho U^2 D0 / sigma, Re = rho U D0 / mu) and the beta band."""
    from dropsph_warp.metrics import beta_max_correlations

    u = math.sqrt(IMPACT_WE * SIGMA / (RHO * IMPACT_D0))
    mu = RHO * u * IMPACT_D0 / IMPACT_RE
    band = beta_max_correlations(IMPACT_WE, IMPACT_RE, 90.0)
    return {"U": u, "mu": mu, "band": band, "mid": 0.5 * (band["min"] + band["max"])}


def impact_simulation(config: Config, level: float, device: str):
    """The impact case's simulation at R/dx = ``level`` (``droplet_on_plate.toml``, the drop 0.3 mm above the plate
    falling at U, sigma 0.07 N/m by the Laplace-pressure model, mu for Re 200), before its first step."""
    prm = impact_parameters()
    r = 0.5 * IMPACT_D0
    ov = [
        f"numerics.particle_spacing={r / level}",
        "physics.surface_tension=0.07",
        'physics.surface_tension_model="laplace_pressure"',
        f"physics.viscosity={prm['mu']}",
        f"fluid.0.center=[0.0, {r + 0.3e-3}, 0.0]",
        f"fluid.0.velocity=[0.0, {-prm['U']}, 0.0]",
        "numerics.dt_max=1e-4",
        *config.overrides(),
    ]
    return _simulation("droplet_on_plate.toml", ov, device)


def dt_limits(sim, dx: float, speed: float) -> dict:
    """The adaptive step's limits [s] after ``sim``'s last step: CFL of ``speed`` [m/s] (acoustic for WCSPH,
    cfl dx / (c0 + |u|)), the acceleration limit of the last step's largest |a| (kernels/step.py's MAX_ACC), and
    the fixed viscous / terms' (capillary) limit; None where a limit does not bind (zero speed or acceleration)."""
    from dropsph_warp.kernels import step as stk

    num = sim.spec.numerics
    c0 = float(getattr(sim.solver, "sound_speed", 0.0))
    acc = float(sim.solver.scalars.numpy()[stk.MAX_ACC])
    return {
        "cfl": num.cfl * dx / (c0 + speed) if c0 + speed > 0 else None,
        "acceleration": num.force_number * math.sqrt(dx / acc) if acc > 0 else None,
        "fixed": sim.solver._fixed_limit(),
    }


def impact_spreads(x: np.ndarray, dx: float) -> tuple[float, float, np.ndarray]:
    """The impact's spread diameters [m] within 2 dx of the plate (the plane y = 0): of the largest connected piece
    (particles within 1.5 dx: the drop, not what a thin sheet sheds) and of all the liquid (a rim that tears off
    leaves the body but spreads on); and the pieces' sizes, largest first."""
    from dropsph_warp.metrics import connected_components, spread_diameter

    labels, sizes = connected_components(x, 1.5 * dx)
    order = np.argsort(-np.asarray(sizes), kind="stable")  # ties: the first piece leads, as np.argmax picks
    body = labels == int(order[0])
    plane = ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    d_body = spread_diameter(x[body], *plane, dx, band=2.0, dimension=3)
    return d_body, spread_diameter(x, *plane, dx, band=2.0, dimension=3), np.asarray(sizes)[order]


def impact(config: Config, level: float, device: str, dim: int = 3) -> dict:
    """3D drop D0 = 4 mm onto a plate (theta 90 deg, no wetting force) at We = 50, Re = 200 (K = sqrt(We) Re^1/4
    = 26.6 < 57.7: deposition); beta_max = max spread diameter (of the largest connected droplet, particles
    within 2 dx of the plate) / D0 against
    the middle of the correlations' band; stops 0.5 D0/U after the maximum or at 2.5 D0/U. Beside it the spread of all
    the liquid in that band, at the body's maximum and the largest until the stop (``all_liquid_beta_*``: a torn-off
    rim leaves the body, not the plate; benchmarks/impact_body_trace.py traces both)."""

    prm = impact_parameters()
    dx = 0.5 * IMPACT_D0 / level
    sim = impact_simulation(config, level, device)
    t_unit = IMPACT_D0 / prm["U"]
    timer = Timer(device)
    best, t_best = 0.0, 0.0
    # the run's health beside beta: the fastest particle, the smallest mean step of a frame (a time step that
    # collapses), and how many pieces the drop is in when the spread peaks
    fastest, smallest_dt, pieces_at_best, body_at_best = 0.0, math.inf, 0, 0
    all_best, all_at_best = 0.0, 0.0  # the spread of all the liquid in the band: over the run, at the body's maximum
    t_smallest_dt, fastest_where, at_smallest_dt = 0.0, {}, {}
    smallest_scale = 1.0
    while sim.time < 2.5 * t_unit:
        t0, steps0 = sim.time, sim.steps
        timer.advance(sim, 0.05 * t_unit)
        frame_dt = (sim.time - t0) / max(sim.steps - steps0, 1)
        scale = sim.guard.scale if sim.guard is not None else 1.0
        smallest_scale = min(smallest_scale, scale)
        if frame_dt < smallest_dt:
            smallest_dt, t_smallest_dt = frame_dt, sim.time
            # which limit held dt there: the CFL limit of the frame's fastest particle (near the frame-mean dt:
            # the speed held it; far above: the acceleration, viscous or capillary limit) and the guard's back-off
            last = sim.last_step
            speed = last.max_speed if last is not None else 0.0
            limits = dt_limits(sim, dx, speed)
            at_smallest_dt = {
                "last_step_dt_s": last.dt if last is not None else None,
                "cfl_limit_s": limits["cfl"],
                "acceleration_limit_s": limits["acceleration"],
                "fixed_limit_s": limits["fixed"],
                "max_speed_over_U": speed / prm["U"],
                "guard_scale": scale,
            }
        x = sim.positions()
        speed = np.linalg.norm(sim.velocities(), axis=1)
        k = int(np.argmax(speed)) if len(speed) else 0
        if len(speed) and speed[k] > fastest:
            # where the fastest particle is: on the plate's wall band, in the rim, or shed
            fastest = float(speed[k])
            fastest_where = {
                "t_over_D0_U": sim.time / t_unit,
                "height_over_dx": float(x[k, 1] / dx),
                "radius_over_dx": float(math.hypot(x[k, 0], x[k, 2]) / dx),
                "free_surface": bool(sim.free_surface()[k]),
            }
        d, d_all, sizes = impact_spreads(x, dx)
        all_best = max(all_best, d_all)
        if d > best:
            best, t_best = d, sim.time
            pieces_at_best, body_at_best = len(sizes), int(np.max(sizes))
            all_at_best = d_all
        elif best > 0 and sim.time > t_best + 0.5 * t_unit:
            break
    beta = best / IMPACT_D0
    band = prm["band"]
    return _result(
        sim,
        timer,
        abs(beta / prm["mid"] - 1.0),
        measured=beta,
        reference=f"band [{band['min']:.3f}, {band['max']:.3f}]",
        in_band=bool(band["min"] <= beta <= band["max"]),
        t_max_over_D0_U=t_best / t_unit,
        max_speed_over_U=fastest / prm["U"],
        smallest_frame_mean_dt_s=smallest_dt,
        t_of_smallest_dt_over_D0_U=t_smallest_dt / t_unit,
        at_smallest_dt=at_smallest_dt,
        smallest_guard_scale=smallest_scale,
        fastest_particle=fastest_where,
        pieces_at_max=pieces_at_best,
        body_fraction_at_max=body_at_best / max(sim.fluid_count, 1),
        all_liquid_beta_at_max=all_at_best / IMPACT_D0,
        all_liquid_beta_max=all_best / IMPACT_D0,
    )


CASES = {
    "hydrostatic": hydrostatic,
    "laplace": laplace,
    "oscillation": oscillation,
    "sessile": sessile,
    "impact": impact,
}


def goal(case: str, dim: int) -> float:
    """The accuracy goal of a case (issue 3; hydrostatic: the engine-core test bound), in its error's unit."""
    return {
        "hydrostatic": 0.02,
        "laplace": 0.05 if dim == 2 else 0.03,
        "oscillation": 0.05 if dim == 2 else 0.03,
        "sessile": 5.0 if dim == 2 else 3.0,
        "impact": math.inf,  # judged by in_band
    }[case]


def meets_goal(case: str, dim: int, row: dict) -> bool:
    if not math.isfinite(row.get("error", math.nan)):
        return False
    if case == "impact":
        return bool(row.get("in_band"))
    return row["error"] <= goal(case, dim)
