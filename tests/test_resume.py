"""Checkpoints and resume: a run continued from a checkpoint matches the uninterrupted run bit for bit (CPU)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ESCAPE_2D, SCENES

import dropsph_warp as dw
from dropsph_warp.checkpoint import load_checkpoint, save_checkpoint
from dropsph_warp.errors import InputError

# a 2D drop thrown sideways out of a small box: removals at frame ends, wall contact, shifting, CG


def _sim(*extra):
    return dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", device="cpu", overrides=ESCAPE_2D + list(extra))


def test_resumed_simulation_matches_the_uninterrupted_one_bitwise(tmp_path):
    ref = _sim()
    for _ in range(2):
        ref.advance_frame()
    ckpt = save_checkpoint(ref, tmp_path / "c.checkpoint.npz")
    for _ in range(3):
        ref.advance_frame()
    assert ref.removed_count > 0  # the checkpointed range includes removals

    resumed = _sim()
    resumed.load_state_dict(load_checkpoint(ckpt, resumed.spec))
    assert resumed.frame == 2
    for _ in range(3):
        resumed.advance_frame()
    assert resumed.steps == ref.steps and resumed.time == ref.time and resumed.removed_count == ref.removed_count
    assert np.array_equal(resumed.ids(), ref.ids())
    for a, b in ((resumed.positions(), ref.positions()), (resumed.velocities(), ref.velocities())):
        assert np.array_equal(a, b)
    assert np.array_equal(resumed.pressure(), ref.pressure())


def test_checkpoint_of_another_scene_is_refused(tmp_path):
    sim = _sim()
    sim.step()
    ckpt = save_checkpoint(sim, tmp_path / "c.checkpoint.npz")
    other = _sim("physics.viscosity=0.002")
    with pytest.raises(InputError, match="written for a different scene"):
        load_checkpoint(ckpt, other.spec)
    longer = _sim("output.frames=99")  # only the frame count may change
    assert load_checkpoint(ckpt, longer.spec)["steps"] == 1
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable dropsph checkpoint"):
        load_checkpoint(tmp_path / "bad.npz", sim.spec)
    with pytest.raises(InputError, match="no checkpoint to resume from"):
        load_checkpoint(tmp_path / "missing.npz", sim.spec)


# -- a killed run: SIGKILL of `dropsph run` (value-clip layout), then `dropsph run --resume` ----------------------


def _set_args(*extra):
    out = []
    for o in ESCAPE_2D + list(extra):
        out += ["--set", o]
    return out


def test_sigkill_keeps_every_completed_frame_and_resume_matches_the_uninterrupted_run(tmp_path, capsys):
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    from pxr import Usd

    from dropsph_warp import cli
    from dropsph_warp.io.usd_checks import read_frames, validate_cache
    from dropsph_warp.runner import run_scene

    shot = tmp_path / "killed.usdc"
    clips = ['output.layout="clips"', "output.frames=400"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SCENES.parent), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "dropsph_warp", "run", str(SCENES / "droplet_on_plate.toml"), "--quiet"]
    proc = subprocess.Popen(
        [*cmd, "--device", "cpu", "--out", str(shot), *_set_args(*clips)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    ckpt = tmp_path / "killed.checkpoint.npz"
    clip_dir = tmp_path / "killed.clips"
    deadline = time.monotonic() + 300  # a cold kernel cache compiles first
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ckpt.exists() and len(list(clip_dir.glob("killed.*.usdc"))) >= 4:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        assert time.monotonic() < deadline, "the run wrote fewer than 4 frames in 300 s"
        os.kill(proc.pid, signal.SIGKILL)  # mid-run: between frames or inside one, wherever it is
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL

    # every completed frame is a valid file on its own, and the shot opens with the frames so far
    files = sorted(clip_dir.glob("killed.*.usdc"))
    for f in files:
        assert Usd.Stage.Open(str(f)) is not None
    assert validate_cache(shot, velocity_rtol=None) == []
    frames = [f["frame"] for f in read_frames(shot)]
    # a kill between a frame file's rename and the re-stitch leaves that one frame out of the shot
    assert frames == list(range(len(frames))) and len(frames) >= 3 and len(files) - len(frames) in (0, 1)

    k = int(load_checkpoint(ckpt, dw.SceneSpec.from_toml(SCENES / "droplet_on_plate.toml", ESCAPE_2D))["frame"])
    assert k in (frames[-1], frames[-1] - 1)  # the checkpoint follows the last frame file
    total = k + 2
    status = cli.main(
        [*cmd[3:], "--device", "cpu", "--out", str(shot), "--resume", "--frames", str(total), *_set_args(*clips)]
    )
    assert status == 0, capsys.readouterr().err
    assert f"resumed from frame {k}" in capsys.readouterr().out

    ref_shot = tmp_path / "reference.usdc"
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml", ESCAPE_2D + ['output.layout="clips"', f"output.frames={total}"]
    )
    run_scene(spec, device="cpu", progress=False, out=str(ref_shot))
    assert validate_cache(shot, velocity_rtol=None) == []
    got, ref = read_frames(shot), read_frames(ref_shot)
    assert [f["frame"] for f in got] == list(range(total + 1))
    for a, b in zip(got, ref, strict=True):
        assert np.array_equal(a["ids"], b["ids"])
        assert np.array_equal(a["positions"], b["positions"])  # bitwise on the CPU
    m_got = json.loads((tmp_path / "killed.metrics.json").read_text())["frames"]
    m_ref = json.loads((tmp_path / "reference.metrics.json").read_text())["frames"]
    assert m_got == m_ref


def test_resume_of_a_single_file_cache_is_refused(tmp_path, capsys):
    from dropsph_warp import cli

    status = cli.main(
        ["run", str(SCENES / "droplet_on_plate.toml"), "--device", "cpu", "--out", str(tmp_path / "a.usdc")]
        + ["--resume", *_set_args()]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and 'output.layout = "clips"' in err


def test_resume_on_cuda_matches_within_tolerance(cuda_device, tmp_path):
    """On a GPU the resumed run follows the uninterrupted one to within 1e-3 dx after 3 more frames (float
    reductions may be ordered differently there; on the CPU the match is exact, see above)."""
    sims = [
        dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", device=cuda_device, overrides=ESCAPE_2D)
        for _ in range(2)
    ]
    ref, resumed = sims
    for _ in range(2):
        ref.advance_frame()
    resumed.load_state_dict(load_checkpoint(save_checkpoint(ref, tmp_path / "c.checkpoint.npz"), resumed.spec))
    for sim in sims:
        for _ in range(3):
            sim.advance_frame()
    assert resumed.frame == ref.frame == 5
    if resumed.fluid_count == ref.fluid_count and np.array_equal(resumed.ids(), ref.ids()):
        err = np.abs(resumed.positions() - ref.positions()).max() / 5e-4
        print(f"CUDA resume: max |x_resumed - x_ref| = {err:.3g} dx")
        assert err < 1e-3
    else:  # a particle at the domain boundary may leave in one run and not the other
        assert abs(resumed.fluid_count - ref.fluid_count) <= 2


def test_particles_that_stay_keep_their_lagged_pressure_gradient_when_others_leave():
    """Removing particles compacts the solver's lagged arrays (the previous pressure gradient the wall rows and the
    truncation correction read) with the particles: until session 23 the next step reallocated them as zeros, a
    kick at the walls in every frame that particles left. A checkpoint taken right after the removal carries them."""
    sim = _sim()
    for _ in range(3):
        sim.step()
    n = sim.fluid_count
    before = sim.solver.grad_p.numpy().copy()
    assert np.abs(before).max() > 0
    keep = np.ones(n, dtype=bool)
    keep[[0, 5, n - 1]] = False
    ids = sim.ids()[keep]
    sim._keep_fluid(keep)
    assert sim.fluid_count == n - 3 and sim.solver.allocated_for == n - 3
    assert np.array_equal(sim.solver.grad_p.numpy(), before[keep])
    assert np.array_equal(sim.ids(), ids)
    st = sim.state_dict()
    assert np.array_equal(st["solver_grad_p"], before[keep]) and st["solver_allocated_for"] == n - 3
    info = sim.step()
    assert np.isfinite(sim.positions()).all() and info.dt > 0
