"""Droplet-impact validation (physics.md §5.4): maximum spreading factor beta_max = D_max / D0 in 3D.

    python -m benchmarks.validate_impact [--device cuda:0] [--r-over-dx 8 12] [--cases 30:200 100:400 200:500]

A drop of diameter D0 = 4 mm hits a plate at U = 1 m/s; sigma and mu are set from the case's Weber and
Reynolds numbers (We = rho U^2 D0 / sigma, Re = rho U D0 / mu), gravity off so only We and Re matter,
surface tension by the Laplace-pressure model, no wetting model by default (``--set
'physics.wetting="contact_angle"'`` gives theta = 90 deg by wall images; without it the wall is left out of
the colour normals, which a sessile drop sees as non-wetting, README "Wetting"; the impact's beta_max
differs by < 10 % between the two, because its lamella floats: see README "Where the model still misses").
The Reynolds numbers keep K = sqrt(We) Re^(1/4) < 57.7 (deposition, no splashing) and stay where the
Laplace-pressure model is stable (mu / sqrt(rho sigma dx) >= ~0.1, see README "Surface tension").  D(t) is
measured every 0.1 ms with ``metrics.spread_diameter`` (particles within 2 dx of the plate) until 3 D0 / U
(``--t-end``);
beta_max is its maximum.  Beside it, every 0.5 ms, the same diameter of the largest connected body alone (link
1.5 dx, ``metrics.connected_components``): ``beta_max_body``, with the number of components and the body's share of
the particles, since single particles shed by the lamella or left on the wall count in beta_max but are no
droplets at this resolution (a diagnostic; the pass line stays on beta_max).  Pass line: beta_max inside the band
of the three correlations of ``metrics.beta_max_correlations`` (Pasandideh-Fard 1996, Laan 2014, Scheller &
Bousfield 1995), widened by +-dx / D0 (the diameter is measured to a particle), and increasing with We.  Prints a
table and writes benchmarks/results/impact_<device>.json, rewritten every 0.5 ms of a run with its row so far
(marked partial), so a run cut off by a time limit keeps what it reached.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

SCENES = Path(__file__).resolve().parents[1] / "scenes"
DIAMETER = 0.004  # m
SPEED = 1.0  # m/s
DENSITY = 1000.0  # kg/m^3
DEFAULT_CASES = ((30.0, 200.0), (100.0, 400.0), (200.0, 250.0))  # (We, Re): K = sqrt(We) Re^(1/4) = 21, 45, 56


def impact_overrides(we: float, re: float, r_over_dx: float) -> list[str]:
    """--set overrides of droplet_on_plate.toml for one (We, Re) impact at resolution R/dx."""
    sigma = DENSITY * SPEED**2 * DIAMETER / we
    mu = DENSITY * SPEED * DIAMETER / re
    dx = 0.5 * DIAMETER / r_over_dx
    half = 2.6 * DIAMETER  # room for beta up to ~5
    return [
        f"physics.surface_tension={sigma}",
        f"physics.viscosity={mu}",
        'physics.surface_tension_model="laplace_pressure"',
        "physics.gravity=[0.0, 0.0, 0.0]",
        f"numerics.particle_spacing={dx}",
        f"domain.lower=[{-half}, 0.0, {-half}]",
        f"domain.upper=[{half}, {1.5 * DIAMETER}, {half}]",
        f"fluid.0.radius={0.5 * DIAMETER}",
        f"fluid.0.center=[0.0, {0.5 * DIAMETER + 0.6 * dx}, 0.0]",
        f"fluid.0.velocity=[0.0, {-SPEED}, 0.0]",
    ]


def body_sample(x: np.ndarray, dx: float) -> tuple[float, int, float]:
    """The largest connected body of the fluid positions x (N, 3) [m], linked at 1.5 dx: its spread diameter [m]
    (particles within 2 dx of the plate y = 0), the number of components and the body's share of the particles.
    An empty x gives (0, 0, 0)."""
    from dropsph_warp.metrics import connected_components, spread_diameter

    if len(x) == 0:
        return 0.0, 0, 0.0
    labels, sizes = connected_components(x, 1.5 * dx)
    body = spread_diameter(x[labels == 0], [0, 0, 0], [0, 1, 0], dx, 2.0, 3)
    return body, len(sizes), float(sizes[0] / len(x))


SHEET_BANDS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0))  # heights above the plate [dx] of the sheet profile


def sheet_profile(x: np.ndarray, v: np.ndarray, dx: float) -> dict:
    """Where the sheet rides: the particles between 0.5 and 0.8 of the wetted radius (the outermost particle within
    2 dx of the plate y = 0), their count and mean radial speed [m/s] in the height bands SHEET_BANDS [dx].  A sheet
    on a no-slip wall has most particles in the first band, moving slowest; one riding above the wall, few there."""
    if len(x) == 0:
        return {"radius_dx": 0.0, "bands": []}
    r = np.hypot(x[:, 0], x[:, 2])
    u_r = (x[:, 0] * v[:, 0] + x[:, 2] * v[:, 2]) / np.maximum(r, 1e-30)
    y = x[:, 1] / dx
    near = y < 2.0
    radius = float(r[near].max()) if near.any() else 0.0
    sheet = (r > 0.5 * radius) & (r < 0.8 * radius)
    bands = []
    for lo, hi in SHEET_BANDS:
        mine = sheet & (y >= lo) & (y < hi)
        bands.append(
            {"y_dx": [lo, hi], "count": int(mine.sum()), "u_r": float(u_r[mine].mean()) if mine.any() else None}
        )
    return {"radius_dx": radius / dx, "bands": bands}


def impact(
    we: float,
    re: float,
    r_over_dx: float,
    device: str | None,
    t_end_over_tc: float = 3.0,
    extra: tuple = (),
    on_progress=None,
) -> dict:
    """Run one impact until t_end_over_tc D0 / U and return beta_max, the correlation band and run statistics.

    ``on_progress(row)``, if given, is called with the row as it stands (``"partial": True``) after every body
    sample (0.5 ms), so that a long run cut off by a time limit keeps what it reached."""
    from dropsph_warp import Simulation
    from dropsph_warp.metrics import spread_diameter

    sim = Simulation.from_scene(
        SCENES / "droplet_on_plate.toml", device=device, overrides=[*impact_overrides(we, re, r_over_dx), *extra]
    )
    dx = sim.spec.numerics.particle_spacing
    t_end = t_end_over_tc * DIAMETER / SPEED
    t0 = time.perf_counter()
    times, diameters, bodies, sheets = [], [], [], []
    error = None

    def row(partial: bool) -> dict:
        return impact_row(we, re, r_over_dx, sim, dx, times, diameters, bodies, sheets, error, t0, partial)

    try:
        while sim.time < t_end - 1e-12:
            sim.advance(1.0e-4)
            times.append(sim.time)
            x = sim.positions()
            diameters.append(spread_diameter(x, [0, 0, 0], [0, 1, 0], dx, 2.0, 3))
            if len(x) == 0:
                error = "every particle left the domain"
                break
            if len(times) % 5 == 0:
                bodies.append((sim.time, *body_sample(x, dx)))
                sheets.append(sheet_profile(x, sim.velocities(), dx))
                if on_progress is not None:
                    on_progress(row(partial=True))
    except Exception as exc:  # a blow-up is a result of the study, reported in the table
        error = str(exc).splitlines()[0][:200]
    return row(partial=False)


def impact_row(we, re, r_over_dx, sim, dx, times, diameters, bodies, sheets, error, t0, partial) -> dict:
    """The result row of an impact run from its samples so far (see :func:`impact`)."""
    from dropsph_warp.metrics import beta_max_correlations

    wall = time.perf_counter() - t0
    d = np.asarray(diameters) if diameters else np.zeros(1)
    beta = float(d.max() / DIAMETER)
    body_d = np.asarray([b[1] for b in bodies]) if bodies else np.zeros(1)
    band = beta_max_correlations(we, re, 90.0)
    tol = dx / DIAMETER
    k = math.sqrt(we) * re**0.25
    return {
        "case": "impact",
        "partial": partial,
        "t_end_ms": float(times[-1] * 1e3) if times else 0.0,
        "We": we,
        "Re": re,
        "K_splash": k,
        "R_over_dx": r_over_dx,
        # the scene's own numerics beside the overrides: session 19's figures ran at h/dx 2.5, the scene ships 3
        # since session 21, and beta at We 50 moved by 9-30 % with it at R/dx 24-32 (README, session 24)
        "support_ratio": sim.spec.numerics.support_ratio,
        "scheme": sim.spec.numerics.scheme,
        "free_surface_condition": sim.spec.numerics.free_surface_condition,
        "particles": sim.fluid_count,
        "beta_max": beta,
        "t_beta_max_ms": float(times[int(d.argmax())] * 1e3) if times else float("nan"),
        "band_min": band["min"],
        "band_max": band["max"],
        "pasandideh_fard_1996": band["pasandideh_fard_1996"],
        "laan_2014": band["laan_2014"],
        "scheller_bousfield_1995": band["scheller_bousfield_1995"],
        "in_band": bool(band["min"] - tol <= beta <= band["max"] + tol),
        "beta_max_body": float(body_d.max() / DIAMETER),
        "t_beta_max_body_ms": float(bodies[int(body_d.argmax())][0] * 1e3) if bodies else float("nan"),
        "components_end": bodies[-1][2] if bodies else 0,
        "body_fraction_end": float(bodies[-1][3]) if bodies else float("nan"),
        "lost_particles": sim.removed_count,
        "steps": sim.steps,
        "ppe_iterations_mean": sim.ppe_iterations_total / max(sim.steps, 1),
        "wall_s": wall,
        "error": error,
        "diameter_history_mm": [float(x * 1e3) for x in d],
        "body_history": [
            {"t_ms": t * 1e3, "body_diameter_mm": b * 1e3, "components": c, "body_fraction": float(f), "sheet": sh}
            for (t, b, c, f), sh in zip(bodies, sheets, strict=True)
        ],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--r-over-dx", type=float, nargs="+", default=[8.0])
    ap.add_argument("--cases", nargs="+", default=[f"{w:g}:{r:g}" for w, r in DEFAULT_CASES], help="We:Re pairs")
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    ap.add_argument("--set", dest="extra", nargs="*", default=[], help="further scene overrides (key=value)")
    ap.add_argument("--t-end", type=float, default=3.0, help="end of each run in D0 / U (default 3, i.e. 12 ms)")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    device = args.device or str(wp.get_device())
    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    path = RESULTS / f"impact_{tag}.json"
    rows = []
    for r_over_dx in args.r_over_dx:
        for case in args.cases:
            we, re = (float(v) for v in case.split(":"))
            write = lambda partial: write_json(  # noqa: E731
                path, {"device": device_name(device), "overrides": args.extra, "runs": [*rows, partial]}
            )
            row = impact(we, re, r_over_dx, device, args.t_end, tuple(args.extra), on_progress=write)
            rows.append(row)
            print(
                f"We={we:g} Re={re:g} R/dx={r_over_dx:g}: beta_max={row['beta_max']:.3f} "
                f"band [{row['band_min']:.3f}, {row['band_max']:.3f}] in_band={row['in_band']} "
                f"({row['steps']} steps, {row['wall_s']:.1f} s){' ERROR ' + row['error'] if row['error'] else ''}",
                flush=True,
            )
            # after every run, so that a run cut off by a time limit keeps the cases it finished
            write_json(path, {"device": device_name(device), "overrides": args.extra, "runs": rows})
    for r_over_dx in args.r_over_dx:
        betas = [r["beta_max"] for r in rows if r["R_over_dx"] == r_over_dx]
        print(f"R/dx={r_over_dx:g}: beta_max increasing with We: {all(np.diff(betas) > 0)}")
    cols = [
        "We",
        "Re",
        "K_splash",
        "R_over_dx",
        "particles",
        "beta_max",
        "band_min",
        "band_max",
        "in_band",
        "t_beta_max_ms",
        "beta_max_body",
        "components_end",
        "lost_particles",
        "steps",
        "ppe_iterations_mean",
        "wall_s",
    ]
    print(markdown_table(rows, cols))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
