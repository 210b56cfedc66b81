"""Tests of dropsph_warp.metrics / dropsph_warp.preview on synthetic lattices with known answers (no Warp)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dropsph_warp.metrics import (
    MetricsRecorder,
    beta_max_correlations,
    center_of_mass,
    com_velocity,
    connected_components,
    contact_angle_cap,
    contact_angle_fit,
    droplet_volumes,
    frame_metrics,
    kinetic_energy,
    spherical_cap_reference,
    spread_diameter,
    surface_area_estimate,
    surface_energy,
)

ANGLES = (30.0, 60.0, 90.0, 120.0, 150.0)
DX = 1.0e-3  # 1 mm spacing: SI inputs of the size the engine uses
ORIGIN = np.zeros(3)


def cap_lattice(theta_deg: float, dimension: int, r0_over_dx: float, offset: float = 0.0):
    """Spherical cap holding the volume of a free drop of radius R0 = r0_over_dx * DX, wall y = 0 (2D) / z = 0 (3D).

    Particles: the points of a regular lattice of spacing DX (layers at heights (k + 1/2) DX, the
    first one half a spacing above the wall; in-plane offset ``offset`` * DX) inside the cap region;
    free surface: those within 1.0 DX of the curved boundary.
    """
    a, h, r = spherical_cap_reference(theta_deg, dimension, r0_over_dx * DX)
    zc = -r * math.cos(math.radians(theta_deg))
    n = int(math.ceil(r / DX)) + 2
    ax = (np.arange(-n, n + 1) + offset) * DX
    hz = (np.arange(0, int(math.ceil(h / DX)) + 2) + 0.5) * DX
    if dimension == 2:
        x, y = np.meshgrid(ax, hz, indexing="ij")
        p = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
        d = np.hypot(p[:, 0], p[:, 1] - zc)
        normal = np.array([0.0, 1.0, 0.0])
    else:
        x, y, z = np.meshgrid(ax, ax, hz, indexing="ij")
        p = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
        d = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - zc) ** 2)
        normal = np.array([0.0, 0.0, 1.0])
    keep = d < r
    return p[keep], d[keep] > r - DX, normal, a, h, r


def ball_lattice(dimension: int, r_over_dx: float, offset: float = 0.3):
    n = int(r_over_dx) + 2
    ax = (np.arange(-n, n + 1) + offset) * DX
    g = np.meshgrid(*([ax] * dimension), indexing="ij")
    p = np.stack([c.ravel() for c in g], axis=1)
    d = np.linalg.norm(p, axis=1)
    r = r_over_dx * DX
    keep = d < r
    p = p[keep]
    if dimension == 2:
        p = np.hstack([p, np.zeros((p.shape[0], 1))])
    return p, d[keep] > r - DX


# ------------------------------------------------------------------------------------------------
# references


@pytest.mark.parametrize(
    "theta,a3,h3,a2,h2",
    [
        (30, 2.1341, 0.5718, 2.9445, 0.7890),
        (60, 1.6079, 0.9283, 1.9586, 1.1308),
        (90, 1.2599, 1.2599, 1.4142, 1.4142),
        (120, 0.9165, 1.5874, 0.9655, 1.6724),
        (150, 0.5022, 1.8741, 0.5074, 1.8935),
    ],
)
def test_spherical_cap_reference_reproduces_physics_table(theta, a3, h3, a2, h2):
    a, h, r = spherical_cap_reference(theta, 3, 1.0)
    assert (round(a, 4), round(h, 4)) == (a3, h3)
    assert math.isclose(a, r * math.sin(math.radians(theta))) and math.isclose(h / a, math.tan(math.radians(theta) / 2))
    # volume of the cap equals that of the unit sphere
    assert math.isclose(math.pi * h * h * (3 * r - h) / 3, 4 * math.pi / 3, rel_tol=1e-12)
    a, h, r = spherical_cap_reference(theta, 2, 1.0)
    assert (round(a, 4), round(h, 4)) == (a2, h2)
    t = math.radians(theta)
    assert math.isclose(r * r * (t - math.sin(t) * math.cos(t)), math.pi, rel_tol=1e-12)


@pytest.mark.parametrize("we,re,lo,hi", [(50, 500, 2.16, 2.37), (100, 1000, 2.64, 2.83), (200, 2000, 3.17, 3.39)])
def test_beta_max_band_at_90_degrees(we, re, lo, hi):
    b = beta_max_correlations(we, re, 90.0)
    vals = [b["pasandideh_fard_1996"], b["laan_2014"], b["scheller_bousfield_1995"]]
    assert b["min"] == min(vals) and b["max"] == max(vals)
    # physics.md §5.4 quotes the bands to 2 decimals.  The formulas give 2.156-2.368 (We = 50),
    # 2.665-2.814 (We = 100) and 3.186-3.344 (We = 200): the first band is reproduced, the other two
    # stated bands are up to 0.045 wider than what the three formulas span, so we check "inside".
    assert all(lo - 0.006 <= v <= hi + 0.006 for v in vals)
    assert b["max"] - b["min"] > 0.1  # the correlations do disagree at these We
    if we == 50:
        assert (round(b["min"], 2), round(b["max"], 2)) == (lo, hi)


def test_beta_max_trends():
    base = beta_max_correlations(100, 1000, 90.0)
    assert beta_max_correlations(200, 1000, 90.0)["max"] > base["max"]  # more inertia, more spreading
    assert beta_max_correlations(100, 2000, 90.0)["laan_2014"] > base["laan_2014"]  # less viscous
    # only Pasandideh-Fard sees the wettability; a wetting surface spreads further
    assert beta_max_correlations(100, 1000, 30.0)["pasandideh_fard_1996"] > base["pasandideh_fard_1996"]
    assert beta_max_correlations(100, 1000, 30.0)["laan_2014"] == base["laan_2014"]


# ------------------------------------------------------------------------------------------------
# contact angle, spread


@pytest.mark.parametrize("dimension,r0", [(2, 30.0), (3, 16.0)])
@pytest.mark.parametrize("theta", ANGLES)
def test_contact_angle_fit_recovers_cap_angle(dimension, r0, theta):
    p, fs, n, a, h, r = cap_lattice(theta, dimension, r0)
    support = 3.0 * DX
    fit = contact_angle_fit(p, fs, ORIGIN, n, DX, support, dimension)
    assert fit is not None and fit.n_points >= 6
    assert abs(fit.theta_deg - theta) < 3.0
    assert fit.min_height == pytest.approx(2 * support)
    assert math.isclose(fit.center_height, -fit.radius * math.cos(math.radians(fit.theta_deg)), rel_tol=1e-9)
    assert fit.base_radius == pytest.approx(a, abs=1.5 * DX)
    assert fit.residual_rms < DX


def test_contact_angle_fit_fallback_and_none():
    p, fs, n, *_ = cap_lattice(30.0, 2, 10.0)  # h = 7.9 dx: nothing above 2 supports of 4 dx
    fit = contact_angle_fit(p, fs, ORIGIN, n, DX, 4.0 * DX, 2)
    assert fit is not None and fit.min_height == pytest.approx(4.0 * DX)
    assert contact_angle_fit(p, fs, ORIGIN, n, DX, 20.0 * DX, 2) is None
    # a cap of radius 30 dx at 30 deg is 4 dx high: above 3 dx only the flat top row is left, whose
    # circle fit bends the wrong way; it is rejected rather than reported as ~180 deg
    r = 30 * DX
    r0 = r / math.sqrt(math.pi / (math.pi / 6 - math.sin(math.pi / 6) * math.cos(math.pi / 6)))
    p, fs, n, *_ = cap_lattice(30.0, 2, r0 / DX)
    assert contact_angle_fit(p, fs, ORIGIN, n, DX, 3.0 * DX, 2) is None


@pytest.mark.parametrize("dimension,r0", [(2, 30.0), (3, 16.0)])
@pytest.mark.parametrize("theta", ANGLES)
def test_contact_angle_cap_and_spread(dimension, r0, theta):
    p, fs, n, a, h, r = cap_lattice(theta, dimension, r0)
    cap = contact_angle_cap(p, ORIGIN, n, DX, dimension)
    assert cap.theta_min_deg <= cap.theta_deg <= cap.theta_max_deg
    assert cap.height == pytest.approx(h, abs=0.5 * DX)
    d = spread_diameter(p, ORIGIN, n, DX)
    assert 2 * cap.base_radius == pytest.approx(d)
    cot = 1.0 / math.tan(math.radians(theta))
    if 60.0 <= theta <= 90.0:
        assert abs(d - 2 * a) <= DX
        assert cap.theta_min_deg <= theta <= cap.theta_max_deg
    else:
        # the outermost particle of a 2 dx band sits ~band*dx*|cot theta| off the contact line:
        # inside it for small angles, outside it for large ones (documented bias of the convention)
        assert (d < 2 * a) if theta < 90 else (d > 2 * a)
        assert abs(d - 2 * a) <= DX + 2 * 2.0 * DX * abs(cot)
    # first layer + extrapolation to the wall: within its ±dx/2 band at every angle
    corr = contact_angle_cap(p, ORIGIN, n, DX, dimension, contact_line_correction=True)
    assert corr.theta_min_deg <= theta <= corr.theta_max_deg
    assert abs(corr.base_radius - a) <= 0.6 * DX


def test_spread_diameter_none_touching_and_flat_film():
    p = np.stack([np.arange(11) * DX, np.full(11, 10 * DX), np.zeros(11)], axis=1)
    assert spread_diameter(p, ORIGIN, [0, 1, 0], DX) == 0.0
    assert contact_angle_cap(p, ORIGIN, [0, 1, 0], DX, 2) is None
    p[:, 1] = 0.5 * DX  # a one-row film from x = 0 to 10 dx: covers [-dx/2, 10.5 dx]
    assert spread_diameter(p, ORIGIN, [0, 1, 0], DX) == pytest.approx(11 * DX)
    # any orientation of the wall
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert spread_diameter(p @ rot.T, ORIGIN, rot @ [0, 1, 0], DX) == pytest.approx(11 * DX)


# ------------------------------------------------------------------------------------------------
# droplets


def test_connected_components_two_blobs_and_dumbbell():
    p, _ = ball_lattice(3, 4.0)
    q = p + [12 * DX, 0, 0]
    small = p[np.linalg.norm(p, axis=1) < 3 * DX] + [0, 20 * DX, 0]
    labels, counts = connected_components(np.vstack([small, p, q, small + [0, 20 * DX, 0]]), 1.5 * DX)
    assert counts.tolist() == [len(p), len(q), len(small), len(small)]
    assert labels[len(small)] == 0 and labels[0] == 2
    # two blobs only
    labels, counts = connected_components(np.vstack([p, q]), 1.5 * DX)
    assert len(counts) == 2 and set(labels[: len(p)]) == {0}
    # a one-particle neck joins them into a dumbbell
    neck = np.stack([np.arange(3, 10) * DX + 0.3 * DX, np.full(7, 0.3 * DX), np.full(7, 0.3 * DX)], axis=1)
    labels, counts = connected_components(np.vstack([p, neck, q]), 1.5 * DX)
    assert counts.tolist() == [len(p) + len(neck) + len(q)]
    assert np.all(labels == 0)
    e_labels, e_counts = connected_components(np.zeros((0, 3)), 1.5 * DX)
    assert e_labels.size == 0 and e_counts.size == 0


@pytest.mark.parametrize("dimension", [2, 3])
def test_droplet_volumes_sum(dimension):
    p, _ = ball_lattice(dimension, 5.0)
    q = p + [0, 0, 15 * DX] if dimension == 3 else p + [15 * DX, 0, 0]
    pts = np.vstack([p, q[: len(q) // 2]])
    labels, counts = connected_components(pts, 1.5 * DX)
    vols = droplet_volumes(labels, DX, dimension)
    assert vols.sum() == pytest.approx(len(pts) * DX**dimension)
    assert vols.tolist() == pytest.approx((counts * DX**dimension).tolist())
    assert vols[0] >= vols[-1]


# ------------------------------------------------------------------------------------------------
# momentum, energy, surface


def test_momentum_and_energy_exact():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -3.0]])
    m = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(center_of_mass(x, m), [2.0 / 6.0, 6.0 / 6.0, 0.0])
    np.testing.assert_allclose(com_velocity(v, m), [1.0 / 6.0, 4.0 / 6.0, -9.0 / 6.0])
    assert kinetic_energy(v, m) == pytest.approx(0.5 * (1 * 1 + 2 * 4 + 3 * 9))
    assert kinetic_energy(v, 2.0) == pytest.approx(0.5 * 2.0 * 14.0)
    np.testing.assert_allclose(center_of_mass(x, 5.0), x.mean(axis=0))
    assert surface_energy(np.array([1, 0, 1, 1]), 0.07, DX, 3) == pytest.approx(0.07 * 3 * DX**2)
    assert surface_energy(np.array([True, False]), 0.07, DX, 2) == pytest.approx(0.07 * DX)


@pytest.mark.parametrize("r_over_dx", [15.0, 30.0])
def test_surface_area_circle_2d(r_over_dx):
    p, fs = ball_lattice(2, r_over_dx)
    exact = 2 * math.pi * r_over_dx * DX
    raster = surface_area_estimate(p, fs, DX, 2)
    count = surface_area_estimate(p, fs, DX, 2, method="count")
    assert abs(raster / exact - 1) < 0.015  # measured: +0.6 % (R = 30 dx), -0.6 % (R = 15 dx)
    assert abs(count / exact - 1) < 0.05  # measured: -0.8 %, -1.3 % (layer of 1 dx)


@pytest.mark.parametrize("theta", ANGLES)
def test_surface_area_cap_2d_liquid_gas_only(theta):
    p, fs, n, a, h, r = cap_lattice(theta, 2, 30.0)
    exact = 2 * math.radians(theta) * r  # arc length, no wetted base
    est = surface_area_estimate(p, fs, DX, 2, wall_point=ORIGIN, wall_normal=n)
    assert abs(est / exact - 1) < 0.02  # measured -0.9 % .. +1.5 %


def test_surface_area_sphere_3d_count():
    p, fs = ball_lattice(3, 16.0)
    exact = 4 * math.pi * (16 * DX) ** 2
    est = surface_area_estimate(p, fs, DX, 3)
    assert -0.10 < est / exact - 1 < 0.0  # measured -6 %: the 1 dx layer lies inside the surface (~ -dx/R)
    with pytest.raises(ValueError):
        surface_area_estimate(p, fs, DX, 3, method="raster")


# ------------------------------------------------------------------------------------------------
# frame metrics, recorder, preview


def test_frame_metrics_sessile_drop_with_satellite(tmp_path):
    p, fs, n, a, h, r = cap_lattice(90.0, 2, 20.0)
    sat, sat_fs = ball_lattice(2, 3.0)
    sat = sat + [0, 40 * DX, 0]
    pos = np.vstack([sat, p])
    free = np.concatenate([sat_fs, fs])
    vel = np.zeros_like(pos)
    vel[:, 1] = -0.5
    mass = 1000.0 * DX**2
    out = frame_metrics(
        pos,
        vel,
        free,
        particle_mass=mass,
        dx=DX,
        dimension=2,
        support_radius=3 * DX,
        sigma=0.07,
        wall_point=ORIGIN,
        wall_normal=n,
    )
    json.dumps(out, allow_nan=False)
    assert out["droplet_count"] == 2 and out["droplet_particle_counts"] == [len(p), len(sat)]
    assert out["total_volume"] == pytest.approx(len(pos) * DX**2)
    assert out["wall_droplet"] == 0
    assert out["com_velocity"] == pytest.approx([0.0, -0.5, 0.0])
    assert out["com_normal_velocity"] == pytest.approx(-0.5)
    assert out["kinetic_energy"] == pytest.approx(0.5 * mass * len(pos) * 0.25)
    assert out["kinetic_energy_com"] == pytest.approx(out["kinetic_energy"])
    assert abs(out["contact_angle_fit"]["theta_deg"] - 90.0) < 3.0
    assert out["contact_angle_cap"]["theta_min_deg"] <= 90.0 <= out["contact_angle_cap"]["theta_max_deg"]
    assert abs(out["spread_diameter"] - 2 * a) <= DX
    cc = out["contact_angle_cap_corrected"]
    assert cc["theta_min_deg"] <= 90.0 <= cc["theta_max_deg"]
    exact_area = math.pi * r + 2 * math.pi * 3 * DX
    assert out["surface_area"] == pytest.approx(exact_area, rel=0.05)
    assert out["surface_energy"] == pytest.approx(0.07 * free.sum() * DX)
    # no wall: wall entries are None
    nowall = frame_metrics(pos, vel, free, particle_mass=mass, dx=DX, dimension=2, support_radius=3 * DX)
    assert nowall["spread_diameter"] is None and nowall["contact_angle_fit"] is None
    assert nowall["com_height"] is None

    rec = MetricsRecorder(
        particle_mass=mass,
        dx=DX,
        dimension=2,
        support_radius=3 * DX,
        sigma=0.07,
        wall_point=ORIGIN,
        wall_normal=n,
        metadata={"scene": "test"},
    )
    rec.record(0.0, pos, vel, free)
    rec.record(1e-3, pos + [0, 50 * DX, 0], vel, free)  # lifted off: not touching
    t, d = rec.series("spread_diameter")
    assert t.tolist() == [0.0, 1e-3] and d[1] == 0.0
    _, th = rec.series("contact_angle_fit.theta_deg")
    assert np.isnan(th[1]) and abs(th[0] - 90) < 3
    path = rec.write_json(tmp_path / "sub" / "metrics.json")
    data = json.loads(path.read_text())
    assert [f["time"] for f in data["frames"]] == [0.0, 1e-3]
    assert data["metadata"] == {"scene": "test"}
    assert [x.name for x in path.parent.iterdir()] == ["metrics.json"]  # no temp file left


@pytest.mark.parametrize("dimension", [2, 3])
def test_render_preview_writes_png(tmp_path, dimension):
    pytest.importorskip("matplotlib")
    from dropsph_warp.preview import render_preview

    if dimension == 2:
        p, _ = ball_lattice(2, 8.0)
        solid = np.stack([np.arange(-15, 16) * DX, np.full(31, -0.5 * DX), np.zeros(31)], axis=1)
        normal = [0.0, 1.0, 0.0]
        p = p + [0, 9 * DX, 0]
    else:
        p, _ = ball_lattice(3, 6.0)
        xs, zs = np.meshgrid(np.arange(-10, 11) * DX, np.arange(-10, 11) * DX)
        solid = np.stack([xs.ravel(), np.full(xs.size, -0.5 * DX), zs.ravel()], axis=1)
        normal = [0.0, 1.0, 0.0]
        p = p + [0, 7 * DX, 0]
    frames = [
        {"time": 0.0, "positions": p, "speed": np.linalg.norm(p, axis=1), "solid_positions": solid},
        {"time": 0.0123, "positions": p * [1.3, 0.6, 1.0], "speed": np.linalg.norm(p, axis=1)},
    ]
    out = render_preview(
        frames,
        tmp_path / "preview.png",
        dimension=dimension,
        dx=DX,
        wall_point=ORIGIN,
        wall_normal=normal,
        title="test",
        scatter3d=dimension == 3,
    )
    data = out.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["preview.png"]
