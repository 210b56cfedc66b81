"""Does this engine give another checkout's results bit for bit on one device? (a refactor's check)

    python -m benchmarks.check_same_results --device cuda:0 --base /path/to/engine-985f555 --tag h100

The base checkout needs its package links, as a worktree: ``git archive 985f555 | tar -x -C DIR`` then
``ln -s ../kernels DIR/dropsph_warp/kernels`` and ``ln -s ../scenes DIR/dropsph_warp/scenes``.

Runs a few steps of small droplet_on_plate variants (CG and Jacobi PPE, with and without the a_ij cache,
Laplace-pressure surface tension with the contact force, Akinci cohesion, shifting, WCSPH), each with the
row kernels and with the thread-per-particle kernels, in this engine and in the ``--base`` checkout (each
engine in its own Python process: they share a package name), and compares positions, velocities,
pressures and step sizes bit for bit.  Written for the row/thread kernel dedup (985f555 -> its factories):
on the CPU device it is bit for bit (tests/test_speed_parity checks rows = threads there); on a GPU the
row kernels' lane sums differ from the thread kernels' by float32 rounding, but each form must equal
its own pre-refactor self.  Prints a table; writes benchmarks/results/same_results_<tag>.json.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["numerics.particle_spacing=5e-4", "output.fps=4000.0", "numerics.step_retries=0"]
JACOBI = ['numerics.pressure_solver="jacobi"', "numerics.pressure_max_iterations=20"]
LAPLACE_WETTING = [
    "physics.surface_tension=0.072",
    'physics.surface_tension_model="laplace_pressure"',
    'physics.wetting="contact_force"',
]
# (name, overrides, a_ij cache off)
CASES = [
    ("cg", [], False),
    ("cg_no_cache", [], True),
    ("jacobi_shifting", [*JACOBI, "numerics.shifting=0.05"], False),
    ("jacobi_no_cache", JACOBI, True),
    ("laplace_wetting", LAPLACE_WETTING, False),
    ("laplace_wetting_jacobi_no_cache", [*LAPLACE_WETTING, *JACOBI], True),
    (
        "akinci",
        [
            "physics.surface_tension=0.072",
            'physics.surface_tension_model="akinci2013"',
            "numerics.curvature_weight=0.0",
            "physics.viscosity=0.0",
        ],
        False,
    ),
    ("wcsph_shifting", ['numerics.scheme="wcsph"', "numerics.shifting=0.05"], False),
]


def worker(device: str, steps: int, out: Path) -> None:
    """Run every case in the engine on ``PYTHONPATH`` and save its arrays to ``out`` (.npz)."""
    import warp as wp

    wp.config.quiet = True
    from dropsph_warp import Simulation
    from dropsph_warp.spec import SceneSpec

    arrays = {}
    for name, overrides, no_cache in CASES:
        for rows in (False, True):
            spec = SceneSpec.from_toml(ROOT / "scenes" / "droplet_on_plate.toml", [*SMALL, *overrides])
            sim = Simulation(spec, device, row_kernels=rows)
            if no_cache and hasattr(sim.solver, "set_coefficient_cache"):
                sim.solver.set_coefficient_cache(False)
            key = f"{name}/{'rows' if rows else 'threads'}"
            arrays[f"{key}/dt"] = np.array([sim.step().dt for _ in range(steps)])
            arrays[f"{key}/x"] = sim.positions()
            arrays[f"{key}/v"] = sim.velocities()
            arrays[f"{key}/p"] = sim.pressure()
    np.savez(out, **arrays)


def _run_engine(engine_root: Path, device: str, steps: int, out: Path) -> float:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(engine_root), env.get("PYTHONPATH", "")])
    script = Path(__file__).resolve()
    cmd = [sys.executable, str(script), "--worker", str(out), "--device", device, "--steps", str(steps)]
    t = time.perf_counter()
    # both engines read this checkout's scenes/droplet_on_plate.toml: the same input
    subprocess.run(cmd, env=env, check=True, cwd=engine_root)
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--base", type=Path, required=False, help="checkout of the engine to compare with")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--tag", default="latest")
    ap.add_argument("--out", type=Path, default=None, help="folder for the JSON (default benchmarks/results)")
    ap.add_argument("--worker", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        worker(args.device, args.steps, args.worker)
        return 0
    if args.base is None or not (args.base / "dropsph_warp").is_dir():
        print(f"--base: {args.base} is not a checkout of the engine (no dropsph_warp/ in it)", file=sys.stderr)
        return 2
    from benchmarks.common import RESULTS, device_name, markdown_table, write_json

    with tempfile.TemporaryDirectory() as tmp:
        new, old = Path(tmp) / "new.npz", Path(tmp) / "base.npz"
        t_new = _run_engine(ROOT, args.device, args.steps, new)
        t_old = _run_engine(args.base.resolve(), args.device, args.steps, old)
        a, b = np.load(new), np.load(old)
        rows = []
        for name, _, _ in CASES:
            for form in ("threads", "rows"):
                key = f"{name}/{form}"
                diff = {q: float(np.abs(a[f"{key}/{q}"] - b[f"{key}/{q}"]).max()) for q in ("x", "v", "p", "dt")}
                same = all(np.array_equal(a[f"{key}/{q}"], b[f"{key}/{q}"]) for q in ("x", "v", "p", "dt"))
                row = {"case": name, "kernels": form, "bit_for_bit": same}
                rows.append(row | {f"max_d{q}": diff[q] for q in diff})
    print(markdown_table(rows, ["case", "kernels", "bit_for_bit", "max_dx", "max_dv", "max_dp", "max_ddt"]))
    data = {
        "device": device_name(args.device),
        "base": str(args.base),
        "steps": args.steps,
        "seconds": {"new": t_new, "base": t_old},
        "all_bit_for_bit": all(r["bit_for_bit"] for r in rows),
        "rows": rows,
    }
    path = write_json((args.out or RESULTS) / f"same_results_{args.tag}.json", data)
    print(f"all bit for bit: {data['all_bit_for_bit']}  ({data['device']}; wrote {path})")
    return 0 if data["all_bit_for_bit"] else 1


if __name__ == "__main__":
    sys.exit(main())
