"""Each kernel of the frame loop's step timed on its own as a CUDA graph replays it (session 26).

    python -m benchmarks.bench_kernel_replay --device cuda:0 --sizes 1e4 1e6 --tag gpu

Why: eager profiling (``dropsph plan --profile``, the speed benchmark's breakdowns) times each launch between two
events around the host's launch, so every small kernel also carries the host's launch cost (~5-10 us): at 1e4
particles those breakdowns add up to more than the frame loop's whole step.  Here the speed benchmark's impact scene
(bench_gpu_speed.impact_scene: ISPH, Laplace-pressure surface tension, contact force, 20 fixed Jacobi sweeps) at N
fluid particles runs two host steps, then a frame through ``Solver.run_frame`` (the production path: the frame loop in
one graph, the kernels-only CellGrid, the automatic kernel form); every ``wp.launch`` / ``wp.launch_tiled`` made while
that graph is captured is recorded (the step body's launches, once each), and afterwards each recorded launch is
captured ``--repeats`` times into a graph of its own and replayed (best of 5 replays): its time as a graph node,
launch gap included.  The per-kernel sums are set beside the frame loop's measured ms a step.  Kernels that add into
their outputs keep adding over the repeats (the numbers are timings only; the state is not used afterwards).  On the
CPU device Warp's capture replays the same launches, so the script runs there too (slowly).

Prints a table (kernel, launches a step, us a launch, us a step, share) per size; writes
``benchmarks/results/kernel_replay_<tag>.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import warp as wp

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, source_commit, write_json


def _record_capture(solver, a, b, target: float) -> list:
    """Run a frame through ``solver.run_frame`` with wp.launch / wp.launch_tiled wrapped: the launches made while its
    graph is captured (the first frame captures), as (launcher, args, kwargs)."""
    recorded = []
    launch, launch_tiled = wp.launch, wp.launch_tiled

    def rec(fn):
        def wrapped(*args, **kwargs):
            recorded.append((fn, args, kwargs))
            return fn(*args, **kwargs)

        return wrapped

    wp.launch, wp.launch_tiled = rec(launch), rec(launch_tiled)
    try:
        solver.run_frame(a, b, 0.0, target)
    finally:
        wp.launch, wp.launch_tiled = launch, launch_tiled
    return recorded


def _replay_time(fn, args, kwargs, device, repeats: int) -> float:
    """Seconds one launch takes as one of ``repeats`` identical nodes of a graph (best of 5 replays)."""
    with wp.ScopedCapture(device=device, force_module_load=False) as capture:
        for _ in range(repeats):
            fn(*args, **kwargs)
    graph = capture.graph
    wp.capture_launch(graph)
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        wp.capture_launch(graph)
        wp.synchronize_device(device)
        best = min(best, time.perf_counter() - t0)
    return best / repeats


def replay_size(n_target: float, device: str, folder: Path, repeats: int) -> dict:
    from benchmarks.bench_gpu_speed import PPE_SWEEPS, _scene_file
    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene

    sim = Simulation(parse_scene(_scene_file(n_target, folder)), device, fixed_ppe_iterations=PPE_SWEEPS)
    for _ in range(2):
        sim.step()
    solver = sim.solver
    a, b = sim._state, sim._next
    dt = float(sim.last_step.dt)
    solver.graph_mode = None
    recorded = _record_capture(solver, a, b, 3.0 * dt)  # capture (recorded) and first launch
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    _, taken = solver.run_frame(a, b, 0.0, 40.0 * dt)
    wp.synchronize_device(device)
    frame_ms = (time.perf_counter() - t0) / max(taken, 1) * 1e3
    per_kernel: dict[str, list[float]] = {}
    for fn, args, kwargs in recorded:
        kernel = args[0] if args else kwargs["kernel"]
        seconds = _replay_time(fn, args, kwargs, device, repeats)
        per_kernel.setdefault(kernel.key, []).append(seconds)
    rows = [
        {"kernel": k, "launches": len(v), "us_per_launch": 1e6 * sum(v) / len(v), "us_per_step": 1e6 * sum(v)}
        for k, v in per_kernel.items()
    ]
    rows.sort(key=lambda r: -r["us_per_step"])
    total = sum(r["us_per_step"] for r in rows)
    for r in rows:
        r["share"] = r["us_per_step"] / total if total > 0 else 0.0
    return {
        "n_target": n_target,
        "fluid": sim.fluid_count,
        "row_kernels": bool(solver.rows),
        "cell_grid": bool(solver.neighbors.cell_grid),
        "fixed_width_neighbors": bool(solver.neighbors.fixed),
        "graph_mode": solver.graph_mode,
        "frame_steps": taken,
        "frame_step_us": 1e3 * frame_ms,
        "launches_per_step": len(recorded),
        "replayed_sum_us": total,
        "kernels": rows,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4])
    ap.add_argument("--repeats", type=int, default=50, help="copies of a launch in its timing graph")
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    device = init_device(args.device)
    tag = args.tag or ("gpu" if wp.get_device(device).is_cuda else "cpu")
    with tempfile.TemporaryDirectory() as tmp:
        sizes = [replay_size(n, device, Path(tmp), args.repeats) for n in args.sizes]
    for s in sizes:
        print(
            f"N = {s['fluid']}: frame loop {s['frame_step_us']:.1f} us a step ({s['graph_mode']}, rows "
            f"{s['row_kernels']}, cell grid {s['cell_grid']}); {s['launches_per_step']} launches replayed one by one "
            f"sum to {s['replayed_sum_us']:.1f} us"
        )
        print(markdown_table(s["kernels"], ["kernel", "launches", "us_per_launch", "us_per_step", "share"]))
    out = RESULTS / f"kernel_replay_{tag}.json"
    write_json(out, {"card": device_name(device), "device": device, "commit": source_commit(), "sizes": sizes})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
