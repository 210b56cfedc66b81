"""Checks and readers for the point-instancer caches written by :mod:`dropsph_warp.io.usd_cache`.

:func:`validate_cache` runs every registered UsdValidation validator and then the structural checks that
UsdValidation does not do for a particle cache (per time sample: equal array lengths, unique ids,
prototype indices in range, an extent that contains every instance, velocities consistent with the motion
of the positions; and the stage metadata a pipeline relies on). It works on any stage with
``UsdGeomPointInstancer`` prims, not only on the ones this package writes.

:func:`read_frames` and :func:`read_metadata` return plain numpy / Python data for tests and tools.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom

__all__ = ["validate_cache", "read_frames", "read_metadata", "read_mesh", "open_cache_stage", "mesh_edge_problems"]

_MAX_VELOCITY_REPORTS = 5  # frame pairs reported one by one before summarising
_PER_ELEMENT = (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying, UsdGeom.Tokens.faceVarying)


def open_cache_stage(path) -> Usd.Stage:
    """Open ``path`` as a stage, re-reading the file if an unmodified copy of its layer is already loaded.

    Sdf shares open layers by identifier, so without the reload a cache replaced on disk (for instance by
    a second :class:`~dropsph_warp.io.usd_cache.UsdCacheWriter` run) could be read stale. A layer with
    unsaved in-memory edits is used as it is.
    """
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no cache file at {str(p)!r}")
    ident = str(p.resolve())
    layer = Sdf.Layer.Find(ident)
    if layer is not None and not layer.dirty:
        layer.Reload(force=True)
    if layer is None:
        layer = Sdf.Layer.FindOrOpen(ident)
    if layer is None:
        raise OSError(f"USD could not open {ident!r}")
    return Usd.Stage.Open(layer, Usd.Stage.LoadAll)


def _native(value):
    """Vt/Gf values -> plain Python (lists, tuples, dicts, scalars)."""
    if isinstance(value, dict):
        return {k: _native(v) for k, v in value.items()}
    if isinstance(value, (Gf.Vec2d, Gf.Vec3d, Gf.Vec4d, Gf.Vec2f, Gf.Vec3f, Gf.Vec4f, Gf.Vec2i, Gf.Vec3i)):
        return tuple(value)
    if hasattr(value, "__len__") and type(value).__module__.endswith("Vt"):
        return [_native(v) for v in value]
    return value


def _time_label(t: Usd.TimeCode | float) -> str:
    if isinstance(t, Usd.TimeCode):
        if t.IsDefault():
            return "default time"
        t = t.GetValue()
    return f"frame {int(t)}" if float(t).is_integer() else f"time {t:g}"


def _frame_number(t: float):
    return int(t) if float(t).is_integer() else float(t)


def _times(attrs) -> list:
    """Union of the authored time samples of ``attrs``; [Default] when none is time-sampled."""
    samples = sorted({s for a in attrs if a and a.HasAuthoredValue() for s in a.GetTimeSamples()})
    return [Usd.TimeCode(s) for s in samples] if samples else [Usd.TimeCode.Default()]


def _array(attr: Usd.Attribute, t: Usd.TimeCode, dtype=None):
    if not attr or not attr.HasAuthoredValue():
        return None
    value = attr.Get(t)
    if value is None:
        return None
    return np.array(value, dtype=dtype)


def _find_instancer(stage: Usd.Stage, prim_path=None):
    """The particle prim: a PointInstancer, or a Points prim with time-sampled points (wall points are static)."""
    if prim_path is not None:
        prim = stage.GetPrimAtPath(Sdf.Path(str(prim_path)))
        if prim and prim.IsA(UsdGeom.PointInstancer):
            return UsdGeom.PointInstancer(prim)
        if prim and prim.IsA(UsdGeom.Points):
            return UsdGeom.Points(prim)
        raise ValueError(f"no PointInstancer or Points prim at {prim_path}")
    roots = [stage.GetDefaultPrim()] if stage.GetDefaultPrim() else []
    roots.append(stage.GetPseudoRoot())
    for root in roots:
        for prim in Usd.PrimRange(root):
            if prim.IsA(UsdGeom.PointInstancer):
                return UsdGeom.PointInstancer(prim)
            if prim.IsA(UsdGeom.Points) and UsdGeom.Points(prim).GetPointsAttr().GetNumTimeSamples():
                return UsdGeom.Points(prim)
    raise ValueError("the stage has no PointInstancer (or time-sampled Points)")


# ---------------------------------------------------------------------------------------------------- checks
def _usd_validation(stage: Usd.Stage) -> list[str]:
    from pxr import UsdValidation

    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    problems = []
    for err in ctx.Validate(stage):
        if err.HasNoError():
            continue
        sites = sorted({str(s.GetPrim().GetPath()) for s in err.GetSites() if s.GetPrim()})
        where = f" at {', '.join(sites)}" if sites and sites != ["/"] else ""
        problems.append(f"UsdValidation {err.GetType().displayName} {err.GetIdentifier()}{where}: {err.GetMessage()}")
    return problems


def _stage_metadata(stage: Usd.Stage) -> list[str]:
    problems = []
    if not stage.HasAuthoredMetadata("upAxis"):
        problems.append("stage: upAxis is not authored")
    elif UsdGeom.GetStageUpAxis(stage) not in (UsdGeom.Tokens.y, UsdGeom.Tokens.z):
        problems.append(f"stage: upAxis {UsdGeom.GetStageUpAxis(stage)!r} is neither 'Y' nor 'Z'")
    if not UsdGeom.StageHasAuthoredMetersPerUnit(stage):
        problems.append("stage: metersPerUnit is not authored (the cache is in metres: expected 1)")
    elif not math.isclose(UsdGeom.GetStageMetersPerUnit(stage), 1.0, rel_tol=1e-12):
        problems.append(f"stage: metersPerUnit is {UsdGeom.GetStageMetersPerUnit(stage)}, expected 1 (SI metres)")
    if not stage.GetRootLayer().HasTimeCodesPerSecond():
        problems.append("stage: timeCodesPerSecond is not authored (velocities are per second; time is ambiguous)")
    if not stage.GetRootLayer().HasFramesPerSecond():
        problems.append("stage: framesPerSecond is not authored")
    tcps, fps = stage.GetTimeCodesPerSecond(), stage.GetFramesPerSecond()
    if not math.isclose(tcps, fps, rel_tol=1e-12):
        problems.append(f"stage: timeCodesPerSecond ({tcps:g}) != framesPerSecond ({fps:g})")
    default = stage.GetDefaultPrim()
    if not stage.GetRootLayer().HasDefaultPrim():
        problems.append("stage: defaultPrim is not set")
    elif not default:
        problems.append(f"stage: defaultPrim {stage.GetRootLayer().defaultPrim!r} names no prim")
    return problems


def _check_time_range(stage: Usd.Stage, times: list[float]) -> list[str]:
    if not times:
        return []
    if not stage.HasAuthoredTimeCodeRange():
        return ["stage: startTimeCode/endTimeCode are not authored"]
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    problems = []
    if start != min(times):
        problems.append(f"stage: startTimeCode {start:g} != first positions sample {min(times):g}")
    if end != max(times):
        problems.append(f"stage: endTimeCode {end:g} != last positions sample {max(times):g}")
    return problems


def _fmt_box(lo, hi) -> str:
    return "[(" + ", ".join(f"{float(c):.7g}" for c in lo) + "), (" + ", ".join(f"{float(c):.7g}" for c in hi) + ")]"


def _contains(extent, lo_need: np.ndarray, hi_need: np.ndarray) -> tuple[bool, float]:
    """Whether the authored (2, 3) ``extent`` contains [lo_need, hi_need] (float32 tolerance); the shortfall."""
    lo, hi = np.asarray(extent[0], np.float64), np.asarray(extent[1], np.float64)
    scale = max(1.0, float(np.abs(np.concatenate([lo_need, hi_need])).max()))
    tol = 1e-6 * scale
    short = max(float((lo - lo_need).max()), float((hi_need - hi).max()), 0.0)
    return short <= tol, short


def _check_instancer(inst: UsdGeom.PointInstancer, tcps: float, velocity_rtol, velocity_floor) -> tuple[list, list]:
    """Structural checks of one PointInstancer; returns (problems, position sample times)."""
    path = inst.GetPath()
    problems: list[str] = []
    targets = inst.GetPrototypesRel().GetForwardedTargets()
    stage = inst.GetPrim().GetStage()
    n_protos = len(targets)
    if n_protos == 0:
        problems.append(f"{path}: prototypes relationship has no targets")
    for tgt in targets:
        if not stage.GetPrimAtPath(tgt):
            problems.append(f"{path}: prototype target {tgt} does not exist")
    proto_pad = 0.0  # largest half-size of a prototype bound, for the fallback extent check
    for tgt in targets:
        prim = stage.GetPrimAtPath(tgt)
        if prim and prim.IsA(UsdGeom.Boundable):
            ext = UsdGeom.Boundable(prim).GetExtentAttr().Get()
            if ext is not None and len(ext) == 2:
                proto_pad = max(proto_pad, float(np.abs(np.array(ext, np.float64)).max()))

    api = UsdGeom.PrimvarsAPI(inst.GetPrim())
    primvars = [pv for pv in api.GetPrimvarsWithValues() if pv.GetInterpolation() in _PER_ELEMENT]
    attrs = {
        "positions": inst.GetPositionsAttr(),
        "protoIndices": inst.GetProtoIndicesAttr(),
        "ids": inst.GetIdsAttr(),
        "velocities": inst.GetVelocitiesAttr(),
        "orientations": inst.GetOrientationsAttr(),
        "scales": inst.GetScalesAttr(),
        "accelerations": inst.GetAccelerationsAttr(),
        "angularVelocities": inst.GetAngularVelocitiesAttr(),
        "extent": inst.GetExtentAttr(),
    }
    times = _times([*attrs.values(), *(pv.GetAttr() for pv in primvars)])
    # asked once: on a value-clip stage every time-sample query walks the clips
    pos_times = [float(s) for s in attrs["positions"].GetTimeSamples()]
    motion = []  # (time value, ids, positions, velocities) per time sample, for the velocity check
    for t in times:
        where = f"{path} @ {_time_label(t)}"
        pos = _array(attrs["positions"], t, np.float64)
        if pos is None:
            problems.append(f"{where}: positions not authored")
            continue
        pos = pos.reshape(-1, 3)
        n = len(pos)
        ok = True  # positions and protoIndices usable for the extent check
        consistent = True  # every per-instance array has n entries (what ComputeExtentAtTime needs)
        if not np.isfinite(pos).all():
            problems.append(f"{where}: positions contain non-finite values")
            ok = False
        proto = _array(attrs["protoIndices"], t, np.int64)
        if proto is None:
            problems.append(f"{where}: protoIndices not authored (required by UsdGeomPointInstancer)")
            ok = False
        elif len(proto) != n:
            problems.append(f"{where}: protoIndices has {len(proto)} entries, positions {n}")
            ok = False
        elif n and (proto.min() < 0 or proto.max() >= n_protos):
            bad = np.flatnonzero((proto < 0) | (proto >= n_protos))
            problems.append(
                f"{where}: {bad.size} protoIndices outside [0, {n_protos}) (e.g. index {bad[0]} = {proto[bad[0]]})"
            )
            ok = False
        ids = _array(attrs["ids"], t, np.int64)
        if ids is not None:
            if len(ids) != n:
                problems.append(f"{where}: ids has {len(ids)} entries, positions {n}")
                ids = None
                consistent = False
            else:
                uniq, counts = np.unique(ids, return_counts=True)
                if uniq.size != n:
                    dup = uniq[counts > 1]
                    problems.append(f"{where}: ids are not unique ({dup.size} duplicated, e.g. {dup[:5].tolist()})")
                    ids = None
        vel = _array(attrs["velocities"], t, np.float64)
        if vel is not None:
            vel = vel.reshape(-1, 3)
            if len(vel) != n:
                problems.append(f"{where}: velocities has {len(vel)} entries, positions {n}")
                vel = None
                consistent = False
            elif not np.isfinite(vel).all():
                problems.append(f"{where}: velocities contain non-finite values")
                vel = None
        for name in ("orientations", "scales", "accelerations", "angularVelocities"):
            value = attrs[name].Get(t) if attrs[name].HasAuthoredValue() else None
            if value is not None and len(value) != n:
                problems.append(f"{where}: {name} has {len(value)} entries, positions {n}")
                consistent = False
        for pv in primvars:
            value = pv.ComputeFlattened(t)
            if value is None:
                continue
            elem = max(1, pv.GetElementSize())
            if len(value) != n * elem:
                problems.append(
                    f"{where}: {pv.GetName()} ({pv.GetInterpolation()}) has {len(value)} values, expected "
                    f"{n * elem} for {n} instances"
                )

        extent = attrs["extent"].Get(t) if attrs["extent"].HasAuthoredValue() else None
        if extent is None or len(extent) != 2:
            problems.append(f"{where}: extent not authored (or not 2 points)")
        elif ok and n:
            need = None
            if consistent:
                try:
                    need = inst.ComputeExtentAtTime(t, t)
                except Exception:  # noqa: BLE001 - Tf errors surface as several exception types
                    need = None
            if need is not None and len(need) == 2:
                lo_need, hi_need = np.array(need[0], np.float64), np.array(need[1], np.float64)
            else:
                lo_need, hi_need = pos.min(axis=0) - proto_pad, pos.max(axis=0) + proto_pad
            inside, short = _contains(extent, lo_need, hi_need)
            if not inside:
                problems.append(
                    f"{where}: extent {_fmt_box(extent[0], extent[1])} does not contain every instance "
                    f"(needs {_fmt_box(lo_need, hi_need)}, short by {short:.3g})"
                )
        if not t.IsDefault() and pos_times:
            motion.append((t.GetValue(), ids, pos, vel, n))

    if velocity_rtol is not None:
        problems += _check_velocities(path, motion, tcps, velocity_rtol, velocity_floor)
    return problems, pos_times


def _check_velocities(path, motion, tcps: float, rtol: float, floor: float) -> list[str]:
    problems, failed = [], []
    for (ta, ids_a, xa, va, na), (tb, ids_b, xb, vb, nb) in zip(motion, motion[1:], strict=False):
        if va is None or vb is None:
            continue
        if ids_a is not None and ids_b is not None:
            _, ia, ib = np.intersect1d(ids_a, ids_b, assume_unique=True, return_indices=True)
        elif na == nb:
            ia = ib = np.arange(na)
        else:
            continue
        if ia.size == 0:
            continue
        dt = (tb - ta) / tcps
        fd = (xb[ib] - xa[ia]) / dt
        v_avg = 0.5 * (va[ia] + vb[ib])
        speed = np.linalg.norm(v_avg, axis=1)
        rel = np.linalg.norm(fd - v_avg, axis=1) / (speed + floor)
        med = float(np.median(rel))
        if med > rtol:
            failed.append((med, ta, tb))
            if len(failed) > _MAX_VELOCITY_REPORTS:
                continue
            ratio = float(np.median(np.linalg.norm(fd, axis=1)) / max(float(np.median(speed)), floor))
            problems.append(
                f"{path} @ {_time_label(ta)} -> {_time_label(tb)}: velocities disagree with the motion of the "
                f"positions: median |dx/dt - (v_a + v_b)/2| / (|v| + {floor:g} m/s) = {med:.3g} > {rtol:g} over "
                f"{ia.size} particles (median |dx/dt| / |v| = {ratio:.3g}; velocities must be in units per "
                f"second, timeCodesPerSecond = {tcps:g})"
            )
    if len(failed) > _MAX_VELOCITY_REPORTS:
        worst = max(failed)
        problems.append(
            f"{path}: ... and {len(failed) - _MAX_VELOCITY_REPORTS} more frame pairs with inconsistent velocities "
            f"(worst median relative error {worst[0]:.3g} at {_time_label(worst[1])} -> {_time_label(worst[2])})"
        )
    return problems


def _check_points(points: UsdGeom.Points, tcps: float, velocity_rtol, velocity_floor) -> tuple[list, list]:
    """Structural checks of one Points prim (particles or wall particles); returns (problems, sample times)."""
    path = points.GetPath()
    problems = []
    pts_attr, w_attr = points.GetPointsAttr(), points.GetWidthsAttr()
    api = UsdGeom.PrimvarsAPI(points.GetPrim())
    primvars = [pv for pv in api.GetPrimvarsWithValues() if pv.GetInterpolation() in _PER_ELEMENT]
    per_point = {"ids": points.GetIdsAttr(), "velocities": points.GetVelocitiesAttr()}
    motion = []
    pts_times = [float(s) for s in pts_attr.GetTimeSamples()]
    for t in _times([pts_attr, w_attr, points.GetExtentAttr(), *per_point.values(), *(p.GetAttr() for p in primvars)]):
        where = f"{path} @ {_time_label(t)}"
        pts = _array(pts_attr, t, np.float64)
        if pts is None:
            problems.append(f"{where}: points not authored")
            continue
        pts = pts.reshape(-1, 3)
        n = len(pts)
        if not np.isfinite(pts).all():
            problems.append(f"{where}: points contain non-finite values")
            continue
        widths = _array(w_attr, t, np.float64)
        pad = 0.0
        if widths is not None:
            interp = points.GetWidthsInterpolation()
            expect = 1 if interp in (UsdGeom.Tokens.constant, UsdGeom.Tokens.uniform) else n
            if len(widths) != expect:
                problems.append(f"{where}: widths ({interp}) has {len(widths)} values, expected {expect}")
            elif widths.size:
                pad = 0.5 * float(widths.max())
        ids = _array(per_point["ids"], t, np.int64)
        if ids is not None:
            if len(ids) != n:
                problems.append(f"{where}: ids has {len(ids)} entries, points {n}")
                ids = None
            elif np.unique(ids).size != n:
                problems.append(f"{where}: ids are not unique")
                ids = None
        vel = _array(per_point["velocities"], t, np.float64)
        if vel is not None:
            vel = vel.reshape(-1, 3)
            if len(vel) != n:
                problems.append(f"{where}: velocities has {len(vel)} entries, points {n}")
                vel = None
            elif not np.isfinite(vel).all():
                problems.append(f"{where}: velocities contain non-finite values")
                vel = None
        for pv in primvars:
            value = pv.ComputeFlattened(t)
            if value is not None and len(value) != n * max(1, pv.GetElementSize()):
                problems.append(
                    f"{where}: {pv.GetName()} ({pv.GetInterpolation()}) has {len(value)} values, expected {n}"
                )
        extent = points.GetExtentAttr().Get(t) if points.GetExtentAttr().HasAuthoredValue() else None
        if n and extent is not None and len(extent) == 2:
            inside, short = _contains(extent, pts.min(axis=0) - pad, pts.max(axis=0) + pad)
            if not inside:
                problems.append(f"{where}: extent does not contain every point (short by {short:.3g})")
        elif n and extent is None:
            problems.append(f"{where}: extent not authored")
        if not t.IsDefault() and pts_times:
            motion.append((t.GetValue(), ids, pts, vel, n))
    if velocity_rtol is not None:
        problems += _check_velocities(path, motion, tcps, velocity_rtol, velocity_floor)
    return problems, pts_times


def mesh_edge_problems(counts: np.ndarray, indices: np.ndarray) -> str | None:
    """None when the triangle mesh is closed and consistently oriented (every undirected edge in exactly two
    faces, once in each direction); else a description of the first kind of fault found."""
    counts = np.asarray(counts).reshape(-1)
    if counts.size and not (counts == 3).all():
        return "not all faces are triangles"
    tri = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    if not len(tri):
        return None
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts_u = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if (counts_u != 2).any():
        bad = int((counts_u != 2).sum())
        return f"{bad} edges are not shared by exactly two faces (the surface is not closed or not manifold)"
    forward = directed[:, 0] < directed[:, 1]
    if (np.bincount(inverse.reshape(-1), weights=forward, minlength=len(counts_u)) != 1).any():
        return "faces are not consistently oriented (an edge is used twice in the same direction)"
    return None


def _check_mesh(mesh: UsdGeom.Mesh, closed: bool) -> tuple[list, list]:
    """Array consistency of a (time-sampled) triangle mesh; with ``closed``, also watertightness."""
    path = mesh.GetPath()
    problems = []
    attrs = [mesh.GetPointsAttr(), mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()]
    for t in _times([*attrs, mesh.GetNormalsAttr(), mesh.GetExtentAttr()]):
        where = f"{path} @ {_time_label(t)}"
        pts = _array(attrs[0], t, np.float64)
        counts = _array(attrs[1], t, np.int64)
        idx = _array(attrs[2], t, np.int64)
        if pts is None or counts is None or idx is None:
            problems.append(f"{where}: points, faceVertexCounts and faceVertexIndices must all be authored")
            continue
        pts = pts.reshape(-1, 3)
        if int(counts.sum()) != len(idx):
            problems.append(f"{where}: faceVertexCounts sum to {int(counts.sum())} but there are {len(idx)} indices")
            continue
        if len(idx) and (idx.min() < 0 or idx.max() >= len(pts)):
            problems.append(f"{where}: faceVertexIndices outside [0, {len(pts)})")
            continue
        normals = _array(mesh.GetNormalsAttr(), t, np.float64)
        if normals is not None:
            interp = mesh.GetNormalsInterpolation()
            expect = {"vertex": len(pts), "varying": len(pts), "faceVarying": len(idx), "uniform": len(counts)}
            if interp in expect and len(normals) != expect[interp]:
                problems.append(f"{where}: normals ({interp}) has {len(normals)} values, expected {expect[interp]}")
        extent = mesh.GetExtentAttr().Get(t) if mesh.GetExtentAttr().HasAuthoredValue() else None
        if len(pts):
            if extent is None or len(extent) != 2:
                problems.append(f"{where}: extent not authored")
            else:
                inside, short = _contains(extent, pts.min(axis=0), pts.max(axis=0))
                if not inside:
                    problems.append(f"{where}: extent does not contain every point (short by {short:.3g})")
        if closed and len(idx):
            fault = mesh_edge_problems(counts, idx)
            if fault:
                problems.append(f"{where}: {fault}")
    return problems, [float(s) for s in attrs[0].GetTimeSamples()]


def validate_cache(
    path, *, velocity_rtol: float | None = 0.25, velocity_floor: float = 1e-6, mesh_closed: bool = True
) -> list[str]:
    """Return a list of problems with the cache at ``path`` (empty: fine).

    Runs all registered UsdValidation validators (each error or warning becomes one entry, with its
    identifier and message), then for every ``UsdGeomPointInstancer`` and ``UsdGeomPoints`` prim and
    every authored time sample checks that positions / protoIndices / ids / velocities / per-instance
    primvars have equal lengths, ids are unique, protoIndices address existing prototypes, and the
    authored ``extent`` contains every instance (prototype bound included, i.e. padded by the particle
    radius). Stage checks: ``metersPerUnit == 1``, ``timeCodesPerSecond == framesPerSecond`` (both
    authored), ``defaultPrim`` and ``upAxis`` set, ``startTimeCode``/``endTimeCode`` equal to the first and
    last positions sample.

    Velocity check: for every pair of consecutive position samples ``a``, ``b`` and the particles present
    in both (matched by id, or by index when ids are absent and the counts agree), the median over
    particles of ``|(x_b - x_a)/dt - (v_a + v_b)/2| / (|(v_a + v_b)/2| + velocity_floor)`` must not exceed
    ``velocity_rtol`` (``dt = (b - a) / timeCodesPerSecond`` seconds). The trapezoid average is exact for
    constant acceleration, so a cache written at (or close to) every simulation step passes easily; with
    frames far apart compared with the time scale of the motion (splashes, collisions, bouncing between
    frames) the chord no longer matches the end-point velocities, and the tolerance must be loosened or
    the check disabled with ``velocity_rtol=None``. A factor ``timeCodesPerSecond`` between the two
    (velocities per time code instead of per second) is the classic failure this catches.
    """
    try:
        stage = open_cache_stage(path)
    except Exception as exc:  # noqa: BLE001 - report, don't raise: this is a checker
        return [f"cannot open {str(path)!r}: {exc}"]
    problems = _usd_validation(stage)
    problems += _stage_metadata(stage)
    tcps = stage.GetTimeCodesPerSecond()
    all_times: list[float] = []
    n_particles = 0
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.PointInstancer):
            n_particles += 1
            found, times = _check_instancer(UsdGeom.PointInstancer(prim), tcps, velocity_rtol, velocity_floor)
        elif prim.IsA(UsdGeom.Points):
            points = UsdGeom.Points(prim)
            moving = points.GetPointsAttr().GetNumTimeSamples() > 0
            n_particles += moving
            found, times = _check_points(points, tcps, velocity_rtol if moving else None, velocity_floor)
        elif prim.IsA(UsdGeom.Mesh):
            mesh = UsdGeom.Mesh(prim)
            # a double-sided mesh is a sheet (an open collider, a plane): it has no inside to close
            found, times = _check_mesh(mesh, mesh_closed and not mesh.GetDoubleSidedAttr().Get())
        else:
            continue
        problems += found
        all_times += times
    if n_particles == 0:
        problems.append("stage: no PointInstancer (or time-sampled Points) found")
    problems += _check_time_range(stage, all_times)
    return problems


# ---------------------------------------------------------------------------------------------------- readers
def read_frames(path, prim_path=None) -> list[dict]:
    """Per-frame numpy data of the particle prim at ``prim_path`` (default: the first PointInstancer, or
    time-sampled Points prim, found). Works on single-file caches and on value-clip shots alike.

    Each dict has ``frame`` (int when integral), ``positions`` (N, 3) float32, ``velocities`` (N, 3)
    float32 or None, ``ids`` (N,) int64 or None, ``proto_indices`` (N,) int32 (None for Points), ``extent``
    (2, 3) float32 or None, and ``primvars``: name (without the ``primvars:`` prefix) -> flattened numpy array.
    """
    stage = open_cache_stage(path)
    inst = _find_instancer(stage, prim_path)
    is_points = isinstance(inst, UsdGeom.Points)
    pos_attr = inst.GetPointsAttr() if is_points else inst.GetPositionsAttr()
    primvars = UsdGeom.PrimvarsAPI(inst.GetPrim()).GetPrimvarsWithValues()
    frames = []
    for t in _times([pos_attr]):
        pos = _array(pos_attr, t, np.float32)
        vel = _array(inst.GetVelocitiesAttr(), t, np.float32)
        ext = _array(inst.GetExtentAttr(), t, np.float32)
        proto = None if is_points else _array(inst.GetProtoIndicesAttr(), t, np.int32)
        pvs = {}
        for pv in primvars:
            value = pv.ComputeFlattened(t)
            if value is not None:
                pvs[pv.GetPrimvarName()] = np.array(value)
        frames.append(
            {
                "frame": None if t.IsDefault() else _frame_number(t.GetValue()),
                "positions": pos.reshape(-1, 3) if pos is not None else np.zeros((0, 3), np.float32),
                "velocities": vel.reshape(-1, 3) if vel is not None else None,
                "ids": _array(inst.GetIdsAttr(), t, np.int64),
                "proto_indices": proto,
                "extent": ext.reshape(2, 3) if ext is not None and ext.size == 6 else None,
                "primvars": pvs,
            }
        )
    return frames


def read_metadata(path) -> dict:
    """Stage metadata of the cache as plain Python: upAxis, metersPerUnit, timeCodesPerSecond,
    framesPerSecond, startTimeCode, endTimeCode, defaultPrim, customLayerData (Vt arrays become lists)."""
    stage = open_cache_stage(path)
    root = stage.GetRootLayer()
    return {
        "upAxis": str(UsdGeom.GetStageUpAxis(stage)),
        "metersPerUnit": UsdGeom.GetStageMetersPerUnit(stage),
        "timeCodesPerSecond": stage.GetTimeCodesPerSecond(),
        "framesPerSecond": stage.GetFramesPerSecond(),
        "startTimeCode": stage.GetStartTimeCode(),
        "endTimeCode": stage.GetEndTimeCode(),
        "defaultPrim": root.defaultPrim,
        "customLayerData": _native(dict(root.customLayerData)),
    }


def read_mesh(path, frame, prim_path="/Sim/Surface") -> dict:
    """The surface mesh at time code ``frame``: ``points`` (V, 3) float32, ``faces`` (F, 3) int32, ``normals``
    (V, 3) float32 or None."""
    stage = open_cache_stage(path)
    mesh = UsdGeom.Mesh.Get(stage, Sdf.Path(str(prim_path)))
    if not mesh:
        raise ValueError(f"no Mesh at {prim_path}")
    t = Usd.TimeCode(frame)
    pts = _array(mesh.GetPointsAttr(), t, np.float32)
    idx = _array(mesh.GetFaceVertexIndicesAttr(), t, np.int32)
    nrm = _array(mesh.GetNormalsAttr(), t, np.float32)
    return {
        "points": np.zeros((0, 3), np.float32) if pts is None else pts.reshape(-1, 3),
        "faces": np.zeros((0, 3), np.int32) if idx is None else idx.reshape(-1, 3),
        "normals": None if nrm is None else nrm.reshape(-1, 3),
    }
