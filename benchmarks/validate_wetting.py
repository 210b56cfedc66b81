"""Sessile-drop validation of the contact angle (physics.md §5.3), 2D and 3D, no gravity.

    python -m benchmarks.validate_wetting [--device cuda:0] [--dim 2 3] [--r-over-dx 12] [--wetting contact_angle]
        [--shift 0 0.25 0.5]

A drop of the volume of a free drop of radius R0 = 2 mm (sigma = 0.07 N/m, mu = 0.05 Pa s, Oh = 0.13) starts
on the plate as a spherical cap of angle theta_0 (the R0 lattice clipped by the plate, its rows at
(k + 1/2) dx), or as a flat box of the theta_0-cap's base where theta_0 < 50 deg, and relaxes for
``--duration`` capillary times tau_c = sqrt(rho R0^3 / sigma).  For each theta_eq in {30, 60, 90, 120, 150}
it starts once above and once below theta_eq (the pairs of ``CASES``).  The default duration ``auto`` is per case:
at least 9 tau_c, and long enough that the quasi-static Cox-Voinov relaxation of the same drop
(``metrics.cox_voinov_relaxation``, slip length dx/2) is within 2 deg of theta_eq before the averaging window (the last
quarter) begins -- a line moving at the speed the no-slip wall allows cannot settle sooner (with mu = 0.05 Pa s a 2D
drop on the 30 deg plate from 60 deg needs ~27 tau_c, from 15 deg ~77).  Each row also gives that reference's angle
averaged over the same window (``theta_cox_voinov``).  theta is the circle/sphere fit of
the free-surface particles more than 2 supports above the wall, averaged over the last quarter of the run
(the shape still rings), with the height/base (cap) estimate beside it; base radius a and height h are
compared with the spherical-cap table (``metrics.spherical_cap_reference``).  Pass line: |theta - theta_eq|
< 5 deg in 2D, < 3 deg in 3D.  ``--shift`` repeats the table with the start moved along the plate by those
fractions of dx (how the drop's lattice sits on the wall's), which measures how robust each pass is.
Prints a table; writes benchmarks/results/wetting_<tag>.json and a plot.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

SCENES = Path(__file__).resolve().parents[1] / "scenes"
R0 = 0.002  # m
SIGMA = 0.07  # N/m
DENSITY = 1000.0  # kg/m^3
VISCOSITY = 0.05  # Pa s
CASES = ((30, 15), (30, 60), (60, 30), (60, 90), (90, 60), (90, 120), (120, 90), (120, 150), (150, 120), (150, 165))
BOX_BELOW = 50.0  # deg: start as a flat box below this theta_0 (a low cap's sphere would not fit the domain)
MIN_DURATION = 9.0  # tau_c: the shortest auto duration (the ringing of the start has died down)
SETTLE_DEG = 2.0  # auto duration: the Cox-Voinov reference is this close to theta_eq when the averaging window opens
TAU_C = math.sqrt(DENSITY * R0**3 / SIGMA)  # s: the capillary time of the R0 drop


def cap_radius(theta_deg: float, dimension: int) -> float:
    """Radius [m] of the theta-cap holding the area (2D) / volume (3D) of the R0 disk / ball."""
    t = math.radians(theta_deg)
    c = math.cos(t)
    if dimension == 2:
        return R0 * math.sqrt(math.pi / (t - math.sin(t) * c))
    return R0 * (4.0 / ((1.0 - c) ** 2 * (2.0 + c))) ** (1.0 / 3.0)


def box_start_angle(theta0: float, dimension: int, dx: float) -> float:
    """theta_0 of a box start, raised until the box is at least 3 dx tall [deg]."""
    while box_size(theta0, dimension)[1] < 3.0 * dx:
        theta0 += 1.0
    return theta0


def box_size(theta0: float, dimension: int) -> tuple[float, float]:
    """Half-width and height [m] of the box holding the drop on the theta0-cap's base (a square in 3D)."""
    base = cap_radius(theta0, dimension) * math.sin(math.radians(theta0))
    side = base if dimension == 2 else base * math.sqrt(math.pi) / 2.0  # square of the disk's area in 3D
    volume = math.pi * R0**2 if dimension == 2 else 4.0 / 3.0 * math.pi * R0**3
    return side, volume / (2.0 * side if dimension == 2 else 4.0 * side * side)


def start_block(theta0: float, dimension: int, dx: float, shift: float = 0.0) -> tuple[str, list[str]]:
    """The [[fluid]] table of the starting shape and its extra overrides: a clipped sphere with its lattice
    rows at (k + 1/2) dx above the plate, or a flat box below BOX_BELOW; ``shift`` [dx] moves it along the
    plate (x), which changes how its lattice sits on the wall's."""
    radius = cap_radius(theta0, dimension)
    z = lambda v: "" if dimension == 2 else f", {v}"  # noqa: E731
    if theta0 < BOX_BELOW:
        side, height = box_size(theta0, dimension)
        x0 = shift * dx
        block = f'shape = "box"\nlower = [{x0 - side}, 0.0{z(-side)}]\nupper = [{x0 + side}, {height}{z(side)}]\n'
        return block, []
    zc = round(-radius * math.cos(math.radians(theta0)) / dx) * dx  # centre on the lattice: rows at (k + 1/2) dx
    block = f'shape = "sphere"\ncenter = [{shift * dx}, {zc}{z(0.0)}]\nradius = {radius}\n'
    return block, ['numerics.initial_overlap="remove"']


def scene_overrides(theta_eq: float, theta0: float, dimension: int, r_over_dx: float, wetting: str) -> list[str]:
    dx = R0 / r_over_dx
    half = 1.1 * cap_radius(15.0, dimension) * math.sin(math.radians(15.0)) if dimension == 2 else 3.2 * R0
    depth = 4.0 * dx
    if theta0 >= BOX_BELOW:  # the clipped sphere's bottom
        depth += 1.05 * cap_radius(theta0, dimension) * (1.0 + math.cos(math.radians(theta0)))
    z = lambda v: "" if dimension == 2 else f", {v}"  # noqa: E731
    common = [
        f"physics.surface_tension={SIGMA}",
        f"physics.viscosity={VISCOSITY}",
        f"physics.density={DENSITY}",
        f"physics.gravity=[0.0, 0.0{z(0.0)}]",
        'physics.surface_tension_model="laplace_pressure"',
        f'physics.wetting="{wetting}"',
        f"numerics.particle_spacing={dx}",
        "numerics.support_ratio=3.0" if dimension == 2 else "numerics.support_ratio=2.5",
        'numerics.pressure_solver="cg"',
        "numerics.pressure_tolerance=1e-4",
        "numerics.pressure_max_iterations=2000",
        f"domain.lower=[{-half}, {-depth}{z(-half)}]",
        f"domain.upper=[{half}, {2.2 * cap_radius(165.0, dimension)}{z(half)}]",
        f"solid.0.contact_angle={theta_eq}",
    ]
    return common


def sessile_spec(
    theta_eq: float, theta0: float, dimension: int, r_over_dx: float, wetting: str, extra_overrides=(), shift=0.0
):
    """The scene: sessile_2d.toml / droplet_on_plate.toml (3D) with the starting shape as its [[fluid]], moved by
    ``shift`` [dx] along the plate."""
    from dropsph_warp.scene_parser import parse_scene_text

    path = SCENES / ("sessile_2d.toml" if dimension == 2 else "droplet_on_plate.toml")
    text = path.read_text()
    head, rest = text.split("[[fluid]]", 1)
    solids = rest[rest.index("[[solid]]") :]
    block, extra = start_block(theta0, dimension, R0 / r_over_dx, shift)
    text = f'{head}[[fluid]]\nname = "drop"\n{block}\n{solids}'
    overrides = [*scene_overrides(theta_eq, theta0, dimension, r_over_dx, wetting), *extra, *extra_overrides]
    return parse_scene_text(text, f"{path.name} (sessile start theta0 = {theta0:g})", overrides)


def auto_duration(
    theta_eq: float,
    theta0: float,
    dimension: int,
    r_over_dx: float,
    viscosity: float = VISCOSITY,
    minimum: float = MIN_DURATION,
    step: float = 0.5,
) -> float:
    """Run length [tau_c] of one case (see the module docstring): max(``minimum``, 4/3 of the Cox-Voinov time (slip
    dx/2, ``viscosity`` [Pa s]) to come within SETTLE_DEG of theta_eq), rounded up to ``step`` capillary times."""
    from dropsph_warp.metrics import cox_voinov_settling_time

    if theta0 < BOX_BELOW:
        theta0 = box_start_angle(theta0, dimension, R0 / r_over_dx)
    slip = 0.5 * R0 / r_over_dx
    t_settle = cox_voinov_settling_time(
        theta_eq, theta0, dimension, R0, SIGMA, viscosity, SETTLE_DEG, slip, t_max=400.0 * TAU_C
    )
    return max(minimum, math.ceil(4.0 / 3.0 * t_settle / TAU_C / step) * step)


def sessile(
    theta_eq, theta0, dimension, r_over_dx, wetting, device, duration_tc=9.0, samples=24, extra=(), shift=0.0
) -> dict:
    """One relaxation: the time-averaged angle and cap geometry against the spherical-cap reference."""
    if theta0 < BOX_BELOW:
        theta0 = box_start_angle(theta0, dimension, R0 / r_over_dx)
    from dropsph_warp import Simulation
    from dropsph_warp.metrics import (
        connected_components,
        contact_angle_cap,
        contact_angle_fit,
        cox_voinov_relaxation,
        spherical_cap_reference,
    )

    sim = Simulation(sessile_spec(theta_eq, theta0, dimension, r_over_dx, wetting, extra, shift), device)
    dx, h = sim.spec.numerics.particle_spacing, sim.spec.support_radius
    tau = TAU_C
    wall_p, wall_n = (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    fits, caps, bases, heights = [], [], [], []
    error = None
    t0 = time.perf_counter()
    try:
        for _ in range(samples):
            sim.advance(duration_tc * tau / samples)
            x, fs = sim.positions(), sim.free_surface()
            labels, sizes = connected_components(x, 1.5 * dx)
            mine = labels == int(np.argmax(sizes))
            fit = contact_angle_fit(x[mine], fs[mine], wall_p, wall_n, dx, h, dimension)
            cap = contact_angle_cap(x[mine], wall_p, wall_n, dx, dimension)
            fits.append(fit.theta_deg if fit is not None else float("nan"))
            caps.append(cap.theta_deg if cap is not None else float("nan"))
            bases.append(cap.base_radius if cap is not None else float("nan"))
            heights.append(cap.height if cap is not None else float("nan"))
    except Exception as exc:  # a blow-up is a result of the study
        error = str(exc).splitlines()[0][:200]
    wall = time.perf_counter() - t0
    k = max(1, len(fits) // 4)
    mean = lambda v: float(np.nanmean(v[-k:])) if len(v) and np.isfinite(v[-k:]).any() else float("nan")  # noqa: E731
    a_ref, h_ref, _ = spherical_cap_reference(float(theta_eq), dimension, R0)
    theta = mean(np.asarray(fits))
    sample_times = (np.arange(samples) + 1.0) * duration_tc * tau / samples
    cv = cox_voinov_relaxation(theta_eq, theta0, dimension, R0, SIGMA, VISCOSITY, sample_times, slip_length=0.5 * dx)
    return {
        "dimension": dimension,
        "theta_eq": float(theta_eq),
        "theta_start": float(theta0),
        "R0_over_dx": r_over_dx,
        "shift_dx": float(shift),
        "wetting": wetting,
        "particles": sim.fluid_count,
        "theta_fit": theta,
        "theta_fit_std": float(np.nanstd(np.asarray(fits)[-k:])) if fits else float("nan"),
        "theta_cap": mean(np.asarray(caps)),
        "error_deg": theta - float(theta_eq),
        "duration_tc": float(duration_tc),
        "theta_cox_voinov": float(np.mean(cv[-max(1, samples // 4) :])),
        "cox_voinov_history": [float(v) for v in cv],
        "base_over_ref": mean(np.asarray(bases)) / a_ref,
        "height_over_ref": mean(np.asarray(heights)) / h_ref,
        "lost_particles": sim.removed_count,
        "steps": sim.steps,
        "wall_s": wall,
        "error": error,
        "theta_history": fits,
    }


def plot(rows: list[dict], path: Path) -> None:
    """theta(t) per case and the final angle against theta_eq."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dropsph_warp.io.atomic import atomic_open

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, r in enumerate(rows):
        n = len(r["theta_history"])
        t = (np.arange(1, n + 1)) * r["duration_tc"] / max(len(r["cox_voinov_history"]), 1)
        ax1.plot(t, r["theta_history"], color=f"C{k % 10}", label=f"{r['theta_eq']:g} from {r['theta_start']:g}")
        ax1.plot(t, r["cox_voinov_history"][:n], color=f"C{k % 10}", ls="--", lw=0.8)
        ax2.plot(
            [r["theta_eq"]],
            [r["theta_fit"]],
            "o" if r["theta_start"] > r["theta_eq"] else "s",
            color="C0" if r["dimension"] == 2 else "C1",
        )
    ax1.set_xlabel("t / tau_c (dashed: Cox-Voinov, slip dx/2)")
    ax1.set_ylabel("theta, circle fit [deg]")
    ax1.legend(fontsize=6, ncol=2)
    ax2.plot([0, 180], [0, 180], "k--", lw=0.8)
    ax2.set_xlabel("theta_eq [deg]")
    ax2.set_ylabel("theta measured [deg] (o from above, s from below)")
    fig.tight_layout()
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--dim", type=int, nargs="+", default=[2], choices=[2, 3])
    ap.add_argument("--r-over-dx", type=float, nargs="+", default=[12.0])
    ap.add_argument("--wetting", default="contact_angle", choices=["contact_angle", "contact_force"])
    ap.add_argument(
        "--duration", default="auto", help="capillary times tau_c per run, or auto (per case; module docstring)"
    )
    ap.add_argument("--cases", nargs="+", default=None, help="theta_eq:theta_start pairs (default: all ten)")
    ap.add_argument(
        "--shift", type=float, nargs="+", default=[0.0], help="start offsets along the plate [dx], one run each"
    )
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    ap.add_argument("--set", dest="extra", action="append", default=[], help="extra scene override KEY=VALUE")
    args = ap.parse_args(argv)
    if args.duration != "auto":
        try:
            float(args.duration)
        except ValueError:
            ap.error(f"--duration: {args.duration!r} is neither a number of capillary times nor auto")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    device = args.device or str(wp.get_device())
    cases = [tuple(float(v) for v in c.split(":")) for c in args.cases] if args.cases else CASES
    rows = []
    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    path = RESULTS / f"wetting_{tag}.json"
    for dim in args.dim:
        for r_over_dx in args.r_over_dx:
            for shift in args.shift:
                for theta_eq, theta0 in cases:
                    duration = (
                        auto_duration(theta_eq, theta0, dim, r_over_dx)
                        if args.duration == "auto"
                        else float(args.duration)
                    )
                    row = sessile(
                        theta_eq,
                        theta0,
                        dim,
                        r_over_dx,
                        args.wetting,
                        device,
                        duration,
                        extra=args.extra,
                        shift=shift,
                    )
                    rows.append(row)
                    # each row as it ends: a run cut short by a time limit keeps what it finished
                    write_json(path, {"device": device_name(device), "wetting": args.wetting, "runs": rows})
                    print(
                        f"{dim}D R0/dx={r_over_dx:g} shift {shift:g} dx theta_eq={theta_eq:g} from {theta0:g}: "
                        f"fit {row['theta_fit']:.1f} +- {row['theta_fit_std']:.1f} (cap {row['theta_cap']:.1f}) "
                        f"a/a_ref {row['base_over_ref']:.3f}, Cox-Voinov {row['theta_cox_voinov']:.1f} "
                        f"({duration:g} tau_c, {row['steps']} steps, {row['wall_s']:.0f} s)"
                        f"{' ERROR ' + row['error'] if row['error'] else ''}",
                        flush=True,
                    )
    cols = [
        "dimension",
        "R0_over_dx",
        "shift_dx",
        "theta_eq",
        "theta_start",
        "theta_fit",
        "theta_fit_std",
        "theta_cap",
        "error_deg",
        "theta_cox_voinov",
        "duration_tc",
        "base_over_ref",
        "height_over_ref",
        "lost_particles",
        "particles",
        "steps",
        "wall_s",
    ]
    print(markdown_table(rows, cols))
    for dim in args.dim:
        tol = 5.0 if dim == 2 else 3.0
        for shift in args.shift:
            errs = [abs(r["error_deg"]) for r in rows if r["dimension"] == dim and r["shift_dx"] == shift]
            ok = sum(e < tol for e in errs)
            print(f"{dim}D, start shifted {shift:g} dx: {ok} of {len(errs)} cases within {tol:g} deg")
    plot(rows, RESULTS / f"wetting_{tag}.png")  # the JSON is complete since the last row
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
