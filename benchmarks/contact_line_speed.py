"""Contact-line speed of a sessile drop against the Cox-Voinov law at the same apparent angle (2D or 3D, no gravity).

    python -m benchmarks.contact_line_speed [--theta-eq 90] [--theta0 60] [--duration 4] [--dim 2] [--r-over-dx 12]
        [--set KEY=VALUE ...] [--tag TAG]

The drop of ``benchmarks/validate_wetting.py`` (R0 = 2 mm, sigma = 0.07 N/m, mu = 0.05 Pa s) relaxes from a theta0
cap (or box) on a theta_eq plate.  At 16 samples per capillary time tau_c it records the height/base angle and base
radius a of the largest component (``metrics.contact_angle_cap``), the line speed U = da/dt, the speed Cox-Voinov
allows at that angle, U_CV = sigma (theta^3 - theta_eq^3) / (9 mu ln(a / lambda)) with the slip length lambda = dx / 2,
and the height of the wall row (the lowest fluid particle, dx / 2 at the start).  A line that recedes while theta >
theta_eq, or sits still where U_CV is large, is driven by something other than the contact angle (session 18 found a
wall row lifted off the plate this way, README "Wetting").  Prints a table; writes
benchmarks/results/contact_line_speed_<tag>.json and a PNG (U and U_CV against time, theta against time).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from benchmarks import validate_wetting as vw
from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_results

SAMPLES_PER_TAU = 16


def cox_voinov_speed(theta_deg: float, theta_eq_deg: float, base: float, slip: float) -> float:
    """Line speed [m/s] the Cox-Voinov law allows at apparent angle theta [deg] (positive: advancing), for this
    benchmark's sigma and mu (:func:`dropsph_warp.metrics.cox_voinov_speed`)."""
    from dropsph_warp.metrics import cox_voinov_speed as speed

    return speed(math.radians(theta_deg), math.radians(theta_eq_deg), base, vw.SIGMA, vw.VISCOSITY, slip)


def line_history(theta_eq, theta0, dimension, r_over_dx, duration_tc, device, extra=()) -> list[dict]:
    """One relaxation sampled SAMPLES_PER_TAU times per tau_c: angle, base, line speed, its Cox-Voinov speed."""
    from dropsph_warp import Simulation
    from dropsph_warp.metrics import connected_components, contact_angle_cap

    if theta0 < vw.BOX_BELOW:
        theta0 = vw.box_start_angle(theta0, dimension, vw.R0 / r_over_dx)
    sim = Simulation(vw.sessile_spec(theta_eq, theta0, dimension, r_over_dx, "contact_angle", extra), device)
    dx = sim.spec.numerics.particle_spacing
    n = max(2, int(round(duration_tc * SAMPLES_PER_TAU)))
    rows = []
    for k in range(n):
        sim.advance(duration_tc * vw.TAU_C / n)
        x = sim.positions()
        labels, sizes = connected_components(x, 1.5 * dx)
        mine = labels == int(np.argmax(sizes))
        cap = contact_angle_cap(x[mine], (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), dx, dimension)
        rows.append(  # the plate's normal is +y in both scenes
            {
                "t_over_tau": (k + 1) * duration_tc / n,
                "theta_cap": cap.theta_deg if cap is not None else float("nan"),
                "base_over_dx": cap.base_radius / dx if cap is not None else float("nan"),
                "wall_row_over_dx": float(x[mine][:, 1].min() / dx),
                "lost_particles": sim.removed_count,
            }
        )
    t = np.array([r["t_over_tau"] for r in rows]) * vw.TAU_C
    base = np.array([r["base_over_dx"] for r in rows]) * dx
    speed = np.gradient(base, t)
    for r, u, a in zip(rows, speed, base, strict=True):
        r["line_speed"] = float(u)
        ok = math.isfinite(r["theta_cap"]) and math.isfinite(a)
        r["cox_voinov_speed"] = cox_voinov_speed(r["theta_cap"], theta_eq, a, 0.5 * dx) if ok else float("nan")
    return rows


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    t = [r["t_over_tau"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(t, [r["line_speed"] for r in rows], label="line speed da/dt")
    ax1.plot(t, [r["cox_voinov_speed"] for r in rows], "--", label="Cox-Voinov at the same angle")
    ax1.axhline(0.0, color="k", lw=0.6)
    ax1.set_xlabel("t / tau_c")
    ax1.set_ylabel("U [m/s] (> 0 advancing)")
    ax1.legend(fontsize=7)
    ax2.plot(t, [r["theta_cap"] for r in rows])
    ax2.axhline(result["theta_eq"], color="k", ls="--", lw=0.8)
    ax2.set_xlabel("t / tau_c")
    ax2.set_ylabel("theta, height/base [deg]")
    fig.suptitle(f"theta_eq {result['theta_eq']:g} from {result['theta_start']:g}, {result['dimension']}D", fontsize=9)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--theta-eq", type=float, default=90.0)
    ap.add_argument("--theta0", type=float, default=60.0)
    ap.add_argument("--duration", type=float, default=4.0, help="capillary times tau_c")
    ap.add_argument("--dim", type=int, default=2, choices=[2, 3])
    ap.add_argument("--r-over-dx", type=float, default=12.0)
    ap.add_argument("--set", dest="extra", action="append", default=[], help="extra scene override KEY=VALUE")
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    args = ap.parse_args(argv)
    if args.duration <= 0.0:
        ap.error(f"--duration: {args.duration:g} must be a positive number of capillary times")
    device = init_device(args.device)
    rows = line_history(args.theta_eq, args.theta0, args.dim, args.r_over_dx, args.duration, device, args.extra)
    cols = ["t_over_tau", "theta_cap", "base_over_dx", "line_speed", "cox_voinov_speed", "wall_row_over_dx"]
    print(markdown_table(rows, cols))
    result = {
        "device": device_name(device),
        "theta_eq": args.theta_eq,
        "theta_start": args.theta0,
        "dimension": args.dim,
        "R0_over_dx": args.r_over_dx,
        "overrides": args.extra,
        "rows": rows,
    }
    import warp as wp

    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    print(f"wrote {write_results(RESULTS, 'contact_line_speed', tag, result, plot)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
