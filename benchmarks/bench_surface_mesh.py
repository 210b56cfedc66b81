"""Surface mesh accuracy and cost: lattice sphere drops of R/dx = 6 ... 32 through :class:`SurfaceMesher`.

For each radius and each (cell, radius, smoothing) setting: the mesh volume against the liquid's N dx^3 and
the sphere's 4/3 pi R^3, the area against 4 pi R^2, closedness (every edge in exactly two faces), the
triangle count and the time of one ``mesh()`` call after a warm-up (grid splat + smoothing + marching
cubes + normals + copies back to the host).

    python -m benchmarks.bench_surface_mesh --device cpu            # this machine
    python -m benchmarks.bench_surface_mesh --device cuda --tag h100

Results: ``benchmarks/results/surface_mesh_<tag>.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from .common import RESULTS, device_name, markdown_table, write_json

SETTINGS = [  # (cell / dx, splat radius / dx, smoothing passes)
    (0.5, 2.0, 1),  # the scene defaults
    (0.5, 2.0, 0),
    (0.33, 2.0, 1),
    (1.0, 2.0, 1),
    (0.5, 1.5, 1),
]


def main(argv=None) -> dict:
    from dropsph_warp.io.usd_checks import mesh_edge_problems
    from dropsph_warp.sampling import lattice_offsets
    from dropsph_warp.surface_mesh import SurfaceMesher, mesh_area, mesh_volume

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--radii", type=float, nargs="+", default=[6, 8, 12, 16, 32], help="R / dx")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    dx = 2.5e-4
    rows = []
    for r_dx in args.radii:
        R = r_dx * dx
        x = lattice_offsets(R, dx, 3, cell_centred=True).astype(np.float32)
        for cell, radius, smoothing in SETTINGS:
            mesher = SurfaceMesher(dx, cell=cell, radius=radius, smoothing=smoothing, device=args.device)
            mesh = mesher.mesh(x)  # warm-up (compiles on the first call)
            wp.synchronize_device(args.device)
            t0 = time.perf_counter()
            for _ in range(args.repeat):
                mesh = mesher.mesh(x)
            wp.synchronize_device(args.device)
            dt = (time.perf_counter() - t0) / args.repeat
            v = mesh_volume(mesh.points, mesh.faces)
            rows.append(
                {
                    "R_over_dx": r_dx,
                    "particles": len(x),
                    "cell": cell,
                    "radius": radius,
                    "smoothing": smoothing,
                    "grid_nodes": int(np.prod(mesher.grid(x)[1])),
                    "triangles": len(mesh.faces),
                    "volume_over_Ndx3": v / (len(x) * dx**3),
                    "volume_over_sphere": v / (4.0 / 3.0 * np.pi * R**3),
                    "area_over_sphere": mesh_area(mesh.points, mesh.faces) / (4.0 * np.pi * R**2),
                    "closed": mesh_edge_problems(np.full(len(mesh.faces), 3), mesh.faces) is None,
                    "ms_per_mesh": 1e3 * dt,
                }
            )
    cols = ["R_over_dx", "particles", "cell", "radius", "smoothing", "grid_nodes", "triangles", "volume_over_Ndx3"]
    cols += ["volume_over_sphere", "area_over_sphere", "closed", "ms_per_mesh"]
    print(markdown_table(rows, cols))
    tag = args.tag or ("cpu" if args.device == "cpu" else "cuda")
    data = {"device": device_name(args.device), "warp": wp.config.version, "rows": rows}
    write_json(RESULTS / f"surface_mesh_{tag}.json", data)
    _plot(rows, RESULTS / f"surface_mesh_{tag}.png", data["device"])
    return data


def _plot(rows, path, device: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from dropsph_warp.io.atomic import atomic_open

    fig = Figure(figsize=(9.0, 3.4), dpi=110)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for cell, radius, smoothing in SETTINGS:
        sel = [r for r in rows if (r["cell"], r["radius"], r["smoothing"]) == (cell, radius, smoothing)]
        label = f"cell {cell} dx, radius {radius} dx, {smoothing} pass" + ("es" if smoothing != 1 else "")
        x = [r["R_over_dx"] for r in sel]
        ax1.plot(x, [r["volume_over_Ndx3"] for r in sel], marker="o", label=label)
        ax2.plot([r["particles"] for r in sel], [r["ms_per_mesh"] for r in sel], marker="o", label=label)
    ax1.axhspan(0.97, 1.03, color="0.9", zorder=0)
    ax1.set_xlabel("drop radius R / dx")
    ax1.set_ylabel("mesh volume / (N dx^3)")
    ax1.legend(fontsize=6)
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("particles")
    ax2.set_ylabel("ms per mesh")
    ax2.set_title(device, fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_open(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png")


if __name__ == "__main__":
    main()
