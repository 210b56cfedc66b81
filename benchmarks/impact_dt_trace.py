"""What holds the time step of the frontier's impact, frame by frame, to a fixed end time.

Session 21's ISPH impact at R/dx 32 (H200) took 12 244 steps, a mean dt of 0.75 us against 8.8 us at R/dx 24, and
the frontier's run stops 0.5 D0/U after the spread's maximum, which at R/dx 24 came early (0.5 D0/U): the coarser
runs never simulated the late spreading where the finer one collapsed. This script runs the frontier's impact case
(``benchmarks.frontier.cases.impact_simulation``: We 50, Re 200, 90 deg, h/dx 3, CFL 0.25) in the scene's form
(``isph-cg-1e-4-graph``, or ``--config``) at one R/dx to ``--until`` D0/U and writes, every 0.05 D0/U: steps, the
frame-mean dt against its limits (CFL of the frame's fastest particle, acoustic for WCSPH; the last step's
acceleration limit; the fixed viscous / capillary limit), the step guard's dt scale and retries by reason, the
PPE iterations, where the fastest particle is, and how many pieces the liquid is in.

    python -m benchmarks.impact_dt_trace --r-over-dx 24 --until 2.2 --device cpu --tag cpu-r24

Prints a table; writes ``benchmarks/results/impact_dt_trace_<tag>.json`` (each frame's row as it ends, so a run
cut off by ``--budget`` keeps what it traced) and a PNG of dt and its limits against time. ``--checkpoint PATH``
saves the state after every frame and ``--resume`` goes on from it (the CPU's R/dx 32 trace, ~4 s a step, can be
continued by a later session: the CPU resumes bit for bit).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, write_json
from benchmarks.frontier.cases import IMPACT_D0, dt_limits, impact_parameters, impact_simulation
from benchmarks.frontier.sweep import BASE as ISPH_BASE
from benchmarks.frontier.sweep import GRAPH, VARIANTS, WCSPH, WCSPH_GRAPH
from dropsph_warp.errors import InputError

CONFIGS = {c.name: c for c in (ISPH_BASE, GRAPH, WCSPH, WCSPH_GRAPH, *VARIANTS)}
COLUMNS = [
    "t_over_D0_U",
    "steps",
    "mean_dt_us",
    "cfl_limit_us",
    "acceleration_limit_us",
    "fixed_limit_us",
    "guard_scale",
    "retries_ppe_nan_jump",
    "ppe_iterations_mean",
    "max_speed_over_U",
    "fastest_height_over_dx",
    "fastest_radius_over_dx",
    "fastest_free_surface",
    "pieces",
    "particles",
]


FRAME_D0_U = 0.05  # frame length in D0/U


def run_header(what: str, config, level: float, device: str) -> dict:
    """The fields every impact study's JSON starts with: what, the configuration, R/dx, device, card, Warp."""
    import warp as wp

    return {
        "what": what,
        "config": config.to_dict(),
        "r_over_dx": level,
        "device": device,
        "card": device_name(device),
        "warp": wp.__version__,
    }


def advance_frames(sim, until: float, t_unit: float) -> None:
    """The trace's frames of ``FRAME_D0_U`` to ``until`` D0/U (``t_unit`` = D0/U [s]), in this process."""
    while sim.time < until * t_unit - 1e-12:
        sim.advance(FRAME_D0_U * t_unit)


def trace(
    config_name: str,
    level: float,
    until: float,
    device: str,
    budget: float,
    out_json=None,
    checkpoint=None,
    resume: bool = False,
) -> dict:
    """Frames of 0.05 D0/U to ``until`` D0/U (or ``budget`` seconds of wall time) of the impact at R/dx ``level``.

    ``checkpoint``: an .npz written after every frame (the simulation's state and the frames traced), from which
    ``resume`` continues (a CPU trace of R/dx 32 takes hours: it can go on in a later session)."""
    import warp as wp

    from dropsph_warp.checkpoint import load_checkpoint, save_checkpoint
    from dropsph_warp.metrics import connected_components

    config = CONFIGS[config_name]
    prm = impact_parameters()
    dx = 0.5 * IMPACT_D0 / level
    t_unit = IMPACT_D0 / prm["U"]
    sim = impact_simulation(config, level, device)
    what = "the frontier impact's time step and its limits, frame by frame (benchmarks/impact_dt_trace.py)"
    result = {
        **run_header(what, config, level, device),
        "until_D0_U": until,
        "U": prm["U"],
        "D0": IMPACT_D0,
        "frames": [],
    }
    if resume:
        saved = load_checkpoint(checkpoint, sim.spec)
        sim.load_state_dict(saved)
        result["frames"] = list(saved["metrics_frames"])
    t_wall = time.perf_counter()
    retries_before = {"ppe_not_converged": 0, "non_finite": 0, "velocity_jump": 0}
    if sim.guard is not None:
        retries_before = dict(sim.guard.counters.rejected)
    iterations_before = sim.ppe_iterations_total
    while sim.time < until * t_unit - 1e-12 and time.perf_counter() - t_wall < budget:
        t0, steps0 = sim.time, sim.steps
        sim.advance(FRAME_D0_U * t_unit)
        wp.synchronize_device(device)
        steps = sim.steps - steps0
        speed_frame = sim.last_step.max_speed if sim.last_step is not None else 0.0
        limits = {k: None if v is None else 1e6 * v for k, v in dt_limits(sim, dx, speed_frame).items()}
        x = sim.positions()
        speeds = np.linalg.norm(sim.velocities(), axis=1)
        k = int(np.argmax(speeds)) if len(speeds) else 0
        _, sizes = connected_components(x, 1.5 * dx)
        rejected = sim.guard.counters.rejected if sim.guard is not None else retries_before
        new = {r: rejected[r] - retries_before[r] for r in rejected}
        retries_before = dict(rejected)
        row = {
            "t_over_D0_U": sim.time / t_unit,
            "steps": steps,
            "mean_dt_us": 1e6 * (sim.time - t0) / max(steps, 1),
            "cfl_limit_us": limits["cfl"],
            "acceleration_limit_us": limits["acceleration"],
            "fixed_limit_us": limits["fixed"],
            "guard_scale": sim.guard.scale if sim.guard is not None else 1.0,
            "retries_ppe_nan_jump": f"{new['ppe_not_converged']}/{new['non_finite']}/{new['velocity_jump']}",
            "ppe_iterations_mean": (sim.ppe_iterations_total - iterations_before) / max(steps, 1),
            "max_speed_over_U": speed_frame / prm["U"],
            "fastest_height_over_dx": float(x[k, 1] / dx) if len(x) else None,
            "fastest_radius_over_dx": float(math.hypot(x[k, 0], x[k, 2]) / dx) if len(x) else None,
            "fastest_free_surface": bool(sim.free_surface()[k]) if len(x) else None,
            "pieces": len(sizes),
            "particles": sim.fluid_count,
        }
        iterations_before = sim.ppe_iterations_total
        result["frames"].append(row)
        print(" | ".join(_fmt(row[c]) for c in COLUMNS), flush=True)
        if out_json is not None:
            write_json(out_json, result)  # as it goes: a budget cut keeps the frames traced
        if checkpoint is not None:
            save_checkpoint(sim, checkpoint, metrics_frames=result["frames"])
    result["wall_s"] = time.perf_counter() - t_wall
    result["steps"] = sim.steps
    return result


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = result["frames"]
    t = [r["t_over_D0_U"] for r in f]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label in (
        ("mean_dt_us", "frame-mean dt"),
        ("cfl_limit_us", "CFL limit (frame's fastest particle)"),
        ("acceleration_limit_us", "acceleration limit (last step)"),
        ("fixed_limit_us", "fixed limit (viscous, capillary)"),
    ):
        ax.plot(
            t,
            [np.nan if r[key] is None else r[key] for r in f],
            label=label,
            marker="." if key == "mean_dt_us" else None,
        )
    ax.set_yscale("log")
    ax.set_xlabel("t / (D0 / U)")
    ax.set_ylabel("dt [µs]")
    cfg = result["config"]["config"]
    ax.set_title(f"impact We 50 Re 200, R/dx {result['r_over_dx']:g}, {cfg}\n{result['card']}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--r-over-dx", type=float, default=24.0)
    ap.add_argument("--until", type=float, default=2.2, help="end time in D0/U (the R/dx 32 run reached 2.15)")
    ap.add_argument("--config", default=GRAPH.name, choices=sorted(CONFIGS))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--budget", type=float, default=math.inf, help="wall seconds after which no frame starts")
    ap.add_argument("--tag", default="latest")
    ap.add_argument("--checkpoint", type=Path, default=None, help="write the state here after every frame (.npz)")
    ap.add_argument("--resume", action="store_true", help="continue from --checkpoint (the same case and R/dx)")
    args = ap.parse_args(argv)
    if args.r_over_dx <= 0 or args.until <= 0:
        ap.error(f"--r-over-dx and --until must be > 0 (got {args.r_over_dx}, {args.until})")
    if args.resume and args.checkpoint is None:
        ap.error("--resume needs --checkpoint PATH (the file a traced run wrote)")
    out = RESULTS / f"impact_dt_trace_{args.tag}.json"
    print(" | ".join(COLUMNS))
    try:
        result = trace(
            args.config,
            args.r_over_dx,
            args.until,
            args.device,
            args.budget,
            out_json=out,
            checkpoint=args.checkpoint,
            resume=args.resume,
        )
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_json(out, result)
    plot(result, out.with_suffix(".png"))
    print(markdown_table(result["frames"], COLUMNS))
    print(f"{result['steps']} steps in {result['wall_s']:.1f} s; wrote {out} and .png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
