"""Engine-core validation figures (no surface tension, no wetting) on one device.

    python -m benchmarks.validate_core [--device cpu]

Runs the validation cases of the test suite with the same scenes, overrides and step counts
(tests/test_hydrostatic.py, tests/test_droplet_impact.py, tests/test_neighbors.py) and reports the
measured figures instead of pass/fail:

- hydrostatic column 2D and 3D after 100 steps: pressure L2 error / (rho g H), bottom-row pressure
  error, max |u| / sqrt(g H), mean density error of the bulk (more than one support radius below the
  top), free-surface particles below H - 1.5 dx (should be 0), steps and wall time;
- Jacobi vs CG on the same state (one step of a smaller 2D column, cold start, tolerance 1e-4):
  iterations of each and the relative L2 difference of the pressures;
- a droplet falling on a plate, 2D and 3D, 8 frames: worst bulk and non-surface density errors,
  particles lost, minimum height of a particle centre above the plate / dx;
- the hash-grid neighbour list against the all-pairs search on a random 3D set: mismatched lists.

Wall times exclude module compilation (a warm-up step loads every kernel module first).
Prints a markdown table and writes benchmarks/results/validate_core_<device>.json (atomically).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from benchmarks.common import RESULTS, device_name, markdown_table, source_commit, write_json

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"

# The droplet cases and the density-error definition are the tests' own, so the figures cannot drift
# from what the tests check.
sys.path.insert(0, str(REPO / "tests"))
from test_droplet_impact import CASES as DROPLET_CASES  # noqa: E402
from test_droplet_impact import density_errors  # noqa: E402
from test_hydrostatic import RHO, G, H  # noqa: E402

HYDROSTATIC_STEPS = 100
# tests/test_hydrostatic.py::test_jacobi_and_cg_agree_and_cg_is_faster
SOLVER_COMPARISON = [
    "fluid.0.upper=[0.04, 0.05]",
    "numerics.pressure_tolerance=1e-4",
    "numerics.pressure_max_iterations=50000",
    "physics.viscosity=0.001",
]


def _scene(name: str, overrides=()):
    from dropsph_warp.spec import SceneSpec

    return SceneSpec.from_toml(SCENES / name, list(overrides))


def warm_up(device: str) -> float:
    """Compile or load every kernel module once (one step of a tiny column with each solver), so the
    wall times below measure stepping only. Returns the seconds it took."""
    from dropsph_warp import Simulation

    t0 = time.perf_counter()
    for solver in ("cg", "jacobi"):
        tiny = ["fluid.0.upper=[0.01, 0.01]", f"numerics.pressure_solver={solver}"]
        Simulation(_scene("hydrostatic_column_2d.toml", tiny), device).step()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def hydrostatic(dimension: int, device: str) -> dict:
    """The settled column of tests/test_hydrostatic.py::test_hydrostatic_column."""
    from dropsph_warp import Simulation

    sim = Simulation(_scene(f"hydrostatic_column_{dimension}d.toml"), device)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(HYDROSTATIC_STEPS):
        sim.step()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    dx = sim.spec.numerics.particle_spacing
    x, p, v, rho, fs = sim.positions(), sim.pressure(), sim.velocities(), sim.density(), sim.free_surface()
    p_ref = RHO * G * (H - x[:, 1])
    bottom = x[:, 1] < dx
    bulk = x[:, 1] < H - sim.spec.support_radius
    return {
        "case": f"hydrostatic_{dimension}d",
        "particles": sim.fluid_count,
        "pressure_l2_error": float(np.sqrt(np.mean((p - p_ref) ** 2)) / (RHO * G * H)),
        "bottom_pressure_error": float(abs(p[bottom].mean() - p_ref[bottom].mean()) / p_ref[bottom].mean()),
        "max_speed_over_sqrt_gH": float(np.linalg.norm(v, axis=1).max() / np.sqrt(G * H)),
        "bulk_density_error": float(abs(rho[bulk].mean() - RHO) / RHO),
        "free_surface_below_top": int(np.count_nonzero(fs & (x[:, 1] <= H - 1.5 * dx))),
        "free_surface_count": int(np.count_nonzero(fs)),
        "removed": sim.removed_count,
        "steps": sim.steps,
        "simulated_time_s": sim.time,
        "wall_s": wall,
    }


def solver_comparison(device: str) -> dict:
    """Jacobi and CG from the same state and cold start (the tests' Jacobi/CG agreement case)."""
    from dropsph_warp import Simulation

    out = {"case": "jacobi_vs_cg"}
    pressures = {}
    for solver in ("jacobi", "cg"):
        spec = _scene("hydrostatic_column_2d.toml", [*SOLVER_COMPARISON, f"numerics.pressure_solver={solver}"])
        sim = Simulation(spec, device)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        info = sim.step(dt=1.0e-3)
        wp.synchronize_device(device)
        out[f"{solver}_wall_s"] = time.perf_counter() - t0
        out[f"{solver}_iterations"] = info.ppe_iterations
        out[f"{solver}_residual"] = info.ppe_residual
        out[f"{solver}_converged"] = info.ppe_converged
        out["particles"] = sim.fluid_count
        pressures[solver] = sim.pressure()
    p_j, p_c = pressures["jacobi"], pressures["cg"]
    out["pressure_l2_difference"] = float(np.linalg.norm(p_j - p_c) / np.linalg.norm(p_c))
    return out


def droplet(case: str, device: str) -> dict:
    """tests/test_droplet_impact.py::test_droplet_falling_on_plate_conserves_volume, measured."""
    from dropsph_warp import Simulation

    scene, overrides = DROPLET_CASES[case]
    sim = Simulation(_scene(scene, overrides), device)
    n0 = sim.fluid_count
    h = sim.spec.support_radius
    dx = sim.spec.numerics.particle_spacing
    worst_bulk = worst_inner = 0.0
    min_height = np.inf
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(sim.spec.output.frames):
        sim.advance_frame()
        x, rho, fs = sim.positions(), sim.density(), sim.free_surface()
        bulk_err, bulk_count, inner_err = density_errors(x, rho, fs, h, sim.spec.physics.density)
        if bulk_count >= 50:  # as in the test: a thin film has no particle with a full support left
            worst_bulk = max(worst_bulk, bulk_err)
        worst_inner = max(worst_inner, inner_err)
        min_height = min(min_height, float(x[:, 1].min()))  # the plate's surface is y = 0
    wall = time.perf_counter() - t0
    return {
        "case": f"droplet_{case}",
        "particles": n0,
        "worst_bulk_density_error": float(worst_bulk),
        "worst_non_surface_density_error": float(worst_inner),
        "particles_lost": int(n0 - sim.fluid_count),
        "removed": sim.removed_count,
        "min_height_over_dx": min_height / dx,
        "frames": sim.frame,
        "steps": sim.steps,
        "simulated_time_s": sim.time,
        "wall_s": wall,
    }


def neighbours(device: str) -> dict:
    """Hash-grid list vs all-pairs on the random 3D set of tests/test_neighbors.py."""
    from dropsph_warp.neighbors import NeighborList, brute_force_neighbors

    rng = np.random.default_rng(7 + 3)
    pts = rng.uniform(-0.01, 0.01, size=(1500, 3))
    query, radius = len(pts) // 2, 0.0025
    nl = NeighborList(radius, 3, device)
    nl.build(wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device), query)
    got = nl.as_sets()
    want = brute_force_neighbors(pts, query, radius)
    return {
        "case": "neighbours_3d_random",
        "points": len(pts),
        "queries": query,
        "pairs": sum(len(s) for s in want),
        "mismatched_lists": sum(got[i] != want[i] for i in range(query)),
        "total_matches": int(nl.total == sum(len(s) for s in want)),
    }


# (case key, figure key, label, test bound) for the printed table
FIGURES = [
    ("hydrostatic_{d}", "particles", "fluid particles", ""),
    ("hydrostatic_{d}", "pressure_l2_error", "pressure L2 error / (rho g H)", "<= 0.02"),
    ("hydrostatic_{d}", "bottom_pressure_error", "bottom-row pressure error", "<= 0.02"),
    ("hydrostatic_{d}", "max_speed_over_sqrt_gH", "max abs(u) / sqrt(g H)", "<= 0.01"),
    ("hydrostatic_{d}", "bulk_density_error", "mean bulk density error", "<= 0.005"),
    ("hydrostatic_{d}", "free_surface_below_top", "free-surface particles below H - 1.5 dx", "0"),
    ("hydrostatic_{d}", "steps", "steps", ""),
    ("hydrostatic_{d}", "wall_s", "wall time [s]", ""),
    ("droplet_{d}", "particles", "fluid particles", ""),
    ("droplet_{d}", "worst_bulk_density_error", "worst bulk density error", "<= 0.01"),
    ("droplet_{d}", "worst_non_surface_density_error", "worst non-surface density error", "<= 0.01"),
    ("droplet_{d}", "particles_lost", "particles lost", "0"),
    ("droplet_{d}", "min_height_over_dx", "min height above the plate / dx", "> 0, < 1"),
    ("droplet_{d}", "steps", "steps (8 frames)", ""),
    ("droplet_{d}", "wall_s", "wall time [s]", ""),
]


def table(results: dict) -> str:
    rows = []
    for case, key, label, bound in FIGURES:
        r2, r3 = results[case.format(d="2d")], results[case.format(d="3d")]
        rows.append({"case": case.split("_")[0], "figure": label, "2D": r2[key], "3D": r3[key], "test bound": bound})
    s = results["jacobi_vs_cg"]
    rows.append(
        {
            "case": "jacobi vs cg",
            "figure": "iterations Jacobi / CG",
            "2D": f"{s['jacobi_iterations']} / {s['cg_iterations']}",
            "test bound": "CG < Jacobi",
        }
    )
    rows.append(
        {
            "case": "jacobi vs cg",
            "figure": "pressure L2 difference",
            "2D": s["pressure_l2_difference"],
            "test bound": "<= 0.01",
        }
    )
    nb = results["neighbours_3d_random"]
    rows.append(
        {
            "case": "neighbours",
            "figure": f"mismatched lists ({nb['queries']} queries, {nb['pairs']} pairs)",
            "3D": nb["mismatched_lists"],
            "test bound": "0",
        }
    )
    return markdown_table(rows, ["case", "figure", "2D", "3D", "test bound"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Engine-core validation figures (hydrostatics, solvers, impact).")
    ap.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N (default cpu)")
    args = ap.parse_args(argv)
    wp.config.log_level = 30  # warnings and errors only (no per-module load lines)
    wp.init()
    device = str(wp.get_device(args.device))
    t0 = time.perf_counter()
    warm = warm_up(device)
    results = {}
    for r in (
        hydrostatic(2, device),
        hydrostatic(3, device),
        solver_comparison(device),
        droplet("2d", device),
        droplet("3d", device),
        neighbours(device),
    ):
        results[r["case"]] = r
    total = time.perf_counter() - t0
    print(table(results))
    card = device_name(device)
    print(f"\n{card}; total {total:.1f} s")
    path = write_json(
        RESULTS / f"validate_core_{device.replace(':', '')}.json",
        {
            "device": device,
            "card": card,
            "warp": wp.config.version,
            "python": platform.python_version(),
            "commit": source_commit(),
            "total_wall_s": total,
            "warm_up_s": warm,
            "results": results,
        },
    )
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
