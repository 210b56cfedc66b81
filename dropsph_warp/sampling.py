"""Regular-lattice sampling of fluid bodies and solid boundary layers (numpy, no Warp).

Plane boundary particles sit at half-integer tangential offsets from the plane's point, so a fluid box
whose corner is that point continues the same lattice into the wall (no density bump at the wall).
Spheres are sampled cell-centred too (``c + (i + 1/2) dx``, keeping |x - c| < R), so a drop whose
centre is R above a plane rests on it with its lowest row dx/2 above the surface, like the wall rows.

Fluid boxes are filled cell-centred (``lower + (i + 1/2) dx``) so a box wall sits dx/2 from the first
row, as do the boundary particles of solids: boundary particle layer k lies (k + 1/2) dx behind the
solid surface.

Mesh solids (``shape = "mesh"``) are sampled by :func:`dropsph_warp.mesh_solids.sample_mesh_solid` on the
same kind of lattice, in the solid's own frame, and deduplicated against the others like any solid."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spec import DomainSpec, FluidBodySpec, SolidSpec


@dataclass(frozen=True)
class BoundarySamples:
    """Boundary particles of the solids: positions [m] (M,3), inward-to-fluid unit normals (M,3),
    depth behind the solid surface [m] (M,), and the index of the solid each belongs to (M,)."""

    positions: np.ndarray
    normals: np.ndarray
    depths: np.ndarray
    solid_index: np.ndarray


def _axis_counts(dimension: int) -> int:
    return 3 if dimension == 3 else 2


def lattice_offsets(radius: float, spacing: float, dimension: int, cell_centred: bool = False) -> np.ndarray:
    """Lattice offsets within ``radius``, (K,3): multiples of ``spacing`` (the origin included), or with
    ``cell_centred`` the half-integer lattice (i + 1/2) spacing."""
    n = int(math.ceil(radius / spacing)) + 1
    rng = (np.arange(-n, n + 1, dtype=np.float64) + (0.5 if cell_centred else 0.0)) * spacing
    zs = rng if dimension == 3 else np.zeros(1)
    grid = np.stack(np.meshgrid(rng, rng, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid[np.linalg.norm(grid, axis=1) < radius]


def box_lattice(lower, upper, spacing: float, dims: int) -> np.ndarray:
    """Cell-centred lattice points lower + (i + 1/2) dx filling a box, (N,3) [m]; z = 0 when dims = 2."""
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    axes = []
    for a in range(3):
        if a < dims:
            count = max(int(round((hi[a] - lo[a]) / spacing)), 1)
            axes.append(lo[a] + (np.arange(count) + 0.5) * spacing)
        else:
            axes.append(np.zeros(1))
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def sample_fluid_body(body: FluidBodySpec, spacing: float, dimension: int) -> np.ndarray:
    """Particle positions [m] (N,3) of one fluid body."""
    dims = _axis_counts(dimension)
    if body.shape == "sphere":
        c = np.asarray(body.center, dtype=np.float64)
        return c[None, :] + lattice_offsets(body.radius, spacing, dimension, cell_centred=True)
    if body.shape == "box":
        return box_lattice(body.lower, body.upper, spacing, dims)
    raise ValueError(f"unknown fluid shape {body.shape!r}")


def _plane_frame(normal: np.ndarray, dimension: int) -> tuple[np.ndarray, np.ndarray | None]:
    if dimension == 2:
        return np.array([-normal[1], normal[0], 0.0]), None
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(normal, helper)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(normal, t1)


def _sample_plane(solid: SolidSpec, domain: DomainSpec, spacing: float, layers: int, dimension: int, margin: float):
    n = np.asarray(solid.normal, dtype=np.float64)
    n /= np.linalg.norm(n)
    p = np.asarray(solid.point, dtype=np.float64)
    t1, t2 = _plane_frame(n, dimension)
    lo = np.asarray(domain.lower, dtype=np.float64) - margin
    hi = np.asarray(domain.upper, dtype=np.float64) + margin
    dims = _axis_counts(dimension)
    corners = np.array(np.meshgrid(*[[lo[a], hi[a]] if a < dims else [0.0] for a in range(3)], indexing="ij"))
    corners = corners.reshape(3, -1).T - p

    def span(t):
        proj = corners @ t
        return (np.arange(math.floor(proj.min() / spacing), math.ceil(proj.max() / spacing) + 1) + 0.5) * spacing

    u = span(t1)
    v = span(t2) if t2 is not None else np.zeros(1)
    depth = (np.arange(layers) + 0.5) * spacing
    uu, vv, dd = np.meshgrid(u, v, depth, indexing="ij")
    t2v = t2 if t2 is not None else np.zeros(3)
    pts = p + uu.reshape(-1, 1) * t1 + vv.reshape(-1, 1) * t2v - dd.reshape(-1, 1) * n
    inside = np.all((pts[:, :dims] >= lo[:dims]) & (pts[:, :dims] <= hi[:dims]), axis=1)
    pts = pts[inside]
    return pts, np.tile(n, (len(pts), 1)), dd.reshape(-1)[inside]


def _sample_box(solid: SolidSpec, spacing: float, layers: int, dimension: int):
    dims = _axis_counts(dimension)
    lo = np.asarray(solid.lower, dtype=np.float64)
    hi = np.asarray(solid.upper, dtype=np.float64)
    pts = box_lattice(lo, hi, spacing, dims)
    # distance to each face from inside: columns (x-, x+, y-, y+, z-, z+)
    dist = np.concatenate([pts[:, :dims] - lo[:dims], hi[:dims] - pts[:, :dims]], axis=1)
    nearest = np.argmin(dist, axis=1)
    depth = dist[np.arange(len(pts)), nearest]
    keep = depth < layers * spacing
    pts, nearest, depth = pts[keep], nearest[keep], depth[keep]
    normals = np.zeros_like(pts)
    axis = nearest % dims
    sign = np.where(nearest < dims, -1.0, 1.0)
    normals[np.arange(len(pts)), axis] = sign
    return pts, normals, depth


def sample_solids(solids, domain: DomainSpec, spacing: float, support: float, dimension: int) -> BoundarySamples:
    """Boundary particles of all solids; enough layers to fill a fluid particle's support."""
    layers = int(math.ceil(support / spacing))
    parts = []
    for index, solid in enumerate(solids):
        if solid.shape == "plane":
            pts, nrm, dep = _sample_plane(solid, domain, spacing, layers, dimension, margin=support)
        elif solid.shape == "box":
            pts, nrm, dep = _sample_box(solid, spacing, layers, dimension)
        elif solid.shape == "mesh":
            from .mesh_solids import sample_mesh_solid  # Warp's wp.Mesh signed distance

            pts, nrm, dep = sample_mesh_solid(solid, domain, spacing, layers, margin=support)
        else:
            raise ValueError(f"unknown solid shape {solid.shape!r}")
        parts.append((pts, nrm, dep, np.full(len(pts), index, dtype=np.int32)))
    if not parts:
        empty = np.zeros((0, 3))
        return BoundarySamples(empty, empty, np.zeros(0), np.zeros(0, dtype=np.int32))
    pts, nrm, dep, idx = (np.concatenate([p[k] for p in parts]) for k in range(4))
    keep = _first_of_coincident(pts, 0.5 * spacing)
    return BoundarySamples(pts[keep], nrm[keep], dep[keep], idx[keep])


def _first_of_coincident(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Mask keeping the first of any points closer than ``tolerance`` (overlapping solids' corners)."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(points), dtype=bool)
    for i, j in sorted(cKDTree(points).query_pairs(tolerance)):
        if keep[i]:
            keep[j] = False
    return keep
