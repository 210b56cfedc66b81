"""Solids from triangle meshes: reading (OBJ / PLY through trimesh, USD through pxr), placement, and their
no-slip boundary particles.

A ``[[solid]] shape = "mesh"`` is sampled like the analytic solids (``sampling.py``): a regular lattice of
spacing dx, cell-centred in the solid's own frame (its ``translate`` and ``rotate``, not its ``scale``),
keeps the points whose signed distance s to the surface lies in [-band, 0) on the solid side; the depth
behind the surface is -s and the wall normal the outward face normal at the closest point. So a mesh
plane through the frame origin gives exactly the particles of the analytic plane, and a plate tilted by
``rotate`` gets layers parallel to it.

- Closed (watertight) meshes: the solid is the inside (winding number > 1/2); band = ceil(h/dx) dx.
  Inside-out meshes are flipped (a closed surface has only one inside).
- Open meshes: the solid lies behind the faces (opposite their normals), ``thickness`` deep
  (default: the full band); points past the sheet's rim (closest point reached sideways, more than
  dx/2 along the surface) are not solid.

Everything except :func:`sample_mesh_solid` and :func:`mesh_signed_distance` is numpy only (the scene
parser loads meshes to validate them and must not import Warp).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "MESH_SUFFIXES",
    "MeshError",
    "MeshGeometry",
    "load_mesh",
    "mesh_geometry",
    "mesh_signed_distance",
    "rotation_matrix",
    "sample_mesh_solid",
    "sphere_mesh_gap",
]

from .spec import MESH_SUFFIXES  # noqa: F401 (re-exported)

_USD_SUFFIXES = (".usd", ".usda", ".usdc")


class MeshError(ValueError):
    """A mesh file that cannot be used; ``str(err)`` is the reason (the parser adds file and key);
    ``key`` is the scene key at fault, ``"file"`` or ``"prim"``."""

    def __init__(self, message: str, key: str = "file") -> None:
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class MeshGeometry:
    """A triangle mesh in the scene's world frame [m]: vertices (V,3) float64, faces (F,3) int64,
    ``closed`` when every edge is shared by exactly two faces (then oriented outwards), and the unit
    normals at each face's corners (F,3,3), smoothed over neighbouring faces within the crease angle
    (None: the flat face normals)."""

    vertices: np.ndarray
    faces: np.ndarray
    closed: bool
    corner_normals: np.ndarray | None = None


def rotation_matrix(rotate_deg) -> np.ndarray:
    """R = Rz Ry Rx for rotations [deg] about x, then y, then z (USD's ``xformOp:rotateXYZ``)."""
    ax, ay, az = (math.radians(a) for a in rotate_deg)
    cx, sx, cy, sy, cz, sz = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay), math.cos(az), math.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


# ----------------------------------------------------------------------------------------------------------- reading


def load_mesh(path: str | os.PathLike, prim: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V,3) float64 [file units; USD: metres, its transform applied] and faces (F,3) int64.

    Raises :class:`MeshError` with a reason when the file cannot be read or holds no usable triangles.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise MeshError("mesh file not found") from None
    except OSError as exc:
        raise MeshError(f"cannot read mesh file: {exc.strerror or exc}") from None
    if not p.is_file():
        raise MeshError("is not a file")
    v, f = _load_cached(str(p.resolve()), prim, st.st_mtime_ns, st.st_size)
    return v.copy(), f.copy()


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, prim: str, _mtime: int, _size: int) -> tuple[np.ndarray, np.ndarray]:
    suffix = Path(path).suffix.lower()
    if suffix in _USD_SUFFIXES:
        v, f = _load_usd(path, prim)
    elif prim:
        raise MeshError(f"prim is only for USD files ({', '.join(_USD_SUFFIXES)}), not {suffix} files", key="prim")
    else:
        v, f = _load_trimesh(path)
    if len(f) == 0 or len(v) == 0:
        raise MeshError("the mesh has no triangles")
    if not np.isfinite(v).all():
        raise MeshError("the mesh has non-finite vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"face vertex indices must be in [0, {len(v) - 1}]")
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    if not (area > 0).any():
        raise MeshError("every triangle of the mesh has zero area")
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def _load_trimesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        import trimesh
    except ImportError:
        raise MeshError(
            "reading OBJ / PLY meshes needs the optional trimesh package: pip install 'dropsph-warp[mesh]' "
            "(or give a USD mesh, .usd/.usda/.usdc, which needs no extra)"
        ) from None
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise MeshError(f"cannot read mesh: {' '.join(str(exc).split()) or type(exc).__name__}") from None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if faces.ndim != 2 or (len(faces) and faces.shape[1] != 3):
        raise MeshError("only triangle meshes are allowed")
    return np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3), faces.reshape(-1, 3)


def _load_usd(path: str, prim_path: str) -> tuple[np.ndarray, np.ndarray]:
    from pxr import Sdf, Usd, UsdGeom

    try:
        stage = Usd.Stage.Open(path)
    except Exception as exc:  # noqa: BLE001 - pxr raises Tf errors
        raise MeshError(f"cannot open USD stage: {' '.join(str(exc).split())[:200]}") from None
    if stage is None:
        raise MeshError("cannot open USD stage")
    if prim_path:
        if not Sdf.Path.IsValidPathString(prim_path) or not Sdf.Path(prim_path).IsAbsolutePath():
            raise MeshError(f"prim = {prim_path!r} is not an absolute USD prim path like /World/Leaf", key="prim")
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or not prim.IsValid():
            meshes = [str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
            raise MeshError(f"has no prim at {prim_path}; its meshes: {', '.join(meshes[:8]) or 'none'}", key="prim")
        if not prim.IsA(UsdGeom.Mesh):
            raise MeshError(f"prim {prim_path} is a {prim.GetTypeName() or 'typeless prim'}, not a Mesh", key="prim")
    else:
        meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
        if len(meshes) != 1:
            names = ", ".join(str(p.GetPath()) for p in meshes[:8])
            raise MeshError(
                f'holds {len(meshes)} meshes{": " + names if names else ""}; name one with prim = "..."', key="prim"
            )
        prim = meshes[0]
    mesh = UsdGeom.Mesh(prim)
    t = Usd.TimeCode.EarliestTime()
    pts = mesh.GetPointsAttr().Get(t)
    counts = mesh.GetFaceVertexCountsAttr().Get(t)
    indices = mesh.GetFaceVertexIndicesAttr().Get(t)
    if pts is None or counts is None or indices is None or len(counts) == 0:
        raise MeshError(f"mesh {prim.GetPath()} has no points or faces")
    counts = np.asarray(counts, dtype=np.int64)
    if (counts != 3).any():
        bad = counts[counts != 3]
        raise MeshError(
            f"mesh {prim.GetPath()} has {bad.size} faces that are not triangles (e.g. {int(bad[0])} vertices); "
            "only triangle meshes are allowed (triangulate it first)"
        )
    idx = np.asarray(indices, dtype=np.int64)
    if idx.size != 3 * counts.size:
        raise MeshError(f"mesh {prim.GetPath()} has {idx.size} face vertex indices for {counts.size} triangles")
    v = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    xf = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t), dtype=np.float64)
    v = v @ xf[:3, :3] + xf[3, :3]  # USD matrices act on row vectors
    v *= UsdGeom.GetStageMetersPerUnit(stage)
    faces = idx.reshape(-1, 3)
    if mesh.GetOrientationAttr().Get(t) == UsdGeom.Tokens.leftHanded:
        faces = faces[:, ::-1]
    return v, np.ascontiguousarray(faces)


# --------------------------------------------------------------------------------------------------------- placement


def _transform(solid) -> tuple[np.ndarray, np.ndarray, float]:
    return np.asarray(solid.translate, dtype=np.float64), rotation_matrix(solid.rotate), float(solid.scale)


def _is_closed(faces: np.ndarray) -> bool:
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def mesh_geometry(solid) -> MeshGeometry:
    """The solid's mesh placed in the world: x = translate + R (scale x_file) [m]."""
    v, f = load_mesh(solid.file, solid.prim)
    keep = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) > 0
    f = f[keep]
    t, r, s = _transform(solid)
    v = t + (s * v) @ r.T
    closed = _is_closed(f)
    if closed and _signed_volume(v, f) < 0:
        f = f[:, ::-1]  # inside-out: a closed surface has one inside, so orient it outwards
    f = np.ascontiguousarray(f)
    crease = solid.crease_angle
    return MeshGeometry(v, f, closed, _corner_normals(v, f, crease) if crease > 0 else None)


def _corner_normals(v: np.ndarray, f: np.ndarray, crease_deg: float) -> np.ndarray:
    """Unit normals (F,3,3) at the face corners: the area-weighted mean of the normals of the faces around
    that vertex that differ from the face's own by at most ``crease_deg`` (so a box keeps sharp edges and
    a tessellated curve gets one normal per vertex)."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # |fn| = twice the area
    unit = fn / np.linalg.norm(fn, axis=1, keepdims=True)
    corner_v = f.reshape(-1)
    corner_f = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(corner_v, kind="stable")
    cv, cf = corner_v[order], corner_f[order]
    starts = np.flatnonzero(np.r_[True, cv[1:] != cv[:-1]])
    counts = np.diff(np.r_[starts, len(cv)])
    group = np.repeat(np.arange(len(starts)), counts)
    k = counts[group]  # every sorted corner pairs with each corner of its vertex
    i = np.repeat(np.arange(len(cv)), k)
    j = starts[group[i]] + np.arange(len(i)) - np.repeat(np.cumsum(k) - k, k)
    a, b = cf[i], cf[j]
    near = np.einsum("ij,ij->i", unit[a], unit[b]) >= math.cos(math.radians(crease_deg)) - 1e-12
    acc = np.zeros((len(cv), 3))
    np.add.at(acc, i[near], fn[b[near]])
    out = np.empty_like(acc)
    out[order] = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    return out.reshape(-1, 3, 3)


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric weights (N,3) of points ``p`` (on their triangles) for the corners a, b, c."""
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    wb = (d11 * d20 - d01 * d21) / den
    wc = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - wb - wc, wb, wc], axis=1)


# ------------------------------------------------------------------------------------------- numpy distance (parser)


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points (F,3) to ``p`` (one point, or one per triangle) on triangles (a, b, c), by projecting
    onto the plane and clamping to the edges (exact for non-degenerate triangles)."""
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    q = p - (np.einsum("ij,ij->i", p - a, n) / np.where(nn > 0, nn, 1.0))[:, None] * n
    # barycentric inside test of the projection
    inside = np.ones(len(a), dtype=bool)
    for u, w in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(w - u, q - u), n) >= 0
    best = np.where(inside[:, None], q, np.inf)
    for u, w in ((a, b), (b, c), (c, a)):
        e = w - u
        ee = np.einsum("ij,ij->i", e, e)
        t = np.clip(np.einsum("ij,ij->i", p - u, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        on_edge = u + t[:, None] * e
        closer = np.linalg.norm(on_edge - p, axis=1) < np.linalg.norm(best - p, axis=1)
        best = np.where(closer[:, None], on_edge, best)
    return best


def _winding_number(p: np.ndarray, v: np.ndarray, f: np.ndarray) -> float:
    """Generalised winding number of a closed mesh at ``p`` (1 inside, 0 outside; Van Oosterom & Strackee)."""
    a, b, c = v[f[:, 0]] - p, v[f[:, 1]] - p, v[f[:, 2]] - p
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
    den += np.einsum("ij,ij->i", c, a) * lb
    return float(np.arctan2(num, den).sum() / (2.0 * math.pi))


def sphere_mesh_gap(center, radius: float, geo: MeshGeometry) -> float:
    """Clearance [m] between a sphere and the mesh surface; negative when it overlaps (or, for a closed
    mesh, when its centre is inside)."""
    p = np.asarray(center, dtype=np.float64)
    v, f = geo.vertices, geo.faces
    cp = _closest_on_triangles(p, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]])
    dist = float(np.linalg.norm(cp - p, axis=1).min())
    if geo.closed and _winding_number(p, v, f) > 0.5:
        return -dist - radius
    return dist - radius


# ------------------------------------------------------------------------------------------------- sampling (Warp)


class MeshQuery:
    """A ``wp.Mesh`` of a :class:`MeshGeometry` (BVH built once) answering signed-distance queries."""

    def __init__(self, geo: MeshGeometry, device: str = "cpu"):
        import warp as wp

        self.geo = geo
        self.device = device
        with wp.ScopedDevice(device):
            self.mesh = wp.Mesh(
                points=wp.array(geo.vertices.astype(np.float32), dtype=wp.vec3),
                indices=wp.array(geo.faces.astype(np.int32).reshape(-1), dtype=wp.int32),
                support_winding_number=geo.closed,
            )

    def __call__(self, points: np.ndarray, max_dist: float):
        """Signed distance [m] (negative on the solid side; 1e30 farther than ``max_dist``), face normal at
        the closest point, and the distance's part along the surface [m], for (N,3) ``points``."""
        import warp as wp

        from .kernels.mesh_distance import mesh_signed_distance as kernel

        geo = self.geo
        n = len(points)
        if n == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0)
        with wp.ScopedDevice(self.device):
            pts = wp.array(np.asarray(points, dtype=np.float32), dtype=wp.vec3)
            sd = wp.empty(n, dtype=float)
            nrm = wp.empty(n, dtype=wp.vec3)
            lat = wp.empty(n, dtype=float)
            face = wp.empty(n, dtype=wp.int32)
            inputs = [self.mesh.id, pts, float(max_dist), int(geo.closed)]
            wp.launch(kernel, n, inputs=inputs, outputs=[sd, nrm, lat, face])
            sd, nrm, face = sd.numpy().astype(np.float64), nrm.numpy().astype(np.float64), face.numpy()
            lat = lat.numpy().astype(np.float64)
        # Warp works in float32 (~1e-9 m at cm scale); redo the distance to the closest face in float64 so a
        # mesh plane reproduces the analytic plane's depths exactly
        hit = np.flatnonzero(face >= 0)
        if hit.size:
            p = np.asarray(points, dtype=np.float64)[hit]
            a, b, c = (geo.vertices[geo.faces[face[hit], k]] for k in range(3))
            cp = _closest_on_triangles(p, a, b, c)
            d = p - cp
            fn = np.cross(b - a, c - a)
            fn /= np.linalg.norm(fn, axis=1, keepdims=True)
            sd[hit] = np.sign(sd[hit]) * np.linalg.norm(d, axis=1)
            lat[hit] = np.linalg.norm(d - np.einsum("ij,ij->i", d, fn)[:, None] * fn, axis=1)
            if geo.corner_normals is None:
                nrm[hit] = fn
            else:  # the smoothed normal at the closest point (the sign and the rim test keep the face's)
                w = _barycentric(cp, a, b, c)
                sm = np.einsum("ij,ijk->ik", w, geo.corner_normals[face[hit]])
                nrm[hit] = sm / np.linalg.norm(sm, axis=1, keepdims=True)
        return sd, nrm, lat


def mesh_signed_distance(geo: MeshGeometry, points: np.ndarray, max_dist: float, device: str = "cpu"):
    """One-off :class:`MeshQuery`: signed distance [m], face normal, distance along the surface [m]."""
    return MeshQuery(geo, device)(points, max_dist)


def _frame_lattice(lo: np.ndarray, hi: np.ndarray, spacing: float) -> list[np.ndarray]:
    """Cell-centred coordinates (i + 1/2) dx covering [lo, hi] on each axis."""
    return [
        (np.arange(math.floor(lo[a] / spacing - 0.5), math.ceil(hi[a] / spacing - 0.5) + 1) + 0.5) * spacing
        for a in range(3)
    ]


_BLOCK = 16  # lattice cells per block edge for the coarse cull


def sample_mesh_solid(solid, domain, spacing: float, layers: int, margin: float, chunk: int = 1 << 20):
    """Boundary particles of a mesh solid: positions (M,3) [m], unit normals into the fluid (M,3), depths
    behind the surface (M,) [m]; only points inside the domain grown by ``margin`` are kept."""
    geo = mesh_geometry(solid)
    t, r, _ = _transform(solid)
    band = layers * spacing
    if not geo.closed and solid.thickness > 0:
        band = min(band, solid.thickness)
    # lattice bounds in the solid's frame: the mesh's, grown by the band, cut to the (rotated) domain box
    local = (geo.vertices - t) @ r
    lo, hi = local.min(axis=0) - band - spacing, local.max(axis=0) + band + spacing
    dlo = np.asarray(domain.lower, dtype=np.float64) - margin
    dhi = np.asarray(domain.upper, dtype=np.float64) + margin
    corners = np.array(np.meshgrid(*[[dlo[a], dhi[a]] for a in range(3)], indexing="ij")).reshape(3, -1).T
    dloc = (corners - t) @ r
    lo, hi = np.maximum(lo, dloc.min(axis=0)), np.minimum(hi, dloc.max(axis=0))
    empty = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    if (lo > hi).any():
        return empty
    query = MeshQuery(geo)
    ax = _frame_lattice(lo, hi, spacing)
    # coarse cull: only blocks of _BLOCK^3 cells whose centre is within band + half a block diagonal of the
    # surface can hold solid points (a sheet through a large box touches few blocks)
    blocks = [[a[k : k + _BLOCK] for k in range(0, len(a), _BLOCK)] for a in ax]
    centres = np.stack(
        np.meshgrid(*[[0.5 * (b[0] + b[-1]) for b in bl] for bl in blocks], indexing="ij"), axis=-1
    ).reshape(-1, 3)
    reach = band + 0.5 * math.sqrt(3.0) * _BLOCK * spacing + spacing
    near = np.flatnonzero(query(t + centres @ r.T, reach)[0] < 1e29)
    shape = [len(bl) for bl in blocks]
    out_p, out_n, out_d = [], [], []
    pending, count = [], 0

    def flush():
        world = t + np.concatenate(pending) @ r.T
        world = world[np.all((world >= dlo) & (world <= dhi), axis=1)]
        sd, nrm, lat = query(world, band + spacing)
        keep = (sd < 0.0) & (sd >= -band)
        if not geo.closed:
            keep &= lat <= 0.5 * spacing  # past the rim of an open sheet the point is beside it, not behind it
        out_p.append(world[keep])
        out_n.append(nrm[keep])
        out_d.append(-sd[keep])
        pending.clear()

    for b in near:
        i, j, k = np.unravel_index(b, shape)
        pts = np.stack(np.meshgrid(blocks[0][i], blocks[1][j], blocks[2][k], indexing="ij"), axis=-1).reshape(-1, 3)
        pending.append(pts)
        count += len(pts)
        if count >= chunk:
            flush()
            count = 0
    if pending:
        flush()
    if not out_p:
        return empty
    return np.concatenate(out_p), np.concatenate(out_n), np.concatenate(out_d)


def inside_mesh_solid(solid, points: np.ndarray, spacing: float, support: float) -> np.ndarray:
    """Mask (N,) of ``points`` [m] inside a mesh solid: inside a closed mesh, or, for an open sheet, behind it
    within its thickness and not beside its rim (what its wall particles fill)."""
    geo = mesh_geometry(solid)
    band = math.ceil(support / spacing) * spacing
    depth = band if geo.closed else min(band, solid.thickness or band)
    sd, _, lat = mesh_signed_distance(geo, np.asarray(points, dtype=np.float64), 2.0 * band)
    inside = sd < 0.0
    if not geo.closed:
        inside &= (sd >= -depth) & (lat <= 0.5 * spacing)
    return inside


def estimate_mesh_wall_particles(solid, spacing: float, layers: int) -> float:
    """About how many wall particles a mesh solid gets: its surface area / dx^2 per layer (an upper bound
    when part of the mesh lies outside the domain; 10% added for curvature and edges)."""
    geo = mesh_geometry(solid)
    v, f = geo.vertices, geo.faces
    area = 0.5 * float(np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
    depth = layers if geo.closed or solid.thickness <= 0 else min(layers, math.ceil(solid.thickness / spacing))
    return 1.1 * area / (spacing * spacing) * depth
