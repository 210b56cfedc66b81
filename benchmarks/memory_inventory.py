"""Where the device memory of a run goes: every Warp array a simulation holds, in bytes per fluid particle.

Issue 5 asks for at most 400 B of GPU memory per particle; the speed benchmark (bench_gpu_speed.py) measures
the device's memory in use around a whole size's timing, which also holds the other graph forms it times.
This script builds the same impact scene (ISPH, surface tension, contact angle, 20 fixed PPE sweeps), takes
two steps and lists what the engine itself holds (``resources.held_arrays``), grouped by owner, with the
neighbour list and the cached PPE coefficients (one entry per neighbour pair) apart from the per-particle
arrays. ``wp.HashGrid``'s own buffers are added as an estimate (16 B per particle + 8 B per cell).

    python -m benchmarks.memory_inventory [--device cuda:0] [--sizes 2e4 1e5] [--tag TAG]

Writes ``benchmarks/results/memory_inventory_<tag>.json`` and ``.png`` and prints a table.
"""

from __future__ import annotations

import argparse
import tempfile
from collections import defaultdict
from pathlib import Path

from benchmarks.bench_gpu_speed import PPE_SWEEPS, _scene_file
from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_results


def _owner(path: str) -> str:
    """The object an array hangs on (``sim.solver.terms[1].normals`` -> ``sim.solver.terms[1]``)."""
    return path.rsplit(".", 1)[0] if "." in path else path


def inventory(n_target: float, device: str, folder: Path) -> dict:
    import warp as wp

    from dropsph_warp import Simulation
    from dropsph_warp.resources import held_arrays
    from dropsph_warp.scene_parser import parse_scene

    sim = Simulation(parse_scene(_scene_file(n_target, folder)), device, fixed_ppe_iterations=PPE_SWEEPS)
    for _ in range(2):
        sim.step()
    wp.synchronize_device(device)
    arrays = held_arrays(sim)
    nf = sim.fluid_count
    total = sum(a.nbytes for a in arrays)
    # one entry per neighbour pair: the list itself and the PPE coefficients cached beside it (same length)
    index = sim.solver.neighbors.index
    slot_bytes = [a.nbytes for a in arrays if a.shape == tuple(index.shape) and a.dtype != "int32"]
    pair = {"neighbour index": index.size * 4 / nf, "cached a_ij": sum(slot_bytes) / nf}
    by_owner = defaultdict(int)
    for a in arrays:
        by_owner[_owner(a.path)] += a.nbytes
    grid = sim.solver.neighbors.grid
    grid_bytes = 0  # a CellGrid's arrays are in the inventory; a wp.HashGrid's are not arrays
    if isinstance(grid, wp.HashGrid):
        cells = grid._dim_x * grid._dim_y * grid._dim_z  # HashGrid keeps its dimensions private
        grid_bytes = 16 * sim.model.particle_count + 8 * cells  # point ids + cells (x2 for the sort), cell ranges
    return {
        "n_target": n_target,
        "fluid": nf,
        "boundary": sim.model.boundary_count,
        "arrays": len(arrays),
        "array_bytes": total,
        "bytes_per_fluid": total / nf,
        "pair_bytes_per_fluid": sum(pair.values()),
        **{f"{k.replace(' ', '_')}_bytes_per_fluid": v for k, v in pair.items()},
        "other_bytes_per_fluid": total / nf - sum(pair.values()),
        "neighbor_slots_per_fluid": sim.solver.neighbors.index.shape[0] / nf,
        "hash_grid_bytes_estimate_per_fluid": grid_bytes / nf,
        "by_owner_bytes_per_fluid": {k: v / nf for k, v in sorted(by_owner.items(), key=lambda kv: -kv[1])},
        "largest": [
            {"path": a.path, "bytes_per_fluid": a.nbytes / nf, "dtype": a.dtype, "shape": list(a.shape)}
            for a in arrays[:25]
        ],
    }


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    fig, ax = plt.subplots(figsize=(7, 4))
    labels = [f"{r['fluid']:,}" for r in rows]
    bottom = [0.0] * len(rows)
    for key, label in (
        ("neighbour_index_bytes_per_fluid", "neighbour index"),
        ("cached_a_ij_bytes_per_fluid", "cached a_ij"),
        ("other_bytes_per_fluid", "per-particle arrays"),
        ("hash_grid_bytes_estimate_per_fluid", "hash grid (estimate)"),
    ):
        vals = [r[key] for r in rows]
        ax.bar(labels, vals, bottom=bottom, label=label)
        bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
    ax.axhline(400, color="k", ls="--", lw=1, label="issue 5 target, 400 B")
    ax.set_xlabel("fluid particles")
    ax.set_ylabel("bytes per fluid particle")
    ax.set_title(f"Memory the engine holds ({result['card']})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--sizes", type=float, nargs="+", default=[2e4])
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    device = init_device(args.device)
    folder = Path(tempfile.mkdtemp())
    rows = [inventory(n, device, folder) for n in args.sizes]
    result = {"device": device, "card": device_name(device), "ppe_sweeps": PPE_SWEEPS, "rows": rows}
    cols = ["fluid", "boundary", "bytes_per_fluid", "neighbour_index_bytes_per_fluid", "cached_a_ij_bytes_per_fluid"]
    cols += ["other_bytes_per_fluid", "hash_grid_bytes_estimate_per_fluid", "neighbor_slots_per_fluid"]
    print(markdown_table(rows, cols))
    for r in rows:
        print(f"\nN = {r['fluid']}: by owner [B per fluid particle]")
        for owner, b in r["by_owner_bytes_per_fluid"].items():
            print(f"  {b:8.1f}  {owner}")
    tag = args.tag or ("gpu" if device.startswith("cuda") else "cpu")
    out = write_results(RESULTS, "memory_inventory", tag, result, plot)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
