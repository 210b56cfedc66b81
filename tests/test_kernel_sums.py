"""Cubic spline sums on a regular lattice: sum (m/rho0) W = 1 and sum (m/rho0) grad W = 0 in the bulk."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from dropsph_warp.kernels.sph_kernels import cubic_grad, cubic_norm, cubic_w
from dropsph_warp.sampling import lattice_offsets


@wp.kernel
def _sums(
    offsets: wp.array(dtype=wp.vec3),
    h: float,
    norm: float,
    vol: float,
    w_sum: wp.array(dtype=float),
    g_sum: wp.array(dtype=wp.vec3),
):
    k = wp.tid()
    r = offsets[k]
    d = wp.length(r)
    wp.atomic_add(w_sum, 0, vol * cubic_w(d, h, norm))
    wp.atomic_add(g_sum, 0, vol * cubic_grad(-r, d, h, norm))


def _lattice_sums(dimension, ratio, device):
    dx = 1.0e-3
    h = ratio * dx
    off = lattice_offsets(h, dx, dimension)
    w = wp.zeros(1, dtype=float, device=device)
    g = wp.zeros(1, dtype=wp.vec3, device=device)
    wp.launch(
        _sums,
        dim=len(off),
        inputs=[
            wp.array(off.astype(np.float32), dtype=wp.vec3, device=device),
            h,
            cubic_norm(h, dimension),
            dx**dimension,
            w,
            g,
        ],
        device=device,
    )
    return float(w.numpy()[0]), g.numpy()[0], h


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("ratio", [2.0, 2.5, 3.0])
def test_partition_of_unity_and_zero_gradient(device, dimension, ratio):
    w, g, h = _lattice_sums(dimension, ratio, device)
    # m / rho0 = dx^d: the lattice sum of the normalised cubic spline is within 1% of one
    assert w == pytest.approx(1.0, abs=0.01)
    # the gradient sum cancels by symmetry: |sum| h << 1
    assert np.linalg.norm(g) * h < 1e-5


@pytest.mark.parametrize("dimension", [2, 3])
def test_kernel_integrates_to_one(dimension):
    """Continuous check of the normalisation: integral of W over its support = 1 (midpoint rule)."""
    h = 1.0
    r = np.linspace(0.0, h, 200001)[:-1] + 0.5 * h / 200000
    q = r / h
    w = np.where(q <= 0.5, 6 * q**3 - 6 * q**2 + 1, 2 * (1 - q) ** 3) * cubic_norm(h, dimension)
    shell = 4 * np.pi * r**2 if dimension == 3 else 2 * np.pi * r
    assert np.sum(w * shell) * (h / 200000) == pytest.approx(1.0, rel=1e-6)
