"""Steps per second of the default scene (droplet_on_plate) on each available device.

    python -m benchmarks.bench_default_scene [--devices cpu cuda:0] [--frames 6]

Prints a table and writes benchmarks/results/default_scene_<tag>.json.  The first frame (module
compilation/loading, neighbour-list allocation) is excluded from the timing.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import warp as wp

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "droplet_on_plate.toml"


def bench(device: str, frames: int, overrides: list[str]) -> dict:
    from dropsph_warp import Simulation

    sim = Simulation.from_scene(SCENE, device=device, overrides=overrides)
    sim.advance_frame()  # warm-up: compile/load modules
    wp.synchronize_device(device)
    steps0, it0 = sim.steps, sim.ppe_iterations_total
    t0 = time.perf_counter()
    for _ in range(frames):
        sim.advance_frame()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    steps = sim.steps - steps0
    return {
        "device": device,
        "card": device_name(device),
        "particles": sim.fluid_count,
        "boundary_particles": sim.model.boundary_count,
        "frames": frames,
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "particle_steps_per_s": steps * sim.fluid_count / wall,
        "mean_ppe_iterations": (sim.ppe_iterations_total - it0) / max(steps, 1),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--devices", nargs="*", default=None)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--tag", default="latest")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args(argv)
    wp.config.log_level = 30  # warnings and errors only (no per-module load lines)
    wp.init()
    devices = args.devices or (["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    rows = [bench(d, args.frames, args.overrides) for d in devices]
    print(
        markdown_table(
            rows,
            [
                "device",
                "card",
                "particles",
                "steps",
                "wall_s",
                "steps_per_s",
                "particle_steps_per_s",
                "mean_ppe_iterations",
            ],
        )
    )
    write_json(RESULTS / f"default_scene_{args.tag}.json", {"scene": str(SCENE.name), "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
