"""No-slip walls against Stokes' first problem (benchmarks/validate_wall_friction.py): a 2D liquid layer sliding
on a plate loses its momentum to the wall as the series solution says.  Tolerances from the CPU runs of the
benchmark (session 12): with Morris et al.'s wall velocity the wall takes 0.947 / 0.975 of the series' momentum
from a 4 / 8-row layer by the end, the wall particles at rest 0.868 / 0.931 (the velocity's zero then sits about
half a spacing below the wall surface)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import benchmarks.validate_wall_friction as wf


def test_the_series_solution_starts_uniform_and_decays():
    e, nu = 4.0e-4, 1.6e-5
    assert math.isclose(wf.exact_mean(e, nu, 0.0), 1.0, rel_tol=2e-3)  # the series' partial sum at t = 0
    assert wf.exact_mean(e, nu, 0.01) < wf.exact_mean(e, nu, 0.001) < 1.0
    y = np.array([0.0, 0.5 * e, e])
    u = wf.exact_profile(y, e, nu, 0.002)
    assert abs(u[0]) < 1e-12 and u[0] < u[1] < u[2] < 1.0  # no slip at the wall, fastest at the free top


@pytest.mark.parametrize("rows", [4, 8])
def test_morris_walls_brake_a_layer_as_the_series_says(rows):
    morris = wf.slide(2, rows, "morris", "cpu", 3.0)
    rest = wf.slide(2, rows, "rest", "cpu", 3.0)
    assert 0.9 < morris["loss_ratio_end"] < 1.05, morris["history"]
    assert morris["profile_error_max"] < 0.07
    assert rest["loss_ratio_end"] < morris["loss_ratio_end"]  # the wall at rest holds less: its zero is below the wall
    assert morris["particles"] == rows * wf.LENGTH_DX  # nothing left the domain
