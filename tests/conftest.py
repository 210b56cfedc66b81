"""Shared fixtures: Warp initialised quietly once; scenes loaded from scenes/ with overrides."""

from __future__ import annotations

from pathlib import Path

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


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


@pytest.fixture
def cuda_device():
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    return "cuda:0"
