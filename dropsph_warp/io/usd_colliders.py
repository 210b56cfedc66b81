"""The scene's solids as static ``UsdGeomMesh`` colliders under ``/Sim/Colliders``, so a shot holds what the
liquid hit.

One Mesh per solid, named after it (made a valid identifier), no time samples::

    def Scope "Colliders"
    {
        def Mesh "leaf" (prepend apiSchemas = ["PhysicsCollisionAPI"])
        {
            point3f[] points             # [m], world frame (metersPerUnit = 1)
            int[] faceVertexCounts       # all 3
            int[] faceVertexIndices
            float3[] extent
            uniform token subdivisionScheme = "none"
            uniform bool doubleSided     # true for open meshes and planes (sheets)
            custom float dropsph:contactAngle = 100     # theta_eq [deg]
            custom float dropsph:adhesion = 0           # Akinci beta [-]
            custom string dropsph:shape = "mesh"        # "plane", "box" or "mesh"
            custom string dropsph:source = "/abs/leaf.obj"   # mesh solids only
        }
    }

Mesh solids are written as placed in the scene (translate / rotate / scale applied); a plane becomes the
polygon where it cuts the domain box (triangulated), a box its 12 triangles. In a 2D scene planes and
boxes are extruded over z in [-w, w], w = half the largest domain extent, so they can be seen.
"""

from __future__ import annotations

import math
import re

import numpy as np
from pxr import Sdf, UsdGeom, UsdPhysics, Vt

__all__ = ["COLLIDERS_PATH", "collider_geometry", "read_colliders", "write_colliders"]

COLLIDERS_PATH = Sdf.Path("/Sim/Colliders")

_BOX_FACES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [3, 7, 6], [3, 6, 2], [0, 4, 7], [0, 7, 3]]
    + [[1, 2, 6], [1, 6, 5]],
    dtype=np.int64,
)


def _box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array(
        [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]]
        + [[x0, y0, z1], [x1, y0, z1]]
        + [
            [x1, y1, z1],
            [x0, y1, z1],
        ]
    )
    return v, _BOX_FACES.copy()


def _plane_mesh(point, normal, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The convex polygon where the plane cuts the box [lo, hi], as a triangle fan wound about ``normal``."""
    p, n = np.asarray(point, dtype=np.float64), np.asarray(normal, dtype=np.float64)
    corners = np.array(
        [
            [lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1], lo[2] if i & 4 == 0 else hi[2]]
            for i in range(8)
        ]
    )
    s = (corners - p) @ n
    pts = [corners[i] for i in range(8) if abs(s[i]) < 1e-12]
    for i in range(8):
        for b in (1, 2, 4):
            j = i | b
            if j != i and s[i] * s[j] < 0:
                pts.append(corners[i] + s[i] / (s[i] - s[j]) * (corners[j] - corners[i]))
    if len(pts) < 3:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    pts = np.unique(np.round(np.array(pts), 12), axis=0)
    c = pts.mean(axis=0)
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    order = np.argsort(np.arctan2((pts - c) @ t2, (pts - c) @ t1))  # counter-clockwise seen from +n
    v = np.concatenate([c[None], pts[order]])
    k = len(order)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)], dtype=np.int64)
    return v, faces


def collider_geometry(spec, solid) -> tuple[np.ndarray, np.ndarray, bool]:
    """World-frame vertices (V,3) [m], triangles (F,3) and ``double_sided`` for one solid of ``spec``."""
    lo = np.array(spec.domain.lower, dtype=np.float64)
    hi = np.array(spec.domain.upper, dtype=np.float64)
    if spec.dimension == 2:
        w = 0.5 * float(np.max(hi[:2] - lo[:2]))
        lo[2], hi[2] = -w, w
    if solid.shape == "mesh":
        from ..mesh_solids import mesh_geometry

        geo = mesh_geometry(solid)
        return geo.vertices, geo.faces, not geo.closed
    if solid.shape == "box":
        blo, bhi = np.array(solid.lower, dtype=np.float64), np.array(solid.upper, dtype=np.float64)
        if spec.dimension == 2:
            blo[2], bhi[2] = lo[2], hi[2]
        v, f = _box_mesh(blo, bhi)
        return v, f, False
    if solid.shape == "plane":
        v, f = _plane_mesh(solid.point, solid.normal, lo, hi)
        return v, f, True
    raise ValueError(f"unknown solid shape {solid.shape!r}")


def _prim_name(name: str, used: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_]", "_", name) or "solid"
    if base[0].isdigit():
        base = "_" + base
    out, k = base, 1
    while out in used:
        k += 1
        out = f"{base}_{k}"
    used.add(out)
    return out


def write_colliders(stage, spec, root: Sdf.Path | str = COLLIDERS_PATH) -> list[Sdf.Path]:
    """Author every solid of ``spec`` as a static Mesh under ``root`` in ``stage``; returns their paths
    (none, and no ``root``, for a scene without solids)."""
    if not spec.solids:
        return []
    root = Sdf.Path(str(root))
    UsdGeom.Scope.Define(stage, root)
    used: set[str] = set()
    paths = []
    for solid in spec.solids:
        v, f, double_sided = collider_geometry(spec, solid)
        if len(f) == 0:
            continue
        path = root.AppendChild(_prim_name(solid.name, used))
        mesh = UsdGeom.Mesh.Define(stage, path)
        pts = v.astype(np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, dtype=np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).reshape(-1)))
        lo = np.nextafter(pts.min(axis=0), np.float32(-np.inf))
        hi = np.nextafter(pts.max(axis=0), np.float32(np.inf))
        mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi])))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateDoubleSidedAttr(bool(double_sided))
        prim = mesh.GetPrim()
        UsdPhysics.CollisionAPI.Apply(prim)
        prim.CreateAttribute("dropsph:contactAngle", Sdf.ValueTypeNames.Float, custom=True).Set(
            float(solid.contact_angle)
        )
        prim.CreateAttribute("dropsph:adhesion", Sdf.ValueTypeNames.Float, custom=True).Set(float(solid.adhesion))
        prim.CreateAttribute("dropsph:shape", Sdf.ValueTypeNames.String, custom=True).Set(solid.shape)
        if solid.shape == "mesh":
            prim.CreateAttribute("dropsph:source", Sdf.ValueTypeNames.String, custom=True).Set(str(solid.file))
        paths.append(path)
    return paths


def read_colliders(stage, root: Sdf.Path | str = COLLIDERS_PATH) -> dict[str, dict]:
    """The colliders of a stage: {prim name: {"points" (V,3), "faces" (F,3), "contact_angle" [deg],
    "shape"}} (empty when the stage has none)."""
    out = {}
    prim = stage.GetPrimAtPath(str(root))
    if not prim:
        return out
    for child in prim.GetChildren():
        if not child.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(child)
        angle = child.GetAttribute("dropsph:contactAngle").Get()
        out[child.GetName()] = {
            "points": np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3),
            "faces": np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int64).reshape(-1, 3),
            "contact_angle": float(angle) if angle is not None else math.nan,
            "shape": child.GetAttribute("dropsph:shape").Get(),
        }
    return out
