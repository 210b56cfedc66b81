"""PNG previews of the DropSPH paper's seed scenes (Fig. 2 bounce, Fig. 1 coalescence and break-up).

    python -m benchmarks.render_seed_previews [--device cpu|cuda:0] [--reduced] [--scenes NAME ...]

Runs each scene of scenes/seed_*.toml on the chosen Warp device (``--reduced``: with the overrides of
tests/test_seed_scenes.py, cheap enough for the CPU) and draws the fluid at chosen times with
``dropsph_warp.preview.render_preview`` (coloured by speed; 3D scenes as the side view of the slab
|z - z_c| < 2 dx plus a 3D scatter row), writing ``benchmarks/results/previews/<scene>.png``.
Prints per output frame the droplet count (connected components at 1.5 dx), the centre-of-mass height
and vertical velocity and the lowest particle.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name

SCENES = Path(__file__).resolve().parents[1] / "scenes"
OUT = RESULTS / "previews"

# scene -> (times to draw [s], overrides of the reduced run; the same as tests/test_seed_scenes.py)
PREVIEWS = {
    "seed_fig2_bounce": ([0.030, 0.040, 0.090, 0.100], ["numerics.particle_spacing=2.0e-3", "output.frames=110"]),
    "seed_fig1_coalescence": ([0.0, 0.001, 0.002, 0.005, 0.015, 0.030, 0.060], ["output.frames=30"]),
    "seed_fig1_breakup": ([0.0, 0.002, 0.004, 0.007, 0.010, 0.015, 0.020], []),
}


def run_scene(name: str, device: str, reduced: bool, times: list[float]) -> dict:
    import dropsph_warp as dw
    from dropsph_warp.metrics import center_of_mass, connected_components

    overrides = PREVIEWS[name][1] if reduced else []
    sim = dw.Simulation.from_scene(SCENES / f"{name}.toml", device=device, overrides=overrides)
    n0 = sim.fluid_count
    spec = sim.spec
    dx = spec.numerics.particle_spacing
    fps = spec.output.fps
    want = {int(round(t * fps)) for t in times if int(round(t * fps)) <= spec.output.frames}
    solids = sim.solid_positions()
    frames, rows = [], []

    def record():
        x, v = sim.positions(), sim.velocities()[: sim.fluid_count]
        _, counts = connected_components(x, 1.5 * dx)
        com = center_of_mass(x, 1.0)
        largest = int(counts[0]) if len(counts) else 0
        rows.append(
            f"  t = {sim.time * 1e3:6.1f} ms  droplets {len(counts):3d} (largest {largest:5d})"
            f"  com_y = {com[1] * 1e3:7.3f} mm  vy = {v[:, 1].mean():+.3f} m/s  y_min = {x[:, 1].min() / dx:5.2f} dx"
        )
        if sim.frame in want:
            frames.append(
                {"time": sim.time, "positions": x, "speed": np.linalg.norm(v, axis=1), "solid_positions": solids}
            )

    start = time.perf_counter()
    record()
    for _ in range(max(want)):
        sim.advance_frame()
        record()
    wall = time.perf_counter() - start
    return {"sim": sim, "frames": frames, "rows": rows, "wall_s": wall, "n0": n0}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="Warp device: cpu or cuda:0 (default cpu)")
    ap.add_argument("--reduced", action="store_true", help="the reduced settings of tests/test_seed_scenes.py")
    ap.add_argument("--scenes", nargs="*", default=list(PREVIEWS), choices=list(PREVIEWS))
    ap.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT})")
    ap.add_argument("--every", type=int, default=5, help="print every n-th frame (default 5)")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.log_level = 30
    wp.init()
    from dropsph_warp.preview import render_preview

    print(f"device: {device_name(args.device)}; {'reduced' if args.reduced else 'full'} settings")
    for name in args.scenes:
        times = PREVIEWS[name][0]
        res = run_scene(name, args.device, args.reduced, times)
        sim = res["sim"]
        spec = sim.spec
        print(
            f"{name}: {res['n0']} particles (dx = {spec.numerics.particle_spacing * 1e3:g} mm), "
            f"{sim.steps} steps to {sim.time * 1e3:.0f} ms in {res['wall_s']:.1f} s, removed {sim.removed_count}"
        )
        print("\n".join(res["rows"][:: args.every]))
        wall = spec.solids[0] if spec.solids else None
        path = render_preview(
            res["frames"],
            args.out / f"{name}.png",
            dimension=spec.dimension,
            dx=spec.numerics.particle_spacing,
            wall_point=None if wall is None else wall.point,
            wall_normal=None if wall is None else wall.normal,
            title=(
                f"{name} ({'reduced, ' if args.reduced else ''}dx = {spec.numerics.particle_spacing * 1e3:g} mm, "
                f"{res['n0']} particles, {args.device})"
            ),
            scatter3d=spec.dimension == 3,
            dpi=90,
        )
        print(f"  -> {path} ({path.stat().st_size / 1024:.0f} kB)")


if __name__ == "__main__":
    main()
