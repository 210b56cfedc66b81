"""The wall-image mirror plane raised above the wall surface (numerics.wall_image_lift, kernels/wall_images.py), with
the free-surface-normal shifting (numerics.shifting_surface_normal = "surface"), on the sessile drop of
benchmarks/validate_wetting.py.

Reference: a drop at rest on a wall meets it at theta_eq (Young; physics.md §5.3), within 5 deg in 2D and 3 deg in 3D
(issue 3's pass lines).  With "surface" alone (session 18) the 2D drop on a 120 deg plate stands at 133 deg and the 3D
one on a neutral (90 deg) plate at 100-101 deg: the liquid's lowest row rests above the dx / 2 where an ideal
lattice's images would continue it, and the gap to its images reads as a pinch at the line.  Measured with the
plane 0.1 dx up (CPU, session 19): 2D R0/dx 12 120 deg from 90 deg 118.0, 90 from 60 88.3; 3D R0/dx 8 90 from 120
92.2, 90 from 60 89.8.
"""

from __future__ import annotations

import pytest
from conftest import load_scene

from benchmarks import validate_wetting as vw
from dropsph_warp.errors import InputError
from dropsph_warp.plan import step_plan

LIFTED = ('numerics.shifting_surface_normal="surface"', "numerics.wall_image_lift=0.1")


def _row(theta_eq, theta0, dim, r_over_dx, extra):
    duration = vw.auto_duration(theta_eq, theta0, dim, r_over_dx)
    return vw.sessile(theta_eq, theta0, dim, r_over_dx, "contact_angle", "cpu", duration, extra=extra)


def test_lifted_plane_removes_the_2d_hydrophobic_bias():
    lifted = _row(120.0, 90.0, 2, 12.0, LIFTED)
    plain = _row(120.0, 90.0, 2, 12.0, LIFTED[:1])
    assert lifted["error"] is None and lifted["lost_particles"] == 0
    assert abs(lifted["theta_fit"] - 120.0) < 5.0, lifted["theta_fit"]
    assert plain["theta_fit"] - 120.0 > 8.0, plain["theta_fit"]  # the bias the lift removes (133 deg measured)


def test_lifted_plane_holds_a_neutral_wall_at_90_in_3d():
    # the receding start (100.7 deg without the lift); from 120 deg (100.9 without) it gives 92.2, in the README table
    row = _row(90.0, 60.0, 3, 8.0, LIFTED)
    assert row["error"] is None
    assert abs(row["theta_fit"] - 90.0) < 3.0, row["theta_fit"]
    assert abs(row["base_over_ref"] - 1.0) < 0.06, row["base_over_ref"]  # the spherical-cap table's base radius


def test_plan_names_the_lift():
    plain = {s.name: s.reason for s in step_plan(load_scene("sessile_2d.toml"))}
    lifted = {s.name: s.reason for s in step_plan(load_scene("sessile_2d.toml", "numerics.wall_image_lift=0.1"))}
    assert "mirror plane" not in plain["contact_angle_wall_images"]
    assert "mirror plane 0.1 dx above the wall surface" in lifted["contact_angle_wall_images"]


@pytest.mark.parametrize("value", ["-0.1", "0.6", '"x"'])
def test_lift_rejects_bad_values(value):
    with pytest.raises(InputError, match=r"numerics\.wall_image_lift.*\[0, 0\.5\]"):
        load_scene("sessile_2d.toml", f"numerics.wall_image_lift={value}")
