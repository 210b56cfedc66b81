"""Guards that stop a run cleanly: non-finite state and time-step collapse name the step, time and particles."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENES

import dropsph_warp as dw


def _sim():
    return dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml", device="cpu", overrides=["numerics.particle_spacing=5e-4"]
    )


def test_non_finite_velocity_stops_with_step_time_and_ids():
    sim = _sim()
    sim.step()
    v = sim.velocities()
    v[7] = np.nan
    sim.set_velocities(np.nan_to_num(v, nan=0.0))  # set_velocities refuses NaN itself
    with pytest.raises(ValueError, match="finite"):
        sim.set_velocities(v)
    sim._state.particle_v.assign(v.astype(np.float32))  # corrupt the state behind the API's back
    x_before = sim.positions()
    with pytest.raises(dw.SimulationError, match=r"step 2 at t = .* non-finite .* 1 particle\(s\); first ids \[7\]"):
        sim.step()
    assert np.array_equal(sim.positions(), x_before)  # the last good state is kept
    assert sim.steps == 1


def test_time_step_collapse_is_reported():
    sim = dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml",
        device="cpu",
        overrides=["numerics.particle_spacing=5e-4", "numerics.dt_min=1e-3", "numerics.dt_max=2e-3"],
    )
    with pytest.raises(dw.SimulationError, match=r"step 1 at t = 0 s: time step .* fell below numerics.dt_min"):
        sim.step()


def test_a_stopped_run_keeps_its_completed_frames(tmp_path, monkeypatch):
    from dropsph_warp.io.usd_checks import read_frames, validate_cache
    from dropsph_warp.runner import run_scene
    from dropsph_warp.simulation import Simulation

    out = tmp_path / "stopped.usda"
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml", ["numerics.particle_spacing=5e-4", "output.frames=5", f'output.path="{out}"']
    )
    real = Simulation.advance_frame

    def failing(self, callback=None):
        if self.frame == 2:
            raise dw.SimulationError("injected failure")
        return real(self, callback)

    monkeypatch.setattr(Simulation, "advance_frame", failing)
    with pytest.raises(dw.SimulationError, match="injected"):
        run_scene(spec, device="cpu", progress=False)
    assert validate_cache(out, velocity_rtol=None) == []
    assert [f["frame"] for f in read_frames(out)] == [0, 1, 2]
    assert out.with_name("stopped.metrics.json").exists()
