"""Shared fixtures: Warp initialised quietly once; scenes loaded from scenes/ with overrides."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import warp as wp

wp.config.log_level = 30  # warnings and errors only (no per-module load lines)
wp.init()

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
# a 2D drop thrown sideways from droplet_on_plate.toml: particles leave the domain from the third frame on
ESCAPE_2D = [
    "numerics.particle_spacing=5e-4",
    "scene.dimension=2",
    "domain.lower=[-0.004, 0.0]",
    "domain.upper=[0.004, 0.008]",
    "physics.gravity=[0.0, -9.81]",
    "fluid.0.center=[0.0, 0.0023]",
    "fluid.0.velocity=[1.5, -1.0]",
    "solid.0.point=[0.0, 0.0]",
    "solid.0.normal=[0.0, 1.0]",
    "output.fps=2000",
]

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def load_scene(name: str, *overrides: str):
    """A scene from scenes/ with ``section.key=value`` overrides."""
    from dropsph_warp.spec import SceneSpec

    return SceneSpec.from_toml(SCENES / name, list(overrides))


def point_cloud(count: int, dimension: int, seed: int, snap: float | None = None):
    """``count`` random points in a cube of +-4 mm (z = 0 in 2D) as (numpy float64, CPU wp.vec3 array);
    ``snap``: the first quarter moved onto a lattice of that spacing [m] (points on cell faces)."""
    pts = np.random.default_rng(seed).uniform(-0.004, 0.004, size=(count, 3))
    if snap is not None:
        pts[: count // 4] = np.round(pts[: count // 4] / snap) * snap
    if dimension == 2:
        pts[:, 2] = 0.0
    return pts, wp.array(pts.astype(np.float32), dtype=wp.vec3, device="cpu")


def build_into_a_third(nl, x, count: int, full: int):
    """Build ``nl`` for ``count`` points with its index cut to a third of the ``full`` list's entries and the
    graph path's capacity check on; returns the (needed, flags) arrays that check wrote."""
    from dropsph_warp.kernels import step as stk

    nl.index = wp.zeros(full // 3, dtype=wp.int32, device="cpu")
    needed = wp.zeros(1, dtype=wp.int32, device="cpu")
    flags = wp.zeros(stk.FLAG_COUNT, dtype=wp.int32, device="cpu")
    nl.build(x, count, check=(needed, flags))
    return needed, flags


def assert_same_frames(eager, graph) -> None:
    """Two frames of each simulation give the same steps, time, positions, velocities, pressure and PPE iterations,
    bit for bit (a graph-replayed frame against host-driven steps)."""
    for _ in range(2):
        eager.advance_frame()
        graph.advance_frame()
    assert graph.steps == eager.steps > 4
    assert graph.time == eager.time
    np.testing.assert_array_equal(graph.positions(), eager.positions())
    np.testing.assert_array_equal(graph.velocities(), eager.velocities())
    np.testing.assert_array_equal(graph.pressure(), eager.pressure())
    assert graph.ppe_iterations_total == eager.ppe_iterations_total


def assert_same_lists(a, b) -> None:
    """Two NeighborLists hold the same rows at the same starts, entry for entry."""
    np.testing.assert_array_equal(a.start.numpy(), b.start.numpy())
    np.testing.assert_array_equal(a.count.numpy(), b.count.numpy())
    assert a.total == b.total
    np.testing.assert_array_equal(a.index.numpy()[: a.total], b.index.numpy()[: b.total])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


@pytest.fixture
def cuda_device():
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    return "cuda:0"
