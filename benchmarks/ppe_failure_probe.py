"""The first unconverged PPE of a traced impact run, taken apart: which rows fail and why.

Session 23's H100 trace of the frontier impact at R/dx 32 (``impact_dt_trace_gpu-s23t-r32``) showed the collapse
of session 21: from 1.15 to 1.2 D0/U the step guard rejects ~150 steps a frame for an unconverged PPE, the dt
falls from 5.2 us to 0.45 us and stays there, while the mean CG iterations stay ~30 (so the failing solves stop
early). (What it found: a stall at the 500-iteration cap with residual 1.6e-4 and no singular block; the cause was the
GPU dot product's stale tile sums after particles left, fixed in dropsph_warp/reductions.py.) This script resumes a
checkpoint of ``impact_dt_trace.py`` (or ``--live-until``: runs the trace's frames in-process),
steps it on the host one step at a time (``--max-steps``), and at the first step whose first attempt did not
converge it

- writes the state before that step (``--out-checkpoint``, loadable by this script and ``impact_dt_trace
  --resume``), so the failing step can be replayed on any device;
- repeats the step's first attempt once unguarded and reports its CG outcome (iterations, relative residual,
  breakdown or cap), the rows with the largest final residual (position, surface flag, fluid and wall
  neighbours, diagonal, right-hand side, density, speed) and the PPE's islands
  (:func:`dropsph_warp.ppe_islands.find_ppe_islands`: interior sets no surface value reaches, a singular block).

    python -m benchmarks.ppe_failure_probe --checkpoint r32.npz --r-over-dx 32 --device cuda:0 --tag gpu-r32

Writes ``benchmarks/results/ppe_failure_probe_<tag>.json``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, write_json
from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
from benchmarks.frontier.sweep import GRAPH
from benchmarks.impact_dt_trace import CONFIGS, advance_frames, run_header
from benchmarks.resume_divergence import compare_one_step
from dropsph_warp.errors import InputError

TOP_ROWS = 12  # rows reported by final residual


def _rejections(sim) -> int:
    g = sim.guard
    return 0 if g is None else g.counters.retries + sum(g.counters.accepted_failing.values())


def row_report(sim, rows: np.ndarray, residual: np.ndarray, islands, dx: float) -> list[dict]:
    """What each of ``rows`` (fluid indices) looks like in the PPE the solver just built."""
    from scipy.spatial import cKDTree

    n = sim.fluid_count
    x_all = sim._state.particle_x.numpy()
    xf, xw = x_all[:n], x_all[n:]
    h = sim.model.params.support
    fs = sim._next.particle_free_surface.numpy()[:n]
    rhs = sim.solver.rhs.numpy()[:n]
    diag = sim.solver.diag.numpy()[:n]
    rho = sim._next.particle_density.numpy()[:n]
    v = sim._state.particle_v.numpy()[:n]
    fluid_tree, wall_tree = cKDTree(xf), (cKDTree(xw) if len(xw) else None)
    out = []
    for i in rows:
        fluid_nb = [j for j in fluid_tree.query_ball_point(xf[i], h) if j != i]
        out.append(
            {
                "row": int(i),
                "id": int(sim.model.particle_ids[i]),
                "height_over_dx": float(xf[i, 1] / dx),
                "radius_over_dx": float(math.hypot(xf[i, 0], xf[i, 2]) / dx),
                "free_surface": bool(fs[i]),
                "fluid_neighbours": len(fluid_nb),
                "surface_fluid_neighbours": int(sum(bool(fs[j]) for j in fluid_nb)),
                "wall_neighbours": 0 if wall_tree is None else len(wall_tree.query_ball_point(xf[i], h)),
                "nearest_fluid_over_dx": float(
                    min((np.linalg.norm(xf[j] - xf[i]) for j in fluid_nb), default=math.inf) / dx
                ),
                "diag": float(diag[i]),
                "rhs": float(rhs[i]),
                "residual": float(residual[i]),
                "density_over_rho0": float(rho[i] / sim.spec.physics.density),
                "speed": float(np.linalg.norm(v[i])),
                "island_size": int(np.count_nonzero(islands.labels == islands.labels[i])) if islands.mask[i] else 0,
            }
        )
    return out


def probe(
    checkpoint,
    level: float,
    config_name: str,
    device: str,
    max_steps: int,
    out_checkpoint,
    live_until: float | None = None,
) -> dict:

    from dropsph_warp.checkpoint import load_checkpoint, save_checkpoint
    from dropsph_warp.ppe_islands import find_ppe_islands

    config = CONFIGS[config_name]
    prm = impact_parameters()
    dx = 0.5 * IMPACT_D0 / level
    t_unit = IMPACT_D0 / prm["U"]
    sim = impact_simulation(config, level, device)
    if live_until is None:
        sim.load_state_dict(load_checkpoint(checkpoint, sim.spec))
    else:  # the trace's own frames (graph form on a GPU), in this process: no checkpoint round trip
        advance_frames(sim, live_until, t_unit)
    what = "the first unconverged PPE after a checkpoint of the frontier impact (benchmarks/ppe_failure_probe.py)"
    result = {
        **run_header(what, config, level, device),
        "start_t_over_D0_U": sim.time / t_unit,
        "steps": [],
    }
    if live_until is not None:
        # does a run resumed from this state take the same next step? (the resumed traces did not collapse)
        result["resume_vs_live_one_step"] = compare_one_step(sim, impact_simulation(config, level, device))
        result["start_t_over_D0_U"] = sim.time / t_unit
    t_wall = time.perf_counter()
    failing = None
    for _ in range(max_steps):
        before = sim.state_dict()
        rejected = _rejections(sim)
        info = sim.step()
        result["steps"].append(
            {
                "t_over_D0_U": sim.time / t_unit,
                "dt_us": 1e6 * info.dt,
                "ppe_iterations": info.ppe_iterations,
                "guard_rejections": _rejections(sim) - rejected,
            }
        )
        if _rejections(sim) > rejected:
            failing = before
            break
    result["wall_s"] = time.perf_counter() - t_wall
    if failing is None:
        result["failure"] = None
        return result
    sim.load_state_dict(failing)
    if out_checkpoint is not None:
        save_checkpoint(sim, out_checkpoint)
    scale = sim.guard.scale if sim.guard is not None else 1.0
    info = sim.solver.step(sim._state, sim._next, None, math.inf, scale)  # the first attempt, unguarded
    n = sim.fluid_count
    ws = getattr(sim.solver.pressure_solver, "ws", None)
    residual = ws.r.numpy()[:n] if ws is not None and hasattr(ws, "r") else np.full(n, np.nan)
    fs = sim._next.particle_free_surface.numpy()[:n]
    islands = find_ppe_islands(sim._state.particle_x.numpy()[:n], fs, sim.model.params.support)
    order = np.argsort(-np.nan_to_num(np.abs(residual), nan=np.inf))[:TOP_ROWS]
    island_rows = np.nonzero(islands.mask)[0]
    max_it = getattr(sim.solver.pressure_solver, "max_iterations", sim.spec.numerics.pressure_max_iterations)
    result["failure"] = {
        "t_over_D0_U": sim.time / t_unit,
        "dt_us": 1e6 * info.dt,
        "guard_scale": scale,
        "ppe_iterations": info.ppe_iterations,
        "ppe_residual": info.ppe_residual,
        "ppe_converged": info.ppe_converged,
        "stop": "converged" if info.ppe_converged else ("cap" if info.ppe_iterations >= max_it else "breakdown"),
        "interior_rows": islands.interior,
        "interior_components": islands.components,
        "islands": islands.count,
        "island_sizes": sorted(islands.sizes.tolist(), reverse=True)[:50],
        "zero_rows": len(islands.isolated),
        "residual_norm_on_islands": float(np.linalg.norm(np.nan_to_num(residual[island_rows]))),
        "residual_norm": float(np.linalg.norm(np.nan_to_num(residual))),
        "top_residual_rows": row_report(sim, order, residual, islands, dx),
        "island_rows": row_report(sim, island_rows[:TOP_ROWS], residual, islands, dx),
    }
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    start = ap.add_mutually_exclusive_group(required=True)
    start.add_argument("--checkpoint", type=Path, help="start from an impact_dt_trace.py checkpoint (.npz)")
    start.add_argument("--live-until", type=float, help="start from the trace's frames run here to this D0/U")
    ap.add_argument("--r-over-dx", type=float, required=True)
    ap.add_argument("--config", default=GRAPH.name, choices=sorted(CONFIGS))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--out-checkpoint", type=Path, default=None, help="write the state before the failing step")
    ap.add_argument("--tag", default="latest")
    args = ap.parse_args(argv)
    if args.r_over_dx <= 0 or args.max_steps < 1:
        ap.error(f"--r-over-dx must be > 0 and --max-steps >= 1 (got {args.r_over_dx}, {args.max_steps})")
    try:
        result = probe(
            args.checkpoint,
            args.r_over_dx,
            args.config,
            args.device,
            args.max_steps,
            args.out_checkpoint,
            live_until=args.live_until,
        )
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = RESULTS / f"ppe_failure_probe_{args.tag}.json"
    write_json(out, result)
    if "resume_vs_live_one_step" in result:
        print("one host step, resumed against live:", result["resume_vs_live_one_step"])
    f = result["failure"]
    if f is None:
        print(f"no unconverged PPE in {len(result['steps'])} steps from {result['start_t_over_D0_U']:.4g} D0/U")
    else:
        print(
            f"first unconverged PPE at {f['t_over_D0_U']:.4g} D0/U (step {len(result['steps'])} after the checkpoint):"
            f" {f['stop']} after {f['ppe_iterations']} iterations, residual {f['ppe_residual']:.3g};"
            f" {f['islands']} island(s) of sizes {f['island_sizes'][:10]}, {f['zero_rows']} zero row(s);"
            f" residual on islands {f['residual_norm_on_islands']:.3g} of {f['residual_norm']:.3g}"
        )
        for r in f["top_residual_rows"][:6]:
            print("  ", r)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
