"""Mesh colliders: sampling cost and agreement with the analytic solids, and a drop sliding down the leaf.

    python -m benchmarks.mesh_colliders [--device cpu|cuda:0] [--quick] [--tag cpu]

1. Sampling: wall particles of the leaf (scenes/assets/leaf.obj, tilted 20 deg) at several spacings and
   the time ``sample_solids`` takes (wp.Mesh built and queried on the CPU, float64 refinement on the host);
   a tilted mesh plate and a closed box mesh against the analytic plane and box (particle counts, largest
   position / depth / normal differences).
2. Sliding: scenes/drop_on_leaf.toml on ``--device``, the leaf replaced in turn by the analytic plane of the
   same tilt and by a tilted mesh plate: the drop's downhill displacement and speed per frame against
   frictionless sliding (g sin(alpha) t), and the closest approach of any fluid particle to the surface.

Prints tables and writes benchmarks/results/mesh_colliders_<tag>.json and .png (speed vs time).
``--quick`` uses dx = 0.3 mm and 15 frames (the CPU figures in the README); the default dx = 0.2 mm.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "drop_on_leaf.toml"
TILT = 20.0  # deg, as in the scene


def _spec(text: str, folder: Path, overrides=()):
    from dropsph_warp.spec import SceneSpec

    path = folder / "scene.toml"
    path.write_text(text)
    return SceneSpec.from_toml(path, list(overrides))


def _with_solid(solid: str, center: str | None = None) -> str:
    """The scene text with its [[solid]] replaced by ``solid`` (and the drop moved to ``center``)."""
    head = SCENE.read_text().split("[[solid]]")[0]
    if center is not None:
        head = head.replace("center = [0.00087941, 0.00196955, 0.0]", f"center = {center}")
    return head + '[[solid]]\nname = "leaf"\ncontact_angle = 100.0\n' + solid


def _variants(folder: Path) -> dict[str, str]:
    """Scene texts: the leaf, the analytic plane of the same tilt, a tilted mesh plate (a 4 cm quad)."""
    a = math.radians(TILT)
    n = (-math.sin(a), math.cos(a))
    h = 0.02
    (folder / "plate.obj").write_text(f"v {-h} 0 {-h}\nv {h} 0 {-h}\nv {h} 0 {h}\nv {-h} 0 {h}\nf 1 3 2\nf 1 4 3\n")
    rotate = f"rotate = [0.0, 0.0, {TILT}]\n"
    return {
        "leaf (mesh)": _with_solid(f'shape = "mesh"\nfile = "{SCENE.parent / "assets" / "leaf.obj"}"\n' + rotate),
        "plane (analytic)": _with_solid(
            f'shape = "plane"\npoint = [0.0, 0.0, 0.0]\nnormal = [{n[0]!r}, {n[1]!r}, 0.0]\n'
        ),
        "plate (mesh)": _with_solid(f'shape = "mesh"\nfile = "{folder / "plate.obj"}"\n' + rotate),
    }


def _sorted(b):
    order = np.lexsort(np.round(b.positions * 1e7).T)
    return b.positions[order], b.normals[order], b.depths[order]


def sampling_study(folder: Path, spacings) -> tuple[list[dict], list[dict]]:
    from dropsph_warp.sampling import sample_solids

    texts = _variants(folder)
    rows = []
    for dx in spacings:
        spec = _spec(texts["leaf (mesh)"], folder, [f"numerics.particle_spacing={dx}"])
        sample_solids(spec.solids, spec.domain, dx, spec.support_radius, 3)  # warm-up (kernel load)
        t0 = time.perf_counter()
        b = sample_solids(spec.solids, spec.domain, dx, spec.support_radius, 3)
        rows.append(
            {
                "solid": "leaf (1536 triangles)",
                "dx_mm": dx * 1e3,
                "wall_particles": len(b.positions),
                "sampling_s": time.perf_counter() - t0,
            }
        )
    pairs = []
    dx = 2.5e-4
    plane = _spec(texts["plane (analytic)"], folder, [f"numerics.particle_spacing={dx}"])
    plate = _spec(texts["plate (mesh)"], folder, [f"numerics.particle_spacing={dx}"])
    lo, hi = np.array([-0.004, -0.003, -0.004]), np.array([0.004, -0.001, 0.004])
    corners = lo + np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)]) * (hi - lo)
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    tris = [t for q in quads for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]])]
    (folder / "box.obj").write_text(
        "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in corners.tolist())
        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris)
    )
    centre = "[0.0, 0.002, 0.0]"
    box = _spec(_with_solid(f'shape = "box"\nlower = {lo.tolist()}\nupper = {hi.tolist()}\n', centre), folder)
    boxm = _spec(_with_solid(f'shape = "mesh"\nfile = "{folder / "box.obj"}"\n', centre), folder)
    for name, (ref, test) in {"tilted plate vs plane": (plane, plate), "box mesh vs box": (box, boxm)}.items():
        a = _sorted(sample_solids(ref.solids, ref.domain, dx, ref.support_radius, 3))
        b = _sorted(sample_solids(test.solids, test.domain, dx, test.support_radius, 3))
        row = {"pair": name, "dx_mm": dx * 1e3, "particles": f"{len(a[0])} / {len(b[0])}"}
        if len(a[0]) == len(b[0]):
            row["max_dx_position_m"] = float(np.abs(a[0] - b[0]).max())
            row["max_d_depth_m"] = float(np.abs(a[2] - b[2]).max())
            row["normals_differing"] = int((np.abs(a[1] - b[1]).max(axis=1) > 1e-6).sum())
        pairs.append(row)
    return rows, pairs


def sliding_study(folder: Path, device: str, dx: float, frames: int) -> dict:
    from dropsph_warp import Simulation
    from dropsph_warp.mesh_solids import mesh_geometry, mesh_signed_distance

    a = math.radians(TILT)
    down = np.array([-math.cos(a), -math.sin(a), 0.0])
    out = {}
    for name, text in _variants(folder).items():
        spec = _spec(text, folder, [f"numerics.particle_spacing={dx}", f"output.frames={frames}"])
        sim = Simulation(spec, device)
        solid = spec.solids[0]
        geo = mesh_geometry(solid) if solid.shape == "mesh" else None
        n = np.array(solid.normal) if solid.shape == "plane" else None
        x0 = sim.positions().astype(np.float64).mean(axis=0)
        series = {"time_s": [], "downhill_m": [], "speed_m_s": [], "min_gap_dx": [], "particles": []}
        t0 = time.perf_counter()
        for _ in range(frames):
            sim.advance_frame()
            x = sim.positions().astype(np.float64)
            gap = mesh_signed_distance(geo, x, 10 * dx)[0].min() if geo is not None else (x @ n).min()
            series["time_s"].append(sim.time)
            series["downhill_m"].append(float((x.mean(axis=0) - x0) @ down))
            series["speed_m_s"].append(float(sim.velocities().astype(np.float64).mean(axis=0) @ down))
            series["min_gap_dx"].append(float(gap / dx))
            series["particles"].append(len(x))
        series.update(
            fluid=sim.fluid_count, walls=sim.model.boundary_count, steps=sim.steps, wall_s=time.perf_counter() - t0
        )
        out[name] = series
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true", help="dx = 0.3 mm, 15 frames (CPU)")
    ap.add_argument("--frames", type=int, default=15)
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    wp.config.log_level = 30
    wp.init()
    dx = 3.0e-4 if args.quick else 2.0e-4
    tag = args.tag or ("cpu-quick" if args.quick else str(args.device).replace(":", ""))
    g_sin = 9.81 * math.sin(math.radians(TILT))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sampling, pairs = sampling_study(folder, [4e-4, 2e-4, 1e-4] if not args.quick else [4e-4, 2e-4])
        sliding = sliding_study(folder, args.device, dx, args.frames)
    print(f"## sampling (CPU, {device_name('cpu')})")
    print(markdown_table(sampling, ["solid", "dx_mm", "wall_particles", "sampling_s"]))
    print()
    print(
        markdown_table(pairs, ["pair", "dx_mm", "particles", "max_dx_position_m", "max_d_depth_m", "normals_differing"])
    )
    rows = []
    for name, s in sliding.items():
        t = s["time_s"][-1]
        rows.append(
            {
                "surface": name,
                "fluid / walls": f"{s['fluid']} / {s['walls']}",
                "t_ms": t * 1e3,
                "downhill_mm": s["downhill_m"][-1] * 1e3,
                "frictionless_mm": 0.5 * g_sin * t * t * 1e3,
                "speed_m_s": s["speed_m_s"][-1],
                "frictionless_m_s": g_sin * t,
                "min_gap_dx": min(s["min_gap_dx"]),
                "lost": s["particles"][0] - s["particles"][-1],
                "steps": s["steps"],
                "wall_s": s["wall_s"],
            }
        )
    print(f"\n## sliding down a {TILT:g} deg tilt, dx = {dx * 1e3:g} mm, on {args.device} ({device_name(args.device)})")
    cols = ["surface", "fluid / walls", "t_ms", "downhill_mm", "frictionless_mm", "speed_m_s", "frictionless_m_s"]
    print(markdown_table(rows, cols + ["min_gap_dx", "lost", "steps", "wall_s"]))
    result = {
        "device": args.device,
        "card": device_name(args.device),
        "dx": dx,
        "tilt_deg": TILT,
        "sampling": sampling,
        "pairs": pairs,
        "sliding": sliding,
        "summary": rows,
    }
    path = write_json(RESULTS / f"mesh_colliders_{tag}.json", result)
    print(f"\nwrote {path}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from dropsph_warp.io.atomic import atomic_open

        fig, ax = plt.subplots(figsize=(6, 4))
        for name, s in sliding.items():
            ax.plot(np.array(s["time_s"]) * 1e3, s["speed_m_s"], marker="o", ms=3, label=name)
        t = np.linspace(0.0, sliding["leaf (mesh)"]["time_s"][-1], 50)
        ax.plot(t * 1e3, g_sin * t, "k--", label="frictionless g sin(alpha) t")
        ax.set(xlabel="t [ms]", ylabel="downhill speed of the drop [m/s]", title=f"drop_on_leaf, dx = {dx * 1e3:g} mm")
        ax.legend()
        fig.tight_layout()
        with atomic_open(RESULTS / f"mesh_colliders_{tag}.png", "wb", encoding=None) as f:
            fig.savefig(f, format="png", dpi=110)
        print(f"wrote {RESULTS / f'mesh_colliders_{tag}.png'}")
    except ImportError:
        print("(matplotlib missing: no PNG)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
