"""Speed of the full droplet-impact step on a GPU (issue 5), against Warp's example_sph and the engine
before the speed work, in one run on one card.

    python -m benchmarks.bench_gpu_speed --device cuda:0 --base /path/to/engine-65d03a9 --tag h100

The step: ISPH with the Laplace-pressure surface tension (sigma = 0.072 N/m), the Breinlinger contact
force, Morris viscosity, shifting, Jacobi PPE with 20 sweeps and no convergence check (comparable
timings); a water drop (R = 2 mm, 1 m/s) one spacing above a plate, the spacing chosen for N fluid
particles.  Per size it reports particle-steps/s of the new engine (CUDA graph replays, and its
host-driven eager step), of the old engine (``--base``: a checkout of commit 65d03a9, its eager step
with a 20-sweep Jacobi whose tolerance is never met), and of Warp's own ``example_sph`` at the same
particle count (its ``Example.step`` as shipped, only its smoothing length changed to set N); the time
per kernel (CUDA activity timing of eager steps), whole frames through ``Solver.run_frame`` in the fastest
form (``frame_*``: the frame loop in one graph where CUDA instantiates it -- with the kernels-only cell grid --
else a graph per step), GPU memory per particle, and whether the graph path,
the eager path and the old engine agree (positions after a few adaptive steps, bit for bit).  The CPU
rows time the default scene (droplet_on_plate, CG) on the CPU device with both engines.

Each engine runs in its own Python process (the two engines share a package name).  Writes
benchmarks/results/gpu_speed_<tag>.json and .png and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RADIUS = 0.002  # m
SIGMA = 0.072  # N/m
PPE_SWEEPS = 20
PARITY_STEPS = 8


def impact_scene(n_target: float, guard_key: bool = True) -> str:
    """TOML of the benchmark scene with about ``n_target`` fluid particles (``guard_key``: say
    numerics.step_retries = 0, a key the engine before this work does not know)."""
    dx = RADIUS / (3.0 * n_target / (4.0 * math.pi)) ** (1.0 / 3.0)
    half = 2.5 * RADIUS
    return f"""
[scene]
name = "impact_bench"
dimension = 3
[domain]
lower = [{-half}, 0.0, {-half}]
upper = [{half}, {2.5 * RADIUS + 2 * dx}, {half}]
[physics]
density = 1000.0
viscosity = 1.0e-3
gravity = [0.0, -9.81, 0.0]
surface_tension = {SIGMA}
surface_tension_model = "laplace_pressure"
wetting = "contact_force"
[numerics]
particle_spacing = {dx}
support_ratio = 2.5
pressure_solver = "jacobi"
pressure_tolerance = 1e-12
pressure_max_iterations = {PPE_SWEEPS}
dt_max = 1.0e-4
{"step_retries = 0" if guard_key else ""}
[output]
fps = 1000.0
frames = 1
path = "out/impact_bench.usdc"
[[fluid]]
name = "drop"
shape = "sphere"
center = [0.0, {RADIUS + dx}, 0.0]
radius = {RADIUS}
velocity = [0.0, -1.0, 0.0]
[[solid]]
name = "plate"
shape = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
contact_angle = 60.0
"""


def _scene_file(n_target: float, folder: Path, guard_key: bool = True) -> Path:
    path = folder / f"impact_{int(n_target)}{'' if guard_key else '_old'}.toml"
    path.write_text(impact_scene(n_target, guard_key))
    return path


def _sync(device):
    import warp as wp

    wp.synchronize_device(device)


TIME_SCALE = float(os.environ.get("DROPSPH_BENCH_TIME_SCALE", "1.0"))  # < 1: shorter timing windows


def _timed(fn, device, min_time=1.0, min_reps=3, max_reps=200) -> tuple[float, int]:
    """(seconds per call, calls) of ``fn`` run until ``min_time`` (x TIME_SCALE) has passed."""
    min_time *= TIME_SCALE
    reps = 0
    _sync(device)
    t0 = time.perf_counter()
    while True:
        fn()
        reps += 1
        if reps >= max_reps:
            break
        if reps >= min_reps:
            _sync(device)
            if time.perf_counter() - t0 > min_time:
                break
    _sync(device)
    return (time.perf_counter() - t0) / reps, reps


def _kernel_breakdown(sim, steps=3) -> dict:
    """ms per step of each kernel (and memcpy/memset) over ``steps`` eager steps (dropsph_warp.profile: CUDA
    activity timing on a GPU, each launch timed on the CPU), largest first."""
    from dropsph_warp.profile import profile_steps

    prof = profile_steps(sim, steps, warmup=0, graph=False)
    return {k.name: k.ms_per_step for k in sorted(prof.kernels, key=lambda k: -k.ms_per_step)}


def _used(device) -> int:
    import warp as wp

    d = wp.get_device(device)
    if d.is_cuda and d.is_mempool_enabled:
        return wp.get_mempool_used_mem_current(d)
    return d.total_memory - d.free_memory if d.is_cuda else 0


# graph forms timed at every size: (name, row kernels, a_ij cache, sliced neighbour rows, one-pass fixed-width
# neighbour build); the *_2pass forms build the list as count -> scan -> fill (the engine before session 26)
WARPS = 2  # dropsph_warp.kernels.lanes.WARPS, not imported at the top: the old engine's role runs this file too
VARIANTS = (
    ("rows", True, False, False, True),
    ("rows_cached", True, True, False, True),  # session 25: the a_ij cache read by a block of lanes per row
    ("threads", False, False, False, True),
    ("threads_sliced", False, False, True, True),
    ("threads_cached", False, True, False, True),
    ("threads_cached_sliced", False, True, True, True),
    ("rows_cached_2pass", True, True, False, False),
    ("threads_cached_sliced_2pass", False, True, True, False),
    # session 27: a warp of lanes per particle, 8 particles a block, warp-shuffle sums (kernels/lanes.py); last, so
    # that a failure there (it breaks the loop) costs none of the forms above
    ("warps", WARPS, False, False, True),
    ("warps_cached", WARPS, True, False, True),
)
FORMS = {name: form for name, *form in VARIANTS}


def _production(graph: dict) -> str:
    """The fastest of the timed forms that build the list in one pass (the engine's own)."""
    return min((v for v in graph if FORMS[v][3]), key=graph.get)


# -- roles (each in its own process) -------------------------------------------------------------
def _emit(rows: list, row: dict) -> None:
    """Keep a row and print it at once (a role cut off by its time limit keeps what it measured)."""
    rows.append(row)
    print(json.dumps({"rows": [row]}), flush=True)


def _ratio(a, b) -> float:
    return a / b if b else math.nan


def role_new(sizes, device, folder: Path, dump: Path | None, term_savings: bool = True) -> list[dict]:
    import warp as wp

    from dropsph_warp import Simulation
    from dropsph_warp.resources import held_arrays
    from dropsph_warp.scene_parser import parse_scene

    rows = []
    for n_target in sizes:
        spec = parse_scene(_scene_file(n_target, folder))
        _sync(device)
        used0 = _used(device)
        sim = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS)
        solver = sim.solver
        sim.step()  # compile/load, allocate the terms' buffers
        _sync(device)
        used_first = _used(device)  # the engine in its default form, before the other forms are timed
        held = sum(h.nbytes for h in held_arrays(sim))
        a, b = sim._state, sim._next

        def eager(sim=sim):
            sim.step()

        eager_s, eager_reps = _timed(eager, device, min_time=1.0, max_reps=50)
        breakdown = _kernel_breakdown(sim)
        auto_rows = solver.rows
        a, b = sim._state, sim._next
        chunk = max(1, min(20, int(0.05 / eager_s)))
        graph = {}
        graph_error = solver.graph_supported()
        auto_sliced = solver.neighbors.sliced
        pairs = int(solver.neighbors.count.numpy().sum())
        slots = {}
        start = sim.state_dict()  # every form is timed from this same state (the drop spreads as it runs)
        for variant, *form in VARIANTS:
            if graph_error is not None:
                break
            try:
                a, b = _use_form(sim, start, *form)
                solver.launch_steps(a, b, 1)  # capture

                def replay(a=a, b=b, solver=solver, chunk=chunk):
                    solver.launch_steps(a, b, chunk)

                step_s, reps = _timed(replay, device, min_time=1.0, min_reps=2, max_reps=100)
                graph[variant] = (step_s / chunk, reps * chunk)
                slots[variant] = (solver.neighbors.slots_in_use(), int(solver.neighbors.count.numpy().sum()))
            except Exception as exc:  # noqa: BLE001  keep the eager numbers
                graph_error = f"{type(exc).__name__}: {exc}"
        frame = _time_frames(sim, graph, start, device) if graph_error is None and graph else {}
        _sync(device)
        used1 = _used(device)
        best = graph[_production(graph)] if graph else (math.nan, 0)
        graph_s, graph_steps = best
        x = a.particle_x.numpy()[: sim.fluid_count]
        row = {
            "engine": "new",
            "n_target": n_target,
            "fluid": sim.fluid_count,
            "boundary": sim.model.boundary_count,
            "neighbors_per_fluid": pairs / max(sim.fluid_count, 1),
            "sliced_slots_per_pair": _ratio(*slots.get("threads_cached_sliced_2pass", (math.nan, 1))),
            "fixed_sliced_slots_per_pair": _ratio(*slots.get("threads_cached_sliced", (math.nan, 1))),
            "graph_step_ms": graph_s * 1e3,
            "graph_steps_per_s": 1.0 / graph_s,
            "graph_particle_steps_per_s": sim.fluid_count / graph_s,
            **{f"graph_{v}_step_ms": graph.get(v, (math.nan,))[0] * 1e3 for v in FORMS},
            # the one-pass build against count -> scan -> fill, in the same form, same state, same call
            **{
                f"one_pass_speedup_{v}": graph.get(f"{v}_2pass", (math.nan,))[0] / graph.get(v, (math.nan,))[0]
                for v in ("rows_cached", "threads_cached_sliced")
            },
            "graph_best": _production(graph) if graph else None,
            **frame,
            "eager_step_ms": eager_s * 1e3,
            "eager_particle_steps_per_s": sim.fluid_count / eager_s,
            "eager_and_breakdown_kernels": ("rows" if auto_rows else "threads") + (" sliced" if auto_sliced else ""),
            "timed_steps": graph_steps,
            "neighbor_list_bytes_per_fluid": 4 * solver.neighbors.index.shape[0] / sim.fluid_count,
            "memory_bytes": used1 - used0,
            "bytes_per_fluid_after_first_step": (used_first - used0) / sim.fluid_count,
            "engine_array_bytes_per_fluid": held / sim.fluid_count,  # resources.held_arrays: the engine's own
            "bytes_per_fluid_particle": (used1 - used0) / sim.fluid_count,
            "bytes_per_particle": (used1 - used0) / sim.model.particle_count,
            "finite": bool(np.isfinite(x).all()),
            "kernel_ms_per_step": breakdown,
            "conditional_graphs": bool(wp.is_conditional_graph_supported()),
            "graph_error": graph_error,
        }
        _emit(rows, row)
        print(f"# new N={sim.fluid_count}: {row['graph_particle_steps_per_s']:.3g} particle-steps/s", flush=True)
        del sim, solver, a, b
        wp.synchronize_device(device)
    if dump is not None:
        _emit(rows, _parity_new(device, folder, dump))
    for n_target in sizes if term_savings else ():
        if n_target >= 1e5:
            for row in _term_savings(n_target, device, folder):
                _emit(rows, row)
            break
    return rows


def _use_form(sim, start: dict, use_rows: bool, cache: bool, sliced: bool, fixed: bool = True):
    """Restore the start state and switch the solver to one kernel form; the (a, b) states to step."""
    sim.load_state_dict(start)
    solver = sim.solver
    solver.set_row_kernels(use_rows)
    solver.set_sliced_neighbors(sliced)
    solver.set_coefficient_cache(cache)
    solver.set_fixed_width_neighbors(fixed)
    return sim._state, sim._next


def _launches_per_step(sim) -> int:
    """Kernels (and copies) one eager step of ``sim``'s current form launches on its device (activity records)."""
    import warp as wp

    if not wp.get_device(sim.device).is_cuda:
        return 0
    sim.step()
    _sync(sim.device)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    sim.step()
    _sync(sim.device)
    return len(wp.timing_end())


def _time_frames(sim, graph: dict, start: dict, device, steps: int = 40) -> dict:
    """Whole frames through ``Solver.run_frame`` (the path of ``Simulation(graph=True)``: the frame's step
    loop in one graph where CUDA instantiates it, else a graph per step with a host check) in the fastest
    replay form, from the same start state: ms per step over about ``steps`` adaptive steps, after one
    frame of capture."""
    solver = sim.solver
    best = _production(graph)
    try:
        a, b = _use_form(sim, start, *FORMS[best])
        solver.graph_mode = None
        dt = float(sim.last_step.dt) if sim.last_step is not None else 1.0e-5
        solver.run_frame(a, b, 0.0, 3.0 * dt)  # capture and first launch
        _sync(device)
        t0 = time.perf_counter()
        _, taken = solver.run_frame(a, b, 0.0, steps * dt)
        _sync(device)
        wall = time.perf_counter() - t0
        mode = solver.graph_mode
        out = {
            "frame_form": best,
            "frame_mode": mode,
            "frame_cell_grid": bool(solver.neighbors.cell_grid),
            "frame_steps": taken,
            "frame_step_ms": wall / max(taken, 1) * 1e3,
            "frame_steps_per_s": taken / wall,
        }
        # the same form's kernels one by one (eager steps, CUDA activity timing): what the frame loop's time is made
        # of, and by the gap to frame_step_ms what the graph's launches cost
        sim.load_state_dict(start)
        frame_kernels = _kernel_breakdown(sim)
        out["frame_kernel_ms_per_step"] = frame_kernels
        out["frame_kernel_sum_ms"] = sum(frame_kernels.values())
        out["frame_kernel_launches_per_step"] = _launches_per_step(sim)
    except Exception as exc:  # noqa: BLE001  report it, keep the replay numbers
        out = {"frame_error": f"{type(exc).__name__}: {exc}"}
    solver.graph_mode = None
    solver.set_cell_grid(False)
    return out


TERM_CASES = {
    "full": [],
    "no_surface_tension_or_wetting": ["physics.surface_tension=0.0", 'physics.wetting="none"'],
    "no_wetting": ['physics.wetting="none"'],
    "no_viscosity": ["physics.viscosity=0.0"],
    "no_shifting": ["numerics.shifting=0.0"],
    "no_solids": ["solids"],
}


def _term_savings(n_target, device, folder: Path) -> list[dict]:
    """Graph step time of the benchmark scene with one term switched off at a time (what the plan skips)."""
    from dataclasses import replace

    from dropsph_warp import Simulation
    from dropsph_warp.plan import planned_kernels
    from dropsph_warp.scene_parser import parse_scene

    path = _scene_file(n_target, folder)
    out = []
    for case, overrides in TERM_CASES.items():
        if overrides == ["solids"]:
            spec = replace(parse_scene(path), solids=())
        else:
            spec = parse_scene(path, overrides)
        sim = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS)
        sim.step()
        a, b = sim._state, sim._next
        sim.solver.launch_steps(a, b, 1)

        def replay(a=a, b=b, solver=sim.solver):
            solver.launch_steps(a, b, 5)

        step_s, reps = _timed(replay, device, min_time=0.7, min_reps=2, max_reps=100)
        out.append(
            {
                "engine": "terms",
                "case": case,
                "fluid": sim.fluid_count,
                "graph_step_ms": step_s / 5 * 1e3,
                "kernels": sorted(planned_kernels(spec, sim.solver.neighbors.sliced, cpu=False)),
            }
        )
        print(f"# terms {case}: {out[-1]['graph_step_ms']:.3f} ms", flush=True)
        del sim
    full = out[0]["graph_step_ms"]
    for row in out:
        row["saves_ms"] = full - row["graph_step_ms"]
    return out


def _parity_new(device, folder: Path, dump: Path, n_target: float = 1e4) -> dict:
    """Graph replays vs eager steps of the new engine from the same start (adaptive dt)."""
    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene

    spec = parse_scene(_scene_file(n_target, folder))
    eager = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS)
    graph = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS)
    threads = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS, row_kernels=False)
    compact = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS, row_kernels=False, sliced_neighbors=False)
    sliced = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS, row_kernels=False, sliced_neighbors=True)
    for _ in range(PARITY_STEPS):
        eager.step()
        threads.step()
        compact.step()
        sliced.step()
    sliced_bitwise = all(
        np.array_equal(f(sliced), f(compact))
        for f in (Simulation.positions, Simulation.velocities, Simulation.pressure)
    )
    np.save(dump / "new_eager_threads.npy", threads.positions())
    graph.step()
    if graph.solver.graph_supported() is None:
        graph.solver.launch_steps(graph._state, graph._next, PARITY_STEPS - 1)
    else:
        for _ in range(PARITY_STEPS - 1):
            graph.step()
    _sync(device)
    xe, xg = eager.positions(), graph._state.particle_x.numpy()[: graph.fluid_count]
    np.save(dump / "new_eager.npy", xe)
    np.save(dump / "new_graph.npy", xg)
    dx = spec.numerics.particle_spacing
    # whole frames as one graph each (the step loop in wp.capture_while) against host-driven frames
    frames = {}
    for use_graph in (False, True):
        sim = Simulation(spec, device, fixed_ppe_iterations=PPE_SWEEPS, graph=use_graph)
        sim.advance_frame()
        _sync(device)
        steps0 = sim.steps
        t0 = time.perf_counter()
        sim.advance_frame()
        _sync(device)
        frames[use_graph] = (sim, time.perf_counter() - t0, sim.steps - steps0)
    (fe, te, se), (fg, tg, sg) = frames[False], frames[True]
    # the same with CG to a tolerance (its loop, inner products and alpha/beta on the device)
    cg_overrides = ['numerics.pressure_solver="cg"', "numerics.pressure_tolerance=1e-4"]
    cg_spec = parse_scene(_scene_file(n_target, folder), cg_overrides)
    cg = [Simulation(cg_spec, device, graph=g) for g in (False, True)]
    for sim in cg:
        sim.advance_frame()
    _sync(device)
    return {
        "engine": "parity_new",
        "frame_steps": fe.steps,
        "frame_graph_mode": fg.solver.graph_mode,
        "frame_graph_vs_eager_bitwise": bool(np.array_equal(fe.positions(), fg.positions()) and fe.steps == fg.steps),
        "frame_cg_graph_vs_eager_bitwise": bool(
            np.array_equal(cg[0].positions(), cg[1].positions()) and cg[0].steps == cg[1].steps
        ),
        "frame_cg_graph_mode": cg[1].solver.graph_mode,
        "frame_eager_steps_per_s": se / te,
        "frame_graph_steps_per_s": sg / tg,
        "steps": PARITY_STEPS,
        "graph_vs_eager_max_dx": float(np.abs(xe - xg).max() / dx),
        "graph_vs_eager_bitwise": bool(np.array_equal(xe, xg)),
        "sliced_vs_compact_threads_bitwise": bool(sliced_bitwise),
        "kernels": "rows" if graph.solver.rows else "threads",
        "time_eager": eager.time,
    }


def role_old(sizes, device, folder: Path, dump: Path | None) -> list[dict]:
    import warp as wp

    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene

    rows = []
    for n_target in sizes:
        spec = parse_scene(_scene_file(n_target, folder, guard_key=False))
        sim = Simulation(spec, device)
        sim.step()

        def eager(sim=sim):
            sim.step()

        eager_s, reps = _timed(eager, device, min_time=1.0, max_reps=30)
        _emit(
            rows,
            {
                "engine": "old",
                "n_target": n_target,
                "fluid": sim.fluid_count,
                "eager_step_ms": eager_s * 1e3,
                "eager_particle_steps_per_s": sim.fluid_count / eager_s,
                "timed_steps": reps,
            },
        )
        print(f"# old N={sim.fluid_count}: {rows[-1]['eager_particle_steps_per_s']:.3g} particle-steps/s", flush=True)
        del sim
        wp.synchronize_device(device)
    if dump is not None:
        spec = parse_scene(_scene_file(1e4, folder, guard_key=False))
        sim = Simulation(spec, device)
        for _ in range(PARITY_STEPS):
            sim.step()
        np.save(dump / "old.npy", sim.positions())
    return rows


def role_sph(sizes, device) -> list[dict]:
    """Warp's example_sph.Example as shipped, its smoothing length set for N particles."""
    import inspect

    import warp as wp
    import warp.examples.core.example_sph as ex

    src = inspect.getsource(ex)
    assert "self.smoothing_length = 0.8" in src
    rows = []
    for n_target in sizes:
        h = (32000.0 / n_target) ** (1.0 / 3.0)  # n = 80 * 20 * 20 / h^3 in Example.__init__
        ns: dict = {"__name__": "example_sph_bench"}
        patched = src.replace("self.smoothing_length = 0.8", f"self.smoothing_length = {h!r}")
        exec(compile(patched, ex.__file__, "exec"), ns)
        with wp.ScopedDevice(device):
            example = ns["Example"](stage_path=None)
            substeps = example.sim_step_to_frame_ratio
            devnull = open(os.devnull, "w")  # noqa: SIM115  Example.step prints a timer line per frame
            stdout = sys.stdout
            try:
                sys.stdout = devnull
                example.step()  # warm-up frame (module load)
                frame_s, reps = _timed(example.step, device, min_time=1.0, min_reps=1, max_reps=20)
            finally:
                sys.stdout = stdout
                devnull.close()
        step_s = frame_s / substeps
        _emit(
            rows,
            {
                "engine": "example_sph",
                "n_target": n_target,
                "fluid": example.n,
                "smoothing_length": h,
                "eager_step_ms": step_s * 1e3,
                "eager_particle_steps_per_s": example.n / step_s,
                "timed_steps": reps * substeps,
            },
        )
        print(f"# example_sph N={example.n}: {rows[-1]['eager_particle_steps_per_s']:.3g} particle-steps/s", flush=True)
    return rows


def role_cpu(engine: str, frames: int) -> list[dict]:
    """Steps/s of the default scene on the CPU device (first frame excluded: compilation).

    Each engine runs its own default scene (the scenes/ beside the package it imports): the engine before the speed
    work does not know keys the scene has since gained (``numerics.frame_graph``). Since session 21 the default
    scene has h/dx 3 (the frontier's) where the old engine's has 2.5, so this engine also runs it at 2.5
    (``cpu_new_h2.5``): the like-for-like before/after ratio."""
    import warp as wp

    import dropsph_warp
    from dropsph_warp import Simulation

    engine_root = Path(dropsph_warp.__file__).resolve().parents[1]
    scene = engine_root / "scenes" / "droplet_on_plate.toml"
    forms = {f"cpu_{engine}": {}}
    if engine == "new":
        forms["cpu_new_h2.5"] = {"overrides": ["numerics.support_ratio=2.5"]}
    rows: list = []
    for name, kwargs in forms.items():
        sim = Simulation.from_scene(scene, device="cpu", **kwargs)
        sim.advance_frame()
        steps0 = sim.steps
        t0 = time.perf_counter()
        for _ in range(frames):
            sim.advance_frame()
        wall = time.perf_counter() - t0
        wp.synchronize()
        steps = sim.steps - steps0
        h_over_dx = sim.spec.numerics.support_ratio
        _emit(
            rows,
            {
                "engine": name,
                "fluid": sim.fluid_count,
                "steps": steps,
                "steps_per_s": steps / wall,
                "support_ratio": h_over_dx,
            },
        )
    return rows


# -- orchestration -------------------------------------------------------------------------------
def _run_role(args, role: str, engine_root: Path, extra: list[str]) -> list[dict]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(engine_root), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--role", role, *extra]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, env=env, cwd=str(engine_root), capture_output=True, text=True, timeout=args.role_timeout
        )
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        proc = subprocess.CompletedProcess(cmd, -9, out, f"timed out after {args.role_timeout} s")
    sys.stderr.write(proc.stderr[-3000:])
    rows = []
    for line in proc.stdout.splitlines():
        if line.startswith("#"):
            print(line, flush=True)
        elif line.startswith("{"):
            rows.extend(json.loads(line)["rows"])
    if proc.returncode != 0:
        print(f"# role {role} ({engine_root}) failed with exit {proc.returncode}", flush=True)
        rows.append({"engine": f"{role}_failed", "exit": proc.returncode, "stderr_tail": proc.stderr[-1500:]})
    print(f"# role {role} took {time.perf_counter() - t0:.1f} s", flush=True)
    return rows


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5))
    series = [
        ("new", "graph_particle_steps_per_s", "this engine, CUDA graph"),
        ("new", "eager_particle_steps_per_s", "this engine, eager"),
        ("old", "eager_particle_steps_per_s", "engine at 65d03a9 (before)"),
        ("example_sph", "eager_particle_steps_per_s", "warp example_sph (WCSPH, 2 passes)"),
    ]
    for engine, key, label in series:
        rows = [r for r in result["rows"] if r.get("engine") == engine and key in r]
        if rows:
            ax.loglog([r["fluid"] for r in rows], [r[key] for r in rows], "o-", label=label)
    ax.axhline(2e8, color="grey", ls=":", lw=1)
    ax.set_xlabel("fluid particles N")
    ax.set_ylabel("particle-steps / s")
    ax.set_title(f"droplet-impact step, {result['card']}")
    ax.legend(fontsize=8)
    new = [r for r in result["rows"] if r.get("engine") == "new"]
    if new:
        big = new[-1]
        items = list(big["kernel_ms_per_step"].items())[:14]
        bx.barh([k for k, _ in items][::-1], [v for _, v in items][::-1])
        bx.set_xlabel(f"ms per eager step at N = {big['fluid']}")
        bx.tick_params(axis="y", labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--sizes", nargs="*", type=float, default=[1e4, 1e5, 1e6, 4e6])
    ap.add_argument("--base", type=Path, default=None, help="checkout of the engine before this work (65d03a9)")
    ap.add_argument("--tag", default="latest")
    ap.add_argument("--out", type=Path, default=None, help="folder for the JSON/PNG (default benchmarks/results)")
    ap.add_argument("--cpu-frames", type=int, default=2)
    ap.add_argument("--skip", nargs="*", default=[], help="roles or parts to skip: new old sph cpu terms")
    ap.add_argument("--role-timeout", type=float, default=240.0, help="seconds per engine process")
    ap.add_argument("--role", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--folder", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--dump", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--engine", default="new", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.role is not None:
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = 30
        wp.init()
        if args.role == "new":
            role_new(args.sizes, args.device, args.folder, args.dump, term_savings="terms" not in args.skip)
        elif args.role == "old":
            role_old(args.sizes, args.device, args.folder, args.dump)
        elif args.role == "sph":
            role_sph(args.sizes, args.device)
        else:
            role_cpu(args.engine, args.cpu_frames)
        return 0

    import warp as wp

    wp.config.quiet = True
    wp.init()
    from benchmarks.common import RESULTS, device_name, markdown_table, write_json

    out = args.out or RESULTS
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    sizes = [str(s) for s in args.sizes]
    with tempfile.TemporaryDirectory() as tmp:
        folder, dump = Path(tmp) / "scenes", Path(tmp) / "dump"
        folder.mkdir()
        dump.mkdir()
        common = ["--device", args.device, "--sizes", *sizes, "--folder", str(folder), "--dump", str(dump)]
        if "terms" in args.skip:
            common += ["--skip", "terms"]
        card = device_name(args.device)

        def save():  # after every role, so a run cut short keeps what it measured
            write_json(out / f"gpu_speed_{args.tag}.json", {"card": card, "partial": True, "rows": rows})

        if "new" not in args.skip:
            rows += _run_role(args, "new", ROOT, common)
            save()
        if args.base is not None and "old" not in args.skip:
            rows += _run_role(args, "old", args.base.resolve(), common)
            save()
        if "sph" not in args.skip:
            rows += _run_role(args, "sph", ROOT, ["--device", args.device, "--sizes", *sizes])
            save()
        if "cpu" not in args.skip:
            rows += _run_role(args, "cpu", ROOT, ["--engine", "new", "--cpu-frames", str(args.cpu_frames)])
            if args.base is not None:
                cpu_args = ["--engine", "old", "--cpu-frames", str(args.cpu_frames)]
                rows += _run_role(args, "cpu", args.base.resolve(), cpu_args)
        files = {p.stem: np.load(p) for p in dump.glob("*.npy")}
        if "old" in files and "new_eager" in files:
            rows.append(
                {
                    "engine": "parity_old",
                    "new_eager_vs_old_bitwise": bool(np.array_equal(files["old"], files["new_eager"])),
                    "new_eager_vs_old_max_abs_m": float(np.abs(files["old"] - files["new_eager"]).max()),
                    "new_graph_vs_old_bitwise": bool(np.array_equal(files["old"], files.get("new_graph"))),
                    "new_threads_vs_old_bitwise": bool(np.array_equal(files["old"], files.get("new_eager_threads"))),
                    "new_threads_vs_old_max_abs_m": float(np.abs(files["old"] - files["new_eager_threads"]).max()),
                    "spacing_m": RADIUS / (3.0 * 1e4 / (4.0 * math.pi)) ** (1.0 / 3.0),
                }
            )

    new = {r["n_target"]: r for r in rows if r.get("engine") == "new"}
    for r in rows:
        if r.get("engine") in ("old", "example_sph") and r.get("n_target") in new:
            r["new_graph_speedup"] = new[r["n_target"]]["graph_particle_steps_per_s"] / r["eager_particle_steps_per_s"]
    card = device_name(args.device)
    result = {"card": card, "device": args.device, "ppe_sweeps": PPE_SWEEPS, "warp": wp.__version__, "rows": rows}
    cpu_name = device_name("cpu")
    result["cpu"] = cpu_name
    write_json(out / f"gpu_speed_{args.tag}.json", result)
    try:
        _plot(result, out / f"gpu_speed_{args.tag}.png")
    except Exception as exc:  # noqa: BLE001  the numbers matter more than the figure
        print(f"# plot failed: {exc}")
    cols = ["engine", "fluid", "graph_step_ms", "graph_particle_steps_per_s", "eager_step_ms"]
    cols += ["eager_particle_steps_per_s", "new_graph_speedup", "bytes_per_fluid_particle", "bytes_per_particle"]
    cols += ["bytes_per_fluid_after_first_step", "engine_array_bytes_per_fluid"]
    print(f"card: {card}")
    print(markdown_table([r for r in rows if r.get("engine") in ("new", "old", "example_sph")], cols))
    frames = [
        "fluid",
        "frame_form",
        "frame_mode",
        "frame_cell_grid",
        "frame_steps",
        "frame_step_ms",
        "frame_steps_per_s",
        "frame_kernel_sum_ms",
        "frame_kernel_launches_per_step",
    ]
    print(markdown_table([r for r in rows if r.get("engine") == "new"], frames))
    cols2 = [
        "fluid",
        "graph_rows_step_ms",
        "graph_rows_cached_step_ms",
        "graph_threads_step_ms",
        "graph_threads_sliced_step_ms",
        "graph_threads_cached_step_ms",
        "graph_threads_cached_sliced_step_ms",
        "graph_rows_cached_2pass_step_ms",
        "graph_threads_cached_sliced_2pass_step_ms",
        "one_pass_speedup_rows_cached",
        "one_pass_speedup_threads_cached_sliced",
        "graph_best",
        "sliced_slots_per_pair",
    ]
    cols2 += ["neighbors_per_fluid", "neighbor_list_bytes_per_fluid"]
    print(markdown_table([r for r in rows if r.get("engine") == "new"], cols2))
    term_rows = [r for r in rows if r.get("engine") == "terms"]
    print(markdown_table(term_rows, ["case", "fluid", "graph_step_ms", "saves_ms"]))
    cpu_rows = [r for r in rows if r.get("engine", "").startswith("cpu")]
    print(markdown_table(cpu_rows, ["engine", "steps", "steps_per_s"]))
    for r in rows:
        if r.get("engine", "").startswith("parity") or r.get("engine", "").endswith("failed"):
            print(json.dumps(r))
    if new:
        big = max(new.values(), key=lambda r: r["fluid"])
        print(f"kernel ms per eager step at N = {big['fluid']}:")
        for k, v in list(big["kernel_ms_per_step"].items())[:25]:
            print(f"  {k:<40} {v:8.3f}")
    for r in sorted(new.values(), key=lambda r: r["fluid"]):
        if "frame_kernel_ms_per_step" in r:
            form = r["frame_form"] + (", cell grid" if r["frame_cell_grid"] else "")
            print(f"kernel ms per eager step in the frame form ({form}) at N = {r['fluid']}:")
            for k, v in list(r["frame_kernel_ms_per_step"].items())[:30]:
                print(f"  {k:<40} {v:8.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
