"""The constant K of the seed's eq. (4): scales Akinci 2013 surface tension so sigma is physical [N/m].

Akinci's cohesion + curvature force has no physical surface tension: its strength gamma has odd units
and its effect depends on the particle mass, the support radius and the dimension.  Following the
seed ("K is found for any interior particle in the initial regular configuration of particles at the
free surface"), K is computed at start-up from lattice sums of the very forces the kernels apply
(:mod:`dropsph_warp.kernels.surface_tension`, reproduced here in numpy):

1. Sample a drop of radius R_cal (16 dx in 2D, 12 dx in 3D) on the scene's regular lattice and
   evaluate, for gamma = 1, density, normals and the cohesion + curvature acceleration a_i of every
   particle (with the symmetric factor K_ij = 2 rho0 / (rho_i + rho_j)).
2. In equilibrium the incompressible pressure balances these body forces, grad p = rho a, so the
   solver's pressure at the centre is  p_c = -sum_i m a_i . e_r,i / A(r_i),  A = 4 pi r^2 (3D),
   2 pi r (2D): the lattice-sum form of  p(0) = -int_0^inf rho a_r dr.
3. Pairwise attraction carries a bulk virial, the internal pressure P_int = (1 / 2 d V) sum_j f r_ij
   of the lattice; p_c = P_int + dp, and only the mechanical pressure dp = p_c - P_int is curvature
   dependent (P_int is the same under a flat surface).  Laplace's law dp = (d - 1) sigma / R gives the
   model's surface tension per unit gamma, sigma_1 = dp R / (d - 1), R the radius of the drop's volume
   (N dx^d), and K = 1 / sigma_1.

So gamma = K sigma makes the input sigma the real surface tension.  The flat-interface Kirkwood-Buff
sum of the cohesion pair potential (physics.md §3) is computed beside it as a cross-check: for a
sharp flat interface sigma = (1 / 2 dx^(d-1)) sum_{i above} sum_{j below} U(r_ij), U(r) = int_r^h f(s) ds,
f = m^2 C the pair attraction; the Laplace calibration and it agree to the share of the curvature term
and the O(h / R) curvature correction (see tests/test_surface_tension_scale.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .kernels.sph_kernels import cubic_dw_host, cubic_w_host
from .kernels.surface_tension import COHESION_NORM_2D
from .model import lattice_kernel_sum
from .sampling import lattice_offsets


def cohesion_norm(support: float, dimension: int) -> float:
    """Normalisation of Akinci's cohesion kernel C for support h in 2D or 3D."""
    if dimension == 3:
        return 32.0 / (math.pi * support**9)
    return COHESION_NORM_2D / support**8


def cohesion_kernel(r: np.ndarray, h: float, dimension: int) -> np.ndarray:
    """Akinci's cohesion kernel C(r) [1/m^d] (numpy twin of the Warp function)."""
    r = np.asarray(r, dtype=np.float64)
    t = (h - r) ** 3 * r**3
    c = np.where(r > 0.5 * h, t, 2.0 * t - h**6 / 64.0)
    c = np.where((r > h) | (r <= 0.0), 0.0, c)
    return cohesion_norm(h, dimension) * c


def _radial_integral(f, h: float, dimension: int, n: int = 20001) -> float:
    """int f(r) dV over the ball of radius h in 2D (2 pi r dr) or 3D (4 pi r^2 dr), trapezoid rule."""
    r = np.linspace(0.0, h, n)
    shell = 2.0 * math.pi * r if dimension == 2 else 4.0 * math.pi * r**2
    y = f(r) * shell
    return float(np.sum((y[1:] + y[:-1]) * 0.5 * np.diff(r)))


def adhesion_kernel_shape(r: np.ndarray, h: float) -> np.ndarray:
    """Akinci 2013 adhesion kernel before normalisation, (-4 r^2 / h + 6 r - 2 h)^(1/4) on h/2 < r <= h [m^(1/4)]."""
    r = np.asarray(r, dtype=np.float64)
    inside = (r > 0.5 * h) & (r <= h)
    return np.where(inside, np.maximum(-4.0 * r**2 / h + 6.0 * r - 2.0 * h, 0.0) ** 0.25, 0.0)


def adhesion_norm(support: float, dimension: int) -> float:
    """Normalisation of Akinci's adhesion kernel A: its integral equals that of the cohesion kernel C (the 3D
    volume integral, also in 2D, as for C), so an adhesion beta = 1 pulls like the liquid's own cohesion.
    (Akinci et al. write 0.007 / h^3.25 in their graphics units.)"""
    target = _radial_integral(lambda r: cohesion_kernel(r, support, 3), support, 3)
    return target / _radial_integral(lambda r: adhesion_kernel_shape(r, support), support, dimension)


REPULSION_SUPPORT_FRACTION = 0.6  # h_r / h of the repulsive core


def repulsion_lambda(spacing: float, support: float, dimension: int) -> float:
    """lambda with sum_j r_ij [C(r_ij) - lambda W(r_ij, h_r)] = 0 over the regular lattice (zero bulk virial)."""
    off = lattice_offsets(support, spacing, dimension)
    r = np.linalg.norm(off, axis=1)
    r = r[r > 0]
    hr = REPULSION_SUPPORT_FRACTION * support
    return float(np.sum(r * cohesion_kernel(r, support, dimension)) / np.sum(r * cubic_w_host(r, hr, dimension)))


def pair_shape(r: np.ndarray, support: float, dimension: int, repulsion: float) -> np.ndarray:
    """The cohesion pair shape C(r) - lambda W(r, h_r) [1/m^d] applied by the kernels."""
    out = cohesion_kernel(r, support, dimension)
    if repulsion:
        out = out - repulsion * cubic_w_host(r, REPULSION_SUPPORT_FRACTION * support, dimension)
    return out


def bulk_virial_pressure(
    spacing: float, support: float, dimension: int, rest_density: float, repulsion: float = 0.0
) -> float:
    """Internal pressure P_int [Pa] of gamma = 1 cohesion in the regular lattice bulk (K_ij = 1):
    P = (1 / (2 d V)) sum_j f(r_ij) r_ij with the pair attraction f = m^2 C(r)."""
    off = lattice_offsets(support, spacing, dimension)
    r = np.linalg.norm(off, axis=1)
    r = r[r > 0]
    volume = 1.0 / lattice_kernel_sum(spacing, support, dimension)
    mass = rest_density * volume
    return float(np.sum(mass * mass * pair_shape(r, support, dimension, repulsion) * r) / (2 * dimension * volume))


def cohesion_virial_pressure(
    x: np.ndarray,
    density: np.ndarray,
    spacing: float,
    support: float,
    dimension: int,
    rest_density: float,
    gamma: float,
    repulsion: float = 0.0,
) -> np.ndarray:
    """Per-particle cohesive virial pressure P_vir,i [Pa] of the current particles (fluid only):
    P_vir,i = (gamma / (2 d V)) sum_j K_ij m^2 C(r_ij) r_ij.  The liquid's mechanical pressure is p - P_vir."""
    volume = 1.0 / lattice_kernel_sum(spacing, support, dimension)
    mass = rest_density * volume
    pairs = cKDTree(x).query_pairs(support, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    r = np.linalg.norm(x[i] - x[j], axis=1)
    k_ij = 2.0 * rest_density / (density[i] + density[j])
    w = gamma * k_ij * mass * mass * pair_shape(r, support, dimension, repulsion) * r / (2 * dimension * volume)
    out = np.zeros(len(x))
    np.add.at(out, i, w)
    np.add.at(out, j, w)
    return out


def akinci_accelerations(
    x: np.ndarray,
    spacing: float,
    support: float,
    dimension: int,
    rest_density: float,
    curvature_weight: float = 1.0,
    cohesion: bool = True,
    repulsion: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Akinci 2013 acceleration per unit gamma of a free particle set (numpy reference) and the densities.

    Same formulas, masses and volumes as the Warp kernels (fluid neighbours only).
    """
    volume = 1.0 / lattice_kernel_sum(spacing, support, dimension)
    mass = rest_density * volume
    pairs = cKDTree(x).query_pairs(support, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    rij = x[i] - x[j]
    r = np.linalg.norm(rij, axis=1)
    n = len(x)
    rho = np.full(n, mass * cubic_w_host(np.zeros(1), support, dimension)[0])
    w = mass * cubic_w_host(r, support, dimension)
    np.add.at(rho, i, w)
    np.add.at(rho, j, w)
    grad = (cubic_dw_host(r, support, dimension) / np.maximum(r, 1e-30))[:, None] * rij  # grad_i W_ij
    normal = np.zeros_like(x)
    np.add.at(normal, i, -(mass / rho[j])[:, None] * grad)
    np.add.at(normal, j, (mass / rho[i])[:, None] * grad)
    normal *= support
    k_ij = 2.0 * rest_density / (rho[i] + rho[j])
    pair = np.zeros_like(rij)
    if cohesion:
        pair += (mass * pair_shape(r, support, dimension, repulsion) / np.maximum(r, 1e-30))[:, None] * rij
    acc = np.zeros_like(x)
    np.add.at(acc, i, -k_ij[:, None] * pair)
    np.add.at(acc, j, k_ij[:, None] * pair)
    if curvature_weight != 0.0:
        dn = curvature_weight * (normal[i] - normal[j])
        np.add.at(acc, i, -k_ij[:, None] * dn)
        np.add.at(acc, j, k_ij[:, None] * dn)
    return acc, rho


@dataclass(frozen=True)
class SurfaceTensionScale:
    """K [gamma per (N/m)] and the calibration figures behind it."""

    K: float
    repulsion: float  # lambda of the repulsive core (0: plain Akinci cohesion)
    internal_pressure: float  # P_int of gamma = 1 in the lattice bulk [Pa]
    sigma_per_gamma: float  # Laplace-calibrated sigma of gamma = 1, both terms
    cohesion_share: float  # fraction of sigma_per_gamma from the cohesion term
    kirkwood_buff_cohesion: float  # flat-interface sigma of gamma = 1 from the cohesion pair potential
    calibration_radius: float  # [m]


@functools.lru_cache(maxsize=64)  # the parser's weight bound and K at start-up share the cohesion-only sum
def laplace_sigma_per_gamma(
    spacing: float,
    support: float,
    dimension: int,
    rest_density: float,
    radius_in_spacings: float,
    curvature_weight: float = 1.0,
    cohesion: bool = True,
    repulsion: float = 0.0,
) -> float:
    """Surface tension [N/m] produced by gamma = 1 on a lattice drop, from its Laplace pressure."""
    radius = radius_in_spacings * spacing
    x = lattice_offsets(radius, spacing, dimension)
    acc, _ = akinci_accelerations(x, spacing, support, dimension, rest_density, curvature_weight, cohesion, repulsion)
    mass = rest_density / lattice_kernel_sum(spacing, support, dimension)
    r = np.linalg.norm(x, axis=1)
    outer = r > 0.5 * spacing
    e_r = x[outer] / r[outer, None]
    f_r = mass * np.einsum("ij,ij->i", acc[outer], e_r)
    area = 4.0 * math.pi * r[outer] ** 2 if dimension == 3 else 2.0 * math.pi * r[outer]
    # body-force pressure at the centre minus the cohesive internal pressure = mechanical Laplace pressure
    dp = -np.sum(f_r / area)
    if cohesion:
        dp -= bulk_virial_pressure(spacing, support, dimension, rest_density, repulsion)
    cell = spacing**dimension
    r_eff = (3.0 * len(x) * cell / (4.0 * math.pi)) ** (1 / 3) if dimension == 3 else math.sqrt(len(x) * cell / math.pi)
    return dp * r_eff / (dimension - 1)


def kirkwood_buff_sigma_per_gamma(spacing: float, support: float, dimension: int, rest_density: float) -> float:
    """Flat-interface surface tension [N/m] of gamma = 1 from the cohesion pair potential on the lattice."""
    mass = rest_density / lattice_kernel_sum(spacing, support, dimension)
    s = np.linspace(0.0, support, 4001)
    c = cohesion_kernel(s, support, dimension)
    # U(r) = m^2 int_r^h C(s) ds (trapezoid on a fine grid, then interpolated)
    tail = np.concatenate([np.cumsum(((c[1:] + c[:-1]) * 0.5 * np.diff(s))[::-1])[::-1], [0.0]])
    layers = int(math.ceil(support / spacing)) + 1
    off = lattice_offsets(support + layers * spacing, spacing, dimension)
    total = 0.0
    for a in range(layers):  # particle i in layer a above the plane (height (a + 1/2) dx)
        zi = (a + 0.5) * spacing
        below = off[(zi + off[:, 1]) < 0.0]
        r = np.linalg.norm(below, axis=1)
        total += np.sum(np.interp(r, s, tail, right=0.0))
    return mass**2 * total / (2.0 * spacing ** (dimension - 1))


@functools.lru_cache(maxsize=32)
def max_curvature_weight(
    spacing: float, support: float, dimension: int, rest_density: float, zero_virial: bool = True
) -> float:
    """Largest weight of Akinci's curvature term for which K exists (cohesion outweighs curvature on the
    lattice; the Laplace sigma per gamma is linear in the weight); inf where the curvature term adds to it."""
    radius = 16.0 if dimension == 2 else 12.0
    lam = repulsion_lambda(spacing, support, dimension) if zero_virial else 0.0
    coh = laplace_sigma_per_gamma(spacing, support, dimension, rest_density, radius, 0.0, repulsion=lam)
    one = laplace_sigma_per_gamma(spacing, support, dimension, rest_density, radius, 1.0, repulsion=lam)
    return coh / (coh - one) if one < coh else math.inf


@functools.lru_cache(maxsize=32)
def surface_tension_scale(
    spacing: float,
    support: float,
    dimension: int,
    rest_density: float,
    curvature_weight: float = 1.0,
    zero_virial: bool = True,
) -> SurfaceTensionScale:
    """K for the scene's dx [m], h [m], dimension, rho0 [kg/m^3] and curvature weight (cached)."""
    radius = 16.0 if dimension == 2 else 12.0
    lam = repulsion_lambda(spacing, support, dimension) if zero_virial else 0.0
    both = laplace_sigma_per_gamma(spacing, support, dimension, rest_density, radius, curvature_weight, repulsion=lam)
    coh = laplace_sigma_per_gamma(spacing, support, dimension, rest_density, radius, 0.0, repulsion=lam)
    if not both > 0.0:
        raise ValueError(
            f"surface tension: the curvature term (weight {curvature_weight}) outweighs cohesion at support/spacing "
            f"{support / spacing:g} in {dimension}D (lattice Laplace sigma per gamma = {both:.3g}); lower the weight"
        )
    kb = kirkwood_buff_sigma_per_gamma(spacing, support, dimension, rest_density)
    return SurfaceTensionScale(
        K=1.0 / both,
        repulsion=lam,
        internal_pressure=bulk_virial_pressure(spacing, support, dimension, rest_density, lam),
        sigma_per_gamma=both,
        cohesion_share=coh / both,
        kirkwood_buff_cohesion=kb,
        calibration_radius=radius * spacing,
    )
