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

__all__ = ["UsdCacheWriter", "SIM_PATH", "DROPLETS_PATH", "PROTOTYPES_PATH", "PARTICLE_PATH", "SOLIDS_PATH"]

SIM_PATH = Sdf.Path("/Sim")
DROPLETS_PATH = SIM_PATH.AppendChild("Droplets")
PROTOTYPES_PATH = DROPLETS_PATH.AppendChild("Prototypes")
PARTICLE_PATH = PROTOTYPES_PATH.AppendChild("Particle")
SOLIDS_PATH = SIM_PATH.AppendChild("Solids")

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


class UsdCacheWriter:
    """Writes a time-sampled UsdGeomPointInstancer cache of a particle simulation.

    Parameters
    ----------
    path:
        Target file; ``.usd`` / ``.usdc`` (binary crate) or ``.usda`` (text). Parent directories are created
        on :meth:`close`.
    fps:
        Frames per second; becomes both ``timeCodesPerSecond`` and ``framesPerSecond``. A frame number is a
        time code, so consecutive frames ``f`` and ``f + 1`` must be ``1 / fps`` seconds of simulated time
        apart for the (per-second) velocities to agree with the positions.
    particle_radius:
        Radius [m] of the prototype sphere, also the pad of each frame's ``extent``.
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

    Use as a context manager (``with UsdCacheWriter(...) as w: w.add_frame(...)``): a normal exit calls
    :meth:`close`; an exception inside the block discards everything and writes no file.
    """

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
        if isinstance(primvars, str):
            primvars = (primvars,)
        names = tuple(primvars)
        for name in names:
            if not isinstance(name, str) or not Sdf.Path.IsValidNamespacedIdentifier(name):
                raise ValueError(f"primvar name {name!r} is not a valid USD (namespaced) identifier")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate primvar names in {names}")
        custom = _meta_value(dict(scene_metadata), "") if scene_metadata is not None else None
        solids = None
        if solid_positions is not None:
            solids = _as_points("solid_positions", solid_positions)
            solid_radius = radius if solid_radius is None else float(solid_radius)
            if not (math.isfinite(solid_radius) and solid_radius > 0):
                raise ValueError(f"solid_radius must be positive and finite, got {solid_radius}")
        elif solid_radius is not None:
            raise ValueError("solid_radius given without solid_positions")

        self.fps = fps
        self.particle_radius = radius
        self._allowed = names
        self._specs: dict[str, _PrimvarSpec] | None = None  # fixed by the first frame
        self._frames: list[int] = []
        self._closed = False

        fmt = Sdf.FileFormat.FindByExtension(ext.lstrip("."))
        self._layer = Sdf.Layer.CreateAnonymous(self._path.stem, fmt)
        self._stage = stage = Usd.Stage.Open(self._layer)
        stage.SetEditTarget(Usd.EditTarget(self._layer))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        if custom is not None:
            self._layer.customLayerData = custom
        self._layer.documentation = "dropsph-warp ISPH particle cache (positions in m, velocities in m/s)"

        sim = UsdGeom.Xform.Define(stage, SIM_PATH)
        Usd.ModelAPI(sim.GetPrim()).SetKind(Kind.Tokens.component)
        stage.SetDefaultPrim(sim.GetPrim())

        self._instancer = inst = UsdGeom.PointInstancer.Define(stage, DROPLETS_PATH)
        sphere = UsdGeom.Sphere.Define(stage, PARTICLE_PATH)
        sphere.CreateRadiusAttr(radius)
        sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-radius), Gf.Vec3f(radius)]))
        # Define() authored "def" ancestors; turn the prototype container into a typed "over" afterwards.
        protos = stage.GetPrimAtPath(PROTOTYPES_PATH)
        protos.SetSpecifier(Sdf.SpecifierOver)
        protos.SetTypeName("Scope")
        inst.CreatePrototypesRel().SetTargets([PARTICLE_PATH])
        self._attrs = {
            "positions": inst.CreatePositionsAttr(),
            "velocities": inst.CreateVelocitiesAttr(),
            "protoIndices": inst.CreateProtoIndicesAttr(),
            "ids": inst.CreateIdsAttr(),
            "extent": inst.CreateExtentAttr(),
        }
        self._primvars: dict[str, UsdGeom.Primvar] = {}

        if solids is not None:
            pts = UsdGeom.Points.Define(stage, SOLIDS_PATH)
            pts.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(solids))
            pts.CreateWidthsAttr(Vt.FloatArray([2.0 * solid_radius]))
            pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            if len(solids):
                pts.CreateExtentAttr(self._padded_extent(solids, solid_radius))

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _padded_extent(points: np.ndarray, pad: float):
        """float32 extent (Vt.Vec3fArray of 2) of ``points`` padded by ``pad``, rounded outwards so it truly
        contains them."""
        lo = (points.min(axis=0).astype(np.float64) - pad).astype(np.float32)
        hi = (points.max(axis=0).astype(np.float64) + pad).astype(np.float32)
        lo, hi = np.nextafter(lo, np.float32(-np.inf)), np.nextafter(hi, np.float32(np.inf))
        return Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]))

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
    def add_frame(self, frame: int, positions, velocities, ids, **primvars) -> None:
        """Author one frame at time code ``frame``.

        positions [m] and velocities [m/s]: (N, 3); ids: N unique integers (stable per particle); each
        keyword argument: a primvar named in the constructor's ``primvars`` with N values (or (N, 3) floats).
        Bool primvars stay bool, integer ones become int32, floating ones float32. N may change between
        frames. Raises ValueError (and authors nothing) on any inconsistency.
        """
        self._check_open()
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
        arrays: dict[str, np.ndarray] = {}
        for name, value in primvars.items():
            arr = np.asarray(value)
            if arr.shape[:1] != (n,) or arr.ndim > 2 or (arr.ndim == 2 and arr.shape[1] != 3):
                raise ValueError(f"primvar {name!r} must have shape ({n},) or ({n}, 3), got {arr.shape}")
            if arr.dtype.kind not in "biuf":
                raise ValueError(f"primvar {name!r} must be bool, integer or float, got dtype {arr.dtype}")
            arrays[name] = arr
        specs = self._specs
        if specs is None:
            specs = {name: _PrimvarSpec(name, arr) for name, arr in arrays.items()}
        for name, arr in arrays.items():
            width = 1 if arr.ndim == 1 else arr.shape[1]
            if width != specs[name].width:
                raise ValueError(f"primvar {name!r} changed shape: {specs[name].width} -> {width} components")
        vt_primvars = {name: specs[name].convert(arr) for name, arr in arrays.items()}

        # ---- everything validated: author
        if self._specs is None:
            self._specs = specs
            api = UsdGeom.PrimvarsAPI(self._instancer.GetPrim())
            for name, spec in specs.items():
                pv = api.CreatePrimvar(name, spec.type_name, UsdGeom.Tokens.vertex)
                if name in _UNITS:
                    pv.GetAttr().SetCustomDataByKey("units", _UNITS[name])
                self._primvars[name] = pv
        t = Usd.TimeCode(frame)
        a = self._attrs
        a["positions"].Set(Vt.Vec3fArray.FromNumpy(pos), t)
        a["velocities"].Set(Vt.Vec3fArray.FromNumpy(vel), t)
        a["protoIndices"].Set(Vt.IntArray.FromNumpy(np.zeros(n, dtype=np.int32)), t)
        a["ids"].Set(Vt.Int64Array.FromNumpy(id_arr), t)
        if n:
            a["extent"].Set(self._padded_extent(pos, self.particle_radius), t)
        else:
            # UsdGeom's encoding of an empty bound (what GfRange3f() holds): min = +FLT_MAX, max = -FLT_MAX.
            big = float(np.finfo(np.float32).max)
            a["extent"].Set(Vt.Vec3fArray([Gf.Vec3f(big), Gf.Vec3f(-big)]), t)
        for name, vt in vt_primvars.items():
            self._primvars[name].Set(vt, t)
        self._frames.append(frame)
        self._stage.SetStartTimeCode(self._frames[0])
        self._stage.SetEndTimeCode(frame)

    def close(self) -> pathlib.Path:
        """Export the cache atomically onto ``path`` and return it; a second call just returns the path.

        Raises ValueError if no frame was added (nothing is written then). On any failure the temporary
        file is removed and an existing target is left untouched.
        """
        if self._closed:
            return self._path
        if not self._frames:
            raise ValueError(f"no frames were added; not writing {str(self._path)!r}")
        target = self._path
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f"{target.stem}.tmp-{os.getpid()}{self._ext}")
        try:
            if not self._layer.Export(str(tmp)):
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
        self._release()
        return target

    def discard(self) -> None:
        """Drop everything without writing (what an exception inside ``with`` does)."""
        if not self._closed:
            self._release()

    def _release(self) -> None:
        self._closed = True
        self._stage = None
        self._instancer = None
        self._attrs = {}
        self._primvars = {}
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
        return f"UsdCacheWriter({str(self._path)!r}, fps={self.fps}, frames={len(self._frames)}, {state})"
