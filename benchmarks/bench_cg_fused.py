"""The GPU's fused CG iteration (kernels/cg_fused.py, six launches) against the plain one (twelve), same card,
same process, same steps: the frontier's impact case at each R/dx, advanced to ``--until`` D0/U in the scene's
form (frame graph) and host-driven.

    python -m benchmarks.bench_cg_fused --device cuda:0 --levels 12 16 24 32 --until 0.5 --tag gpu

For each level and form: the wall time of the frames after the first (the first compiles and captures), steps,
PPE iterations, ms a step, the fused form's saving per PPE iteration, and how far the two runs' positions part
(the two sum the inner products in another order, so they agree to round-off, then drift as any two SPH runs).
Prints a table; writes ``benchmarks/results/cg_fused_<tag>.json`` (after every run) and a PNG of ms a step.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_json
from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
from benchmarks.frontier.sweep import BASE, GRAPH

COLUMNS = [
    "r_over_dx",
    "form",
    "fused",
    "particles",
    "steps",
    "ppe_iterations",
    "wall_s",
    "ms_per_step",
    "speedup",
    "saved_us_per_iteration",
    "max_dx_apart",
]


def run_one(level: float, graph: bool, fused: bool, until: float, device: str) -> tuple[dict, np.ndarray]:
    """The impact at R/dx ``level`` to ``until`` D0/U; the frames after the first timed. Returns (row, positions)."""
    import warp as wp

    from dropsph_warp.pressure_solvers import ConjugateGradientSolver

    sim = impact_simulation(GRAPH if graph else BASE, level, device)
    num = sim.spec.numerics
    sim.solver.pressure_solver = ConjugateGradientSolver(
        device, num.pressure_tolerance, num.pressure_max_iterations, fused=fused
    )
    t_unit = IMPACT_D0 / impact_parameters()["U"]
    frame = 0.05 * t_unit
    sim.advance(frame)  # compile, capture
    wp.synchronize_device(device)
    steps0, it0 = sim.steps, sim.ppe_iterations_total
    t0 = time.perf_counter()
    while sim.time < until * t_unit - 1e-12:
        sim.advance(frame)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    steps = sim.steps - steps0
    row = {
        "r_over_dx": level,
        "form": "graph" if graph else "host-driven",
        "fused": fused,
        "particles": sim.fluid_count,
        "steps": steps,
        "ppe_iterations": sim.ppe_iterations_total - it0,
        "wall_s": wall,
        "ms_per_step": 1e3 * wall / max(steps, 1),
    }
    return row, sim.positions()


def bench(levels: list[float], until: float, device: str, forms: list[str], out_json=None) -> dict:
    """Every level and form, plain then fused; the pair's speed-up and its saving per PPE iteration."""
    import warp as wp

    result = {
        "what": "fused CG (6 launches an iteration) against the plain CG (12), frontier impact (bench_cg_fused.py)",
        "device": device,
        "card": device_name(device),
        "warp": wp.__version__,
        "until_D0_U": until,
        "rows": [],
    }
    for level in levels:
        dx = 0.5 * IMPACT_D0 / level
        for form in forms:
            plain, x_plain = run_one(level, form == "graph", False, until, device)
            fused, x_fused = run_one(level, form == "graph", True, until, device)
            fused["speedup"] = plain["wall_s"] / fused["wall_s"]
            # per PPE iteration, from the plain run's iteration count (the two counts agree within a few)
            saved = plain["wall_s"] - fused["wall_s"]
            fused["saved_us_per_iteration"] = 1e6 * saved / max(plain["ppe_iterations"], 1)
            same = x_plain.shape == x_fused.shape
            fused["max_dx_apart"] = float(np.abs(x_plain - x_fused).max() / dx) if same else float("nan")
            result["rows"] += [plain, fused]
            print(markdown_table([plain, fused], COLUMNS).split("\n", 2)[2], flush=True)
            if out_json is not None:
                write_json(out_json, result)
    return result


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for form, marker in (("graph", "o"), ("host-driven", "s")):
        for fused, style in ((False, "--"), (True, "-")):
            rows = [r for r in result["rows"] if r["form"] == form and r["fused"] == fused]
            if rows:
                ax.plot(
                    [r["r_over_dx"] for r in rows],
                    [r["ms_per_step"] for r in rows],
                    style,
                    marker=marker,
                    label=f"{form}, {'fused' if fused else 'plain'} CG",
                )
    ax.set_xlabel("R/dx")
    ax.set_ylabel("ms a step")
    ax.set_yscale("log")
    ax.set_title(f"impact step, CG 1e-4, {result['card']}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--levels", type=float, nargs="+", default=[12.0, 16.0, 24.0, 32.0])
    ap.add_argument("--until", type=float, default=0.5, help="end of each run in D0/U (default 0.5)")
    ap.add_argument("--forms", nargs="+", choices=["graph", "host-driven"], default=["graph", "host-driven"])
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    if args.until <= 0.05:
        ap.error(f"--until {args.until}: must be more than one frame (0.05 D0/U)")
    if any(level <= 0 for level in args.levels):
        ap.error(f"--levels {args.levels}: R/dx must be positive")
    device = init_device(args.device)
    tag = args.tag or device.replace(":", "")
    out = RESULTS / f"cg_fused_{tag}.json"
    print("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS), flush=True)
    result = bench(args.levels, args.until, device, args.forms, out)
    plot(result, out.with_suffix(".png"))
    print(f"wrote {out} and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
