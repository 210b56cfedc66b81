"""A TD's loop: load a scene, override the surface tension sigma and the contact angle theta, run each
variant, write its USD cache (value clips, with the liquid surface mesh), check it, and collect a table.

    python examples/td_loop.py --device cuda --sigma 0.03 0.07 --theta 60 120

Each variant is one call of the public API (``dropsph_warp.run_scene``) on a scene built with string
overrides, the same ``section.key=value`` strings as ``dropsph run --set``. Outputs: ``out/td_loop/<name>/``.
(The contact angle is stored and written to the USD stage; the wetting model that uses it is still
experimental, see the README.)
"""

from __future__ import annotations

import argparse
import json
from importlib import resources
from pathlib import Path

import dropsph_warp as dw


def main(scene=None, device=None, sigmas=(0.03, 0.07), thetas=(60.0, 120.0), frames=8, out="out/td_loop", extra=()):
    """Run every (sigma [N/m], theta [deg]) pair of ``scene`` for ``frames`` frames; returns one row per run."""
    if scene is None:
        scene = resources.files("dropsph_warp.scenes") / "droplet_on_plate.toml"
    rows = []
    for sigma in sigmas:
        for theta in thetas:
            name = f"sigma{sigma:g}_theta{theta:g}"
            cache = Path(out) / name / "drop.usdc"
            overrides = [
                f"physics.surface_tension={sigma}",
                'physics.surface_tension_model="laplace_pressure"',
                "physics.viscosity=0.05",  # the Laplace-pressure model needs mu/sqrt(rho sigma dx) >~ 0.1
                f"solid.0.contact_angle={theta}",
                f"output.frames={frames}",
                'output.layout="clips"',  # one file per frame: memory stays flat, a killed run keeps its frames
                'output.primvars=["speed", "pressure", "droplet_id", "wetness"]',
                "output.mesh=true",
                *extra,
            ]
            spec = dw.SceneSpec.from_toml(scene, overrides)  # validated: a bad value is one clear SceneError
            result = dw.run_scene(spec, device=device, progress=False, out=str(cache))
            problems = dw.validate_cache(result.usd_path, velocity_rtol=None)
            last = dw.read_frames(result.usd_path)[-1]
            metrics = json.loads(result.metrics_path.read_text())["frames"][-1]
            rows.append(
                {
                    "variant": name,
                    "frames": result.frames,
                    "steps": result.steps,
                    "particles": len(last["positions"]),
                    "droplets": int(last["primvars"]["droplet_id"].max()) + 1 if len(last["positions"]) else 0,
                    "spread_mm": 1e3 * (metrics.get("spread_diameter") or 0.0),
                    "valid": not problems,
                    "cache": str(result.usd_path),
                }
            )
            print(f"{name}: {result.steps} steps, {rows[-1]['droplets']} droplets, valid USD: {not problems}")
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="sigma x theta loop over a scene, one USD cache per variant")
    ap.add_argument("scene", nargs="?", default=None, help="scene file (default: the built-in droplet_on_plate)")
    ap.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0")
    ap.add_argument("--sigma", type=float, nargs="+", default=[0.03, 0.07], help="surface tensions [N/m]")
    ap.add_argument("--theta", type=float, nargs="+", default=[60.0, 120.0], help="contact angles [deg]")
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--out", default="out/td_loop")
    args = ap.parse_args()
    for row in main(args.scene, args.device, args.sigma, args.theta, args.frames, args.out):
        print(row)
