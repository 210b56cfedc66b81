"""Hydrostatic column (physics.md §5.5), 2D and 3D: pressure rho g (H - y), no motion, no compression."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene

from dropsph_warp import Simulation

H = 0.1  # column height [m]
G = 9.81
RHO = 1000.0


def _settled(scene: str, device: str, steps: int = 100) -> Simulation:
    sim = Simulation(load_scene(scene), device)
    for _ in range(steps):
        sim.step()
    return sim


def _bulk_mask(x: np.ndarray, support: float) -> np.ndarray:
    """Particles with a full kernel support (at least one support radius below the free surface)."""
    return x[:, 1] < H - support


@pytest.mark.parametrize("scene", ["hydrostatic_column_2d.toml", "hydrostatic_column_3d.toml"])
def test_hydrostatic_column(scene):
    sim = _settled(scene, "cpu")
    dx = sim.spec.numerics.particle_spacing
    x, p, v, rho, fs = sim.positions(), sim.pressure(), sim.velocities(), sim.density(), sim.free_surface()
    assert sim.fluid_count == sim.model.fluid_count and sim.removed_count == 0
    p_ref = RHO * G * (H - x[:, 1])
    l2 = np.sqrt(np.mean((p - p_ref) ** 2)) / (RHO * G * H)
    assert l2 <= 0.02, f"pressure L2 error {l2:.4f} of rho g H"
    bottom = x[:, 1] < dx
    bottom_err = abs(p[bottom].mean() - p_ref[bottom].mean()) / p_ref[bottom].mean()
    assert bottom_err <= 0.02, f"bottom pressure off by {bottom_err:.4f}"
    u_max = np.linalg.norm(v, axis=1).max() / np.sqrt(G * H)
    assert u_max <= 0.01, f"max |u| = {u_max:.4f} sqrt(gH)"
    bulk = _bulk_mask(x, sim.spec.support_radius)
    rho_err = abs(rho[bulk].mean() - RHO) / RHO
    assert rho_err <= 0.005, f"mean bulk density error {rho_err:.4%}"
    # only the top row (and its wall corners) is free surface
    assert fs.any()
    assert x[fs, 1].min() > H - 1.5 * dx, "a bulk particle is flagged as free surface"


def test_jacobi_and_cg_agree_and_cg_is_faster():
    """Same state, cold start, both solvers to 1e-4 (float32 Jacobi stalls near 1e-5): same pressure within 1%
    (L2), and CG needs fewer iterations."""
    common = [
        "fluid.0.upper=[0.04, 0.05]",
        "numerics.pressure_tolerance=1e-4",
        "numerics.pressure_max_iterations=50000",
        "physics.viscosity=0.001",
    ]
    results = {}
    for solver in ("jacobi", "cg"):
        sim = Simulation(load_scene("hydrostatic_column_2d.toml", *common, f"numerics.pressure_solver={solver}"), "cpu")
        info = sim.step(dt=1.0e-3)
        assert info.ppe_converged, f"{solver} did not reach the tolerance ({info.ppe_residual:.2e})"
        results[solver] = (sim.pressure(), info.ppe_iterations)
    (p_j, it_j), (p_c, it_c) = results["jacobi"], results["cg"]
    diff = np.linalg.norm(p_j - p_c) / np.linalg.norm(p_c)
    assert diff <= 0.01, f"Jacobi and CG pressures differ by {diff:.4f} (L2)"
    assert it_c < it_j, f"CG took {it_c} iterations, Jacobi {it_j}"
