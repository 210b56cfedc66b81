"""The free-surface band options (numerics.free_surface_scan_radius, numerics.shifting_surface_band) and the
close-pair shift (numerics.shifting_repulsion), and the normal a near-surface shift loses
(numerics.shifting_surface_normal).

A 5:1 rectangle relaxing to a disk has its lattice strained into rows ~2 dx apart at one capillary time; the
default umbrella scan (radius dx) flags interior particles in the gaps as free surface, Marrone's radius (1.5 dx)
fewer of them.  The default shifting band leaves every row within a support of a surface without a normal
shift; a 1.5 dx band keeps only the surface row and the one under it tangential (with h = 3 dx the only rows
whose grad C sees the truncated support).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene

from dropsph_warp import Simulation
from dropsph_warp.errors import InputError

DX = 1e-4  # m


def _block(*overrides: str) -> Simulation:
    return Simulation(
        load_scene(
            "square_relaxation_2d.toml",
            f"numerics.particle_spacing={DX}",
            "fluid.0.lower=[-0.002, -0.0005]",
            "fluid.0.upper=[0.002, 0.0005]",
            "physics.surface_tension=0.0",
            *overrides,
        ),
        "cpu",
    )


def _deep_flags(state: dict, *overrides: str) -> np.ndarray:
    """Free-surface flags of one tiny step from ``state`` of the 5:1 rectangle, for particles more than
    2.5 dx inside its convex hull."""
    from scipy.spatial import ConvexHull

    from benchmarks.energy_budget import build_case

    sim, _, _ = build_case("rect:0.2:0.2", "cpu", list(overrides))
    sim.load_state_dict(state)
    sim.step(dt=1.0e-9)
    x = sim.positions()[:, :2].astype(np.float64)
    hull = ConvexHull(x).equations
    depth = -(x @ hull[:, :2].T + hull[:, 2]).max(axis=1)
    return sim.free_surface()[depth > 2.5 * sim.spec.numerics.particle_spacing] != 0


def test_umbrella_scan_radius_decides_whether_strained_rows_are_surface():
    """The 5:1 rectangle (benchmarks/energy_budget.py case rect) at one capillary time: its rows have separated
    to ~2 dx; 32 particles deeper than 2.5 dx are flagged with the default scan, 20 with Marrone's radius (the
    rest fail the divergence test itself)."""
    from benchmarks import validate_wetting as vw
    from benchmarks.energy_budget import build_case

    sim, _, _ = build_case("rect:0.2:0.2", "cpu", [])
    sim.advance(vw.TAU_C)
    state = sim.state_dict()
    default = _deep_flags(state)
    marrone = _deep_flags(state, "numerics.free_surface_scan_radius=1.5")
    assert default.size >= 200
    assert default.sum() >= 20
    assert marrone.sum() <= 0.75 * default.sum()


def _moved(*overrides: str) -> tuple[np.ndarray, np.ndarray]:
    """Displacement [dx] in one step of the jittered block translating at 0.1 m/s, and each particle's depth [dx]."""
    sim = _block(*overrides)
    d = sim.state_dict()
    d["x"][:, :2] += np.random.default_rng(3).uniform(-0.1, 0.1, size=(len(d["x"]), 2)) * DX
    d["v"][:, 0] = 0.1
    sim.load_state_dict(d)
    before = sim.positions().astype(np.float64)
    sim.step(dt=1.0e-5)
    depth = (np.abs(before[:, 1]).max() - np.abs(before[:, 1])) / DX
    return (sim.positions().astype(np.float64) - before)[:, :2] / DX, depth


def _normal_shift(*overrides: str) -> tuple[np.ndarray, np.ndarray]:
    """|vertical shift| [dx] of one step of a jittered block translating at 0.1 m/s along x, and each particle's
    depth under the top or bottom surface [dx] (see :func:`_moved`)."""
    moved, depth = _moved(*overrides)
    return np.abs(moved[:, 1]), depth


def test_shifting_surface_band_frees_the_rows_below_the_first():
    """With h = 3 dx only the surface row and the one under it see the truncated support in grad C; the
    default band still takes the normal shift from the rows below them, a 1.5 dx band does not."""
    dy, depth = _normal_shift()
    rows = (depth > 1.5) & (depth < 3.5)  # the third and fourth rows under the top and bottom surfaces
    first = (depth > 0.5) & (depth < 1.5)
    assert rows.sum() >= 80 and first.sum() >= 40
    dy_band, _ = _normal_shift("numerics.shifting_surface_band=1.5")
    # with the band the rows below the first move along the normal too (median 1.0e-3 against 2.5e-4 dx of
    # vertical movement, the jittered lattice's grad C not being exactly vertical)
    assert np.median(dy_band[rows]) > 2.5 * np.median(dy[rows])
    np.testing.assert_array_equal(dy_band[first], dy[first])  # the row under the surface: tangential either way


def test_surface_normal_keeps_the_tangential_shift_under_the_surface():
    """The default removes the shift's component along the particle's own grad C, which is the whole Fickian
    shift: within a support of the surface (depth < 3 dx here) particles move exactly as without shifting.
    numerics.shifting_surface_normal = "surface" removes the free surface's normal instead (vertical here), so
    they shift along the surface and hardly across it."""
    unshifted, depth = _moved("numerics.shifting=0")
    own, _ = _moved()
    surface, _ = _moved('numerics.shifting_surface_normal="surface"')
    near = depth < 2.5
    assert near.sum() >= 100 and (~near).sum() >= 50
    np.testing.assert_array_equal(own[near], unshifted[near])
    assert np.abs(own[~near] - unshifted[~near]).max() > 1e-4  # the interior does shift
    shift = surface[near] - unshifted[near]
    assert np.median(np.abs(shift[:, 0])) > 1e-4  # along the surface
    assert np.median(np.abs(shift[:, 1])) < 0.2 * np.median(np.abs(shift[:, 0]))  # hardly across it


def _closest_pair_after_step(*overrides: str) -> tuple[float, float]:
    """(before, after) distance [dx] of a pair squeezed to 0.4 dx in the middle of a block translating at 0.1 m/s."""
    sim = _block(*overrides)
    d = sim.state_dict()
    x = d["x"]
    i = int(np.argmin(np.linalg.norm(x[:, :2], axis=1)))
    j = int(np.argsort(np.linalg.norm(x[:, :2] - x[i, :2], axis=1))[1])
    x[j, :2] = x[i, :2] + 0.4 * DX * (x[j, :2] - x[i, :2]) / np.linalg.norm(x[j, :2] - x[i, :2])
    d["v"][:, 0] = 0.1
    sim.load_state_dict(d)
    before = np.linalg.norm(x[i, :2] - x[j, :2]) / DX
    sim.step(dt=1.0e-5)
    y = sim.positions()
    return before, float(np.linalg.norm(y[i, :2] - y[j, :2]) / DX)


def test_shifting_repulsion_parts_a_close_pair():
    """Xu et al. 2009's close-pair shift (numerics.shifting_repulsion) pushes a pair 0.4 dx apart further apart
    than the Fickian shift alone, whose kernel gradient vanishes at r -> 0."""
    before, fickian = _closest_pair_after_step()
    _, xu = _closest_pair_after_step("numerics.shifting_repulsion=0.3")
    assert before == pytest.approx(0.4, abs=1e-3)
    assert xu - before > 2.0 * max(fickian - before, 0.0)
    assert xu - before > 1e-3


@pytest.mark.parametrize(
    "override",
    [
        "numerics.free_surface_scan_radius=0.2",
        "numerics.shifting_surface_band=6",
        'numerics.shifting_surface_band="x"',
        "numerics.shifting_repulsion=-1",
        'numerics.shifting_surface_normal="wall"',
    ],
)
def test_band_options_reject_bad_values(override):
    key = override.split("=")[0]
    with pytest.raises(InputError, match=key.replace(".", r"\.")):
        load_scene("square_relaxation_2d.toml", override)
