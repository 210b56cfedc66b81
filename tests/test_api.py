"""The scripting API of the README: load with overrides, advance by time and frames, read numpy arrays."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENES

import dropsph_warp as dw


def test_api_round_trip():
    sim = dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml", device="cpu", overrides=["numerics.particle_spacing=5e-4", "output.fps=500"]
    )
    n = sim.fluid_count
    ids0 = sim.ids()
    x0 = sim.positions()
    steps = sim.advance(1.0e-3)
    assert steps >= 1 and sim.time == pytest.approx(1.0e-3)
    sim.advance_frame()
    assert sim.frame == 1 and sim.time == pytest.approx(2.0e-3)
    for arr, shape, dtype in (
        (sim.positions(), (n, 3), np.float32),
        (sim.velocities(), (n, 3), np.float32),
        (sim.density(), (n,), np.float32),
        (sim.pressure(), (n,), np.float32),
        (sim.free_surface(), (n,), np.bool_),
        (sim.ids(), (n,), np.int64),
    ):
        assert arr.shape == shape and arr.dtype == dtype
    assert (sim.ids() == ids0).all()
    # the drop moved down, as a whole, under its initial velocity and gravity
    assert sim.positions()[:, 1].mean() < x0[:, 1].mean()
    assert sim.free_surface().any() and not sim.free_surface().all()


def test_particles_leaving_the_domain_are_removed_and_counted():
    sim = dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml",
        device="cpu",
        overrides=[
            "numerics.particle_spacing=5e-4",
            "fluid.0.velocity=[3.0, 0.0, 0.0]",
            "physics.gravity=[0.0, 0.0, 0.0]",
            "fluid.0.center=[0.0055, 0.004, 0.0]",
        ],
    )
    n0 = sim.fluid_count
    ids = set(sim.ids().tolist())
    sim.advance(1.0e-3)  # 3 mm: the front of the drop crosses x = 8 mm
    assert sim.removed_count > 0
    assert sim.fluid_count == n0 - sim.removed_count
    assert set(sim.ids().tolist()) < ids
    assert (sim.positions()[:, 0] <= sim.spec.domain.upper[0]).all()
