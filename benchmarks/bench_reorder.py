"""Cell-order reordering (``numerics.reorder_particles``): step throughput after a splash has mixed the particles.

    python -m benchmarks.bench_reorder [--device cuda:0] [--spacing 1.6e-4 1.25e-4] [--mix-frames 6] [--frames 3]

The default scene (droplet_on_plate.toml, a 4 mm drop at 1 m/s, 1 ms frames) runs ``--mix-frames`` frames, so
the sampled lattice order has been scrambled by the impact, then ``--frames`` more are timed, with and without
the reorder, each configuration twice in alternation (fresh simulations; the reorder's own cost, once per frame,
is inside the timing).  Prints a table; writes benchmarks/results/reorder_<tag>.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "droplet_on_plate.toml"


def timed_run(spacing: float, reorder: bool, device: str, mix_frames: int, frames: int) -> dict:
    import warp as wp

    from dropsph_warp import Simulation

    flag = "true" if reorder else "false"
    sim = Simulation.from_scene(
        SCENE, device=device, overrides=[f"numerics.particle_spacing={spacing}", f"numerics.reorder_particles={flag}"]
    )
    for _ in range(mix_frames):
        sim.advance_frame()
    wp.synchronize_device(device)
    s0, t0 = sim.steps, time.perf_counter()
    for _ in range(frames):
        sim.advance_frame()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    steps = sim.steps - s0
    return {
        "spacing": spacing,
        "reorder": reorder,
        "particles": sim.fluid_count,
        "steps": steps,
        "wall_s": wall,
        "particle_steps_per_s": sim.fluid_count * steps / wall,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--spacing", type=float, nargs="+", default=[1.6e-4])
    ap.add_argument("--mix-frames", type=int, default=6)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    device = args.device or str(wp.get_device())
    rows = []
    for spacing in args.spacing:
        for reorder in (False, True, False, True):
            row = timed_run(spacing, reorder, device, args.mix_frames, args.frames)
            rows.append(row)
            print(
                f"dx={spacing:g} reorder={reorder}: {row['particles']} particles, {row['steps']} steps, "
                f"{row['wall_s']:.2f} s, {row['particle_steps_per_s']:.3g} particle-steps/s",
                flush=True,
            )
        best = {
            r: max(x["particle_steps_per_s"] for x in rows if x["spacing"] == spacing and x["reorder"] == r)
            for r in (False, True)
        }
        print(f"dx={spacing:g}: reordered / plain (best of two) = {best[True] / best[False]:.3f}")
    print(markdown_table(rows, ["spacing", "particles", "reorder", "steps", "wall_s", "particle_steps_per_s"]))
    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    out = write_json(
        RESULTS / f"reorder_{tag}.json",
        {"device": device_name(device), "mix_frames": args.mix_frames, "frames": args.frames, "runs": rows},
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
