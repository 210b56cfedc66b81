"""Receding and advancing contact lines with the free-surface-normal shifting
(numerics.shifting_surface_normal = "surface", kernels/shifting.py), the sessile drop of benchmarks/validate_wetting.py.

Reference: a drop at rest on a wall meets it at theta_eq (Young; physics.md §5.3), here within 5 deg in 2D and 3 deg
in 3D (issue 3's pass lines).  With the default shifting no particle within a support of the free surface is
shifted; a receding 2D line then overshoots and the drop stands at 125-135 deg on a 90 deg plate (README "Wetting",
session 18), the 3D line from 90 deg stalls at 82.5 deg on the 60 deg plate.  Measured with "surface" (CPU): 2D R0/dx
12 90 deg from 60 deg 93.5, 60 deg from a flat box (30 deg) 57.2; 3D R0/dx 8 60 deg from 90 deg 58.1.
"""

from __future__ import annotations

import pytest

from benchmarks import validate_wetting as vw

SURFACE = ('numerics.shifting_surface_normal="surface"',)


@pytest.mark.parametrize("theta_eq, theta0", [(90.0, 60.0), (60.0, 30.0)])
def test_receding_line_settles_at_theta_eq_2d(theta_eq, theta0):
    duration = vw.auto_duration(theta_eq, theta0, 2, 12.0)  # as the table: until Cox-Voinov has settled
    row = vw.sessile(theta_eq, theta0, 2, 12.0, "contact_angle", "cpu", duration, extra=SURFACE)
    assert row["error"] is None and row["lost_particles"] == 0
    assert abs(row["theta_fit"] - theta_eq) < 5.0, row["theta_fit"]
    assert abs(row["base_over_ref"] - 1.0) < 0.06, row["base_over_ref"]  # the spherical-cap table's base radius


def test_advancing_line_reaches_theta_eq_3d():
    row = vw.sessile(60.0, 90.0, 3, 8.0, "contact_angle", "cpu", vw.MIN_DURATION, extra=SURFACE)
    assert row["error"] is None
    assert abs(row["theta_fit"] - 60.0) < 3.0, row["theta_fit"]
    assert abs(row["base_over_ref"] - 1.0) < 0.08, row["base_over_ref"]
