"""Laplace pressure on sheets one or two particles thick (kernels/thin_sheet.py): the faces' pressure against a
float64 numpy twin of the rule on a lattice strip, a bulk drop left alone, and the Taylor-Culick tension of a
two-particle strip (Taylor 1959, Culick 1960: 2 sigma per unit edge length)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene
from scipy.spatial import cKDTree

from benchmarks.validate_sheet_retraction import CASES, retract, sheet_overrides
from dropsph_warp import Simulation
from dropsph_warp.kernels.sph_kernels import cubic_dw_host, cubic_w_host
from dropsph_warp.kernels.thin_sheet import EDGE_FRACTION, PLANARITY, thin_sheet_edge_gradient

STRIP = CASES[0]  # 2D, e = 0.4 mm at dx = 0.2 mm: two particles across


def _strip(on: bool) -> Simulation:
    dim, e, dx, length_over_e = STRIP[:4]
    spec = load_scene(
        "square_relaxation_2d.toml",
        *sheet_overrides(dim, e, dx, length_over_e * e),
        'numerics.pressure_solver="jacobi"',  # Dirichlet rows take their value exactly
        f"numerics.thin_sheet_faces={'true' if on else 'false'}",
    )
    return Simulation(spec, "cpu")


def face_twin(x, fs, dx, h, dim):
    """Per particle: in-plane |grad c| over the edge gradient, and whether the rule applies (a free-surface
    particle whose fluid neighbours, at least two, are all free surface, in a plane)."""
    tree = cKDTree(x)
    ratio = np.full(len(x), np.nan)
    thin = np.zeros(len(x), dtype=bool)
    edge = thin_sheet_edge_gradient(dx, h, dim)
    for i in np.nonzero(fs)[0]:
        nb = [j for j in tree.query_ball_point(x[i], h) if j != i and np.linalg.norm(x[i] - x[j]) < h]
        if len(nb) < 2 or not fs[nb].all():
            continue
        d = x[i] - x[nb]
        r = np.linalg.norm(d, axis=1)
        moment = np.einsum("k,ka,kb->ab", cubic_w_host(r, h, dim), d, d)
        if dim == 2:
            moment[2, 2] = 2.0 * (moment[0, 0] + moment[1, 1])
        values, vectors = np.linalg.eigh(moment)
        if values[0] > PLANARITY * values[1]:
            continue  # not planar enough: the rule leaves it
        m = vectors[:, 0]
        g = (dx**dim * cubic_dw_host(r, h, dim) / r)[:, None] * d
        g = g.sum(axis=0)
        ratio[i] = np.linalg.norm(g - g.dot(m) * m) / edge
        thin[i] = True
    return ratio, thin


def test_strip_faces_take_zero_and_edges_keep_their_pressure():
    on, off = _strip(True), _strip(False)
    x0, dx, h = on.positions(), on.spec.numerics.particle_spacing, on.spec.support_radius
    on.step(1e-9)
    off.step(1e-9)
    fs = on.free_surface().astype(bool)
    assert fs.all()  # a two-particle strip is all surface
    ratio, thin = face_twin(x0.astype(np.float64), fs, dx, h, 2)
    assert thin.all()
    face = ratio < EDGE_FRACTION
    clear = np.abs(ratio - EDGE_FRACTION) > 0.02  # away from the threshold (float32 against float64)
    p_on, p_off = on.pressure(), off.pressure()
    # the end columns of the strip keep the estimator's value, the middle reads a flat face
    ends = np.abs(x0[:, 0]) > np.abs(x0[:, 0]).max() - 0.5 * dx
    assert not face[ends].any() and face.sum() > 0.7 * len(x0)
    np.testing.assert_array_equal(p_on[face & clear], 0.0)
    np.testing.assert_array_equal(p_on[~face & clear], p_off[~face & clear])
    assert np.abs(p_off[face & clear]).max() > 10.0  # the estimator's face noise this rule removes [Pa]


def test_bulk_drop_is_untouched():
    # a relaxed disk has interior particles under every surface particle: no thin particle, the same bits
    sims = [
        Simulation(
            load_scene("laplace_2d.toml", "numerics.particle_spacing=2.5e-4", f"numerics.thin_sheet_faces={v}"), "cpu"
        )
        for v in ("true", "false")
    ]
    for s in sims:
        for _ in range(3):
            s.step()
    np.testing.assert_array_equal(sims[0].positions(), sims[1].positions())
    np.testing.assert_array_equal(sims[0].pressure(), sims[1].pressure())


@pytest.mark.parametrize("on", [True, False])
def test_two_particle_strip_carries_its_edge_tension(on):
    # sigma_eff = -(dP/dt) / 2 from the half-strip's x momentum over 0.1-0.6 ms; measured 1.07 with the rule,
    # 0.35 without it (README "Sheet tension of thin sheets")
    row = retract(*STRIP, "cpu", [f"numerics.thin_sheet_faces={'true' if on else 'false'}"])
    assert row["error"] is None
    if on:
        assert 0.7 < row["sigma_eff_over_sigma"] < 1.6
    else:
        assert row["sigma_eff_over_sigma"] < 0.6


def test_particles_with_a_wall_plane_keep_their_pressure():
    # with physics.wetting = "contact_angle" the wall-image model owns the pressure of particles within a
    # support of a wall (a film on a wall is not a free sheet): the kernel on the strip with its left half
    # marked as near a wall leaves that half alone and zeroes the faces of the other half
    import warp as wp

    from dropsph_warp.kernels.thin_sheet import zero_thin_sheet_faces

    sim = _strip(True)
    x, dx, h = sim.positions(), sim.spec.numerics.particle_spacing, sim.spec.support_radius
    n = len(x)
    params = sim.model.params
    assert params.fluid_count == n and params.neighbor_stride == 1  # compact rows on the CPU
    i, j = cKDTree(x).query_pairs(h, output_type="ndarray").T
    i, j = np.r_[i, j], np.r_[j, i]
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    count = np.bincount(i, minlength=n).astype(np.int32)
    start = np.r_[0, np.cumsum(count)[:-1]].astype(np.int32)
    planes = np.zeros((n, 3), dtype=np.float32)
    planes[x[:, 0] < 0.0, 1] = 1.0
    p = wp.array(np.full(n, 100.0, dtype=np.float32), dtype=float, device="cpu")
    wp.launch(
        zero_thin_sheet_faces,
        n,
        inputs=[
            wp.array(x, dtype=wp.vec3, device="cpu"),
            wp.array(np.ones(n, dtype=np.int32), dtype=wp.int32, device="cpu"),
            wp.array(start, dtype=wp.int32, device="cpu"),
            wp.array(count, dtype=wp.int32, device="cpu"),
            wp.array(j.astype(np.int32), dtype=wp.int32, device="cpu"),
            params,
            thin_sheet_edge_gradient(dx, h, 2),
            wp.array(planes, dtype=wp.vec3, device="cpu"),
            1,
        ],
        outputs=[p],
        device="cpu",
    )
    out = p.numpy()
    ratio, thin = face_twin(x.astype(np.float64), np.ones(n, dtype=bool), dx, h, 2)
    face = thin & (ratio < EDGE_FRACTION)
    left = x[:, 0] < 0.0
    np.testing.assert_array_equal(out[left], 100.0)
    assert (face & ~left).sum() > 0.3 * n
    np.testing.assert_array_equal(out[face & ~left], 0.0)
    np.testing.assert_array_equal(out[~face & ~left], 100.0)
