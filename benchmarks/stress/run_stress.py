"""Stability stress grid: run every case of :mod:`benchmarks.stress.cases`, print a table, write JSON and a plot.

    python -m benchmarks.stress.run_stress [--device cpu|cuda] [--dims 2 3] [--steps 400] [--full]
                                           [--time-budget S] [--long-budget S] [--tag NAME]

Writes benchmarks/results/stress_<tag>.json and stress_<tag>.png (energy E(t)/E(step 1) per case and group).
``--full`` adds the 20 000-step runs (2D). The CPU table of the README (the whole grid, 409 s on a 2-core Xeon):
``python -m benchmarks.stress.run_stress --device cpu --dims 2 3 --steps 400 --steps-3d 200 --full --tag cpu-full``.
The full grid on a GPU runs the two 20k-step cases in processes of their own beside the grid (the GPU is
launch-bound at this size, so they share it) and merges the three:

    S="python -m benchmarks.stress.run_stress --device cuda"
    $S --full --only-long --select "We = 10" --long-budget 130 --tag h100-long1 &
    $S --full --only-long --select resting --long-budget 130 --tag h100-long2 &
    $S --dims 2 3 --steps 400 --steps-3d 200 --samples 25 --time-budget 130 --tag h100-grid; wait
    $S --merge h100-grid h100-long1 h100-long2 --tag h100
"""

from __future__ import annotations

import argparse
import io
import math
import time
from dataclasses import asdict, replace

import warp as wp

from benchmarks.common import RESULTS, device_name, markdown_table, write_json
from benchmarks.stress.cases import grid, run_case, warm_up

COLUMNS = [
    "group",
    "case",
    "dim",
    "outcome",
    "steps",
    "t [ms]",
    "particles",
    "NaN",
    "volume drift",
    "left domain",
    "bulk density error",
    "E growth",
    "PPE converged",
    "PPE it mean/max",
    "retries ppe/nan/jump",
    "reason",
]


def row(r) -> dict:
    ret = r.retries or {}
    return {
        "group": r.group,
        "case": r.name,
        "dim": f"{r.dimension}D",
        "outcome": r.outcome,
        "steps": r.steps,
        "t [ms]": r.simulated_time * 1e3,
        "particles": f"{r.particles}" + (f" (-{r.overlap_removed} overlap)" if r.overlap_removed else ""),
        "NaN": r.nan,
        "volume drift": f"{r.volume_drift:.2%}",
        "left domain": f"{r.left_domain:.1%}",
        "bulk density error": "n/a" if r.density_error is None else f"{r.density_error:.2%}",
        "E growth": "none" if r.energy_growth <= 0 else f"{r.energy_growth:+.2%}",
        "PPE converged": f"{r.ppe_converged:.0%}",
        "PPE it mean/max": f"{r.ppe_iterations_mean:.1f}/{r.ppe_iterations_max}",
        "retries ppe/nan/jump": "/".join(
            str(ret.get(k, 0)) for k in ("ppe_not_converged", "non_finite", "velocity_jump")
        )
        if ret
        else "off",
        "reason": _short(r.reason),
    }


def _short(reason: str, limit: int = 110) -> str:
    reason = reason.replace("|", "/")
    return reason if len(reason) <= limit else reason[: limit - 3] + "..."


def plot(results, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dropsph_warp.io.atomic import atomic_open

    groups = sorted({(r.dimension, r.group) for r in results}, key=lambda g: (g[0], g[1]))
    cols = 3
    rows_n = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(5 * cols, 3.2 * rows_n), squeeze=False)
    for ax, (dim, group) in zip(axes.flat, groups, strict=False):
        for r in results:
            if r.dimension == dim and r.group == group:
                s = r.series
                k = 1 if len(s["energy"]) > 1 else 0  # from step 1 on (surface energy needs the flags)
                e0 = s["energy"][k] or 1.0
                style = "-" if r.outcome == "finished" else ":"
                energy = [e / e0 for e in s["energy"][k:]]
                ax.plot(s["step"][k:], energy, style, label=f"{r.name} ({r.outcome})")
        ax.set_title(f"{group} ({dim}D)")
        ax.set_xlabel("step")
        ax.set_ylabel("E / E(step 1)")
        ax.set_ylim(0.0, 1.3)
        ax.axhline(1.0, color="k", lw=0.5)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(groups) :]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    with atomic_open(path, "wb", suffix=".png") as fh:
        fh.write(buf.getvalue())


def merge(tags: list[str], tag: str) -> int:
    """One table, JSON and plot from the results of several runs (e.g. the grid and the long runs run side by
    side on one GPU)."""
    import json

    from benchmarks.stress.cases import CaseResult

    parts = [json.loads((RESULTS / f"stress_{t}.json").read_text()) for t in tags]
    results = [CaseResult(**c) for part in parts for c in part["cases"]]
    data = {
        "device": parts[0]["device"],
        "card": parts[0]["card"],
        "wall_time": max(p["wall_time"] for p in parts),
        "merged": tags,
        "cases": [asdict(r) for r in results],
    }
    json_path = write_json(RESULTS / f"stress_{tag}.json", data)
    png_path = RESULTS / f"stress_{tag}.png"
    plot(results, png_path)
    print(f"stress grid on {data['card']} ({data['device']}), merged from {', '.join(tags)}\n")
    print(markdown_table([row(r) for r in results], COLUMNS))
    print(f"\nwrote {json_path} and {png_path}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dims", type=int, nargs="+", default=[2], choices=[2, 3])
    ap.add_argument("--steps", type=int, default=400, help="steps per 2D case (the long runs have their own)")
    ap.add_argument("--steps-3d", type=int, default=200, help="steps per 3D case")
    ap.add_argument("--full", action="store_true", help="add the 20k-step runs (2D)")
    ap.add_argument("--quick", action="store_true", help="only the quick CI subset")
    ap.add_argument("--samples", type=int, default=50, help="state samples (energy, volume, NaN) per case")
    ap.add_argument("--time-budget", type=float, default=math.inf, help="wall seconds for all normal cases")
    ap.add_argument("--long-budget", type=float, default=math.inf, help="wall seconds per 20k-step case")
    ap.add_argument("--long-steps", type=int, default=None, help="steps of the long runs (default 20 000)")
    ap.add_argument("--only-long", action="store_true", help="only the 20k-step runs (with --full)")
    ap.add_argument("--select", default=None, metavar="TEXT", help="only the cases whose name contains TEXT")
    ap.add_argument("--merge", nargs="+", metavar="TAG", help="combine earlier results (stress_<TAG>.json) into --tag")
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    if args.merge:
        return merge(args.merge, args.tag or "merged")
    wp.config.quiet = True
    wp.config.log_level = 30  # no per-module load lines
    wp.init()
    device = str(wp.get_device(args.device))
    tag = args.tag or ("cpu" if device == "cpu" else "cuda")
    t_start = time.perf_counter()
    plan = []
    for dim in args.dims:
        cases = [c for c in grid(dim, full=args.full and dim == 2) if c.quick or not args.quick]
        plan += [(c, dim) for c in cases]
    for dim in args.dims:
        warm_up(dim, device)
    print(f"[{time.perf_counter() - t_start:6.1f} s] kernels compiled / loaded", flush=True)
    t_start_cases = time.perf_counter()
    if args.only_long:
        plan = [p for p in plan if p[0].steps is not None]
    if args.select:
        plan = [p for p in plan if args.select in p[0].name]
    normal = [p for p in plan if p[0].steps is None]
    long_cases = [p for p in plan if p[0].steps is not None]
    results = []
    left = args.time_budget
    for i, (case, dim) in enumerate(normal):
        budget = left / (len(normal) - i)
        t0 = time.perf_counter()
        steps = args.steps if dim == 2 else args.steps_3d
        results.append(run_case(case, dim, device, steps=steps, samples=args.samples, budget=budget))
        left -= time.perf_counter() - t0
        r = results[-1]
        print(f"[{time.perf_counter() - t_start:6.1f} s] {dim}D {case.name}: {r.outcome} ({r.steps} steps)", flush=True)
    for case, dim in long_cases:
        if args.long_steps is not None:
            case = replace(case, steps=args.long_steps)
        results.append(run_case(case, dim, device, samples=args.samples, budget=args.long_budget))
        r = results[-1]
        print(f"[{time.perf_counter() - t_start:6.1f} s] {dim}D {case.name}: {r.outcome} ({r.steps} steps)", flush=True)
    card = device_name(device)
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = {
        "device": device,
        "card": card,
        "wall_time": time.perf_counter() - t_start,
        "wall_time_cases": time.perf_counter() - t_start_cases,
        "args": vars(args),
        "cases": [asdict(r) for r in results],
    }
    json_path = write_json(RESULTS / f"stress_{tag}.json", data)
    table = markdown_table([row(r) for r in results], COLUMNS)
    print(f"\nstress grid on {card} ({device}), {time.perf_counter() - t_start:.0f} s\n")
    print(table)
    png_path = RESULTS / f"stress_{tag}.png"
    plot(results, png_path)
    print(f"\nwrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
