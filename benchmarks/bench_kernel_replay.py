"""Each kernel of the step timed in place as a CUDA graph replays it (session 26).

    python -m benchmarks.bench_kernel_replay --device cuda:0 --sizes 1e4 1e6 --tag gpu

Why: eager profiling (``dropsph plan --profile``, the speed benchmark's breakdowns) times each launch between two
events around the host's launch, so every small kernel also carries the host's launch cost (~5-10 us): at 1e4
particles those breakdowns add up to more than the frame loop's whole step.  Here the speed benchmark's impact scene
(bench_gpu_speed.impact_scene: ISPH, Laplace-pressure surface tension, contact force, 20 fixed Jacobi sweeps) at N
fluid particles runs two host steps, then frames through ``Solver.run_frame`` (the production path: the frame loop in
one graph, the kernels-only CellGrid, the automatic kernel form: its ms a step is the reference).  Then the one-step
graph of the same form is captured again and again with only its first m kernel launches kept (m = 0 .. all; the
memsets and copies always stay), each replayed back to back (best of 5 runs): kernel m's cost is T(m) - T(m - 1), its
time as a node of the step's graph after the nodes before it, launch gap included.  A cut step leaves later buffers
stale; the numbers are timings only.  On the CPU device Warp's capture replays the same launches (slowly).

Prints a table (kernel, launches a step, us a launch, us a step, share of the one-step graph) per size; writes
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
from dropsph_warp.kernels.lanes import ROW_FORM_NAMES


def _captured_step(solver, a, b, keep: int | None) -> tuple[object, list]:
    """The solver's one-step graph (``Solver._graph``, no loop) captured with only its first ``keep`` kernel launches
    (``wp.launch`` / ``wp.launch_tiled``; None: all of them; memsets and copies always stay); (graph, the kernels of
    every launch the step makes, in order)."""
    seen = []
    launch, launch_tiled = wp.launch, wp.launch_tiled

    def prefix(fn):
        def wrapped(*args, **kwargs):
            kernel = args[0] if args else kwargs["kernel"]
            seen.append(kernel.key)
            if keep is None or len(seen) <= keep:
                return fn(*args, **kwargs)
            return None

        return wrapped

    solver._graphs.clear()
    wp.launch, wp.launch_tiled = prefix(launch), prefix(launch_tiled)
    try:
        graph = solver._graph(a, b, False)
    finally:
        wp.launch, wp.launch_tiled = launch, launch_tiled
    return graph, seen


def _replay_seconds(graph, solver, device, replays: int) -> float:
    """Seconds a replay of ``graph`` takes (best of 5 runs of ``replays`` back-to-back replays), the device clock set
    before each (time 0, target 1 s: a full step every replay, as run_frame's step mode sets it; the same small
    host -> device copies before every graph, so they cancel in T(m) - T(m - 1))."""

    def once():
        solver._set_clock(0.0, 1.0)
        wp.capture_launch(graph)

    once()
    wp.synchronize_device(device)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(replays):
            once()
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / replays)
    return best


def _prefix_seconds(sim, start: dict, keep: int | None, device, replays: int) -> tuple[float, list]:
    """(seconds a replay, the step's kernels) of the one-step graph cut after ``keep`` launches, from ``start``."""
    sim.load_state_dict(start)  # every cut step from the same state: replays of cut steps leave later buffers stale
    graph, names = _captured_step(sim.solver, sim._state, sim._next, keep)
    return _replay_seconds(graph, sim.solver, device, replays), names


ROW_FORMS = {"auto": None, **ROW_FORM_NAMES}


def replay_size(n_target: float, device: str, folder: Path, replays: int, form: str = "auto") -> dict:
    """The replay study at ``n_target`` fluid particles with the passes in row form ``form`` (ROW_FORMS; auto: the
    solver's default for the size)."""
    from benchmarks.bench_gpu_speed import PPE_SWEEPS, _scene_file
    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene

    spec = parse_scene(_scene_file(n_target, folder))
    sim = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS, row_kernels=ROW_FORMS[form])
    for _ in range(2):
        sim.step()
    solver = sim.solver
    a, b = sim._state, sim._next
    dt = float(sim.last_step.dt)
    start = sim.state_dict()
    # the production path first: whole frames through run_frame (the frame loop where CUDA has conditional nodes)
    solver.graph_mode = None
    solver.run_frame(a, b, 0.0, 3.0 * dt)  # capture and first launch
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    _, taken = solver.run_frame(a, b, 0.0, 40.0 * dt)
    wp.synchronize_device(device)
    frame_us = (time.perf_counter() - t0) / max(taken, 1) * 1e6
    mode, cell_grid = solver.graph_mode, bool(solver.neighbors.cell_grid)
    # then the one-step graph in the same kernel form and grid, cut after 0, 1, 2, ... of its launches
    full, names = _prefix_seconds(sim, start, None, device, replays)
    step_us = 1e6 * full
    prefix_us = [1e6 * _prefix_seconds(sim, start, m, device, replays)[0] for m in range(len(names) + 1)]
    per_kernel: dict[str, list[float]] = {}
    for m, name in enumerate(names):
        per_kernel.setdefault(name, []).append(prefix_us[m + 1] - prefix_us[m])
    rows = [
        {"kernel": k, "launches": len(v), "us_per_launch": sum(v) / len(v), "us_per_step": sum(v)}
        for k, v in per_kernel.items()
    ]
    rows.sort(key=lambda r: -r["us_per_step"])
    for r in rows:
        r["share"] = r["us_per_step"] / step_us if step_us > 0 else 0.0
    solver.graph_mode = None
    return {
        "n_target": n_target,
        "fluid": sim.fluid_count,
        "row_form": form,
        "row_kernels": int(solver.rows),  # kernels/lanes.py: 0 THREADS, 1 TILES, 2 WARPS
        "cell_grid": cell_grid,
        "fixed_width_neighbors": bool(solver.neighbors.fixed),
        "frame_graph_mode": mode,
        "frame_steps": taken,
        "frame_step_us": frame_us,
        "step_graph_us": step_us,
        "no_kernel_graph_us": prefix_us[0],  # the step's memsets and copies (and a graph launch)
        "launches_per_step": len(names),
        "kernels": rows,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4])
    ap.add_argument("--replays", type=int, default=20, help="back-to-back replays a timing averages")
    ap.add_argument("--forms", nargs="+", default=["auto"], choices=sorted(ROW_FORMS), help="row forms, each in turn")
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    device = init_device(args.device)
    tag = args.tag or ("gpu" if wp.get_device(device).is_cuda else "cpu")
    with tempfile.TemporaryDirectory() as tmp:
        sizes = [replay_size(n, device, Path(tmp), args.replays, f) for n in args.sizes for f in args.forms]
    for s in sizes:
        print(
            f"N = {s['fluid']}: frame loop {s['frame_step_us']:.1f} us a step ({s['frame_graph_mode']}); "
            f"one-step graph {s['step_graph_us']:.1f} us (row form {s['row_form']}: {s['row_kernels']}, "
            f"cell grid {s['cell_grid']}, "
            f"fixed-width list {s['fixed_width_neighbors']}), {s['no_kernel_graph_us']:.1f} us of it with no kernel; "
            f"{s['launches_per_step']} launches"
        )
        print(markdown_table(s["kernels"], ["kernel", "launches", "us_per_launch", "us_per_step", "share"]))
    out = RESULTS / f"kernel_replay_{tag}.json"
    write_json(out, {"card": device_name(device), "device": device, "commit": source_commit(), "sizes": sizes})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
