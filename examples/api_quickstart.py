"""Python API quickstart, shown in full in the README (tests/test_readme_example.py keeps the two equal).

python examples/api_quickstart.py [SCENE.toml] [--device cpu] [--frames 3] [--out out/quickstart.usdc]
"""

import argparse
from importlib import resources

import numpy as np

import dropsph_warp as dw
from dropsph_warp.io.usd_cache import UsdCacheWriter


def main(scene=None, device=None, frames=3, out="out/quickstart.usdc", overrides=()):
    """Run ``frames`` frames of ``scene`` (default: the built-in droplet_on_plate.toml) and write ``out``."""
    if scene is None:
        scene = resources.files("dropsph_warp.scenes") / "droplet_on_plate.toml"
    sim = dw.Simulation.from_scene(scene, device=device, overrides=list(overrides))
    print(f"{sim.spec.name}: {sim.fluid_count} fluid particles on {sim.device}")

    spec = sim.spec
    with UsdCacheWriter(out, spec.output.fps, spec.particle_radius, solid_positions=sim.solid_positions()) as usd:

        def write_frame():
            usd.add_frame(
                sim.frame,  # the USD time code is the frame number
                sim.positions(),  # (N, 3) float32 [m]
                sim.velocities(),  # (N, 3) float32 [m/s]
                sim.ids(),  # (N,) int64, stable per particle
                density=sim.density(),  # (N,) [kg/m^3]
                pressure=sim.pressure(),  # (N,) [Pa]
                free_surface=sim.free_surface().astype(np.int32),  # (N,) bool -> 0/1
            )

        write_frame()
        for _ in range(frames):
            steps = sim.advance_frame()  # adaptive steps; the last one lands on the frame time
            write_frame()
            x, rho, fs = sim.positions(), sim.density(), sim.free_surface()
            print(
                f"frame {sim.frame}: t = {sim.time * 1e3:.2f} ms, {steps} steps, lowest particle at "
                f"{x[:, 1].min() * 1e3:.3f} mm, mean non-surface density {rho[~fs].mean():.1f} kg/m^3, "
                f"{fs.sum()} on the free surface"
            )

    more = sim.advance(0.5 * sim.frame_duration)  # advance by a duration [s] instead of a frame
    print(f"{more} more steps to t = {sim.time * 1e3:.2f} ms; {sim.removed_count} particles left the domain")
    return {"frames": sim.frame, "steps": sim.steps, "time": sim.time, "min_height": float(sim.positions()[:, 1].min())}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="dropsph-warp Python API quickstart")
    ap.add_argument("scene", nargs="?", default=None, help="scene file (default: the built-in droplet_on_plate)")
    ap.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: Warp's default)")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--out", default="out/quickstart.usdc")
    args = ap.parse_args()
    main(args.scene, args.device, args.frames, args.out)
