"""A whole run through the runner: the USD cache validates, its arrays are consistent, metrics are written."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, load_scene
from pxr import Usd, UsdGeom

from dropsph_warp.io.usd_checks import read_frames, validate_cache
from dropsph_warp.runner import run_scene


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "drop.usdc"
    # 2000 fps so frame-to-frame finite differences resolve the motion (velocity check below)
    spec = load_scene(
        "droplet_on_plate.toml",
        "numerics.particle_spacing=4e-4",
        "output.fps=2000.0",
        "output.frames=10",
        "fluid.0.velocity=[0.0, -0.5, 0.0]",
        f'output.path="{out}"',
    )
    result = run_scene(spec, device="cpu", progress=False)
    return spec, result


def test_cache_validates(short_run):
    spec, result = short_run
    assert result.usd_path.exists()
    assert validate_cache(result.usd_path, velocity_rtol=0.25) == []


def test_cache_structure(short_run):
    spec, result = short_run
    stage = Usd.Stage.Open(str(result.usd_path))
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == spec.output.fps
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == spec.output.frames
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/Sim/Droplets"))
    proto = inst.GetPrototypesRel().GetTargets()
    assert len(proto) == 1
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath(proto[0]))
    assert sphere.GetRadiusAttr().Get() == pytest.approx(spec.particle_radius)
    frames = read_frames(result.usd_path)
    assert len(frames) == spec.output.frames + 1
    for f in frames:
        n = len(f["positions"])
        assert len(f["ids"]) == n == len(f["velocities"]) == len(f["proto_indices"])
        assert len(np.unique(f["ids"])) == n
        assert set(np.unique(f["proto_indices"])) <= {0}
        lo, hi = f["extent"]
        assert (f["positions"] >= lo - 1e-9).all() and (f["positions"] <= hi + 1e-9).all()
        for name in ("density", "pressure", "free_surface"):
            assert len(f["primvars"][name]) == n
    # velocities are m/s: the centre-difference of positions over the first frames matches them
    a, b = frames[0], frames[1]
    dt = 1.0 / spec.output.fps
    fd = (b["positions"] - a["positions"]) / dt
    mean_v = 0.5 * (a["velocities"] + b["velocities"])
    assert np.median(np.linalg.norm(fd - mean_v, axis=1)) < 0.05 * np.median(np.linalg.norm(mean_v, axis=1))


def test_metrics_json(short_run):
    spec, result = short_run
    data = json.loads(result.metrics_path.read_text())
    assert len(data["frames"]) == spec.output.frames + 1
    heights = [f["com_height"] for f in data["frames"]]
    assert heights[-1] < heights[0]  # the drop falls
    assert all(f["droplet_count"] >= 1 for f in data["frames"])


def test_cli_run_writes_outputs(tmp_path):
    out = tmp_path / "cli.usda"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dropsph_warp",
            "run",
            str(REPO / "scenes" / "droplet_on_plate.toml"),
            "--device",
            "cpu",
            "--frames",
            "2",
            "--out",
            str(out),
            "--quiet",
            "--set",
            "numerics.particle_spacing=5e-4",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert out.exists() and out.with_name("cli.metrics.json").exists()
    assert "steps/s" in proc.stdout
    assert validate_cache(out, velocity_rtol=None) == []
    assert not list(tmp_path.glob("*.tmp*")), "a temporary file was left behind"
