"""``wedges.usda``: one prim whose USD variant set switches between the variants' caches.

::

    #usda 1.0  (defaultPrim = "Wedge", upAxis, metersPerUnit = 1, time codes of the first variant)
    def Xform "Wedge" (variants = {string wedge = "<first>"}  prepend variantSets = "wedge")
    {
        variantSet "wedge" = {
            "v000_speed_0p5" (prepend references = @./v000_speed_0p5/scene.usdc@) { }   # each cache's /Sim
            ...
        }
    }

Each variant references its cache's default prim (``/Sim``: the droplet PointInstancer and the solids)
through a path relative to ``wedges.usda``, so the wedge folder can be moved as a whole.  A variant's
customData ``dropsph:wedge`` holds its varied values.  :func:`validate_wedge_stage` composes the stage
once per variant selection and checks it: UsdValidation, the stage metadata, that the composed prim's
layers are that variant's cache and no other, and that the instancer it shows is the cache's own.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from pxr import Sdf, Usd, UsdGeom

from ..io.atomic import atomic_open

__all__ = ["PRIM_PATH", "VARIANT_SET", "WedgeEntry", "validate_wedge_stage", "write_wedge_stage"]

PRIM_PATH = "/Wedge"
VARIANT_SET = "wedge"


@dataclass(frozen=True)
class WedgeEntry:
    """One variant in the stage: USD variant ``name``, its ``cache`` file and varied ``values`` (as written)."""

    name: str
    cache: Path
    values: Mapping[str, str]


def _read_timing(cache: Path) -> tuple[float, float, float]:
    layer = Sdf.Layer.FindOrOpen(str(cache))
    if layer is None:
        raise OSError(f"USD could not open {str(cache)!r}")
    return layer.timeCodesPerSecond, layer.startTimeCode, layer.endTimeCode


def write_wedge_stage(path: str | Path, entries: Sequence[WedgeEntry], default: str | None = None) -> Path:
    """Write ``wedges.usda`` at ``path`` (atomically) with one variant per entry; returns the path.

    Time metadata (timeCodesPerSecond = framesPerSecond, start and end) come from the first entry's cache;
    a variant whose cache runs at another rate is retimed by USD itself (layer offsets follow
    timeCodesPerSecond across references).
    """
    path = Path(path).resolve()
    if not entries:
        raise ValueError("a wedge stage needs at least one finished variant")
    names = [e.name for e in entries]
    for n in names:
        if not Sdf.Path.IsValidIdentifier(n.replace("-", "_")):
            raise ValueError(f"{n!r} is not a valid USD variant name")
    tcps, start, end = _read_timing(Path(entries[0].cache))
    for e in entries[1:]:
        _, s, t = _read_timing(Path(e.cache))
        start, end = min(start, s), max(end, t)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.defaultPrim = PRIM_PATH.strip("/")
    layer.timeCodesPerSecond = tcps
    layer.framesPerSecond = tcps
    layer.startTimeCode = start
    layer.endTimeCode = end
    layer.pseudoRoot.SetInfo("upAxis", UsdGeom.Tokens.y)
    layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)
    layer.documentation = f"dropsph wedge of {len(entries)} variants: select one with the '{VARIANT_SET}' variant set"
    prim = Sdf.CreatePrimInLayer(layer, PRIM_PATH)
    prim.specifier = Sdf.SpecifierDef
    prim.typeName = "Xform"
    vset = Sdf.VariantSetSpec(prim, VARIANT_SET)
    prim.variantSetNameList.prependedItems.append(VARIANT_SET)
    for e in entries:
        rel = Path(os.path.relpath(Path(e.cache).resolve(), path.parent)).as_posix()
        variant = Sdf.VariantSpec(vset, e.name)
        variant.primSpec.referenceList.prependedItems.append(Sdf.Reference(f"./{rel}"))
        variant.primSpec.SetInfo("customData", {"dropsph": {"wedge": {str(k): str(v) for k, v in e.values.items()}}})
    prim.variantSelections[VARIANT_SET] = default or names[0]
    text = layer.ExportToString()
    with atomic_open(path, suffix=".usda") as fh:
        fh.write(text)
    return path


def _layer_files(prim: Usd.Prim) -> set[str]:
    """Real paths of every layer that contributes an opinion to ``prim`` or its descendants."""
    files = set()
    for p in Usd.PrimRange(prim):
        for spec in p.GetPrimStack():
            if spec.layer.realPath:
                files.add(os.path.realpath(spec.layer.realPath))
    return files


def _particles_summary(prim: Usd.Prim) -> list[tuple]:
    """(relative path, time samples, point count at the last sample) of each particle prim below ``prim``
    (``PointInstancer`` positions or ``Points`` points, whichever ``output.geometry`` wrote)."""
    out = []
    base = prim.GetPath()
    for p in Usd.PrimRange(prim):
        if p.IsA(UsdGeom.PointInstancer):
            attr = UsdGeom.PointInstancer(p).GetPositionsAttr()
        elif p.IsA(UsdGeom.Points):
            attr = UsdGeom.Points(p).GetPointsAttr()
        else:
            continue
        times = attr.GetTimeSamples()
        last = attr.Get(times[-1]) if times else attr.Get()
        out.append((str(p.GetPath().MakeRelativePath(base)), tuple(times), len(last) if last is not None else 0))
    return out


def validate_wedge_stage(path: str | Path, expected: Mapping[str, str | Path] | None = None) -> list[str]:
    """Problems with ``wedges.usda`` (empty list: fine).

    For every variant of the ``wedge`` set (and, with ``expected`` {variant: cache path}, exactly those
    variants): select it in the session layer, run UsdValidation and the stage-metadata checks, check that
    the composed prim draws its opinions from that cache (and from no other variant's cache) and that its
    particle prims have the cache's own time samples and point counts.
    """
    from ..io.usd_checks import _stage_metadata, _usd_validation, open_cache_stage

    try:
        stage = open_cache_stage(path)
    except Exception as exc:  # noqa: BLE001 - a checker reports
        return [f"cannot open {str(path)!r}: {exc}"]
    problems = list(_stage_metadata(stage))
    prim = stage.GetPrimAtPath(PRIM_PATH)
    if not prim:
        return problems + [f"{PRIM_PATH}: no such prim"]
    vset = prim.GetVariantSets().GetVariantSet(VARIANT_SET)
    names = vset.GetVariantNames() if vset else []
    if not names:
        return problems + [f"{PRIM_PATH}: no '{VARIANT_SET}' variant set (or it has no variants)"]
    if expected is not None and set(names) != set(expected):
        missing, extra = sorted(set(expected) - set(names)), sorted(set(names) - set(expected))
        problems.append(f"{PRIM_PATH}: variants differ from the finished variants (missing {missing}, extra {extra})")
    root_dir = Path(stage.GetRootLayer().realPath).parent
    caches: dict[str, str] = {}
    for name in names:
        variant = stage.GetRootLayer().GetPrimAtPath(f"{PRIM_PATH}{{{VARIANT_SET}={name}}}")
        refs = list(variant.referenceList.GetAddedOrExplicitItems()) if variant else []
        if len(refs) != 1:
            problems.append(f"variant {name}: expected one reference, found {len(refs)}")
            continue
        caches[name] = os.path.realpath(root_dir / refs[0].assetPath)
    session = stage.GetSessionLayer()
    for name in names:
        with Usd.EditContext(stage, session):
            vset.SetVariantSelection(name)
        where = f"variant {name}"
        problems += [f"{where}: {p}" for p in _usd_validation(stage)]
        cache = caches.get(name)
        if cache is None:
            continue
        if expected is not None and name in expected and os.path.realpath(expected[name]) != cache:
            problems.append(f"{where}: references {cache}, expected {os.path.realpath(expected[name])}")
        if not os.path.isfile(cache):
            problems.append(f"{where}: its cache {cache} does not exist")
            continue
        files = _layer_files(prim)
        if cache not in files:
            problems.append(f"{where}: the composed {PRIM_PATH} has no opinion from {cache}")
        others = sorted(files & (set(caches.values()) - {cache}))
        if others:
            problems.append(f"{where}: the composed {PRIM_PATH} also draws from {others}")
        composed = _particles_summary(prim)
        own_stage = open_cache_stage(cache)
        own = _particles_summary(own_stage.GetDefaultPrim())
        tscale = stage.GetTimeCodesPerSecond() / own_stage.GetTimeCodesPerSecond()
        own = [(p, tuple(t * tscale for t in ts), n) for p, ts, n in own]
        same = len(composed) == len(own) and all(
            a[0] == b[0]
            and a[2] == b[2]
            and len(a[1]) == len(b[1])
            and all(math.isclose(x, y) for x, y in zip(a[1], b[1], strict=True))
            for a, b in zip(composed, own, strict=False)
        )
        if not composed:
            problems.append(f"{where}: the composed {PRIM_PATH} has no particles (PointInstancer or Points)")
        elif not same:
            problems.append(f"{where}: the composed particle prims {composed} differ from the cache's own {own}")
        data = prim.GetCustomDataByKey("dropsph:wedge")
        if not isinstance(data, dict):
            problems.append(f"{where}: customData dropsph:wedge (the varied values) is missing")
    with Usd.EditContext(stage, session):
        vset.ClearVariantSelection()
    return problems
