"""Smoothing kernels as ``@wp.func``: cubic spline with *support radius* h (Akinci 2013 convention).

q = r / h;  W = k (6q^3 - 6q^2 + 1) for q <= 1/2,  W = 2k (1 - q)^3 for 1/2 < q <= 1,  else 0,
with k = 8 / (pi h^3) in 3D and 40 / (7 pi h^2) in 2D (passed in as ``norm``).
"""

import math

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})


def cubic_norm(support_radius: float, dimension: int) -> float:
    """Normalisation k of the cubic spline for support radius h [m] in 2D or 3D."""
    h = support_radius
    if dimension == 3:
        return 8.0 / (math.pi * h**3)
    if dimension == 2:
        return 40.0 / (7.0 * math.pi * h**2)
    raise ValueError(f"dimension must be 2 or 3, got {dimension}")


def cubic_w_host(r, h: float, dimension: int):
    """numpy twin of :func:`cubic_w` for arrays of r [m] (start-up lattice sums, reference tests)."""
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q <= 0.5, 6 * q**3 - 6 * q**2 + 1, 2 * (1 - q) ** 3)
    return np.where(q > 1.0, 0.0, w) * cubic_norm(h, dimension)


def cubic_dw_host(r, h: float, dimension: int):
    """numpy twin of :func:`cubic_dw` (dW/dr)."""
    q = np.asarray(r, dtype=np.float64) / h
    dw = np.where(q <= 0.5, 18 * q**2 - 12 * q, -6 * (1 - q) ** 2) / h
    return np.where(q > 1.0, 0.0, dw) * cubic_norm(h, dimension)


@wp.func
def cubic_w(r: float, h: float, norm: float):
    q = r / h
    if q > 1.0:
        return 0.0
    if q <= 0.5:
        return norm * (6.0 * q * q * q - 6.0 * q * q + 1.0)
    t = 1.0 - q
    return norm * 2.0 * t * t * t


@wp.func
def cubic_dw(r: float, h: float, norm: float):
    """dW/dr (<= 0)."""
    q = r / h
    if q > 1.0:
        return 0.0
    if q <= 0.5:
        return norm * (18.0 * q * q - 12.0 * q) / h
    t = 1.0 - q
    return -norm * 6.0 * t * t / h


@wp.func
def cubic_grad(rij: wp.vec3, r: float, h: float, norm: float):
    """Gradient of W with respect to x_i, for r_ij = x_i - x_j."""
    if r < 1.0e-12 * h:
        return wp.vec3(0.0)
    return rij * (cubic_dw(r, h, norm) / r)


@wp.func
def laplacian_factor(rij: wp.vec3, r: float, h: float, norm: float, eta2: float):
    """F_ij = r_ij . grad_i W_ij / (r^2 + eta^2) (<= 0): the Cummins & Rudman / Morris pair factor."""
    return r * cubic_dw(r, h, norm) / (r * r + eta2)
