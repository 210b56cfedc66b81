"""A thin 3D liquid sheet retracting under surface tension collapses into a jet whose tip squeezes a few
particles together (0.3 dx apart, ~11 neighbours): dense, but far from the bulk.  Such a clump must be a
free-surface (Dirichlet) row of the PPE; as interior rows with no surface neighbour it is a singular
island and CG blew up there (p ~ 1e26 Pa at step 140, kernels/free_surface.py).  Taylor-Culick speed of
this sheet: sqrt(2 sigma / (rho e)) = 0.59 m/s; the collapse jet reaches ~2.4 m/s."""

from __future__ import annotations

import numpy as np
from conftest import load_scene

from dropsph_warp import Simulation

DX = 1e-4  # m
THICKNESS = 4 * DX
SIDE = 30 * DX
SHEET = [
    "scene.dimension=3",
    "domain.lower=[-0.003, -0.002, -0.003]",
    "domain.upper=[0.003, 0.002, 0.003]",
    "physics.gravity=[0.0, 0.0, 0.0]",
    "physics.viscosity=0.01",
    "numerics.support_ratio=2.5",
    f"numerics.particle_spacing={DX}",
    "numerics.step_retries=0",  # no retry may hide a blow-up
    # the jet (and its clump) of the estimator this blow-up was found with; the wide-normal curvature's sheet
    # retracts more slowly (peak 0.86 m/s by step 160) and forms no clump yet
    'numerics.curvature_estimator="surface_layer"',
    f"fluid.0.lower=[{-SIDE / 2}, {-THICKNESS / 2}, {-SIDE / 2}]",
    f"fluid.0.upper=[{SIDE / 2}, {THICKNESS / 2}, {SIDE / 2}]",
]


def test_sheet_collapse_jet_stays_finite():
    sim = Simulation(load_scene("square_relaxation_2d.toml", *SHEET), "cpu")
    assert sim.fluid_count == 3600
    peak = 0.0
    while sim.steps < 160:  # the old flags blew up at step 140 (t = 1.67 ms)
        sim.step()
        peak = max(peak, float(np.linalg.norm(sim.velocities(), axis=1).max()))
    assert sim.time > 1.8e-3
    assert np.isfinite(sim.positions()).all()
    assert 1.0 < peak < 5.0  # the collapse jet, ~4x the Taylor-Culick speed; nothing runaway
    assert np.abs(sim.pressure()).max() < 2.0e4  # Pa; sigma / (0.3 dx) = 2.3e3 Pa
