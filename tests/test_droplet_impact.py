"""A droplet falling onto a plate keeps its volume (bulk density within 1%; 1.5% at the 3D impact instant with
the scene's time step) and never crosses the wall."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene
from scipy.spatial import cKDTree

from dropsph_warp import Simulation


def density_errors(x: np.ndarray, rho: np.ndarray, fs: np.ndarray, support: float, rho0: float):
    """(bulk error, bulk count, non-surface error): |mean rho - rho0| / rho0 over particles more than one
    support radius from any free-surface particle (full kernel support), and over all non-surface ones."""
    inner = ~fs
    non_surface = abs(rho[inner].mean() - rho0) / rho0
    dist, _ = cKDTree(x[fs]).query(x[inner])
    bulk = dist > support
    bulk_err = abs(rho[inner][bulk].mean() - rho0) / rho0 if bulk.any() else 0.0
    return bulk_err, int(bulk.sum()), non_surface


CASES = {
    "3d": ("droplet_on_plate.toml", ["fluid.0.velocity=[0.0, -0.5, 0.0]", "physics.viscosity=0.01", "output.frames=8"]),
    "3d-cfl0.2": (
        "droplet_on_plate.toml",
        ["fluid.0.velocity=[0.0, -0.5, 0.0]", "physics.viscosity=0.01", "output.frames=8", "numerics.cfl=0.2"],
    ),
    "2d": (
        "droplet_on_plate.toml",
        [
            "scene.dimension=2",
            "domain.lower=[-0.015, 0.0]",
            "domain.upper=[0.015, 0.008]",
            "physics.gravity=[0.0, -9.81]",
            "fluid.0.center=[0.0, 0.0023]",
            "fluid.0.velocity=[0.0, -0.5]",
            "physics.viscosity=0.01",
            "solid.0.point=[0.0, 0.0]",
            "solid.0.normal=[0.0, 1.0]",
            "output.frames=8",
            "numerics.particle_spacing=1.25e-4",
        ],
    ),
}


# the worst bulk density error allowed: 1 %, except at the 3D impact instant with the scene's CFL 0.25, where the
# projection's compression of one frame reaches 1.07 % (h/dx 3, the scene's since session 21; 0.77 % at h/dx 2.5):
# it is a dt effect (0.37 % at CFL 0.2, the same steps as h/dx 2.5 at 0.25), so the finer-dt case holds 1 %
BULK_BOUND = {"2d": 0.01, "3d": 0.015, "3d-cfl0.2": 0.01}


@pytest.mark.parametrize("case", sorted(CASES))
def test_droplet_falling_on_plate_conserves_volume(case):
    scene, overrides = CASES[case]
    sim = Simulation(load_scene(scene, *overrides), "cpu")
    n0 = sim.fluid_count
    h = sim.spec.support_radius
    worst_bulk = worst_inner = 0.0
    touched = False
    for _ in range(sim.spec.output.frames):
        sim.advance_frame()
        x, rho, fs = sim.positions(), sim.density(), sim.free_surface()
        assert np.isfinite(x).all()
        bulk_err, bulk_count, inner_err = density_errors(x, rho, fs, h, sim.spec.physics.density)
        if bulk_count >= 50:  # a thin film has no particle with a full support left
            worst_bulk = max(worst_bulk, bulk_err)
        worst_inner = max(worst_inner, inner_err)
        # nobody behind the plate's surface (y = 0): boundary particles sit at y <= -dx/2
        assert x[:, 1].min() > 0.0, f"a particle crossed the wall at t = {sim.time:.4f} s"
        touched |= x[:, 1].min() < sim.spec.numerics.particle_spacing
    assert touched, "the drop never reached the plate"
    assert sim.fluid_count == n0 and sim.removed_count == 0
    assert worst_bulk <= BULK_BOUND[case], f"bulk density error reached {worst_bulk:.4%}"
    assert worst_inner <= 0.01, f"non-surface density error reached {worst_inner:.4%}"
