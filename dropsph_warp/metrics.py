"""Droplet metrics for one frame of fluid particles: pure numpy/scipy, no Warp.

Every function takes host arrays of the FLUID particles of one frame:

- ``positions`` (N, 3) [m]; 2D scenes have ``z = 0`` and ``dimension = 2`` (only x and y are used).
- ``velocities`` (N, 3) [m/s].
- ``free_surface`` (N,) bool/int flags from the engine's free-surface detection.
- ``particle_mass`` [kg] (in 2D the engine's "mass" is rho0 * dx^2, i.e. kg per metre of depth).
- ``dx`` the particle spacing [m]; ``dimension`` 2 or 3.
- a flat wall, for wall metrics: ``wall_point`` (3,) on the wall SURFACE and ``wall_normal`` (3,)
  pointing into the fluid side.  The "height" of a point is ``(x - wall_point) . n_hat`` [m].

Conventions (shared by all wall metrics):

- A particle of spacing dx stands for a cell of size dx, so particle CENTRES sit half a spacing inside
  the liquid surface: the first layer on a wall has its centres at height dx/2, the outermost particles
  of a drop of surface radius R have centres at about R - dx/2.  The estimators below add dx/2 (per
  side) back to go from particle centres to the liquid surface.
- Droplets are connected components of the graph "distance <= link_length" (1.5 dx at call sites).
- Wall metrics in :func:`frame_metrics` refer to the LARGEST droplet that touches the wall.

All formulas are in the docstrings; physics.md §5.3 (spherical cap) and §5.4 (beta_max) are the
references for :func:`spherical_cap_reference` and :func:`beta_max_correlations`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as _cc
from scipy.spatial import cKDTree

__all__ = [
    "CapEstimate",
    "ContactAngleFit",
    "MetricsRecorder",
    "beta_max_correlations",
    "center_of_mass",
    "com_velocity",
    "connected_components",
    "contact_angle_cap",
    "contact_angle_fit",
    "cox_voinov_relaxation",
    "cox_voinov_settling_time",
    "droplet_volumes",
    "frame_metrics",
    "kinetic_energy",
    "spherical_cap_reference",
    "spread_diameter",
    "surface_area_estimate",
    "surface_energy",
    "wall_heights",
]


# --------------------------------------------------------------------------------------------------
# helpers


def _pos(positions: np.ndarray, dimension: int | None = None) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"positions must have shape (N, 3) (or (N, d)); got {p.shape}")
    if dimension is not None:
        if dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3, got {dimension}")
        if p.shape[1] < dimension:
            raise ValueError(f"positions have {p.shape[1]} columns, dimension is {dimension}")
        p = p[:, :dimension]
    return p


def _wall(wall_point, wall_normal, dim: int) -> tuple[np.ndarray, np.ndarray]:
    wp = np.asarray(wall_point, dtype=np.float64).reshape(-1)[:dim]
    wn = np.asarray(wall_normal, dtype=np.float64).reshape(-1)[:dim]
    nrm = float(np.linalg.norm(wn))
    if not np.isfinite(nrm) or nrm == 0.0:
        raise ValueError(f"wall_normal must be a non-zero vector in the first {dim} components, got {wall_normal}")
    return wp, wn / nrm


def _masses(masses, n: int) -> np.ndarray:
    m = np.asarray(masses, dtype=np.float64)
    if m.ndim == 0:
        return np.full(n, float(m))
    m = m.reshape(-1)
    if m.shape[0] != n:
        raise ValueError(f"masses has {m.shape[0]} entries for {n} particles")
    return m


def _f(x) -> float | None:
    """JSON-friendly float: None for None / NaN / inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def wall_heights(positions: np.ndarray, wall_point, wall_normal, dimension: int = 3) -> np.ndarray:
    """Signed height of each particle centre above the wall surface, ``h_i = (x_i - p_w) . n_hat`` [m]."""
    p = _pos(positions, dimension)
    wp, wn = _wall(wall_point, wall_normal, p.shape[1])
    return (p - wp) @ wn


def _contact_particles(p: np.ndarray, wp: np.ndarray, wn: np.ndarray, dx: float, band: float) -> np.ndarray:
    """Indices of particles with ``|height| < band * dx``."""
    h = (p - wp) @ wn
    return np.flatnonzero(np.abs(h) < band * dx)


# --------------------------------------------------------------------------------------------------
# droplets


def connected_components(positions: np.ndarray, link_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Split particles into droplets: connected components of the graph ``|x_i - x_j| <= link_length``.

    Uses ``scipy.spatial.cKDTree.query_pairs`` and ``scipy.sparse.csgraph.connected_components``.
    Use ``link_length = 1.5 * dx`` (more than the lattice spacing, less than two spacings).

    Returns ``(labels, counts)``: ``labels`` (N,) int64 with label 0 the LARGEST droplet (labels ordered
    by decreasing particle count, ties by first particle index), ``counts`` (n_droplets,) particle
    counts in that order.  Empty input gives two empty arrays.
    """
    p = _pos(positions)
    n = p.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if not link_length > 0.0:
        raise ValueError(f"link_length must be > 0, got {link_length}")
    pairs = cKDTree(p).query_pairs(float(link_length), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    ncomp, raw = _cc(graph, directed=False)
    counts_raw = np.bincount(raw, minlength=ncomp)
    first = np.full(ncomp, n, dtype=np.int64)
    np.minimum.at(first, raw, np.arange(n))
    order = np.lexsort((first, -counts_raw))  # by count descending, then by first index
    remap = np.empty(ncomp, dtype=np.int64)
    remap[order] = np.arange(ncomp)
    return remap[raw], counts_raw[order].astype(np.int64)


def droplet_volumes(labels: np.ndarray, dx: float, dimension: int) -> np.ndarray:
    """Volume of each droplet, ``V_k = count_k * dx^dimension`` [m^3; m^2 (area) in 2D], in label order."""
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    if labels.size == 0:
        return np.zeros(0)
    return np.bincount(labels).astype(np.float64) * float(dx) ** int(dimension)


# --------------------------------------------------------------------------------------------------
# wall metrics


def spread_diameter(
    positions: np.ndarray, wall_point, wall_normal, dx: float, band: float = 2.0, dimension: int = 3
) -> float:
    """Wetted (spread) diameter D [m] of the particles touching a wall plane.

    Contact particles: ``|height| < band * dx`` (physics.md §5.4 measures D_max from particles within
    ~2 dx of the wall).  With ``c`` their centroid and ``r_i`` the in-plane distance of particle i from
    ``c`` (the normal component removed),

        D = 2 * max_i r_i + dx,

    i.e. the outermost particle centres plus one particle diameter (dx/2 on each side), the surface
    sitting half a spacing outside the last centres.  0.0 if no particle touches.

    Accuracy (lattice caps of R0 = 30 dx in 2D / 16 dx in 3D, see tests), D - 2a in units of dx at
    30/60/90/120/150 deg: 2D -1.7/-0.5/+0.2/+1.1/+4.6, 3D -0.8/+0.2/+0.9/+2.3/+5.3 (in 3D the max over
    many rim particles sits nearer the surface than dx/2, hence ~+dx at 90 deg).  The convention measures
    the outermost particle of the whole band, so it is biased by ~band*dx*|cot(theta)| away from 2a:
    low (the contact line lies under the first layer) for small theta, high (the drop bulges over its
    contact line) for theta > 90 deg.  Use ``band=1.0`` (first layer only) to halve that.
    """
    p = _pos(positions, dimension)
    wp, wn = _wall(wall_point, wall_normal, p.shape[1])
    idx = _contact_particles(p, wp, wn, dx, band)
    if idx.size == 0:
        return 0.0
    q = p[idx]
    d = q - q.mean(axis=0)
    d -= np.outer(d @ wn, wn)
    return float(2.0 * np.sqrt((d * d).sum(axis=1)).max() + dx)


@dataclass
class ContactAngleFit:
    """Result of :func:`contact_angle_fit` (SI units, angles in degrees).

    theta_deg: contact angle from cos(theta) = -z_c / R, clipped to [0, 180].
    radius: liquid-surface radius R = (fitted radius of the particle centres) + dx/2 [m].
    center_height: z_c, height of the fitted centre above the wall surface [m].
    base_radius: a = sqrt(R^2 - z_c^2) [m], None where |z_c| >= R (the sphere misses the wall).
    residual_rms: rms of the geometric residuals |x_i - c| - R_centres of the fitted points [m].
    n_points: number of free-surface particles used; min_height: their height cut-off [m].
    center: fitted centre (dimension components) [m].
    """

    theta_deg: float
    radius: float
    center_height: float
    base_radius: float | None
    residual_rms: float
    n_points: int
    min_height: float
    center: list[float]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float):
                d[k] = _f(v)
        return d


def _kasa_fit(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) circle/sphere fit: least squares of |x|^2 = 2 c.x + k, R^2 = k + |c|^2."""
    mu = q.mean(axis=0)
    y = q - mu
    a = np.hstack([2.0 * y, np.ones((y.shape[0], 1))])
    b = (y * y).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:-1]
    r2 = sol[-1] + c @ c
    return c + mu, float(np.sqrt(max(r2, 0.0)))


def _geometric_refine(q: np.ndarray, c: np.ndarray, r: float, iterations: int = 20) -> tuple[np.ndarray, float]:
    """Gauss-Newton on sum_i (|x_i - c| - R)^2, started from the Kasa fit."""
    c = c.copy()
    for _ in range(iterations):
        d = q - c
        dist = np.sqrt((d * d).sum(axis=1))
        if np.any(dist == 0.0):
            break
        res = dist - r
        jac = np.hstack([-d / dist[:, None], -np.ones((q.shape[0], 1))])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        if not np.all(np.isfinite(step)):
            break
        c += step[:-1]
        r += step[-1]
        if np.abs(step).max() < 1e-12 * max(r, 1e-300):
            break
    return c, float(r)


def contact_angle_fit(
    positions: np.ndarray,
    free_surface: np.ndarray,
    wall_point,
    wall_normal,
    dx: float,
    support_radius: float,
    dimension: int,
    *,
    refine: bool = True,
    min_points: int = 6,
) -> ContactAngleFit | None:
    """Contact angle from a circle (2D) / sphere (3D) fitted to the free-surface particles (physics.md §5.3).

    Points: free-surface particles of ONE droplet whose centre height above the wall surface is
    > 2 * support_radius (away from the contact-line region, where the wall disturbs the flags and
    the shape); if fewer than ``min_points`` (6), > 1 * support_radius; if still fewer, None.

    Fit: algebraic least squares (Kasa): minimise sum_i (|x_i|^2 - 2 c.x_i - k)^2, R_c^2 = k + |c|^2,
    then (``refine=True``) Gauss-Newton on the geometric residuals |x_i - c| - R_c.  The particle
    centres sit half a spacing inside the liquid surface, so the surface radius is R = R_c + dx/2.

    Angle: with z_c = (c - wall_point) . n_hat the centre's height above the wall surface,
    cos(theta) = -z_c / R, clipped to [-1, 1] (theta in [0, 180] deg).  a = sqrt(R^2 - z_c^2).
    Also None if the fitted sphere does not contain the centroid of ``positions`` (a cap is inside its
    sphere; this rejects the fit of a nearly flat patch bending the wrong way), so pass ONE droplet.

    Measured on lattice caps (equal volume to a drop of R0 = 30 dx in 2D, 16 dx in 3D, support 3 dx):
    |error| <= 0.45 deg in 2D and <= 0.9 deg in 3D over 30-150 deg; the fit needs a few layers of
    surface above the cut (a cap only ~2 supports high fails or is rejected).
    """
    p = _pos(positions, dimension)
    fs = np.asarray(free_surface).reshape(-1).astype(bool)
    if fs.shape[0] != p.shape[0]:
        raise ValueError(f"free_surface has {fs.shape[0]} entries for {p.shape[0]} particles")
    wp, wn = _wall(wall_point, wall_normal, p.shape[1])
    h = (p - wp) @ wn
    q = None
    cut = 0.0
    for factor in (2.0, 1.0):
        cut = factor * float(support_radius)
        sel = fs & (h > cut)
        if np.count_nonzero(sel) >= max(min_points, dimension + 1):
            q = p[sel]
            break
    if q is None:
        return None
    c, rc = _kasa_fit(q)
    if refine:
        c, rc = _geometric_refine(q, c, rc)
    d = q - c
    resid = np.sqrt((d * d).sum(axis=1)) - rc
    r_surf = rc + 0.5 * dx
    # a cap lies inside its own sphere: a fit whose sphere misses the droplet's centroid is spurious
    # (e.g. one flat row of points fitted by a circle bending the wrong way)
    if not (np.isfinite(rc) and np.linalg.norm(p.mean(axis=0) - c) < r_surf):
        return None
    zc = float((c - wp) @ wn)
    cos_t = float(np.clip(-zc / r_surf, -1.0, 1.0)) if r_surf > 0 else float("nan")
    theta = math.degrees(math.acos(cos_t)) if math.isfinite(cos_t) else float("nan")
    a = math.sqrt(r_surf * r_surf - zc * zc) if r_surf * r_surf > zc * zc else None
    return ContactAngleFit(
        theta_deg=theta,
        radius=float(r_surf),
        center_height=zc,
        base_radius=a,
        residual_rms=float(np.sqrt(np.mean(resid * resid))),
        n_points=int(q.shape[0]),
        min_height=cut,
        center=[float(v) for v in c],
    )


@dataclass
class CapEstimate:
    """Result of :func:`contact_angle_cap` (SI units, angles in degrees).

    theta_deg = 2 atan(h / a); theta_min_deg / theta_max_deg: the same with (h - dx/2, a + dx/2) and
    (h + dx/2, a - dx/2), the ±dx/2 band of the height/base method.  height h and base_radius a [m].
    """

    theta_deg: float
    theta_min_deg: float
    theta_max_deg: float
    height: float
    base_radius: float

    def to_dict(self) -> dict[str, Any]:
        return {k: _f(v) for k, v in asdict(self).items()}


def contact_angle_cap(
    positions: np.ndarray,
    wall_point,
    wall_normal,
    dx: float,
    dimension: int,
    band: float = 2.0,
    *,
    contact_line_correction: bool = False,
) -> CapEstimate | None:
    """Contact angle of ONE droplet from its height and base, assuming a spherical cap (tan(theta/2) = h/a).

    h = max_i height_i + dx/2 (highest particle centre plus half a spacing);
    a = spread_diameter(..., band) / 2 (particles within ``band`` * dx of the wall, see there);
    theta = 2 atan(h / a); the band [theta_min, theta_max] uses (h - dx/2, a + dx/2) and
    (h + dx/2, a - dx/2).  None if no particle touches the wall.  Biased like :func:`spread_diameter`
    for theta far from 90 deg (a is then off by ~band*dx*|cot theta|; measured on lattice caps:
    theta low by 4-9 deg at 150 deg, outside its own band from ~120 deg on).

    ``contact_line_correction=True``: a from the FIRST layer only (|height| < dx, mean height z1),
    extrapolated along the cap to the wall: a = (max_i r_i + dx/2) + z1 cot(theta), iterated with
    theta = 2 atan(h / a) (a fixed point, 20 iterations at most, a >= dx/2).  This removes the
    theta-dependent bias (the truth falls inside the ±dx/2 band at 30-150 deg in the tests).
    """
    p = _pos(positions, dimension)
    wp, wn = _wall(wall_point, wall_normal, p.shape[1])
    if p.shape[0] == 0:
        return None
    hgt = (p - wp) @ wn
    h = float(hgt.max()) + 0.5 * dx
    if contact_line_correction:
        first = np.abs(hgt) < dx
        if not first.any():
            return None
        z1 = float(hgt[first].mean())
        a1 = 0.5 * spread_diameter(p[first], wp, wn, dx, band=1.0, dimension=p.shape[1])
        a = a1
        for _ in range(20):
            t = 2.0 * math.atan2(max(h, 0.0), a)
            a_new = max(a1 + z1 / math.tan(t), 0.5 * dx) if 0.0 < t < math.pi else a1
            if abs(a_new - a) < 1e-9 * dx:
                a = a_new
                break
            a = a_new
    else:
        dspread = spread_diameter(p, wp, wn, dx, band=band, dimension=p.shape[1])
        if dspread <= 0.0:
            return None
        a = 0.5 * dspread

    def th(hh: float, aa: float) -> float:
        if aa <= 0.0:
            return 180.0
        return math.degrees(2.0 * math.atan2(max(hh, 0.0), aa))

    return CapEstimate(
        theta_deg=th(h, a),
        theta_min_deg=th(h - 0.5 * dx, a + 0.5 * dx),
        theta_max_deg=th(h + 0.5 * dx, a - 0.5 * dx),
        height=h,
        base_radius=a,
    )


# --------------------------------------------------------------------------------------------------
# momentum and energy


def center_of_mass(positions: np.ndarray, masses) -> np.ndarray:
    """Centre of mass, ``sum m_i x_i / sum m_i`` [m] ((3,) for (N, 3) input).  ``masses``: scalar or (N,)."""
    p = _pos(positions)
    m = _masses(masses, p.shape[0])
    mt = m.sum()
    if p.shape[0] == 0 or mt == 0.0:
        return np.full(p.shape[1], np.nan)
    return (m[:, None] * p).sum(axis=0) / mt


def com_velocity(velocities: np.ndarray, masses) -> np.ndarray:
    """Centre-of-mass velocity, ``sum m_i u_i / sum m_i`` [m/s] (total momentum over total mass)."""
    return center_of_mass(velocities, masses)


def kinetic_energy(velocities: np.ndarray, masses) -> float:
    """Kinetic energy ``E_k = 1/2 sum m_i |u_i|^2`` [J]; in 2D the masses are per unit depth so E_k is J/m."""
    v = _pos(velocities)
    m = _masses(masses, v.shape[0])
    return float(0.5 * (m * (v * v).sum(axis=1)).sum())


def surface_energy(free_surface: np.ndarray, sigma: float, dx: float, dimension: int) -> float:
    """ESTIMATE of the surface energy ``E_s = sigma * n_fs * dx^(dimension-1)`` [J; J/m in 2D].

    n_fs is the number of flagged free-surface particles: each is taken to own a dx^(d-1) patch of
    surface, which is right on average for a free-surface layer exactly one spacing thick and scales
    with whatever thickness the free-surface detector actually flags.  See
    :func:`surface_area_estimate` for a flag-independent 2D estimate.  Includes the wetted area if the
    detector flags particles on a wall.
    """
    n_fs = int(np.count_nonzero(np.asarray(free_surface)))
    return float(sigma) * n_fs * float(dx) ** (int(dimension) - 1)


def _crofton_perimeter(mask: np.ndarray, g: float) -> float:
    """Cauchy-Crofton perimeter of a 2D binary image of pixel size g, 4 directions (0, 45, 90, 135 deg).

    P = (1/2) int_0^pi int n(phi, p) dp dphi  ~  (pi/8) g [N_0 + N_90 + (N_45 + N_135)/sqrt(2)],
    N_phi the number of 0/1 transitions along the lines of direction phi (spacing g, or g/sqrt(2)).
    """
    m = mask.astype(np.int8)
    n0 = np.count_nonzero(m[1:, :] != m[:-1, :])
    n90 = np.count_nonzero(m[:, 1:] != m[:, :-1])
    n45 = np.count_nonzero(m[1:, 1:] != m[:-1, :-1])
    n135 = np.count_nonzero(m[1:, :-1] != m[:-1, 1:])
    return float(math.pi / 8.0 * g * (n0 + n90 + (n45 + n135) / math.sqrt(2.0)))


def _raster_perimeter_2d(
    p: np.ndarray, dx: float, cells_per_dx: int = 4, smoothing: float = 1.25
) -> tuple[float, float]:
    """Perimeter [m] and area [m^2] of the 0.5 level set of a Gaussian-smoothed colour field of 2D particles.

    c(x) = sum_j dx^2 G_s(x - x_j) (bulk value 1, 0.5 half a spacing outside the last row of a flat
    lattice), G a Gaussian of std ``smoothing`` * dx, sampled on a grid of dx / ``cells_per_dx``
    (cloud-in-cell deposit + ``scipy.ndimage.gaussian_filter``), thresholded at 0.5, measured with
    the Crofton formula.  std 1.25 dx smooths out the lattice staircase (0.75 dx leaves +3 % on a
    lattice circle); the level set of a circle shrinks by only ~s^2/(2R).
    """
    g = dx / cells_per_dx
    s = smoothing * dx
    pad = 2.0 * dx + 4.0 * s
    lo = p.min(axis=0) - pad
    shape = tuple(np.ceil((p.max(axis=0) + pad - lo) / g).astype(int) + 2)
    u = (p - lo) / g
    i0 = np.floor(u).astype(int)
    f = u - i0
    grid = np.zeros(shape)
    for ox in (0, 1):
        wx = f[:, 0] if ox else 1.0 - f[:, 0]
        for oy in (0, 1):
            wy = f[:, 1] if oy else 1.0 - f[:, 1]
            np.add.at(grid, (i0[:, 0] + ox, i0[:, 1] + oy), wx * wy)
    grid *= (dx / g) ** 2  # each particle carries dx^2 of area: the field is an area fraction
    field = ndimage.gaussian_filter(grid, s / g, mode="constant", truncate=4.0)
    mask = field > 0.5
    return _crofton_perimeter(mask, g), float(np.count_nonzero(mask)) * g * g


def surface_area_estimate(
    positions: np.ndarray,
    free_surface: np.ndarray,
    dx: float,
    dimension: int,
    *,
    wall_point=None,
    wall_normal=None,
    method: str = "auto",
) -> float:
    """Liquid surface area [m^2] (3D) or perimeter [m] (2D, per unit depth: m^2/m).

    method ``"count"``: n_fs * dx^(d-1) (as :func:`surface_energy`); it scales with the thickness of
    the flagged layer and, even for a layer exactly one spacing thick, undercounts a curved surface
    by ~dx/(2R) (2D) or ~dx/R (3D) because the layer lies inside the surface.
    method ``"raster"`` (2D only; what ``"auto"`` means in 2D): the perimeter of the 0.5 level set
    of a Gaussian-smoothed (std 1.25 dx) colour field rasterised at dx/4, measured by the
    Cauchy-Crofton formula, per droplet (components linked at 1.5 dx).  It does not use the flags.
    With a wall, droplets touching it (|height| < 2 dx) are mirrored through the wall plane and half
    the perimeter of the mirrored set is used: the liquid-gas length only, without the wetted base.
    Features thinner than ~2 dx (single-row films, lone particles) vanish from the smoothed field:
    a droplet whose raster area is not within 10 % of n dx^2 falls back to its flag count.
    3D ``"auto"`` is ``"count"``.

    Measured on lattice circles R/dx = 10-30 and 2D caps (R0/dx = 30, 30-150 deg): raster within
    1.6 % (-4 % for one R/dx = 10 lattice circle whose particle count is itself 3 % short of pi R^2); count with a
    one-spacing flag layer -1 % to -17 % in 2D, -2 % to -15 % in 3D (spheres R/dx = 10-16, caps).
    """
    p = _pos(positions, dimension)
    fs = np.asarray(free_surface).reshape(-1).astype(bool)
    if method == "auto":
        method = "raster" if dimension == 2 else "count"
    if method == "count":
        return float(np.count_nonzero(fs)) * float(dx) ** (dimension - 1)
    if method != "raster":
        raise ValueError(f"unknown method {method!r} (use 'auto', 'count' or 'raster')")
    if dimension != 2:
        raise ValueError("method 'raster' is implemented for dimension 2 only")
    if p.shape[0] == 0:
        return 0.0
    if fs.shape[0] != p.shape[0]:
        raise ValueError(f"free_surface has {fs.shape[0]} entries for {p.shape[0]} particles")
    labels, counts = connected_components(p, 1.5 * dx)
    mirrored = wall_point is not None and wall_normal is not None
    if mirrored:
        wp, wn = _wall(wall_point, wall_normal, 2)
    total = 0.0
    for k in range(counts.size):
        sel = labels == k
        q = p[sel]
        factor, pts = 1.0, q
        if mirrored:
            hq = (q - wp) @ wn
            if np.any(np.abs(hq) < 2.0 * dx):
                factor, pts = 0.5, np.vstack([q, q - 2.0 * np.outer(hq, wn)])
        perim, area = _raster_perimeter_2d(pts, dx)
        if abs(area / (pts.shape[0] * dx * dx) - 1.0) <= 0.1:
            total += factor * perim
        else:
            total += np.count_nonzero(fs[sel]) * dx
    return float(total)


# --------------------------------------------------------------------------------------------------
# reference answers


def spherical_cap_reference(theta_deg: float, dimension: int, R0: float) -> tuple[float, float, float]:
    """Spherical cap of contact angle theta holding the volume of a free drop of radius R0 (physics.md §5.3).

    R/R0 = [4 / ((1 - cos t)^2 (2 + cos t))]^(1/3) (3D),  R/R0 = sqrt(pi / (t - sin t cos t)) (2D),
    a = R sin t (base radius), h = R (1 - cos t) (height).  Returns (a, h, R) [m].
    """
    t = math.radians(float(theta_deg))
    if not 0.0 < t <= math.pi:
        raise ValueError(f"theta_deg must be in (0, 180], got {theta_deg}")
    c = math.cos(t)
    if dimension == 3:
        ratio = (4.0 / ((1.0 - c) ** 2 * (2.0 + c))) ** (1.0 / 3.0) if t < math.pi else 1.0
    elif dimension == 2:
        ratio = math.sqrt(math.pi / (t - math.sin(t) * c))
    else:
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    r = ratio * float(R0)
    return r * math.sin(t), r * (1.0 - c), r


def _check_slip(slip_length, log_ratio) -> None:
    if (slip_length is None) == (log_ratio is None):
        raise ValueError("give exactly one of slip_length [m] and log_ratio [-]")
    if slip_length is not None and not slip_length > 0.0:
        raise ValueError(f"slip_length must be > 0 m, got {slip_length}")


def _solve(rhs, theta0: float, t_end: float, **kwargs):
    """scipy's RK45 from theta0 [rad] over [0, t_end] [s], tight enough for the 1% of the tests."""
    from scipy.integrate import solve_ivp

    return solve_ivp(rhs, (0.0, t_end), [theta0], rtol=1e-8, atol=1e-10, **kwargs)


def cox_voinov_speed(
    theta: float,
    theta_eq: float,
    base_radius: float,
    sigma: float,
    viscosity: float,
    slip_length: float | None = None,
    log_ratio: float | None = None,
) -> float:
    """Contact-line speed U [m/s] (> 0 spreading) the Cox-Voinov law allows at the apparent angle ``theta`` [rad]:
    theta^3 - theta_eq^3 = 9 (mu U / sigma) ln(a / lambda), with a = ``base_radius`` [m] and lambda = ``slip_length``
    [m], or a fixed ``log_ratio`` = ln(L / lambda) [-]; sigma [N/m], mu = ``viscosity`` [Pa s]."""
    ln = log_ratio if log_ratio is not None else math.log(max(base_radius / slip_length, 1.0 + 1.0e-9))
    return sigma / viscosity * (theta**3 - theta_eq**3) / (9.0 * ln)


def _cox_voinov_rhs(theta_eq: float, dimension: int, R0: float, sigma: float, viscosity: float, slip_length, log_ratio):
    """d theta / dt [rad/s] of the quasi-static Cox-Voinov relaxation (see cox_voinov_relaxation)."""

    def base(t: float) -> float:
        return spherical_cap_reference(math.degrees(t), dimension, R0)[0]

    def rhs(_time, y):
        t = min(max(float(y[0]), 1.0e-4), math.pi - 1.0e-4)
        a = base(t)
        step = 1.0e-6
        da_dt = (base(t + step) - base(t - step)) / (2.0 * step)  # < 0: a flatter cap has a wider base
        speed = cox_voinov_speed(t, theta_eq, a, sigma, viscosity, slip_length, log_ratio)  # U = da/dt [m/s]
        return [speed / da_dt]

    return rhs


def cox_voinov_relaxation(
    theta_eq_deg: float,
    theta0_deg: float,
    dimension: int,
    R0: float,
    sigma: float,
    viscosity: float,
    times,
    slip_length: float | None = None,
    log_ratio: float | None = None,
) -> np.ndarray:
    """Apparent contact angle [deg] at ``times`` [s] of a drop relaxing from the theta0 cap towards theta_eq, by
    the Cox-Voinov law of a moving contact line, theta^3 - theta_eq^3 = 9 Ca ln(a / lambda) with Ca = mu U / sigma
    and U = da/dt the line speed (Voinov 1976, Cox 1986; physics.md §5.3 for the cap): the drop is a spherical
    (3D) or circular (2D) cap of the volume of a free drop of radius R0 [m] at every instant (quasi-static: no
    inertia, so a sessile run's ringing is not in it), sigma [N/m], viscosity mu [Pa s].  The microscopic length
    is ``slip_length`` lambda [m] (a particle model's own slip: about dx/2, where its wall's velocity condition
    sits), with the base radius a as the macroscopic one; or a fixed ``log_ratio`` = ln(L/lambda) [-].

    It is the reference for how long a sessile relaxation needs: with mu = 0.05 Pa s and R0 = 2 mm a 2D drop
    on a 30 deg plate started at 60 deg is still ~8 deg above theta_eq after 9 capillary times.
    """
    te, t0 = math.radians(float(theta_eq_deg)), math.radians(float(theta0_deg))
    times = np.asarray(times, dtype=np.float64)
    _check_slip(slip_length, log_ratio)
    if t0 == te or times.size == 0:
        return np.full(times.shape, float(theta0_deg))
    rhs = _cox_voinov_rhs(te, dimension, R0, sigma, viscosity, slip_length, log_ratio)
    sol = _solve(rhs, t0, float(times.max()), t_eval=np.sort(times))
    out = np.empty(times.shape)
    out[np.argsort(times)] = np.degrees(sol.y[0])
    return out


def cox_voinov_settling_time(
    theta_eq_deg: float,
    theta0_deg: float,
    dimension: int,
    R0: float,
    sigma: float,
    viscosity: float,
    tolerance_deg: float,
    slip_length: float,
    t_max: float = 10.0,
) -> float:
    """Time [s] the Cox-Voinov relaxation of :func:`cox_voinov_relaxation` takes to come within ``tolerance_deg``
    of theta_eq (0 when the start already is; inf when not by ``t_max`` [s])."""
    _check_slip(slip_length, None)
    if abs(theta0_deg - theta_eq_deg) < tolerance_deg:
        return 0.0
    te = math.radians(float(theta_eq_deg))
    rhs = _cox_voinov_rhs(te, dimension, R0, sigma, viscosity, slip_length, None)
    tol = math.radians(tolerance_deg)

    def within(_time, y):
        return abs(float(y[0]) - te) - tol

    within.terminal = True
    sol = _solve(rhs, math.radians(theta0_deg), t_max, events=within)
    return float(sol.t_events[0][0]) if sol.t_events[0].size else math.inf


def beta_max_correlations(We: float, Re: float, theta_deg: float = 90.0) -> dict[str, float]:
    """Maximum spreading factor beta_max = D_max / D0 of a drop impact (physics.md §5.4), 3D correlations.

    - Pasandideh-Fard et al. 1996: beta = sqrt((We + 12) / (3 (1 - cos theta_a) + 4 We / sqrt(Re))).
    - Laan et al. 2014: beta = Re^(1/5) P^(1/2) / (1.24 + P^(1/2)), P = We Re^(-2/5).
    - Scheller & Bousfield 1995: beta = 0.61 (Re^2 Oh)^0.166, Oh = sqrt(We) / Re.

    We = rho U^2 D0 / sigma, Re = rho U D0 / mu; only Pasandideh-Fard depends on theta_a [deg].
    Returns the three values and their "min" / "max" (the band the validation passes on).
    """
    we, re = float(We), float(Re)
    if we <= 0.0 or re <= 0.0:
        raise ValueError(f"We and Re must be > 0, got We={We}, Re={Re}")
    c = math.cos(math.radians(float(theta_deg)))
    pf = math.sqrt((we + 12.0) / (3.0 * (1.0 - c) + 4.0 * we / math.sqrt(re)))
    pp = we * re ** (-0.4)
    laan = re**0.2 * math.sqrt(pp) / (1.24 + math.sqrt(pp))
    oh = math.sqrt(we) / re
    sb = 0.61 * (re * re * oh) ** 0.166
    vals = {"pasandideh_fard_1996": pf, "laan_2014": laan, "scheller_bousfield_1995": sb}
    return {**vals, "min": min(vals.values()), "max": max(vals.values())}


# --------------------------------------------------------------------------------------------------
# one frame


def frame_metrics(
    positions: np.ndarray,
    velocities: np.ndarray,
    free_surface: np.ndarray,
    *,
    particle_mass: float,
    dx: float,
    dimension: int,
    support_radius: float,
    sigma: float = 0.0,
    wall_point=None,
    wall_normal=None,
    link_factor: float = 1.5,
    contact_band: float = 2.0,
) -> dict[str, Any]:
    """All metrics of one frame of fluid particles, as a JSON-serialisable dict (SI units, None = n/a).

    Keys: n_particles, n_free_surface, droplet_count, droplet_particle_counts, droplet_volumes
    [m^3 | m^2], total_volume, total_mass [kg | kg/m], com [m], com_velocity [m/s], kinetic_energy
    [J | J/m], kinetic_energy_com (1/2 M |u_com|^2), surface_area_count (n_fs dx^(d-1)),
    surface_area (:func:`surface_area_estimate`, liquid-gas only when a wall is given),
    surface_energy (sigma * surface_area_count), surface_energy_area (sigma * surface_area);
    with a wall: com_height, com_normal_velocity (u_com . n_hat), wall_droplet (label of the largest
    droplet touching the wall, None if none touches), n_contact, spread_diameter, contact_angle_fit
    contact_angle_cap and contact_angle_cap_corrected (``contact_line_correction=True``) (dicts, see
    :class:`ContactAngleFit` / :class:`CapEstimate`) of that droplet.
    Droplets are linked at ``link_factor`` * dx; contact particles lie within ``contact_band`` * dx.
    """
    p = _pos(positions, dimension)
    n = p.shape[0]
    v = _pos(velocities, dimension)
    fs = np.asarray(free_surface).reshape(-1).astype(bool)
    if v.shape[0] != n or fs.shape[0] != n:
        raise ValueError(f"positions ({n}), velocities ({v.shape[0]}) and free_surface ({fs.shape[0]}) differ")
    m = _masses(particle_mass, n)
    pad = [0.0] * (3 - dimension)

    labels, counts = connected_components(p, link_factor * dx)
    vols = droplet_volumes(labels, dx, dimension)
    com = center_of_mass(p, m)
    ucom = com_velocity(v, m)
    mt = float(m.sum())
    area_count = surface_area_estimate(p, fs, dx, dimension, method="count")
    has_wall = wall_point is not None and wall_normal is not None
    wkw = {"wall_point": wall_point, "wall_normal": wall_normal} if has_wall else {}
    area = surface_area_estimate(p, fs, dx, dimension, **wkw) if n else 0.0
    out: dict[str, Any] = {
        "n_particles": int(n),
        "n_free_surface": int(np.count_nonzero(fs)),
        "droplet_count": int(counts.size),
        "droplet_particle_counts": [int(c) for c in counts],
        "droplet_volumes": [float(x) for x in vols],
        "total_volume": float(vols.sum()),
        "total_mass": mt,
        "com": [_f(x) for x in com] + pad,
        "com_velocity": [_f(x) for x in ucom] + pad,
        "kinetic_energy": kinetic_energy(v, m),
        "kinetic_energy_com": 0.5 * mt * float(ucom @ ucom) if n else 0.0,
        "surface_area_count": area_count,
        "surface_area": float(area),
        "surface_energy": surface_energy(fs, sigma, dx, dimension),
        "surface_energy_area": float(sigma) * float(area),
        "com_height": None,
        "com_normal_velocity": None,
        "wall_droplet": None,
        "n_contact": 0,
        "spread_diameter": None,
        "contact_angle_fit": None,
        "contact_angle_cap": None,
        "contact_angle_cap_corrected": None,
    }
    if not has_wall or n == 0:
        return out
    wp, wn = _wall(wall_point, wall_normal, dimension)
    out["com_height"] = _f((com - wp) @ wn)
    out["com_normal_velocity"] = _f(ucom @ wn)
    h = (p - wp) @ wn
    contact = np.abs(h) < contact_band * dx
    if not contact.any():
        out["spread_diameter"] = 0.0
        return out
    k = int(labels[contact].min())  # labels are ordered by size: the smallest label is the largest drop
    sel = labels == k
    q = p[sel]
    out["wall_droplet"] = k
    out["n_contact"] = int(np.count_nonzero(contact & sel))
    out["spread_diameter"] = spread_diameter(q, wp, wn, dx, band=contact_band, dimension=dimension)
    fit = contact_angle_fit(q, fs[sel], wp, wn, dx, support_radius, dimension)
    cap = contact_angle_cap(q, wp, wn, dx, dimension, band=contact_band)
    out["contact_angle_fit"] = fit.to_dict() if fit is not None else None
    out["contact_angle_cap"] = cap.to_dict() if cap is not None else None
    cap_c = contact_angle_cap(q, wp, wn, dx, dimension, contact_line_correction=True)
    out["contact_angle_cap_corrected"] = cap_c.to_dict() if cap_c is not None else None
    return out


class MetricsRecorder:
    """Collects :func:`frame_metrics` per frame with its time [s]; writes them as JSON atomically.

    ``MetricsRecorder(particle_mass=m, dx=dx, dimension=3, support_radius=h, sigma=s, wall_point=...,
    wall_normal=..., metadata={...})``; ``record(time, positions, velocities, free_surface)`` per frame
    (keyword overrides are passed on to :func:`frame_metrics`); ``series("spread_diameter")`` gives
    (times, values) arrays (None -> NaN); ``write_json(path)``.
    """

    def __init__(self, *, metadata: dict[str, Any] | None = None, **frame_kwargs: Any) -> None:
        self.frame_kwargs = frame_kwargs
        self.metadata = dict(metadata or {})
        self.frames: list[dict[str, Any]] = []

    def record(self, time: float, positions, velocities, free_surface, **overrides: Any) -> dict[str, Any]:
        kw = {**self.frame_kwargs, **overrides}
        d = {"time": float(time), **frame_metrics(positions, velocities, free_surface, **kw)}
        self.frames.append(d)
        return d

    def __len__(self) -> int:
        return len(self.frames)

    def series(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and the values of a scalar key (dotted for nested dicts: ``"contact_angle_fit.theta_deg"``)."""
        t = np.array([f["time"] for f in self.frames], dtype=np.float64)
        vals = []
        for f in self.frames:
            x: Any = f
            for part in key.split("."):
                x = x.get(part) if isinstance(x, dict) else None
            vals.append(np.nan if x is None else float(x))
        return t, np.array(vals, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        params = {}
        for k, v in self.frame_kwargs.items():
            params[k] = np.asarray(v).tolist() if isinstance(v, np.ndarray | list | tuple) else v
        return {"metadata": self.metadata, "parameters": params, "frames": self.frames}

    def write_json(self, path: str | os.PathLike) -> Path:
        """Write ``to_dict()`` to ``path`` atomically (temp file in the same directory + os.replace)."""
        from .io.atomic import atomic_open

        path = Path(path)
        with atomic_open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1, allow_nan=False)
        return path
