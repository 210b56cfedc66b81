"""Value-clip caches: one .usdc per frame stitched into a shot; equal to the single file; crash-safe; resumable."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import REPO, load_scene
from pxr import Sdf, Usd, UsdGeom
from test_usd_cache import FPS, FRAMES, METADATA, RADIUS, ballistic, primvars_for, write_cache

from dropsph_warp.io.usd_checks import read_frames, read_metadata, validate_cache
from dropsph_warp.io.usd_clips import UsdClipCacheWriter, clip_paths

SOLIDS = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 6), [0.0], np.linspace(-0.05, 0.05, 6)), -1).reshape(-1, 3)


def write_clips(path, frames=FRAMES, **kwargs):
    kwargs.setdefault("scene_metadata", METADATA)
    kwargs.setdefault("solid_positions", SOLIDS)
    with UsdClipCacheWriter(path, FPS, RADIUS, **kwargs) as w:
        for f in frames:
            pos, vel, ids = ballistic(f)
            w.add_frame(f, pos, vel, ids, **primvars_for(len(ids), f))
    return path


@pytest.mark.parametrize("ext", ["usdc", "usda"])
def test_clip_shot_validates_and_equals_single_file(tmp_path, ext):
    shot = write_clips(tmp_path / "clips" / f"drop.{ext}")
    single = write_cache(tmp_path / "single" / f"drop.{ext}", solid_positions=SOLIDS)
    assert validate_cache(shot) == []
    a, b = read_frames(shot), read_frames(single)
    assert [f["frame"] for f in a] == FRAMES == [f["frame"] for f in b]
    for fa, fb in zip(a, b, strict=True):
        for key in ("positions", "velocities", "ids", "proto_indices", "extent"):
            np.testing.assert_array_equal(fa[key], fb[key])
        assert fa["primvars"].keys() == fb["primvars"].keys()
        for name in fa["primvars"]:
            np.testing.assert_array_equal(fa["primvars"][name], fb["primvars"][name])
    ma, mb = read_metadata(shot), read_metadata(single)
    assert ma == mb
    stage = Usd.Stage.Open(str(shot))
    solids = UsdGeom.Points(stage.GetPrimAtPath("/Sim/Solids"))
    np.testing.assert_allclose(np.array(solids.GetPointsAttr().Get()), SOLIDS, atol=1e-7)
    # value clips, not copied samples: the shot layer itself holds no time samples
    assert "timeSamples" not in Sdf.Layer.FindOrOpen(str(shot)).ExportToString()


def test_every_frame_file_is_a_stage_of_its_own(tmp_path):
    shot = write_clips(tmp_path / "drop.usdc")
    files = sorted(clip_paths(shot)["clips"].iterdir())
    assert [int(f.name.split(".")[1]) for f in files] == FRAMES
    assert files[0].name == "drop.00000001.usdc"
    for f, frame in zip(files, FRAMES, strict=True):
        stage = Usd.Stage.Open(str(f))
        assert stage.GetStartTimeCode() == stage.GetEndTimeCode() == frame
        inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/Sim/Droplets"))
        assert inst.GetPositionsAttr().GetTimeSamples() == [frame]
        assert len(inst.GetPositionsAttr().Get(frame)) == len(ballistic(frame)[2])


def test_points_geometry_in_clips(tmp_path):
    shot = write_clips(tmp_path / "drop.usdc", geometry="points")
    assert validate_cache(shot) == []
    stage = Usd.Stage.Open(str(shot))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/Sim/Droplets"))
    assert pts and list(pts.GetWidthsAttr().Get()) == pytest.approx([2 * RADIUS])
    frames = read_frames(shot)
    np.testing.assert_allclose(frames[-1]["positions"], ballistic(FRAMES[-1])[0], atol=1e-6)


def test_non_consecutive_frames_are_stitched_from_the_file_list(tmp_path):
    frames = [1, 2, 5, 9, 10]
    shot = write_clips(tmp_path / "drop.usda", frames=frames)
    assert validate_cache(shot, velocity_rtol=None) == []
    assert [f["frame"] for f in read_frames(shot)] == frames
    stage = Usd.Stage.Open(str(shot))
    clips = Usd.ClipsAPI(stage.GetPrimAtPath("/Sim")).GetClips()["default"]
    assert len(clips["assetPaths"]) == 5 and "templateAssetPath" not in clips
    consecutive = write_clips(tmp_path / "c.usda", frames=[3, 4, 5])
    stage = Usd.Stage.Open(str(consecutive))
    clips = Usd.ClipsAPI(stage.GetPrimAtPath("/Sim")).GetClips()["default"]
    assert clips["templateAssetPath"] == "./c.clips/c.########.usdc" and clips["templateEndTime"] == 5


def test_stale_frames_of_an_earlier_run_are_removed(tmp_path):
    write_clips(tmp_path / "drop.usdc")
    shot = write_clips(tmp_path / "drop.usdc", frames=FRAMES[:5])
    assert len(list(clip_paths(shot)["clips"].iterdir())) == 5
    assert [f["frame"] for f in read_frames(shot)] == FRAMES[:5]
    assert validate_cache(shot) == []


_KILLER = textwrap.dedent(
    """
    import os, signal, sys
    sys.path[:0] = [{repo!r}, {tests!r}]
    from dropsph_warp.io import usd_clips
    from test_usd_clips import write_clips
    kill_at, where = int(sys.argv[2]), sys.argv[3]
    real = usd_clips._export_atomic
    def export(layer, target):
        if where == "frame" and target.name.endswith(f".{{kill_at:08d}}.usdc"):
            os.kill(os.getpid(), signal.SIGKILL)  # before the frame file exists
        real(layer, target)
        if where == "stitch" and target.name.endswith(f".{{kill_at:08d}}.usdc"):
            os.kill(os.getpid(), signal.SIGKILL)  # frame on disk, shot not yet re-stitched
    usd_clips._export_atomic = export
    write_clips(sys.argv[1])
    """
)


@pytest.mark.parametrize("where", ["frame", "stitch"])
def test_sigkill_leaves_every_completed_frame_and_a_valid_shot_then_resume(tmp_path, where):
    script = tmp_path / "killer.py"
    script.write_text(_KILLER.format(repo=str(REPO), tests=str(REPO / "tests")))
    shot = tmp_path / "drop.usdc"
    kill_at = 8
    proc = subprocess.run([sys.executable, str(script), str(shot), str(kill_at), where], capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert validate_cache(shot) == []
    done = [f["frame"] for f in read_frames(shot)]
    assert done == list(range(1, kill_at))  # the frames completed before the kill
    files = sorted(clip_paths(shot)["clips"].iterdir())
    assert len(files) == kill_at - (where == "frame")  # "stitch": frame 8 is on disk but not in the shot yet
    for f in files:
        assert Usd.Stage.Open(str(f)).GetPrimAtPath("/Sim/Droplets")
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]  # no temporary file is left behind
    # a restarted run continues from the last completed frame
    write_clips(shot, frames=FRAMES[kill_at - 2 :], resume=True)
    assert [f["frame"] for f in read_frames(shot)] == FRAMES
    assert validate_cache(shot) == []


def test_close_without_frames_raises(tmp_path):
    w = UsdClipCacheWriter(tmp_path / "drop.usdc", FPS, RADIUS)
    with pytest.raises(ValueError, match="no frames"):
        w.close()
    assert not (tmp_path / "drop.usdc").exists()


def test_runner_writes_a_clip_cache(tmp_path):
    from dropsph_warp.runner import run_scene

    out = tmp_path / "run" / "drop.usdc"
    spec = load_scene(
        "droplet_on_plate.toml",
        "numerics.particle_spacing=5e-4",
        "output.fps=2000.0",
        "output.frames=3",
        'output.layout="clips"',
        'output.primvars=["density", "speed", "droplet_id", "wetness"]',
        "fluid.0.velocity=[0.0, -0.5, 0.0]",
        f'output.path="{out}"',
    )
    result = run_scene(spec, device="cpu", progress=False)
    assert validate_cache(result.usd_path) == []
    frames = read_frames(result.usd_path)
    assert [f["frame"] for f in frames] == [0, 1, 2, 3]
    assert set(frames[-1]["primvars"]) == {"density", "speed", "droplet_id"}
    np.testing.assert_allclose(
        frames[-1]["primvars"]["speed"], np.linalg.norm(frames[-1]["velocities"], axis=1), rtol=1e-6
    )
    stage = Usd.Stage.Open(str(result.usd_path))
    wet = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Sim/Solids")).GetPrimvar("wetness")
    assert wet.GetAttr().GetTimeSamples() == [0.0, 1.0, 2.0, 3.0]
    assert os.path.getsize(result.usd_path) < 20_000  # the shot stays small: data live in the frame files
