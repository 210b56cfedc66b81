"""Time-sampled ``UsdGeomPointInstancer`` caches of a particle simulation, written atomically.

Stage layout written by :class:`UsdCacheWriter`::

    #usda 1.0
    (
        customLayerData = { ...scene_metadata... }
        defaultPrim = "Sim"
        metersPerUnit = 1
        upAxis = "Y"
        timeCodesPerSecond = fps
        framesPerSecond = fps
        startTimeCode = <first frame>
        endTimeCode = <last frame>
    )
    def Xform "Sim" (kind = "component")
    {
        def PointInstancer "Droplets"
        {
            rel prototypes = </Sim/Droplets/Prototypes/Particle>
            point3f[] positions.timeSamples      # [m]
            vector3f[] velocities.timeSamples    # [m/s]: USD velocities are per second, not per time code
            int[] protoIndices.timeSamples       # all 0
            int64[] ids.timeSamples              # stable particle ids
            float3[] extent.timeSamples          # bounds of the positions padded by the particle radius
            float[] primvars:density (interpolation = "vertex")   # and any other per-particle primvar
            over Scope "Prototypes"
            {
                def Sphere "Particle" { double radius = particle_radius  float3[] extent }
            }
        }
        def Points "Solids" { points, widths (constant), extent }   # only with solid_positions
    }

Prototype placement follows the pattern documented on ``UsdGeomPointInstancer`` ("Processing and Not
Processing Prototypes"): the prototype lives *beneath* the instancer, which UsdImaging/Hydra, the
``UsdGeomBBoxCache`` and the Arnold procedural prune from direct drawing, and under an ``over`` so that
default ``UsdPrim`` traversals (``Usd.Stage.Traverse``, exporters, bounding-box tools) skip it too.
Visibility and purpose are deliberately left at their fallbacks (``inherited``/``default``): authoring
``invisible`` or a non-default purpose on a prototype or its ancestors hides the *instances* in several
consumers (Hydra 2 scene-index pipeline, OpenUSD issues #3011/#3748; Arnold's procedural gives each
instance its prototype's visibility), and UsdValidation (26.11) has no validator that asks for it.

The whole stage is held in memory until :meth:`UsdCacheWriter.close` (roughly 45 bytes per particle per
frame plus primvars), then exported to ``<stem>.tmp-<pid><ext>`` beside the target and ``os.replace``-d
onto it, so readers never see a partial cache and a failed run never clobbers an existing one.
"""

from __future__ import annotations

import math
import numbers
import os
import pathlib
from collections.abc import Mapping

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

__all__ = [
    "UsdCacheWriter",
    "GEOMETRIES",
    "SIM_PATH",
    "DROPLETS_PATH",
    "PROTOTYPES_PATH",
    "PARTICLE_PATH",
    "SOLIDS_PATH",
    "SURFACE_PATH",
]

SIM_PATH = Sdf.Path("/Sim")
DROPLETS_PATH = SIM_PATH.AppendChild("Droplets")
PROTOTYPES_PATH = DROPLETS_PATH.AppendChild("Prototypes")
PARTICLE_PATH = PROTOTYPES_PATH.AppendChild("Particle")
SOLIDS_PATH = SIM_PATH.AppendChild("Solids")
SURFACE_PATH = SIM_PATH.AppendChild("Surface")
GEOMETRIES = ("instancer", "points")

_EXTENSIONS = (".usd", ".usda", ".usdc")
_UNITS = {"density": "kg/m^3", "pressure": "Pa"}
_INT32 = np.iinfo(np.int32)
_INT64 = np.iinfo(np.int64)


def _as_points(name: str, value, n: int | None = None) -> np.ndarray:
    """(N, 3) finite float32 array, or ValueError."""
    arr = np.asarray(value)
    if arr.ndim != 2 or arr.shape[1] != 3:
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows but positions has {n}")
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(out).all():
        bad = np.flatnonzero(~np.isfinite(out).all(axis=1))
        raise ValueError(f"{name} has {bad.size} non-finite (or float32-overflowing) rows, first at index {bad[0]}")
    return out


def _meta_value(value, key: str):
    """Convert a metadata value to something Sdf can store in a dictionary (and serialise in usda and usdc).

    Plain Python lists would be stored as ``std::vector<VtValue>``, which usda writes unreadably and usdc
    refuses to pack, so sequences become typed Vt arrays.
    """
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or not k:
                raise ValueError(f"scene_metadata key {k!r} under {key or '<root>'!r} must be a non-empty str")
            out[k] = _meta_value(v, f"{key}.{k}" if key else k)
        return out
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (numbers.Integral, np.integer)):
        iv = int(value)
        if not _INT64.min <= iv <= _INT64.max:
            raise ValueError(f"scene_metadata[{key!r}] = {iv} does not fit in int64")
        return iv
    if isinstance(value, (numbers.Real, np.floating)):
        return float(value)
    if isinstance(value, (str, os.PathLike)):
        return os.fspath(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        items = list(value.tolist() if isinstance(value, np.ndarray) else value)
        if not items:
            return Vt.DoubleArray()
        if all(isinstance(x, (bool, np.bool_)) for x in items):
            return Vt.BoolArray([bool(x) for x in items])
        if all(isinstance(x, (numbers.Integral, np.integer)) and not isinstance(x, (bool, np.bool_)) for x in items):
            ints = [int(x) for x in items]
            if all(_INT32.min <= x <= _INT32.max for x in ints):
                return Vt.IntArray(ints)
            if all(_INT64.min <= x <= _INT64.max for x in ints):
                return Vt.Int64Array(ints)
            raise ValueError(f"scene_metadata[{key!r}] has integers that do not fit in int64")
        if all(isinstance(x, (numbers.Real, np.number)) and not isinstance(x, (bool, np.bool_)) for x in items):
            return Vt.DoubleArray([float(x) for x in items])
        if all(isinstance(x, (str, os.PathLike)) for x in items):
            return Vt.StringArray([os.fspath(x) for x in items])
        if all(isinstance(x, (list, tuple)) for x in items):
            sizes = {len(x) for x in items}
            vec = {2: Vt.Vec2dArray, 3: Vt.Vec3dArray, 4: Vt.Vec4dArray}
            if len(sizes) == 1 and (size := sizes.pop()) in vec:
                try:
                    rows = [[float(c) for c in x] for x in items]
                except (TypeError, ValueError):
                    rows = None
                if rows is not None and not any(isinstance(c, bool) for x in items for c in x):
                    return vec[size]([tuple(r) for r in rows])
        raise ValueError(
            f"scene_metadata[{key!r}]: lists must hold only bools, only ints, only numbers, only strings, "
            f"or only equal-length numeric vectors of 2-4 components (use a nested dict for records), got {value!r}"
        )
    raise ValueError(
        f"scene_metadata[{key!r}] has unsupported type {type(value).__name__}; use str/float/int/bool, lists "
        "of them, or nested dicts"
    )


class _PrimvarSpec:
    """Type of one per-particle primvar, fixed by the first frame that gives it."""

    def __init__(self, name: str, arr: np.ndarray):
        self.name = name
        self.kind = arr.dtype.kind  # "b", "i" (ints, incl. unsigned) or "f"
        if self.kind == "u":
            self.kind = "i"
        self.width = 1 if arr.ndim == 1 else arr.shape[1]
        if self.width == 1:
            self.type_name = {
                "b": Sdf.ValueTypeNames.BoolArray,
                "i": Sdf.ValueTypeNames.IntArray,
                "f": Sdf.ValueTypeNames.FloatArray,
            }[self.kind]
        else:  # (N, 3) vectors are always stored as float3
            if self.kind == "b":
                raise ValueError(f"primvar {name!r}: (N, 3) primvars must be numeric, got bool")
            self.kind = "f"
            self.type_name = Sdf.ValueTypeNames.Float3Array

    def convert(self, arr: np.ndarray):
        """Cast ``arr`` (already shape-checked) to this primvar's type, returning a Vt array."""
        kind = "i" if arr.dtype.kind == "u" else arr.dtype.kind
        if self.kind == "b":
            if kind == "b":
                return Vt.BoolArray.FromNumpy(np.ascontiguousarray(arr, dtype=np.bool_))
            if kind == "i" and np.isin(arr, (0, 1)).all():
                return Vt.BoolArray.FromNumpy(np.ascontiguousarray(arr != 0))
            raise ValueError(f"primvar {self.name!r} is bool (from its first frame) but got {arr.dtype} values")
        if self.kind == "i":
            if kind not in "bi":
                raise ValueError(f"primvar {self.name!r} is integer (from its first frame) but got {arr.dtype}")
            if arr.size and (arr.min() < _INT32.min or arr.max() > _INT32.max):
                raise ValueError(f"primvar {self.name!r} has values outside the int32 range")
            return Vt.IntArray.FromNumpy(np.ascontiguousarray(arr, dtype=np.int32))
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.ascontiguousarray(arr, dtype=np.float32)
        if not np.isfinite(out).all():
            bad = np.flatnonzero(~np.isfinite(out.reshape(out.shape[0], -1)).all(axis=1))
            raise ValueError(f"primvar {self.name!r} has {bad.size} non-finite values, first at index {bad[0]}")
        if self.width == 1:
            return Vt.FloatArray.FromNumpy(out)
        return Vt.Vec3fArray.FromNumpy(out)


def _export_atomic(layer: Sdf.Layer, target: pathlib.Path) -> None:
    """Export ``layer`` to ``<target stem>.tmp-<pid><ext>`` beside ``target``, fsync it and rename it onto
    ``target``: a reader (or a run killed at any instant) sees the old file or the new one, never a part."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
    try:
        if not layer.Export(str(tmp)):
            raise OSError(f"USD failed to export {str(tmp)!r}")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _empty_extent():
    # UsdGeom's encoding of an empty bound (what GfRange3f() holds): min = +FLT_MAX, max = -FLT_MAX.
    big = float(np.finfo(np.float32).max)
    return Vt.Vec3fArray([Gf.Vec3f(big), Gf.Vec3f(-big)])


def _padded_extent(points: np.ndarray, pad: float):
    """float32 extent (Vt.Vec3fArray of 2) of ``points`` padded by ``pad``, rounded outwards so it truly
    contains them; the empty bound for no points."""
    if not len(points):
        return _empty_extent()
    lo = (points.min(axis=0).astype(np.float64) - pad).astype(np.float32)
    hi = (points.max(axis=0).astype(np.float64) + pad).astype(np.float32)
    lo, hi = np.nextafter(lo, np.float32(-np.inf)), np.nextafter(hi, np.float32(np.inf))
    return Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]))


def _check_primvar_arrays(values: Mapping, n: int, what: str) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for name, value in values.items():
        arr = np.asarray(value)
        if arr.shape[:1] != (n,) or arr.ndim > 2 or (arr.ndim == 2 and arr.shape[1] != 3):
            raise ValueError(f"{what} {name!r} must have shape ({n},) or ({n}, 3), got {arr.shape}")
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{what} {name!r} must be bool, integer or float, got dtype {arr.dtype}")
        arrays[name] = arr
    return arrays


def _mesh_arrays(mesh, frame: int):
    """(points (V, 3) float32, face indices (F*3,) int32, normals (V, 3) float32) of a surface mesh given as an
    object with ``points``, ``faces``, ``normals`` attributes or as such a 3-tuple; ValueError if inconsistent."""
    if isinstance(mesh, (tuple, list)):
        if len(mesh) != 3:
            raise ValueError(f"frame {frame}: mesh must be (points, faces, normals), got {len(mesh)} items")
        points, faces, normals = mesh
    else:
        points, faces, normals = mesh.points, mesh.faces, mesh.normals
    pts = _as_points("mesh points", points)
    nrm = _as_points("mesh normals", normals, pts.shape[0])
    f = np.asarray(faces)
    if f.size and (f.dtype.kind not in "iu" or f.reshape(-1).size % 3):
        raise ValueError(f"frame {frame}: mesh faces must be integer triangles (F, 3), got {f.shape} {f.dtype}")
    f = np.ascontiguousarray(f.reshape(-1), dtype=np.int32)
    if f.size and (f.min() < 0 or f.max() >= pts.shape[0]):
        raise ValueError(f"frame {frame}: mesh face indices outside [0, {pts.shape[0]})")
    return pts, f, nrm


class UsdCacheWriter:
    """Writes a time-sampled particle cache of a simulation as USD (one file, or value clips).

    Parameters
    ----------
    path:
        Target file; ``.usd`` / ``.usdc`` (binary crate) or ``.usda`` (text). Parent directories are created.
        With ``layout="clips"`` this is the small shot file that users open (see :mod:`.usd_clips`).
    fps:
        Frames per second; becomes both ``timeCodesPerSecond`` and ``framesPerSecond``. A frame number is a
        time code, so consecutive frames ``f`` and ``f + 1`` must be ``1 / fps`` seconds of simulated time
        apart for the (per-second) velocities to agree with the positions.
    particle_radius:
        Radius [m] of the prototype sphere (points: half the width), also the pad of each frame's ``extent``.
    up_axis:
        ``"Y"`` or ``"Z"`` (the stage ``upAxis``; positions are written as given).
    scene_metadata:
        Flat or nested dict of str/float/int/bool/lists, stored as the root layer's ``customLayerData``.
    solid_positions, solid_radius:
        Optional (M, 3) boundary-particle positions written once as ``/Sim/Solids`` (``UsdGeom.Points``,
        ``widths = 2 * solid_radius``; ``solid_radius`` defaults to ``particle_radius``).
    primvars:
        Names of the per-particle primvars :meth:`add_frame` accepts as keyword arguments. Every frame must
        give the same subset of them (a primvar missing from one frame would otherwise hold the previous,
        differently sized, value there).
    geometry:
        ``"instancer"`` (``UsdGeomPointInstancer`` with a sphere prototype) or ``"points"``
        (``UsdGeomPoints``, ``widths`` = particle diameters, constant interpolation).
    solid_primvars:
        Names of per-wall-particle primvars (e.g. ``"wetness"``) that every frame gives in ``solid_values``,
        written time-sampled on ``/Sim/Solids``; needs ``solid_positions``.
    mesh:
        When true every frame gives a surface mesh (``add_frame(mesh=...)``), written as the time-sampled
        ``UsdGeomMesh`` ``/Sim/Surface`` with vertex normals.
    static_writers:
        Callables ``f(stage)`` run once on the stage that holds the static prims (the cache stage, or the
        static layer of a clip cache), after the solids: the hook for further static geometry (colliders).

    Use as a context manager (``with UsdCacheWriter(...) as w: w.add_frame(...)``): a normal exit calls
    :meth:`close`; an exception inside the block discards everything and writes no file.
    """

    layout = "single"

    def __init__(
        self,
        path,
        fps,
        particle_radius,
        *,
        up_axis="Y",
        scene_metadata: dict | None = None,
        solid_positions=None,
        solid_radius=None,
        primvars=("density", "pressure", "free_surface"),
        geometry: str = "instancer",
        solid_primvars=(),
        mesh: bool = False,
        static_writers=(),
    ):
        self._path = pathlib.Path(path)
        ext = self._path.suffix.lower()
        if ext not in _EXTENSIONS:
            raise ValueError(f"cache path must end in one of {_EXTENSIONS}, got {str(self._path)!r}")
        self._ext = self._path.suffix
        fps = float(fps)
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive and finite, got {fps}")
        radius = float(particle_radius)
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"particle_radius must be positive and finite, got {particle_radius}")
        if up_axis not in ("Y", "Z"):
            raise ValueError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")
        if geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {GEOMETRIES}, got {geometry!r}")
        names = self._names(primvars, "primvar")
        solid_names = self._names(solid_primvars, "solid primvar")
        custom = _meta_value(dict(scene_metadata), "") if scene_metadata is not None else None
        solids = None
        if solid_positions is not None:
            solids = _as_points("solid_positions", solid_positions)
            solid_radius = radius if solid_radius is None else float(solid_radius)
            if not (math.isfinite(solid_radius) and solid_radius > 0):
                raise ValueError(f"solid_radius must be positive and finite, got {solid_radius}")
        elif solid_radius is not None:
            raise ValueError("solid_radius given without solid_positions")
        if solid_names and solids is None:
            raise ValueError(f"solid_primvars {solid_names} given without solid_positions")

        self.fps = fps
        self.particle_radius = radius
        self.geometry = geometry
        self._up_axis = up_axis
        self._custom = custom
        self._allowed = names
        self._solid_allowed = solid_names
        self._solids = solids
        self._solid_radius = solid_radius
        self._mesh = bool(mesh)
        self._static_writers = tuple(static_writers)
        self._specs: dict[str, _PrimvarSpec] | None = None  # fixed by the first frame
        self._solid_specs: dict[str, _PrimvarSpec] | None = None
        self._frames: list[int] = []
        self._closed = False
        self._open()

    @staticmethod
    def _names(primvars, what: str) -> tuple[str, ...]:
        if isinstance(primvars, str):
            primvars = (primvars,)
        names = tuple(primvars)
        for name in names:
            if not isinstance(name, str) or not Sdf.Path.IsValidNamespacedIdentifier(name):
                raise ValueError(f"{what} name {name!r} is not a valid USD (namespaced) identifier")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate {what} names in {names}")
        return names

    # ------------------------------------------------------------------ stage building (shared with clips)
    def _new_stage(self, name: str, ext: str) -> tuple[Sdf.Layer, Usd.Stage]:
        """An anonymous layer with the stage metadata (units, up axis, fps, customLayerData) and its stage."""
        fmt = Sdf.FileFormat.FindByExtension(ext.lstrip(".").lower())
        layer = Sdf.Layer.CreateAnonymous(name, fmt)
        stage = Usd.Stage.Open(layer)
        stage.SetEditTarget(Usd.EditTarget(layer))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if self._up_axis == "Y" else UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        if self._custom is not None:
            layer.customLayerData = self._custom
        layer.documentation = "dropsph-warp ISPH particle cache (positions in m, velocities in m/s)"
        sim = UsdGeom.Xform.Define(stage, SIM_PATH)
        Usd.ModelAPI(sim.GetPrim()).SetKind(Kind.Tokens.component)
        stage.SetDefaultPrim(sim.GetPrim())
        return layer, stage

    def _define_particles(self, stage: Usd.Stage):
        """Define ``/Sim/Droplets`` (and its prototype); returns the prim's schema object."""
        r = self.particle_radius
        if self.geometry == "points":
            pts = UsdGeom.Points.Define(stage, DROPLETS_PATH)
            pts.CreateWidthsAttr(Vt.FloatArray([2.0 * r]))  # widths are diameters
            pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            return pts
        inst = UsdGeom.PointInstancer.Define(stage, DROPLETS_PATH)
        sphere = UsdGeom.Sphere.Define(stage, PARTICLE_PATH)
        sphere.CreateRadiusAttr(r)
        sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-r), Gf.Vec3f(r)]))
        # Define() authored "def" ancestors; turn the prototype container into a typed "over" afterwards.
        protos = stage.GetPrimAtPath(PROTOTYPES_PATH)
        protos.SetSpecifier(Sdf.SpecifierOver)
        protos.SetTypeName("Scope")
        inst.CreatePrototypesRel().SetTargets([PARTICLE_PATH])
        return inst

    def write_static_geometry(self, stage: Usd.Stage) -> None:
        """Author what does not change over time: the wall particles ``/Sim/Solids`` (points, widths,
        extent), then every ``static_writers`` callable (e.g. collider meshes)."""
        if self._solids is not None:
            pts = UsdGeom.Points.Define(stage, SOLIDS_PATH)
            pts.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(self._solids))
            pts.CreateWidthsAttr(Vt.FloatArray([2.0 * self._solid_radius]))
            pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            if len(self._solids):
                pts.CreateExtentAttr(_padded_extent(self._solids, self._solid_radius))
        for writer in self._static_writers:
            writer(stage)

    def _author(self, stage: Usd.Stage, t: Usd.TimeCode, data: dict) -> None:
        """Author one validated frame (``data`` from :meth:`_validate_frame`) on ``stage`` at ``t``."""
        prim = stage.GetPrimAtPath(DROPLETS_PATH)
        n = data["n"]
        if self.geometry == "points":
            geo = UsdGeom.Points(prim)
            geo.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(data["positions"]), t)
            geo.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(data["velocities"]), t)
            geo.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(data["ids"]), t)
        else:
            geo = UsdGeom.PointInstancer(prim)
            geo.GetPositionsAttr().Set(Vt.Vec3fArray.FromNumpy(data["positions"]), t)
            geo.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(data["velocities"]), t)
            geo.GetProtoIndicesAttr().Set(Vt.IntArray.FromNumpy(np.zeros(n, dtype=np.int32)), t)
            geo.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(data["ids"]), t)
        geo.GetExtentAttr().Set(_padded_extent(data["positions"], self.particle_radius), t)
        self._author_primvars(prim, self._specs, data["primvars"], t)
        if data["solid"]:
            # the cache stage defines the wall prim; a clip frame only overrides it with the primvars
            solid = stage.GetPrimAtPath(SOLIDS_PATH) or stage.OverridePrim(SOLIDS_PATH)
            self._author_primvars(solid, self._solid_specs, data["solid"], t)
        if data["mesh"] is not None:
            pts, faces, normals = data["mesh"]
            mesh = UsdGeom.Mesh.Define(stage, SURFACE_PATH)
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a triangle soup, not a subdivision cage
            mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts), t)
            mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(faces.size // 3, 3, np.int32)), t)
            mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(faces), t)
            mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(normals), t)
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            mesh.GetExtentAttr().Set(_padded_extent(pts, 0.0), t)

    @staticmethod
    def _author_primvars(prim: Usd.Prim, specs: dict, values: dict, t: Usd.TimeCode) -> None:
        api = UsdGeom.PrimvarsAPI(prim)
        for name, vt in values.items():
            pv = api.GetPrimvar(name)
            if not pv:
                pv = api.CreatePrimvar(name, specs[name].type_name, UsdGeom.Tokens.vertex)
                if name in _UNITS:
                    pv.GetAttr().SetCustomDataByKey("units", _UNITS[name])
            pv.Set(vt, t)

    # ------------------------------------------------------------------ single-file sink
    def _open(self) -> None:
        self._layer, self._stage = self._new_stage(self._path.stem, self._ext)
        self._define_particles(self._stage)
        self.write_static_geometry(self._stage)

    def _write(self, frame: int, data: dict) -> None:
        self._author(self._stage, Usd.TimeCode(frame), data)
        self._stage.SetStartTimeCode(self._frames[0] if self._frames else frame)
        self._stage.SetEndTimeCode(frame)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"UsdCacheWriter for {str(self._path)!r} is already closed")

    @property
    def path(self) -> pathlib.Path:
        return self._path

    @property
    def frames(self) -> list[int]:
        """Frames written so far, in order."""
        return list(self._frames)

    @property
    def stage(self) -> Usd.Stage:
        """The in-memory stage (for inspection; edits land in the written file)."""
        self._check_open()
        return self._stage

    # ------------------------------------------------------------------ writing
    def _validate_frame(self, frame, positions, velocities, ids, mesh, solid_values, primvars) -> dict:
        if isinstance(frame, (bool, np.bool_)) or not isinstance(frame, (numbers.Integral, np.integer)):
            raise ValueError(f"frame must be an integer, got {frame!r}")
        frame = int(frame)
        if self._frames and frame <= self._frames[-1]:
            raise ValueError(f"frames must be strictly increasing: got {frame} after {self._frames[-1]}")

        pos = _as_points("positions", positions)
        n = pos.shape[0]
        vel = _as_points("velocities", velocities, n)
        id_arr = np.asarray(ids)
        if id_arr.ndim != 1 or id_arr.shape[0] != n:
            raise ValueError(f"ids must have shape ({n},) like positions, got {id_arr.shape}")
        if n and id_arr.dtype.kind not in "iu":
            raise ValueError(f"ids must be integers, got dtype {id_arr.dtype}")
        if n and id_arr.dtype.kind == "u" and id_arr.max() > _INT64.max:
            raise ValueError("ids do not fit in int64")
        id_arr = np.ascontiguousarray(id_arr, dtype=np.int64)
        uniq, counts = np.unique(id_arr, return_counts=True)
        if uniq.size != n:
            dup = uniq[counts > 1]
            raise ValueError(f"ids must be unique: {dup.size} duplicated, e.g. {dup[:5].tolist()}")

        unknown = sorted(set(primvars) - set(self._allowed))
        if unknown:
            raise ValueError(f"unknown primvar(s) {unknown}; the writer was created with primvars={self._allowed}")
        if self._specs is not None and set(primvars) != set(self._specs):
            raise ValueError(
                f"every frame must give the same primvars: first frame gave {sorted(self._specs)}, "
                f"frame {frame} gave {sorted(primvars)}"
            )
        arrays = _check_primvar_arrays(primvars, n, "primvar")
        specs = self._specs or {name: _PrimvarSpec(name, arr) for name, arr in arrays.items()}
        for name, arr in arrays.items():
            width = 1 if arr.ndim == 1 else arr.shape[1]
            if width != specs[name].width:
                raise ValueError(f"primvar {name!r} changed shape: {specs[name].width} -> {width} components")
        vt_primvars = {name: specs[name].convert(arr) for name, arr in arrays.items()}

        solid_values = dict(solid_values or {})
        if set(solid_values) != set(self._solid_allowed):
            raise ValueError(
                f"frame {frame}: solid_values must give exactly {sorted(self._solid_allowed)}, "
                f"got {sorted(solid_values)}"
            )
        m = 0 if self._solids is None else self._solids.shape[0]
        solid_arrays = _check_primvar_arrays(solid_values, m, "solid primvar")
        solid_specs = self._solid_specs or {name: _PrimvarSpec(name, a) for name, a in solid_arrays.items()}
        vt_solid = {name: solid_specs[name].convert(a) for name, a in solid_arrays.items()}

        if self._mesh and mesh is None:
            raise ValueError(f"frame {frame}: the writer has mesh=True: give mesh=(points, faces, normals)")
        if not self._mesh and mesh is not None:
            raise ValueError(f"frame {frame}: mesh given but the writer was created with mesh=False")
        mesh_data = _mesh_arrays(mesh, frame) if mesh is not None else None
        self._specs, self._solid_specs = specs, solid_specs
        return {
            "frame": frame,
            "n": n,
            "positions": pos,
            "velocities": vel,
            "ids": id_arr,
            "primvars": vt_primvars,
            "solid": vt_solid,
            "mesh": mesh_data,
        }

    def add_frame(self, frame: int, positions, velocities, ids, *, mesh=None, solid_values=None, **primvars) -> None:
        """Author one frame at time code ``frame``.

        positions [m] and velocities [m/s]: (N, 3); ids: N unique integers (stable per particle); each
        keyword argument: a primvar named in the constructor's ``primvars`` with N values (or (N, 3) floats).
        Bool primvars stay bool, integer ones become int32, floating ones float32. N may change between
        frames. ``solid_values``: {name: (M,) array} for each of ``solid_primvars``; ``mesh``: the frame's
        surface mesh (``points`` (V, 3) [m], ``faces`` (F, 3) int, ``normals`` (V, 3)) when ``mesh=True``.
        Raises ValueError (and authors nothing) on any inconsistency.
        """
        self._check_open()
        specs, solid_specs = self._specs, self._solid_specs
        try:
            data = self._validate_frame(frame, positions, velocities, ids, mesh, solid_values, primvars)
        except BaseException:
            self._specs, self._solid_specs = specs, solid_specs
            raise
        self._write(data["frame"], data)
        self._frames.append(data["frame"])

    def close(self) -> pathlib.Path:
        """Export the cache atomically onto ``path`` and return it; a second call just returns the path.

        Raises ValueError if no frame was added (nothing is written then). On any failure the temporary
        file is removed and an existing target is left untouched.
        """
        if self._closed:
            return self._path
        if not self._frames:
            raise ValueError(f"no frames were added; not writing {str(self._path)!r}")
        _export_atomic(self._layer, self._path)
        self._release()
        return self._path

    def discard(self) -> None:
        """Drop everything without writing (what an exception inside ``with`` does)."""
        if not self._closed:
            self._release()

    def _release(self) -> None:
        self._closed = True
        self._stage = None
        self._layer = None

    def __enter__(self) -> UsdCacheWriter:
        self._check_open()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self.discard()
        else:
            self.close()
        return False

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return (
            f"{type(self).__name__}({str(self._path)!r}, fps={self.fps}, frames={len(self._frames)}, "
            f"geometry={self.geometry!r}, {state})"
        )
