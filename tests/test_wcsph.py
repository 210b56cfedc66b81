"""The weakly compressible baseline (numerics.scheme = "wcsph"): hydrostatics, Laplace pressure, step plan,
sound speed from the scene, and its scene keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load_scene
from scipy.spatial import cKDTree

from dropsph_warp import Simulation
from dropsph_warp.plan import planned_kernels
from dropsph_warp.scene_parser import SceneError
from dropsph_warp.wcsph_solver import reference_velocity, sound_speed

WCSPH = 'numerics.scheme="wcsph"'
G, RHO, H = 9.81, 1000.0, 0.1
PPE_KERNELS = {"compute_ppe_system", "apply_ppe_operator", "solve_residual", "solve_cg_step", "solve_jacobi_sweep"}


def test_wcsph_hydrostatic_column_2d():
    """2D column H = 0.1 m at H/dx = 20 for 0.1 s (1.4 acoustic periods 4H/c0): pressure within a few % of
    rho g (H - y), averaged over the last 40 ms (WCSPH pressure carries acoustic noise ~ c0^2 drho)."""
    sim = Simulation(load_scene("hydrostatic_column_2d.toml", WCSPH, "numerics.particle_spacing=0.005"), "cpu")
    assert sim.solver.sound_speed == pytest.approx(10 * math.sqrt(G * H), rel=1e-6)
    l2, bottom, speed, rho_err = [], [], [], []
    dx = sim.spec.numerics.particle_spacing
    while sim.time < 0.1 - 1e-9:
        sim.advance(0.01)
        if sim.time < 0.06 - 1e-9:
            continue
        x, p, v, rho = sim.positions(), sim.pressure(), sim.velocities(), sim.density()
        p_ref = RHO * G * (H - x[:, 1])
        l2.append(np.sqrt(np.mean((p - p_ref) ** 2)) / (RHO * G * H))
        low = x[:, 1] < dx
        bottom.append(abs(p[low].mean() - p_ref[low].mean()) / p_ref[low].mean())
        speed.append(np.linalg.norm(v, axis=1).max() / math.sqrt(G * H))
        rho_ref = RHO * (1 + p_ref / (RHO * sim.solver.sound_speed**2 / 7)) ** (1 / 7)
        rho_err.append(np.abs(rho - rho_ref).mean() / RHO)
    print(f"WCSPH column: L2 {np.mean(l2):.4f}, bottom {np.mean(bottom):.4f}, max|u|/sqrt(gH) {max(speed):.4f}")
    assert sim.steps > 500 and sim.removed_count == 0
    assert np.mean(l2) <= 0.05, f"pressure L2 error {np.mean(l2):.4f} of rho g H"
    assert np.mean(bottom) <= 0.05, f"bottom pressure off by {np.mean(bottom):.4f}"
    assert max(speed) <= 0.05
    assert np.mean(rho_err) <= 1e-3, "density departs from the Tait inverse of the hydrostatic pressure"


def test_wcsph_laplace_pressure_2d():
    """Static 2D drop, R/dx = 10: the core pressure averaged over 0.2-0.6 capillary times is sigma / R within 10%."""
    sim = Simulation(load_scene("laplace_2d.toml", WCSPH, "numerics.particle_spacing=5e-4"), "cpu")
    sigma, radius = sim.spec.physics.surface_tension, 0.005
    tau = math.sqrt(RHO * radius**3 / sigma)
    samples = []
    while sim.time < 0.6 * tau:
        sim.advance(0.02 * tau)
        if sim.time > 0.2 * tau:
            x, p, fs = sim.positions(), sim.pressure(), sim.free_surface()
            dist, _ = cKDTree(x[fs]).query(x)
            samples.append(p[dist > sim.spec.support_radius].mean())
    r_vol = math.sqrt(sim.fluid_count * sim.spec.numerics.particle_spacing**2 / math.pi)
    ratio = np.mean(samples) / (sigma / r_vol)
    print(f"WCSPH Laplace 2D R/dx=10: core pressure / (sigma/R) = {ratio:.4f} over {len(samples)} samples")
    assert ratio == pytest.approx(1.0, abs=0.10)


def test_wcsph_plan_has_no_pressure_solve_and_matches_launches():
    spec = load_scene(
        "droplet_on_plate.toml",
        WCSPH,
        "numerics.particle_spacing=5e-4",
        "physics.surface_tension=0.07",
        'physics.surface_tension_model="laplace_pressure"',
    )
    plan = planned_kernels(spec)
    assert {"eval_wcsph_rates", "integrate_wcsph_state", "compute_normals", "eval_viscosity_morris"} <= plan
    assert not (PPE_KERNELS & plan)
    sim = Simulation(spec, "cpu", record_launches=True)
    for _ in range(3):
        info = sim.step()
    assert info.ppe_iterations == 0
    assert set(sim.solver.launched) == plan


def test_reference_velocity_from_the_scene():
    column = reference_velocity(load_scene("hydrostatic_column_2d.toml"))
    assert column.gravity_wave == pytest.approx(math.sqrt(G * H))
    drop = reference_velocity(load_scene("droplet_on_plate.toml"))
    assert drop.impact == pytest.approx(math.sqrt(1.0 + 2 * G * 0.0003), rel=1e-6)  # 1 m/s + 0.3 mm of fall
    still = load_scene("laplace_2d.toml", "numerics.sound_speed_factor=20")
    assert reference_velocity(still).capillary == pytest.approx(math.sqrt(0.07 / (RHO * 0.005)))
    assert sound_speed(still) == pytest.approx(20 * math.sqrt(0.07 / (RHO * 0.005)))


def test_wcsph_scene_keys():
    spec = load_scene("laplace_2d.toml", WCSPH, "numerics.delta_sph=0.0", "numerics.artificial_viscosity=0.05")
    assert (spec.numerics.scheme, spec.numerics.delta_sph, spec.numerics.artificial_viscosity) == ("wcsph", 0.0, 0.05)
    assert load_scene("laplace_2d.toml").numerics.scheme == "isph"
    with pytest.raises(SceneError, match=r'numerics.scheme = "sph": must be one of "isph", "wcsph"'):
        load_scene("laplace_2d.toml", 'numerics.scheme="sph"')
    with pytest.raises(SceneError, match=r"numerics.sound_speed_factor = 0.5: must be a number in \[1, 100\]"):
        load_scene("laplace_2d.toml", "numerics.sound_speed_factor=0.5")
