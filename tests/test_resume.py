"""Checkpoints and resume: a run continued from a checkpoint matches the uninterrupted run bit for bit (CPU)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENES

import dropsph_warp as dw
from dropsph_warp.checkpoint import load_checkpoint, save_checkpoint
from dropsph_warp.errors import InputError

# a 2D drop thrown sideways out of a small box: removals at frame ends, wall contact, shifting, CG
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
