"""numerics.free_surface_condition = "ghost_fill" (Nair & Tomar 2014) and numerics.wall_velocity = "morris"."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp
from conftest import SCENES, load_scene

from dropsph_warp import Simulation
from dropsph_warp.errors import InputError
from dropsph_warp.kernels import viscosity as vk
from dropsph_warp.kernels.sph_kernels import cubic_dw_host
from dropsph_warp.metrics import connected_components
from dropsph_warp.model import lattice_ppe_diagonal, make_params
from dropsph_warp.spec import SceneSpec

GHOST = 'numerics.free_surface_condition="ghost_fill"'
MORRIS = 'numerics.wall_velocity="morris"'
SIGMA, RADIUS = 0.07, 1.0e-3


def _free_drop(r_over_dx: float, *extra: str) -> Simulation:
    """A 2D drop of radius 1 mm at rest, no gravity, no walls (Laplace-pressure model, wide normals)."""
    dx = RADIUS / r_over_dx
    half = 2.0 * RADIUS
    overrides = [
        "physics.gravity=[0.0, 0.0]",
        f"physics.surface_tension={SIGMA}",
        "physics.viscosity=0.01",
        'physics.surface_tension_model="laplace_pressure"',
        'numerics.curvature_estimator="wide_normal"',
        f"numerics.particle_spacing={dx}",
        f"domain.lower=[{-half}, {-half}]",
        f"domain.upper=[{half}, {half}]",
        f"fluid.0.radius={RADIUS}",
        "fluid.0.center=[0.0, 0.0]",
        *extra,
    ]
    return Simulation(load_scene("laplace_2d.toml", *overrides), "cpu")


def test_scene_key_is_checked():
    with pytest.raises(InputError) as err:
        load_scene("laplace_2d.toml", 'numerics.free_surface_condition="ghost"')
    text = str(err.value)
    assert "free_surface_condition" in text and "ghost" in text and "ghost_fill" in text and "dirichlet" in text
    with pytest.raises(InputError, match="wall_velocity"):
        load_scene("laplace_2d.toml", 'numerics.wall_velocity="slip"')


def test_surface_rows_get_the_full_lattice_diagonal():
    """Ghost fill: a free-surface row's diagonal is the bulk row's K with the air's part g (its missing support)
    scaled by the extrapolation factor lambda >= 1 (p0 at the surface, dx / 2 out, the air's weight ~h / 2
    out: lambda ~ 2 on a drop at R/dx 10), the bulk rows' diagonal is the same lattice sum, and the air weights
    are positive on the surface only."""
    sim = _free_drop(10, GHOST)
    sim.step()
    solver = sim.solver
    spec = sim.spec
    params = sim.model.params
    k = lattice_ppe_diagonal(
        spec.numerics.particle_spacing, spec.support_radius, spec.dimension, params.volume, params.eta2
    )
    assert sim.model.params.ghost_fill == 1 and sim.model.params.ghost_diag == pytest.approx(k, rel=1e-6)
    fs = sim.free_surface().astype(bool)
    diag, ghost = solver.diag.numpy(), solver.ppe_ghost.numpy()
    assert fs.sum() > 20
    scale = solver.ppe_ghost_scale.numpy()
    assert (scale[fs] >= 1.0).all() and 1.5 < np.median(scale[fs]) < 3.0
    np.testing.assert_allclose(diag[fs] - ghost[fs] + ghost[fs] / scale[fs], k, rtol=1e-5)
    assert (ghost[fs] > 0.05 * k).all() and (ghost[~fs] == 0.0).all()
    x = sim.positions()
    deep = np.linalg.norm(x, axis=1) < RADIUS - 1.5 * spec.support_radius
    assert deep.sum() > 20
    np.testing.assert_allclose(diag[deep], k, rtol=2e-3)  # lattice rows, slightly moved after one step


def test_dirichlet_default_allocates_no_air_weights():
    sim = _free_drop(6)
    solver = sim.solver
    assert sim.model.params.ghost_fill == 0 and solver.ppe_ghost is None and solver.ppe_ghost_scale is None


def test_ghost_fill_drop_keeps_the_laplace_pressure():
    """A static 2D drop with ghost-filled surface rows: core pressure within 5% of sigma / R (R from the
    particle volume), small spurious currents."""
    sim = _free_drop(12, GHOST)
    tau = math.sqrt(1000.0 * RADIUS**3 / SIGMA)
    sim.advance(0.3 * tau)
    x, p = sim.positions(), sim.pressure()
    dx = sim.spec.numerics.particle_spacing
    r = math.sqrt(sim.fluid_count * dx * dx / math.pi)
    core = np.linalg.norm(x - x.mean(axis=0), axis=1) < 0.5 * r
    ratio = p[core].mean() / (SIGMA / r)
    assert abs(ratio - 1.0) < 0.05, f"core pressure {ratio:.3f} sigma/R"
    ca = 0.01 * np.linalg.norm(sim.velocities(), axis=1).max() / SIGMA
    assert ca < 5e-3, f"capillary number of the spurious currents {ca:.2e}"


def _cylinder_impact(*extra: str) -> Simulation:
    """A 2D 4 mm cylinder hitting a plate at 1 m/s, We 30 / Re 200, g = 0, R/dx 16 (~800 particles)."""
    d, u = 0.004, 1.0
    dx = 0.5 * d / 16
    half = 2.6 * d
    overrides = [
        f"physics.surface_tension={1000 * u * u * d / 30}",
        f"physics.viscosity={1000 * u * d / 200}",
        'physics.surface_tension_model="laplace_pressure"',
        "physics.gravity=[0.0, 0.0]",
        f"numerics.particle_spacing={dx}",
        f"domain.lower=[{-half}, 0.0]",
        f"domain.upper=[{half}, {1.5 * d}]",
        f"fluid.0.radius={0.5 * d}",
        f"fluid.0.center=[0.0, {0.5 * d + 0.6 * dx}]",
        f"fluid.0.velocity=[0.0, {-u}]",
        "numerics.support_ratio=3.0",
        "numerics.dt_max=1e-4",
        MORRIS,
        *extra,
    ]
    return Simulation(SceneSpec.from_toml(SCENES / "wedge_impact_2d.toml", overrides), "cpu")


def _components_at(sim: Simulation, times_ms) -> list[int]:
    dx = sim.spec.numerics.particle_spacing
    counts = []
    for t in times_ms:
        sim.advance(t * 1e-3 - sim.time)
        _, sizes = connected_components(sim.positions(), 1.5 * dx)
        counts.append(len(sizes))
    return counts


def test_ghost_fill_keeps_the_impact_sheet_whole():
    """The spreading sheet of an impacting drop: with Dirichlet surface rows (nothing in a sheet of surface
    particles resists stretching) it tears within 3 ms; with ghost-filled rows it stays one body (measured: 3 / 9 /
    13 components at 2 / 3 / 4 ms against 1 / 1 / 1)."""
    dirichlet = _components_at(_cylinder_impact(), (2.0, 3.0, 4.0))
    ghost = _components_at(_cylinder_impact(GHOST), (2.0, 3.0, 4.0))
    assert ghost == [1, 1, 1], f"ghost fill: {ghost} components"
    assert max(dirichlet) >= 3, f"Dirichlet rows: {dirichlet} components (the sheet no longer tears?)"


def _one_pair_viscosity(cap: float, height: float, depth: float):
    """The viscous acceleration of one fluid particle at ``height`` above a wall surface from one wall particle
    ``depth`` below it, straight under it, against its numpy twin."""
    spec = load_scene("hydrostatic_column_2d.toml", MORRIS if cap > 0 else 'numerics.wall_velocity="rest"')
    params = make_params(spec, 1)
    dx = spec.numerics.particle_spacing
    assert params.wall_velocity_cap == pytest.approx(cap)
    x = wp.array([[0.0, height * dx, 0.0], [0.0, -depth * dx, 0.0]], dtype=wp.vec3, device="cpu")
    u = np.array([0.3, -0.1, 0.0], dtype=np.float32)
    v = wp.array([u], dtype=wp.vec3, device="cpu")
    start, count, index = (wp.array(a, dtype=wp.int32, device="cpu") for a in ([0], [1], [1]))
    normal = wp.array([[0.0, 1.0, 0.0]], dtype=wp.vec3, device="cpu")
    wall_depth = wp.array([depth * dx], dtype=float, device="cpu")
    acc = wp.zeros(1, dtype=wp.vec3, device="cpu")
    wp.launch(
        vk.eval_viscosity_morris_plain,
        dim=1,
        inputs=[x, v, start, count, index, params, normal, wall_depth],
        outputs=[acc],
        device="cpu",
    )
    r = (height + depth) * dx
    factor = r * float(cubic_dw_host(r, params.support, spec.dimension)) / (r * r + params.eta2)
    beta = 1.0 if cap == 0 else min(1.0 + depth / height, cap)
    expected = 2.0 * params.viscosity * params.volume / params.rest_density * factor * beta * u
    return acc.numpy()[0], expected


@pytest.mark.parametrize(
    ("cap", "height", "depth", "beta"),
    [(0.0, 0.5, 0.5, 1.0), (1.5, 0.5, 0.5, 1.5), (1.5, 1.0, 0.5, 1.5), (1.5, 2.0, 0.5, 1.25)],
)
def test_morris_wall_velocity_against_its_twin(cap, height, depth, beta):
    """u_i - u_w = min(1 + d_w / d_i, 1.5) u_i (Morris et al. 1997), and u_w = 0 for walls at rest."""
    got, expected = _one_pair_viscosity(cap, height, depth)
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    rest, _ = _one_pair_viscosity(0.0, height, depth)
    np.testing.assert_allclose(got, beta * rest, rtol=1e-5)


def test_ghost_filled_sheet_pressure_does_not_ring():
    """The lagged truncation correction of a ghost-filled row at full weight fed the row's own previous gradient back
    with a gain above 1: the spreading sheet's pressure changed sign every step (98-100% of the pressures above a
    fifth of the largest, |p| up to 11 kPa, from 2 ms on).  At GHOST_LAGGED_WEIGHT = 1/2 it does not (measured
    0-0.8%, |p| < 2 kPa)."""
    sim = _cylinder_impact(GHOST)
    sim.advance(2.0e-3)
    history = []
    for _ in range(6):
        sim.step()
        history.append(sim.pressure()[np.argsort(sim.ids())])
    p = np.array(history)
    large = np.abs(p[:-1]) > 0.2 * np.abs(p).max()
    flips = np.mean((np.sign(p[:-1]) != np.sign(p[1:]))[large])
    assert flips < 0.1, f"{flips:.0%} of the large pressures change sign every step"
    assert np.abs(p).max() < 4.0e3  # Pa; the drop's dynamic pressure rho U^2 / 2 is 500 Pa
