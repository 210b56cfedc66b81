"""Akinci et al. 2013 adhesion to solids: kernel normalisation, the force against a numpy twin, the switch."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene

from dropsph_warp import Simulation
from dropsph_warp.surface_tension_scale import (
    _radial_integral,
    adhesion_kernel_shape,
    adhesion_norm,
    cohesion_kernel,
    surface_tension_scale,
)

SESSILE = [
    "numerics.particle_spacing=2.5e-4",  # R0 / dx = 8: 200 particles
    'physics.wetting="none"',
    "numerics.step_retries=0",
]


@pytest.mark.parametrize("dimension", [2, 3])
def test_adhesion_kernel_integrates_like_cohesion(dimension):
    h = 3.0e-4
    a = _radial_integral(lambda r: adhesion_norm(h, dimension) * adhesion_kernel_shape(r, h), h, dimension)
    c = _radial_integral(lambda r: cohesion_kernel(r, h, 3), h, 3)
    assert a == pytest.approx(c, rel=1e-6)
    # Akinci's support: zero inside h/2 and beyond h, positive between
    r = np.array([0.2, 0.5, 0.51, 0.75, 0.99, 1.0, 1.2]) * h
    assert np.all(adhesion_kernel_shape(r, h)[[0, 1, 6]] == 0.0)
    assert np.all(adhesion_kernel_shape(r, h)[2:5] > 0.0)


def _adhesion_sim(beta: float) -> Simulation:
    return Simulation(load_scene("sessile_2d.toml", *SESSILE, f"solid.0.adhesion={beta}"), "cpu")


def test_adhesion_matches_numpy_twin_and_pulls_towards_the_wall():
    sim = _adhesion_sim(0.8)
    assert any(t.name == "adhesion_akinci2013" for t in sim.solver.terms)
    sim.step(dt=1.0e-8)  # at rest, no gravity: viscosity gives 0, the Laplace-pressure model no body force
    acc = sim.solver.acc.numpy().astype(np.float64)[:, :2]
    spec = sim.spec
    dx, h = spec.numerics.particle_spacing, spec.support_radius
    x = sim.positions().astype(np.float64)[:, :2]
    walls = sim.solid_positions().astype(np.float64)[:, :2]
    gamma = surface_tension_scale(dx, h, 2, spec.physics.density, 0.0, spec.numerics.zero_virial_cohesion).K
    gamma *= spec.physics.surface_tension
    d = x[:, None, :] - walls[None, :, :]
    r = np.linalg.norm(d, axis=2)
    a_of_r = adhesion_norm(h, 2) * adhesion_kernel_shape(r, h)
    ref = -gamma * 0.8 * sim.model.params.mass * np.einsum("ij,ijk->ik", a_of_r / np.maximum(r, 1e-30), d)
    scale = np.abs(ref).max()
    assert scale > 0.0
    # float32 r in the kernel: A's quarter power has an infinite slope at r = h/2 and h, so a pair there
    # carries a float32 r error of ~1e-7 h up to ~1e-2 of the largest force
    assert np.abs(acc - ref).max() < 1e-2 * scale
    assert np.median(np.abs(acc - ref)[np.abs(ref) > 0]) < 1e-4 * scale
    height = x[:, 1]  # the plate is y = 0
    near = height + 0.5 * dx < 0.95 * h  # the first wall layer lies dx/2 below the plate
    assert np.all(acc[near, 1] < 0.0), "adhesion must pull the liquid towards the wall"
    assert np.all(acc[height + 0.5 * dx >= h] == 0.0), "nothing beyond the support above the wall"


def test_adhesion_is_linear_in_beta_and_off_at_zero():
    a1 = _adhesion_sim(0.4)
    a2 = _adhesion_sim(0.8)
    for sim in (a1, a2):
        sim.step(dt=1.0e-8)
    acc1, acc2 = a1.solver.acc.numpy(), a2.solver.acc.numpy()
    np.testing.assert_allclose(acc2, 2.0 * acc1, rtol=1e-5, atol=1e-6 * np.abs(acc2).max())
    off = _adhesion_sim(0.0)
    assert not any(t.name == "adhesion_akinci2013" for t in off.solver.terms)
