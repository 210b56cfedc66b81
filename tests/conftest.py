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
