"""The DropSPH paper's seed scenes (Fig. 1 coalescence and break-up, Fig. 2 bounce), reduced, on the CPU.

Each scene in scenes/ is run once per module (CPU device) with the overrides below, and the events are
checked on the fluid particles of every output frame: droplets are connected components at 1.5 dx
(``dropsph_warp.metrics.connected_components``), the height is the centre of mass above the plate.

Reductions (why the test is cheaper than the scene files):

- ``seed_fig2_bounce.toml``: dx 1.1 mm -> 2 mm (R/dx 9.1 -> 5, 3112 -> 552 particles) and 150 -> 110
  frames (1 ms each); physics unchanged (sigma = 3 N/m, mu = 0.2 Pa s, 0.5 m/s from 5 mm up).
- ``seed_fig1_coalescence.toml``: the scene as it is (2D, R/dx = 10, 632 particles), 60 -> 30 frames.
- ``seed_fig1_breakup.toml``: the scene as it is (2D, R/dx = 10, 316 particles, 40 frames of 0.5 ms).

Every scene also has to keep its particles finite, above the plate (y > 0: the plate's surface) and
at the rest density: the mean density of the particles that are not on the free surface (and, where
at least 20 exist, of those more than one support radius from it) within 3% of rho0.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import load_scene
from scipy.spatial import cKDTree

from dropsph_warp import Simulation
from dropsph_warp.metrics import center_of_mass, connected_components

DENSITY_TOLERANCE = 0.03  # relative

CASES = {
    "fig2_bounce": ("seed_fig2_bounce.toml", ["numerics.particle_spacing=2.0e-3", "output.frames=110"]),
    "fig1_coalescence": ("seed_fig1_coalescence.toml", ["output.frames=30"]),
    "fig1_breakup": ("seed_fig1_breakup.toml", []),
}


def _frame_record(sim: Simulation) -> dict:
    spec = sim.spec
    dx = spec.numerics.particle_spacing
    x, v, rho, fs = sim.positions(), sim.velocities()[: sim.fluid_count], sim.density(), sim.free_surface()
    labels, counts = connected_components(x, 1.5 * dx)
    com = center_of_mass(x, 1.0)  # every fluid particle has the same mass
    inner = ~fs
    rho0 = spec.physics.density
    non_surface_err = abs(float(rho[inner].mean()) / rho0 - 1.0) if inner.any() else 0.0
    bulk_err = None
    if fs.any() and inner.any():
        dist, _ = cKDTree(x[fs]).query(x[inner])
        bulk = dist > spec.support_radius
        if bulk.sum() >= 20:
            bulk_err = abs(float(rho[inner][bulk].mean()) / rho0 - 1.0)
    return {
        "time": sim.time,
        "n": int(x.shape[0]),
        "finite": bool(np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(rho).all()),
        "counts": counts,
        "com_height": float(com[1]),  # the plate is y = 0 with normal +y in every seed scene
        "com_vy": float(v[:, 1].mean()),
        "min_height": float(x[:, 1].min()),
        "main_min_height": float(x[labels == 0, 1].min()),
        "non_surface_err": non_surface_err,
        "bulk_err": bulk_err,
    }


def _run(case: str) -> dict:
    scene, overrides = CASES[case]
    sim = Simulation(load_scene(scene, *overrides), "cpu")
    start = time.perf_counter()
    frames = [_frame_record(sim)]
    for _ in range(sim.spec.output.frames):
        sim.advance_frame()
        frames.append(_frame_record(sim))
    return {
        "frames": frames,
        "dx": sim.spec.numerics.particle_spacing,
        "n0": frames[0]["n"],
        "removed": sim.removed_count,
        "steps": sim.steps,
        "wall_s": time.perf_counter() - start,
    }


@pytest.fixture(scope="module")
def runs():
    return {}


def _get(runs: dict, case: str) -> dict:
    if case not in runs:
        runs[case] = _run(case)
    return runs[case]


def _table(run: dict, every: int = 1) -> str:
    dx = run["dx"]
    rows = []
    for f in run["frames"][::every]:
        c = f["counts"]
        rows.append(
            f"t={f['time'] * 1e3:6.1f} ms  com_y={f['com_height'] * 1e3:6.2f} mm  vy={f['com_vy']:+.3f} m/s  "
            f"y_min={f['min_height'] / dx:5.2f} dx  droplets={len(c)} (largest {c[0] if len(c) else 0})"
        )
    return "\n".join(rows)


@pytest.mark.parametrize("case", sorted(CASES))
def test_seed_scene_stays_finite_above_plate_at_rest_density(runs, case):
    run = _get(runs, case)
    frames = run["frames"]
    print(f"{case}: {run['n0']} particles, {run['steps']} steps in {run['wall_s']:.1f} s")
    for f in frames:
        assert f["finite"], f"non-finite particle data at t = {f['time']:.4f} s"
        assert f["min_height"] > 0.0, f"a particle crossed the plate at t = {f['time']:.4f} s"
    worst = max(frames, key=lambda f: f["non_surface_err"])
    worst_ns = worst["non_surface_err"]
    bulk = [f["bulk_err"] for f in frames if f["bulk_err"] is not None]
    worst_bulk = max(bulk) if bulk else 0.0
    print(
        f"  worst non-surface density error {worst_ns:.4f} (t = {worst['time'] * 1e3:.1f} ms), worst bulk density "
        f"error {f'{worst_bulk:.4f}' if bulk else 'n/a (no particle a support radius inside)'} over {len(bulk)} frames"
    )
    assert worst_ns <= DENSITY_TOLERANCE
    assert worst_bulk <= DENSITY_TOLERANCE


def test_fig2_drop_bounces_off_the_plate(runs):
    run = _get(runs, "fig2_bounce")
    frames, dx, n0 = run["frames"], run["dx"], run["n0"]
    print(_table(run, every=5))
    h = np.array([f["com_height"] for f in frames])
    vy = np.array([f["com_vy"] for f in frames])
    radius = load_scene(CASES["fig2_bounce"][0]).fluids[0].radius
    # first contact: the lowest particle centre within 1.5 dx of the plate (1 dx above the resting row)
    contact = next(k for k, f in enumerate(frames) if f["min_height"] < 1.5 * dx)
    assert frames[contact]["time"] < 0.03, "the drop must touch the plate before 30 ms"
    assert np.all(vy[: contact + 1] < 0.0), "the drop falls until it touches the plate"
    # the bounce: after contact the COM stops, turns round (vy > 0) and rises well above its lowest point; the
    # first turnaround is that lowest point (the landing after the bounce may settle lower as the drop spreads)
    up = contact + int(np.argmax(vy[contact:] > 0.0))
    assert vy[up] > 0.0, "the centre of mass never turns round after contact"
    low = contact + int(np.argmin(h[contact : up + 1]))
    rising = low + int(np.argmax(vy[low:] > 0.05))
    assert vy[rising] > 0.05, "the centre of mass never moves up after contact"
    down = rising + int(np.argmax(vy[rising:] < 0.0))  # the first fall after the rebound
    apex = low + int(np.argmax(h[low : down + 1]))
    print(
        f"contact {frames[contact]['time'] * 1e3:.0f} ms (com {h[contact] * 1e3:.2f} mm), lowest "
        f"{frames[low]['time'] * 1e3:.0f} ms ({h[low] * 1e3:.2f} mm), apex {frames[apex]['time'] * 1e3:.0f} ms "
        f"({h[apex] * 1e3:.2f} mm), max upward com velocity {vy[low:].max():.3f} m/s"
    )
    assert h[apex] - h[low] > 0.3 * radius, "the rebound must lift the centre of mass by more than 0.3 R"
    # the main drop leaves the plate (lowest particle of the largest droplet more than dx up)
    lifted = [f["main_min_height"] / dx for f in frames[low : apex + 1]]
    print(f"highest lowest-particle height of the main drop between lowest point and apex: {max(lifted):.2f} dx")
    assert max(lifted) > 1.0, "the main drop never leaves the plate"
    # and it comes back: falling again, well below the apex, before the end
    assert apex < len(frames) - 1 and vy[apex + 1 :].min() < -0.05, "the drop does not come back down"
    assert h[apex + 1 :].min() < h[apex] - 0.2 * radius
    # one drop throughout (a few stray particles may be shed)
    largest = min(int(f["counts"][0]) for f in frames)
    print(f"largest droplet kept >= {largest} of {n0} particles; removed {run['removed']}")
    assert largest >= 0.9 * n0


def test_fig1_two_drops_coalesce(runs):
    run = _get(runs, "fig1_coalescence")
    frames = run["frames"]
    print(_table(run, every=3))
    counts = [len(f["counts"]) for f in frames]
    print("droplets per frame:", counts)
    assert counts[0] == 2, "the two drops must start apart (more than 1.5 dx between them)"
    assert frames[0]["counts"].tolist() == [frames[0]["n"] // 2] * 2
    merged = next(k for k, c in enumerate(counts) if c == 1)
    print(f"one drop from t = {frames[merged]['time'] * 1e3:.0f} ms")
    assert all(c == 1 for c in counts[-10:]), "the merged drop must stay one drop over the last 10 frames"
    assert frames[-1]["n"] == run["n0"]


def test_fig1_drop_breaks_up(runs):
    run = _get(runs, "fig1_breakup")
    frames = run["frames"]
    print(_table(run, every=2))
    n0 = run["n0"]
    counts = [len(f["counts"]) for f in frames]
    # droplets that hold at least 5% of the liquid, i.e. real droplets and not stray particles
    big = [int((f["counts"] >= 0.05 * n0).sum()) for f in frames]
    print("droplets per frame:", counts)
    print("droplets with >= 5% of the particles:", big)
    assert counts[0] == 1
    assert max(counts[1:]) >= 3
    assert max(big) >= 3, "the drop must break into at least three sizeable droplets"
    assert all(b >= 3 for b in big[-10:]), "the droplets must stay apart over the last 10 frames (5 ms)"
