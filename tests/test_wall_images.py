"""Contact angle by wall images (physics.wetting = "contact_angle", kernels/wall_images.py), 2D sessile drop.

Reference: a drop at rest on a wall meets it at theta_eq (Young); without gravity its shape is a circular
cap (physics.md §5.3).  The drop starts as the half-disk of the R0 = 2 mm disk's area sitting on the plate
(theta = 90 deg, the cap at rest for a neutral wall), R0/dx = 12; theta is the circle fit of the free-surface
particles more than 2 supports above the wall, averaged over the last quarter of 100 ms (~9 capillary
times; the shape still rings with a ~25 ms period at Oh = 0.13).  Measured (CPU, this suite's settings):
90 deg stays at 88-96 deg; 60 -> 58.3 +- 0.4, 120 -> 121.8 +- 2.7.  The default wetting = "none" dewets the
same half-disk to > 170 deg and lifts it off the plate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp
from conftest import load_scene

from dropsph_warp import Simulation
from dropsph_warp.kernels.wall_images import image_normal
from dropsph_warp.metrics import contact_angle_fit
from dropsph_warp.scene_parser import SceneError

R0 = 0.002  # m
DX = R0 / 12.0
HALF_DISK = [
    "fluid.0.center=[0.0, 0.0]",
    f"fluid.0.radius={math.sqrt(2.0) * R0}",
    'numerics.initial_overlap="remove"',
    f"numerics.particle_spacing={DX}",
    "domain.lower=[-0.01, -0.003]",
]


def _mean_angle(theta_eq: float, wetting: str, duration: float = 0.1, samples: int = 20) -> tuple[float, float]:
    sim = Simulation(
        load_scene("sessile_2d.toml", *HALF_DISK, f"solid.0.contact_angle={theta_eq}", f'physics.wetting="{wetting}"'),
        "cpu",
    )
    angles = []
    for _ in range(samples):
        sim.advance(duration / samples)
        fit = contact_angle_fit(
            sim.positions(), sim.free_surface(), [0, 0, 0], [0, 1, 0], DX, sim.spec.support_radius, 2
        )
        angles.append(fit.theta_deg if fit is not None else 180.0)
    last = np.asarray(angles[-samples // 4 :])
    return float(last.mean()), float(np.asarray(sim.positions())[:, 1].min())


@pytest.mark.parametrize("theta_eq", [60.0, 90.0, 120.0])
def test_sessile_half_disk_goes_to_theta_eq(theta_eq):
    theta, lowest = _mean_angle(theta_eq, "contact_angle")
    assert abs(theta - theta_eq) < 5.0, f"theta = {theta:.1f} deg for theta_eq = {theta_eq}"
    assert lowest < DX, "the drop must stay on the plate"


def test_without_a_wetting_model_the_half_disk_dewets():
    theta, lowest = _mean_angle(90.0, "none", duration=0.03, samples=6)
    assert theta > 150.0 and lowest > 0.6 * DX  # the documented non-wetting behaviour of wetting = "none"


@wp.kernel
def _images(nhat: wp.array(dtype=wp.vec3), cos_eq: float, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = image_normal(nhat[i], wp.vec3(0.0, 1.0, 0.0), cos_eq)


@pytest.mark.parametrize("theta_eq", [30.0, 90.0, 150.0])
def test_image_normal_mirrors_the_angle_about_theta_eq(theta_eq):
    # psi = angle of the unit normal from the wall normal towards the outward wall tangent; the image of a
    # normal at psi is at 2 theta_eq - psi: a surface at theta_eq continues into its image without a kink
    psi = np.radians([20.0, 60.0, 90.0, 135.0, 170.0])
    nhat = np.stack([np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=1)
    out = wp.zeros(len(psi), dtype=wp.vec3, device="cpu")
    wp.launch(
        _images,
        len(psi),
        [wp.array(nhat, dtype=wp.vec3, device="cpu"), math.cos(math.radians(theta_eq))],
        [out],
        device="cpu",
    )
    got = out.numpy()
    want = 2.0 * math.radians(theta_eq) - psi
    np.testing.assert_allclose(got[:, 0], np.sin(want), atol=1e-5)
    np.testing.assert_allclose(got[:, 1], np.cos(want), atol=1e-5)


def test_contact_angle_needs_the_laplace_pressure_model():
    with pytest.raises(SceneError, match=r"physics\.wetting.*needs physics\.surface_tension_model"):
        load_scene(
            "sessile_2d.toml",
            'physics.wetting="contact_angle"',
            'physics.surface_tension_model="akinci2013"',
            "numerics.curvature_weight=0.25",
        )
