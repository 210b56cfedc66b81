"""The wide-normal curvature estimator (kernels/curvature.py): the kernels against a float64 numpy twin on a
relaxed lattice drop, and the 3D Laplace pressure it gives (physics.md §5.1) on the CPU."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load_scene
from scipy.spatial import cKDTree

from dropsph_warp import Simulation
from dropsph_warp.kernels.curvature import (
    DET_MIN,
    DIRECTION_MIN,
    SMALL_RADIUS,
    WIDE_MIN_FRACTION,
    WIDE_SUPPORT_RATIO,
    flat_surface_gradient,
)
from dropsph_warp.kernels.sph_kernels import cubic_dw_host, cubic_w_host


def _pairs(x: np.ndarray, radius: float):
    i, j = cKDTree(x).query_pairs(radius, output_type="ndarray").T
    i, j = np.r_[i, j], np.r_[j, i]
    d = x[i] - x[j]
    return i, j, d, np.linalg.norm(d, axis=1)


def layer_sums(normals, i, j, d, gw, threshold=0.5):
    """The surface-layer estimator's sums over the pairs (i, j): (layer flags, sum (n_j - n_i).grad W,
    sum (x_j - x_i).grad W), over pairs whose both normals exceed ``threshold``."""
    n = len(normals)
    ln = np.linalg.norm(normals, axis=1)
    layer = ln > threshold
    unit = normals / np.maximum(ln, 1e-300)[:, None]
    both = layer[i] & layer[j]
    div_n = np.bincount(i[both], weights=np.einsum("ka,ka->k", unit[j] - unit[i], gw)[both], minlength=n)
    div_x = np.bincount(i[both], weights=-np.einsum("ka,ka->k", d, gw)[both], minlength=n)
    return layer, div_n, div_x


def curvature_twin(x, fs, normals, dx, h, volume, dim, threshold=0.5):
    """kappa of every free-surface particle by the formulas of kernels/curvature.py, in float64 (x: fluid
    positions [m], fs: free-surface flags, normals: the support-h colour normals of compute_normals)."""
    n = len(x)
    wide = WIDE_SUPPORT_RATIO * h
    i, j, d, r = _pairs(x, h)
    near = fs.copy()
    np.logical_or.at(near, i, fs[j])
    # wide normals: -grad c with support 2h, for particles on or next to the surface
    wi, wj, wd, wr = _pairs(x, wide)
    grad_c = np.zeros((n, 3))
    for a in range(3):
        grad_c[:, a] = np.bincount(wi, weights=cubic_dw_host(wr, wide, dim) / wr * wd[:, a], minlength=n)
    grad_c *= volume
    length = np.where(near, np.linalg.norm(grad_c, axis=1), 0.0)
    nhat = np.where(near[:, None] & (length[:, None] > 1e-30), -grad_c / np.maximum(length, 1e-300)[:, None], 0.0)
    flat = flat_surface_gradient(wide, dim)
    wide_ok = length > WIDE_MIN_FRACTION * flat
    gw = volume * (cubic_dw_host(r, h, dim) / r)[:, None] * d  # grad_i W_ij, d = x_i - x_j
    # this side of the liquid, neighbours whose normal has a direction
    side = (np.einsum("ka,ka->k", nhat[j], nhat[i]) > 0.0) & (length[j] > DIRECTION_MIN * flat)
    moment = np.einsum("ka,kb->kab", -d, gw) * side[:, None, None]
    grad_n = np.einsum("ka,kb->kab", nhat[j] - nhat[i], gw) * side[:, None, None]
    m = np.zeros((n, 3, 3))
    g = np.zeros((n, 3, 3))
    np.add.at(m, i, moment)
    np.add.at(g, i, grad_n)
    w = cubic_w_host(r, h, dim) * side
    along = np.einsum("ka,ka->k", -d, nhat[i])
    weight = np.bincount(i, weights=w, minlength=n)
    offset = np.bincount(i, weights=w * along, minlength=n)
    outward = np.zeros(n)
    np.maximum.at(outward, i[side], along[side])
    if dim == 2:
        m[:, 2, 2] = 1.0
    layer, div_n, div_x = layer_sums(normals, i, j, d, gw, threshold)  # the surface-layer fallback
    kappa = np.full(n, np.nan)
    dim1 = dim - 1.0
    for k in np.nonzero(fs)[0]:
        ok = wide_ok[k]
        if ok and layer[k] and div_x[k] > 0.1 and div_n[k] / div_x[k] * h > SMALL_RADIUS:
            ok = False  # a feature smaller than the wide support: the layer estimate
        if ok and weight[k] > 0 and abs(np.linalg.det(m[k])) > DET_MIN:
            kap = np.trace(g[k] @ np.linalg.inv(m[k]))
            kap = kap / (1.0 - kap * (offset[k] / weight[k]) / dim1)
            kappa[k] = kap / (1.0 + kap * (0.5 * dx + outward[k]) / dim1)
        elif layer[k] and div_x[k] > 0.1:
            kappa[k] = dim1 * div_n[k] / div_x[k]
    return kappa, wide_ok


def _relaxed_drop(*overrides: str) -> Simulation:
    sim = Simulation(load_scene("laplace_2d.toml", "numerics.particle_spacing=5e-4", *overrides), "cpu")
    sim.advance(0.01)  # the lattice disk relaxes its corners
    sim.step(dt=1.0e-9)  # the curvature of the positions now held (they move by ~1e-15 m in this step)
    return sim


def test_wide_normal_curvature_matches_numpy_twin():
    sim = _relaxed_drop()
    term = next(t for t in sim.solver.terms if t.name == "surface_tension_laplace_pressure")
    assert term.wide
    x = sim.positions().astype(np.float64)
    fs = sim.free_surface()
    spec, params = sim.spec, sim.model.params
    sigma = spec.physics.surface_tension
    kappa, wide_ok = curvature_twin(
        x,
        fs,
        term.normals.numpy().astype(np.float64),
        spec.numerics.particle_spacing,
        spec.support_radius,
        params.volume,
        spec.dimension,
    )
    got = term.raw_pressure.numpy() / sigma
    assert fs.sum() > 40 and np.isfinite(kappa[fs]).all()
    assert wide_ok[fs].mean() > 0.9  # a drop of R/dx = 10: the wide normals hold almost everywhere
    radius = math.sqrt(sim.fluid_count * spec.numerics.particle_spacing**2 / math.pi)
    err = np.abs(got[fs] - kappa[fs]) * radius
    print(
        f"wide-normal curvature vs twin: max |d kappa| R = {err.max():.2e}, "
        f"mean kappa R = {kappa[fs].mean() * radius:.3f}"
    )
    assert err.max() < 1e-3
    assert np.all(got[~fs] == 0.0)
    assert kappa[fs].mean() * radius == pytest.approx(1.0, abs=0.1)  # R/dx = 10: one particle's estimate


def test_surface_layer_estimator_is_the_fallback_twin():
    """With curvature_estimator = "surface_layer" the same kernel returns the layer estimate everywhere."""
    sim = _relaxed_drop('numerics.curvature_estimator="surface_layer"')
    term = next(t for t in sim.solver.terms if t.name == "surface_tension_laplace_pressure")
    assert not term.wide and term.wide_normals is None
    x = sim.positions().astype(np.float64)
    fs = sim.free_surface()
    spec, params = sim.spec, sim.model.params
    normals = term.normals.numpy().astype(np.float64)
    h, dim = spec.support_radius, spec.dimension
    i, j, d, r = _pairs(x, h)
    gw = params.volume * (cubic_dw_host(r, h, dim) / r)[:, None] * d
    layer, div_n, div_x = layer_sums(normals, i, j, d, gw)
    ok = fs & layer & (div_x > 0.1)
    expect = np.where(ok, (dim - 1) * div_n / np.where(ok, div_x, 1.0), 0.0)
    got = term.raw_pressure.numpy() / spec.physics.surface_tension
    assert ok.sum() > 40
    assert np.abs(got - expect).max() * 0.005 < 1e-3  # kappa R, R = 5 mm


def test_laplace_pressure_3d_wide_normal():
    """3D static drop, R/dx = 8, h = 2.5 dx: core pressure within 3% of 2 sigma / R (measured 0.979 here, 0.984
    in benchmarks.validate_surface_tension; the surface-layer estimator gave 1.113 at this resolution)."""
    r_over_dx, radius, sigma = 8.0, 0.005, 0.07
    sim = Simulation(
        load_scene(
            "laplace_2d.toml",
            f"numerics.particle_spacing={radius / r_over_dx}",
            "numerics.support_ratio=2.5",
            "scene.dimension=3",
            "domain.lower=[-0.02, -0.02, -0.02]",
            "domain.upper=[0.02, 0.02, 0.02]",
            "physics.gravity=[0.0, 0.0, 0.0]",
            "fluid.0.center=[0.0, 0.0, 0.0]",
        ),
        "cpu",
    )
    tau = math.sqrt(sim.spec.physics.density * radius**3 / sigma)
    dx = sim.spec.numerics.particle_spacing
    volume_radius = (3 * sim.fluid_count * dx**3 / (4 * math.pi)) ** (1 / 3)
    samples = []
    while sim.time < 1.2 * tau:
        sim.advance(0.1 * tau)
        if sim.time > 0.6 * tau:
            x, p, fs = sim.positions(), sim.pressure(), sim.free_surface()
            dist, _ = cKDTree(x[fs]).query(x)
            samples.append(p[dist > sim.spec.support_radius].mean())
    ratio = np.mean(samples) / (2 * sigma / volume_radius)
    print(f"Laplace 3D R/dx=8, wide normal: p_core / (2 sigma / R) = {ratio:.4f}")
    assert ratio == pytest.approx(1.0, abs=0.03)


def test_thin_sheet_falls_back_to_the_layer_estimate():
    """A 2D sheet four particles thick: its rims (radius ~2 dx < h / 0.6) take the surface-layer estimate, its
    flat faces the wide normals; the kernel equals the twin on both."""
    dx = 1e-4
    sim = Simulation(
        load_scene(
            "square_relaxation_2d.toml",
            f"numerics.particle_spacing={dx}",
            "fluid.0.lower=[-0.0015, -0.0002]",
            "fluid.0.upper=[0.0015, 0.0002]",
        ),
        "cpu",
    )
    sim.step(dt=1.0e-9)
    term = next(t for t in sim.solver.terms if t.name == "surface_tension_laplace_pressure")
    x = sim.positions().astype(np.float64)
    fs = sim.free_surface()
    spec = sim.spec
    kappa, wide_ok = curvature_twin(
        x, fs, term.normals.numpy().astype(np.float64), dx, spec.support_radius, sim.model.params.volume, 2
    )
    got = term.raw_pressure.numpy() / spec.physics.surface_tension
    rim = fs & (np.abs(x[:, 0]) > 0.0015 - 3 * dx)
    face = fs & (np.abs(x[:, 0]) < 0.0015 - 8 * dx)
    assert rim.sum() >= 8 and face.sum() >= 20
    assert np.nanmax(np.abs(got[fs] - np.nan_to_num(kappa[fs]))) * dx < 1e-4
    assert wide_ok[face].all()
    # the rims read a curvature of order 1 / (2 dx), the faces none
    assert np.median(np.abs(got[rim])) * dx > 0.1
    assert np.abs(got[face]).max() * dx < 0.05


def test_mid_plane_of_a_three_particle_sheet_does_not_bend_its_faces():
    """A 3D sheet three particles thick: its mid-plane has |grad c| ~ 0 by symmetry, so the direction of its wide
    normal is round-off.  Counted on the faces' side (before DIRECTION_MIN) it made the flat faces read kappa dx ~ 0.85,
    more than the rims' 2 / e, and the sheet had no Taylor-Culick drive (sigma_eff 0.57 -> 0.80 with the fix,
    benchmarks/validate_sheet_retraction.py).  What the faces still read (~0.1) is the surface-layer fallback
    counting the far face (documented in kernels/curvature.py)."""
    dx, half, e = 1e-4, 2e-3, 3e-4
    sim = Simulation(
        load_scene(
            "square_relaxation_2d.toml",
            f"numerics.particle_spacing={dx}",
            "scene.dimension=3",
            "numerics.support_ratio=2.5",
            "physics.gravity=[0.0, 0.0, 0.0]",
            f"fluid.0.lower=[{-half}, {-e / 2}, {-half}]",
            f"fluid.0.upper=[{half}, {e / 2}, {half}]",
            f"domain.lower=[{-2 * half}, {-2 * half}, {-2 * half}]",
            f"domain.upper=[{2 * half}, {2 * half}, {2 * half}]",
        ),
        "cpu",
    )
    sim.step(dt=1.0e-9)
    term = next(t for t in sim.solver.terms if t.name == "surface_tension_laplace_pressure")
    x = sim.positions()
    kappa = term.raw_pressure.numpy()[: sim.fluid_count] / sim.spec.physics.surface_tension
    fs = sim.free_surface().astype(bool)
    inner = (np.abs(x[:, 0]) < half - 8 * dx) & (np.abs(x[:, 2]) < half - 8 * dx)
    face = fs & inner & (np.abs(x[:, 1]) > 0.5 * dx)
    rim = fs & (np.abs(x[:, 0]) > half - dx) & (np.abs(x[:, 2]) < half - 8 * dx)
    assert face.sum() >= 200 and rim.sum() >= 20
    assert np.abs(kappa[face]).max() * dx < 0.15  # nearly flat (was 0.85)
    assert np.median(kappa[rim]) * e / 2 > 0.5  # the rim, a half cylinder of radius ~e / 2, reads ~2 / e
