"""Taylor-Culick retraction of a free liquid sheet: rim speed against sqrt(2 sigma / (rho e)).

    python -m benchmarks.validate_sheet_retraction [--device cuda:0] [--dims 2 3] [--tag cpu]

A flat sheet of thickness e, no gravity, no solid, retracts from its free edges under surface tension; the
rim collects the liquid and, once the start-up transient is over, moves at the Taylor-Culick speed
v_TC = sqrt(2 sigma / (rho e)) (Taylor 1959, Culick 1960; also for viscous sheets after a transient of
order the viscous time, Brenner & Gueyffier 1999, Savva & Bush 2009).  The sheets here are inertial
(Oh_e = mu / sqrt(rho sigma e) = 0.04-0.08).  This is the surface-tension mechanism that stops a spreading
lamella (benchmarks/validate_impact.py), tested on its own, at the thicknesses a lamella reaches in
particles: 2D strips of 2, 4, 8 particles across (the same e = 0.4 mm at dx = 0.2, 0.1, 0.05 mm:
convergence) and 3D square sheets 5 mm wide of 2, 3, 4 particles (dx = 0.1 mm).  Rim position: the 99.5th
percentile of x (3D: in the band |z| < 0.3 L, away from the corners, whose faster retraction collapses
the sheet into a jet); speed: a least-squares line through the rim positions in the window.
The rim position of a few particles is noisy (the rim's own capillary oscillation), so the force is also
measured directly: the edge pulls the half x > 0 of the sheet with 2 sigma per unit edge length, so its
x momentum P falls at dP/dt = -2 sigma (2D, per unit depth) or -2 sigma L (3D, edge length L), and
sigma_eff = -(dP/dt) / (2 L) from a line through P(t) over 0.1-0.6 ms is the tension the sheet's model
exerts (sigma_eff / sigma = 1: right; a monolayer without curvature would give 0).  Later the force turns
erratic (the rim sheds drops, the sheet buckles; in 3D the corners collapse into a jet), so only this early
window is a measurement; the rim speed is reported beside it and is the noisier of the two.
Laplace-pressure surface tension, sigma = 0.07 N/m, mu = 0.01 Pa s, rho = 1000 kg/m^3.
Prints a table, writes benchmarks/results/sheet_retraction_<tag>.json (and .png with matplotlib).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SIGMA = 0.07  # N/m
DENSITY = 1000.0  # kg/m^3
VISCOSITY = 0.01  # Pa s
# the force is fitted early, before the sheet's later deformation (rim pinch-off, corner collapse in 3D)
FORCE_WINDOW = (0.1e-3, 0.6e-3)  # s
# (dimension, thickness e [m], spacing dx [m], sheet length or side in e, rim-speed window [s], duration [s])
CASES = (
    (2, 4e-4, 2e-4, 20.0, (1.0e-3, 3.0e-3), 3.0e-3),
    (2, 4e-4, 1e-4, 20.0, (1.0e-3, 3.0e-3), 3.0e-3),
    (2, 4e-4, 5e-5, 20.0, (1.0e-3, 3.0e-3), 3.0e-3),
    (3, 2e-4, 1e-4, 25.0, (0.5e-3, 1.2e-3), 1.2e-3),
    (3, 3e-4, 1e-4, 50.0 / 3.0, (0.5e-3, 1.2e-3), 1.2e-3),
    (3, 4e-4, 1e-4, 12.5, (0.5e-3, 1.2e-3), 1.2e-3),
)


def sheet_overrides(dimension: int, e: float, dx: float, length: float) -> list[str]:
    """--set overrides of square_relaxation_2d.toml for a sheet of thickness e [m] and side length [m]."""
    half = 0.5 * length
    ov = [
        f"numerics.particle_spacing={dx}",
        f"physics.viscosity={VISCOSITY}",
        f"physics.surface_tension={SIGMA}",
        'physics.surface_tension_model="laplace_pressure"',
    ]
    if dimension == 2:
        return [
            *ov,
            f"fluid.0.lower=[{-half}, {-e / 2}]",
            f"fluid.0.upper=[{half}, {e / 2}]",
            f"domain.lower=[{-1.5 * half}, {-0.3 * half}]",
            f"domain.upper=[{1.5 * half}, {0.3 * half}]",
        ]
    return [
        *ov,
        "scene.dimension=3",
        "numerics.support_ratio=2.5",
        "physics.gravity=[0.0, 0.0, 0.0]",
        f"fluid.0.lower=[{-half}, {-e / 2}, {-half}]",
        f"fluid.0.upper=[{half}, {e / 2}, {half}]",
        f"domain.lower=[{-2 * half}, {-1.5 * half}, {-2 * half}]",
        f"domain.upper=[{2 * half}, {1.5 * half}, {2 * half}]",
    ]


def retract(dimension, e, dx, length_over_e, window, duration, device, extra=()) -> dict:
    """Run one sheet (``extra``: further --set overrides); return the fitted rim speed, v_TC and run statistics."""
    from dropsph_warp import Simulation

    length = length_over_e * e
    sim = Simulation.from_scene(
        SCENES / "square_relaxation_2d.toml",
        device=device,
        overrides=[*sheet_overrides(dimension, e, dx, length), *extra],
    )
    v_tc = math.sqrt(2.0 * SIGMA / (DENSITY * e))
    times, rims, momenta = [], [], []
    mass = sim.model.params.mass
    error = None
    t0 = time.perf_counter()
    try:
        while sim.time < duration - 1e-12:
            sim.advance(0.05e-3)
            x = sim.positions()
            band = np.abs(x[:, 2]) < 0.3 * length if dimension == 3 else np.ones(len(x), dtype=bool)
            times.append(sim.time)
            rims.append(float(np.percentile(x[band, 0], 99.5)))
            momenta.append(float(mass * sim.velocities()[x[:, 0] > 0.0, 0].sum()))
    except Exception as exc:  # a blow-up is a result of the study, reported in the table
        error = str(exc).splitlines()[0][:200]
    wall = time.perf_counter() - t0
    t, r = np.asarray(times), np.asarray(rims)
    inside = (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    fit = inside.sum() >= 3
    speed = float(-np.polyfit(t[inside], r[inside], 1)[0]) if fit else float("nan")
    edge = 1.0 if dimension == 2 else length
    early = (t >= FORCE_WINDOW[0] - 1e-12) & (t <= FORCE_WINDOW[1] + 1e-12)
    force = float(-np.polyfit(t[early], np.asarray(momenta)[early], 1)[0]) if early.sum() >= 3 else float("nan")
    return {
        "dimension": dimension,
        "thickness_m": e,
        "spacing_m": dx,
        "e_over_dx": e / dx,
        "particles": sim.fluid_count,
        "v_taylor_culick": v_tc,
        "v_rim": speed,
        "ratio": speed / v_tc,
        "sigma_eff": force / (2.0 * edge),
        "sigma_eff_over_sigma": force / (2.0 * edge) / SIGMA,
        "ohnesorge_e": VISCOSITY / math.sqrt(DENSITY * SIGMA * e),
        "window_ms": [window[0] * 1e3, window[1] * 1e3],
        "steps": sim.steps,
        "wall_s": wall,
        "error": error,
        "rim_history_mm": [float(v * 1e3) for v in r],
        "momentum_history": momenta,
        "time_ms": [float(v * 1e3) for v in t],
    }


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for dim, ax in zip((2, 3), axes, strict=True):
        for r in (r for r in rows if r["dimension"] == dim):
            t = np.asarray(r["time_ms"])
            rim = np.asarray(r["rim_history_mm"])
            ax.plot(t, rim[0] - rim, label=f"e/dx = {r['e_over_dx']:g} ({r['ratio']:.2f} v_TC)")
            ax.plot(t, r["v_taylor_culick"] * t, "k:", lw=0.8)
        ax.set_xlabel("t [ms]")
        ax.set_ylabel("rim displacement [mm]")
        ax.set_title(f"{dim}D sheet retraction (dotted: v_TC t)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    ap.add_argument("--set", dest="extra", action="append", default=[], help="extra scene override KEY=VALUE")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    device = args.device or str(wp.get_device())
    rows = []
    for case in CASES:
        if case[0] not in args.dims:
            continue
        row = retract(*case, device, args.extra)
        rows.append(row)
        print(
            f"{row['dimension']}D e/dx={row['e_over_dx']:g}: v_rim={row['v_rim']:.3f} m/s, "
            f"v_TC={row['v_taylor_culick']:.3f} m/s, ratio {row['ratio']:.2f}, "
            f"sigma_eff/sigma {row['sigma_eff_over_sigma']:.2f} ({row['steps']} steps, "
            f"{row['wall_s']:.1f} s){' ERROR ' + row['error'] if row['error'] else ''}",
            flush=True,
        )
    cols = ["dimension", "e_over_dx", "spacing_m", "particles", "v_taylor_culick", "v_rim", "ratio"]
    cols.append("sigma_eff_over_sigma")
    print(markdown_table(rows, [*cols, "ohnesorge_e", "steps", "wall_s"]))
    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    out = write_json(RESULTS / f"sheet_retraction_{tag}.json", {"device": device_name(device), "runs": rows})
    try:
        _plot(rows, RESULTS / f"sheet_retraction_{tag}.png")
    except ImportError:
        pass
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
