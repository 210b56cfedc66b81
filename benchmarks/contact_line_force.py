"""How much of Young's force the contact-angle model delivers: a static probe of the triple line.

    python -m benchmarks.contact_line_force [--device cuda:0] [--dim 2] [--r-over-dx 12] [--theta-rel 90]
        [--theta-new 30 60 75 105 120 150] [--settle 6] [--wetting contact_angle] [--tag TAG]

A sessile drop (benchmarks/validate_wetting's scene: R0 = 2 mm, sigma = 0.07 N/m, mu = 0.05 Pa s, no gravity) rests on
a theta_rel plate for ``--settle`` capillary times.  Its state is then loaded, at rest (u = 0), into the same scene
with the plate's angle switched to theta_new, and one step of 1 us is taken: the velocity that step gives the right
half of the drop (x > x_c) is the horizontal force F on it, F = sum m u / dt, the impulse of the pressure (and of any
wetting force) alone -- viscosity and gravity act on nothing at rest.  A drop at rest has F = F(theta_rel) ~ 0; the
difference F(theta_new) - F(theta_rel) is the unbalanced Young force the model exerts at the line, against the
continuum's sigma (cos theta_new - cos theta_rel) per unit line (2D), times the projected line 2 a in 3D (a the
base radius).  With the Laplace-pressure model (the wall images) the same step also gives the kink: the change of
the surface particles' Dirichlet pressure integrated along the right half's surface, sum dp dA / (sigma L) with
L = 1 (2D) or pi a (3D), which a sharp corner at the wall would make theta_new - theta_rel [rad] (positive: the line
must recede, the corner's pressure pushes the liquid in).

Prints a table; writes benchmarks/results/contact_line_force_<tag>.json and a plot.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks import validate_wetting as vw
from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_results

PROBE_DT = 1.0e-6  # s: short enough that nothing but the pressure impulse moves the particles
FIXED = ("numerics.step_retries=0", "numerics.frame_graph=false")


def _simulation(theta_eq: float, theta_rel: float, dim: int, r_over_dx: float, wetting: str, device: str):
    from dropsph_warp import Simulation

    spec = vw.sessile_spec(theta_eq, theta_rel, dim, r_over_dx, wetting, FIXED)
    return Simulation(spec, device, graph=False)


def rest_impulse(sim) -> tuple[float, float, np.ndarray]:
    """Zero the velocities and take one PROBE_DT step: the x force on the right half (x > x_c) and on all the liquid
    [N/m in 2D, N in 3D], and the right half's mask."""
    x = sim.positions()
    sim.set_velocities(np.zeros_like(x))
    sim.step(dt=PROBE_DT)
    v = sim.velocities()
    right = x[:, 0] > x[:, 0].mean()
    mass = float(sim.model.params.mass)
    return mass * float(v[right, 0].sum()) / PROBE_DT, mass * float(v[:, 0].sum()) / PROBE_DT, right


def probe(
    theta_rel: float,
    theta_new: list[float],
    dim: int = 2,
    r_over_dx: float = 12.0,
    settle_tc: float = 6.0,
    wetting: str = "contact_angle",
    device: str = "cpu",
) -> dict:
    """Settle at theta_rel, then one rest step per theta_new (and one at theta_rel, the baseline); see the module
    docstring.  Returns the rows and the settled drop's geometry."""
    from dropsph_warp.metrics import spherical_cap_reference

    t0 = time.perf_counter()
    rest = _simulation(theta_rel, theta_rel, dim, r_over_dx, wetting, device)
    rest.advance(settle_tc * vw.TAU_C)
    state = rest.state_dict()
    dx = rest.spec.numerics.particle_spacing
    base = spherical_cap_reference(theta_rel, dim, vw.R0)[0]
    line = 1.0 if dim == 2 else 2.0 * base  # the right half's line projected on the cut plane [m]
    half_line = 1.0 if dim == 2 else math.pi * base  # the right half's line length [m]
    area = dx ** (dim - 1)
    rows = []
    baseline = None
    for theta in [float(theta_rel), *[float(t) for t in theta_new if float(t) != float(theta_rel)]]:
        sim = _simulation(theta, theta_rel, dim, r_over_dx, wetting, device)
        sim.load_state_dict(state)
        force, total, right = rest_impulse(sim)
        fs = sim.free_surface() != 0
        surface_p = float(sim.pressure()[right & fs].sum())
        row = {
            "theta_new": theta,
            "force_right": force,
            "force_total": total,
            "surface_pressure_sum": surface_p,
            "young_force": vw.SIGMA * (math.cos(math.radians(theta)) - math.cos(math.radians(theta_rel))) * line,
            "young_turning_rad": math.radians(theta - theta_rel),
        }
        if baseline is None:
            baseline = row
        row["force_change"] = force - baseline["force_right"]
        row["force_ratio"] = row["force_change"] / row["young_force"] if abs(row["young_force"]) > 1e-12 else None
        row["kink_turning_rad"] = (surface_p - baseline["surface_pressure_sum"]) * area / (vw.SIGMA * half_line)
        row["kink_ratio"] = (
            row["kink_turning_rad"] / row["young_turning_rad"] if abs(row["young_turning_rad"]) > 1e-12 else None
        )
        rows.append(row)
    return {
        "theta_rel": float(theta_rel),
        "dimension": dim,
        "R0_over_dx": r_over_dx,
        "settle_tc": settle_tc,
        "wetting": wetting,
        "particles": rest.fluid_count,
        "base_radius": base,
        "unit": "N/m" if dim == 2 else "N",
        "rows": rows,
        "wall_s": time.perf_counter() - t0,
    }


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result["rows"], key=lambda r: r["theta_new"])
    th = [r["theta_new"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.plot(th, [1e3 * r["young_force"] for r in rows], "k--", label="Young")
    ax1.plot(th, [1e3 * r["force_change"] for r in rows], "o-", label="model")
    ax1.set_xlabel("theta_new [deg]")
    ax1.set_ylabel(f"F - F(rel) [m{result['unit']}]")
    ax1.legend()
    ax2.plot(th, [r["young_turning_rad"] for r in rows], "k--", label="theta_new - theta_rel")
    ax2.plot(th, [r["kink_turning_rad"] for r in rows], "o-", label="kink: sum dp dA / (sigma L)")
    ax2.set_xlabel("theta_new [deg]")
    ax2.set_ylabel("[rad]")
    ax2.legend()
    fig.suptitle(f"{result['dimension']}D R0/dx {result['R0_over_dx']:g}, settled at {result['theta_rel']:g} deg")
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--dim", type=int, default=2, choices=[2, 3])
    ap.add_argument("--r-over-dx", type=float, default=12.0)
    ap.add_argument("--theta-rel", type=float, default=90.0)
    ap.add_argument("--theta-new", type=float, nargs="+", default=[30.0, 60.0, 75.0, 105.0, 120.0, 150.0])
    ap.add_argument("--settle", type=float, default=6.0, help="capillary times at theta_rel before the probe")
    ap.add_argument("--wetting", default="contact_angle", choices=["contact_angle", "contact_force"])
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    args = ap.parse_args(argv)
    for name, value in (("--theta-rel", args.theta_rel), *(("--theta-new", t) for t in args.theta_new)):
        if not 0.0 < value < 180.0:
            ap.error(f"{name}: {value:g} deg is outside (0, 180)")
    device = init_device(args.device)
    result = probe(args.theta_rel, args.theta_new, args.dim, args.r_over_dx, args.settle, args.wetting, device)
    result["device"] = device_name(device)
    scale = 1e3
    table = [
        {
            "theta_new": r["theta_new"],
            f"F_change_m{result['unit']}": scale * r["force_change"],
            f"young_m{result['unit']}": scale * r["young_force"],
            "force_ratio": r["force_ratio"],
            "kink_rad": r["kink_turning_rad"],
            "young_turning_rad": r["young_turning_rad"],
            "kink_ratio": r["kink_ratio"],
            f"F_total_m{result['unit']}": scale * r["force_total"],
        }
        for r in result["rows"]
    ]
    print(markdown_table(table, list(table[0])))
    tag = args.tag or ("cuda" if "cuda" in device else "cpu")
    out = write_results(RESULTS, "contact_line_force", tag, result, plot)
    print(f"wrote {out} ({result['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
