"""Read and validate TOML scene files into :class:`dropsph_warp.spec.SceneSpec`.

Everything the user can get wrong in a scene file is reported as a :class:`SceneError` whose message is
one line of the form ``"<file>: <key> = <value as written>: <what is wrong and what is allowed>"``.
Keys are dotted (``numerics.particle_spacing``); entries of ``[[fluid]]`` / ``[[solid]]`` are named
``fluid[0].radius``, ``solid[1].normal``.  The first problem found is reported.

Overrides (the CLI's ``--set``) are ``"section.key=value"`` strings (``fluid.0.radius=0.004`` or
``fluid[0].radius=0.004`` for array entries), or a dict of the same.  String values are parsed as TOML
values and fall back to a plain string when that fails.  They are applied to the raw document before
validation; errors in or caused by them name the source as ``"<file> (--set)"``.  Overriding one of
``output.frames`` / ``output.end_time`` drops the other one if it came from the file.

This module must not import Warp (``dropsph check`` has to start fast).
"""

from __future__ import annotations

import difflib
import math
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import InputError
from .spec import (
    MESH_SUFFIXES,
    OUTPUT_GEOMETRIES,
    OUTPUT_LAYOUTS,
    OUTPUT_PRIMVARS,
    DomainSpec,
    FluidBodySpec,
    NumericsSpec,
    OutputSpec,
    PhysicsSpec,
    SceneSpec,
    SolidSpec,
    Vec3,
)

__all__ = [
    "MAX_FLUID_PARTICLES",
    "MAX_FRAMES",
    "SceneError",
    "body_volume",
    "estimate_fluid_particles",
    "parse_scene",
    "parse_scene_text",
]

#: Upper bound on the estimated number of fluid particles (Warp indexes launches with int32).
MAX_FLUID_PARTICLES = 2**31 - 1
#: Upper bound on ``output.frames`` (also when computed from ``end_time``).
MAX_FRAMES = 10_000_000

_AXES = "xyz"


class SceneError(InputError):
    """A problem in a scene file or its overrides. ``str(err)`` is one line naming file, key and value.

    ``source`` is the source name as shown (``"a.toml"`` or ``"a.toml (--set)"``), ``key`` the dotted
    key (``None`` for file-level problems such as TOML syntax errors).
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None) -> None:
        super().__init__(message)
        self.source = source
        self.key = key


# --------------------------------------------------------------------------------------------------------------------
# Value formatting (for messages)
# --------------------------------------------------------------------------------------------------------------------


def _fmt_str(s: str) -> str:
    out = []
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif not ch.isprintable():
            out.append(f"\\u{ord(ch):04x}" if ord(ch) <= 0xFFFF else f"\\U{ord(ch):08x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _fmt_raw(v: Any, depth: int = 0) -> str:
    if depth > 4:
        return "..."
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        if v.bit_length() > 128:
            return ("-" if v < 0 else "") + f"<{v.bit_length()}-bit integer>"
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _fmt_str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_raw(x, depth + 1) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_fmt_raw(x, depth + 1)}" for k, x in v.items()) + "}"
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return _fmt_str(repr(v))


def _fmt(v: Any, limit: int = 100) -> str:
    """TOML-like rendering of a value, on one line, shortened to ``limit`` characters."""
    s = _fmt_raw(v)
    s = " ".join(s.splitlines())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _written(s: str, limit: int = 100) -> str:
    """An override value as the user typed it, on one line and shortened."""
    s = " ".join(s.splitlines()) or '""'
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, (list, tuple)):
        return "an array"
    if isinstance(v, Mapping):
        return "a table"
    return f"a {type(v).__name__}"


def _g(x: float) -> str:
    return f"{x:.6g}"


def _vec_str(v: Iterable[float], dim: int) -> str:
    return "[" + ", ".join(_g(c) for c in list(v)[:dim]) + "]"


# --------------------------------------------------------------------------------------------------------------------
# Field schema
# --------------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Num:
    """A finite number (or integer) with an optional range. ``what`` completes "must be ..."."""

    what: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    integer: bool = False


@dataclass(frozen=True)
class _Str:
    what: str
    choices: tuple[str, ...] = ()
    suffixes: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Vec:
    what: str
    nonzero: bool = False


@dataclass(frozen=True)
class _Bool:
    what: str


@dataclass(frozen=True)
class _StrList:
    """A list of distinct strings, each one of ``choices``."""

    what: str
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Field:
    kind: _Num | _Str | _Vec | _Bool | _StrList
    required: bool = False


_SCENE = {
    "name": _Field(_Str("a non-empty string"), required=True),
    "description": _Field(_Str("a string")),
    "dimension": _Field(_Num("2 or 3", integer=True), required=True),
}
_DOMAIN = {
    "lower": _Field(_Vec("the lower corner of the domain box [m]"), required=True),
    "upper": _Field(_Vec("the upper corner of the domain box [m]"), required=True),
}
_PHYSICS = {
    "density": _Field(_Num("a positive number of kg/m^3", gt=0.0)),
    "viscosity": _Field(_Num("a number >= 0 of Pa s", ge=0.0)),
    "gravity": _Field(_Vec("the gravitational acceleration [m/s^2]")),
    "surface_tension": _Field(_Num("a number >= 0 of N/m", ge=0.0)),
    "wetting": _Field(_Str("one of", choices=("none", "contact_force", "contact_angle"))),
    "surface_tension_model": _Field(_Str("one of", choices=("akinci2013", "laplace_pressure"))),
}
_UNIT = "a number in (0, 1]"
_NUMERICS = {
    "particle_spacing": _Field(_Num("a positive number of metres", gt=0.0), required=True),
    "support_ratio": _Field(_Num("a number in [1.5, 5] (kernel support radius h / particle_spacing)", ge=1.5, le=5.0)),
    "pressure_solver": _Field(_Str("one of", choices=("cg", "jacobi"))),
    "pressure_tolerance": _Field(_Num("a number in (0, 0.1] (relative residual)", gt=0.0, le=0.1)),
    "pressure_max_iterations": _Field(_Num("a whole number >= 1", ge=1, integer=True)),
    "jacobi_relaxation": _Field(_Num(_UNIT, gt=0.0, le=1.0)),
    "cfl": _Field(_Num(_UNIT, gt=0.0, le=1.0)),
    "viscous_number": _Field(_Num(_UNIT, gt=0.0, le=1.0)),
    "force_number": _Field(_Num(_UNIT, gt=0.0, le=1.0)),
    "capillary_number": _Field(_Num(_UNIT, gt=0.0, le=1.0)),
    "dt_max": _Field(_Num("a positive number of seconds", gt=0.0)),
    "dt_min": _Field(_Num("a positive number of seconds", gt=0.0)),
    "density_relaxation": _Field(_Num("a number in [0, 1]", ge=0.0, le=1.0)),
    "shifting": _Field(_Num("a number in [0, 20] (0 disables particle shifting)", ge=0.0, le=20.0)),
    "free_surface_threshold": _Field(_Num("a number in (0, 1) (exclusive)", gt=0.0, lt=1.0)),
    "free_surface_scan_radius": _Field(
        _Num("a number in [0.5, 2] (the umbrella scan's radius / particle_spacing)", ge=0.5, le=2.0)
    ),
    "shifting_repulsion": _Field(
        _Num("a number in [0, 2] (Xu et al. 2009's close-pair shift coefficient C; 0 switches it off)", ge=0.0, le=2.0)
    ),
    "shifting_surface_band": _Field(
        _Num("a number in [0, 5] (distance to a free-surface particle / particle_spacing)", ge=0.0, le=5.0)
    ),
    "shifting_surface_normal": _Field(_Str("one of", choices=("own", "surface"))),
    "wall_image_lift": _Field(
        _Num("a number in [0, 0.5] (the wall-image mirror plane's height above the wall / spacing)", ge=0.0, le=0.5)
    ),
    "curvature_weight": _Field(_Num("a number in [0, 10] (weight of Akinci's curvature term)", ge=0.0, le=10.0)),
    "curvature_estimator": _Field(_Str("one of", choices=("wide_normal", "surface_layer"))),
    "thin_sheet_faces": _Field(_Bool("a boolean (zero Laplace pressure on the faces of sheets 1-2 particles thick)")),
    "free_surface_condition": _Field(_Str("one of", choices=("dirichlet", "ghost_fill"))),
    "wall_velocity": _Field(_Str("one of", choices=("rest", "morris"))),
    "zero_virial_cohesion": _Field(_Bool("a boolean (Akinci cohesion with the repulsive core that zeroes its virial)")),
    "step_retries": _Field(_Num("a whole number in [0, 20] (0: no step guard)", ge=0, le=20, integer=True)),
    "frame_graph": _Field(_Bool("a boolean (advance each frame as one device graph)")),
    "initial_overlap": _Field(_Str("one of", choices=("error", "remove"))),
    "reorder_particles": _Field(_Bool("a boolean (sort the fluid particles into cell order after every frame)")),
    "scheme": _Field(_Str("one of", choices=("isph", "wcsph"))),
    "sound_speed_factor": _Field(_Num("a number in [1, 100] (WCSPH sound speed / reference velocity)", ge=1, le=100)),
    "delta_sph": _Field(_Num("a number in [0, 1] (WCSPH delta-SPH diffusion; 0 disables it)", ge=0.0, le=1.0)),
    "artificial_viscosity": _Field(_Num("a number in [0, 1] (WCSPH artificial viscosity alpha)", ge=0.0, le=1.0)),
}
_OUTPUT = {
    "fps": _Field(_Num("a positive number of frames per second", gt=0.0)),
    "frames": _Field(_Num(f"a whole number in [1, {MAX_FRAMES}]", ge=1, le=MAX_FRAMES, integer=True)),
    "end_time": _Field(_Num("a positive number of seconds", gt=0.0)),
    "path": _Field(_Str("a file name ending in .usd, .usda or .usdc", suffixes=(".usd", ".usda", ".usdc"))),
    "layout": _Field(_Str("one of", choices=OUTPUT_LAYOUTS)),
    "geometry": _Field(_Str("one of", choices=OUTPUT_GEOMETRIES)),
    "primvars": _Field(_StrList("a list of distinct primvar names", choices=OUTPUT_PRIMVARS)),
    "mesh": _Field(_Bool("a boolean (write the liquid surface mesh /Sim/Surface; 3D scenes only)")),
    "mesh_cell": _Field(_Num("a number in [0.2, 2] (grid spacing / particle_spacing)", ge=0.2, le=2.0)),
    "mesh_radius": _Field(_Num("a number in [1, 4] (splat kernel support / particle_spacing)", ge=1.0, le=4.0)),
    "mesh_smoothing": _Field(_Num("a whole number in [0, 10] (grid smoothing passes)", ge=0, le=10, integer=True)),
    "mesh_iso": _Field(_Num("a number in (0, 1) (iso level of the liquid fraction)", gt=0.0, lt=1.0)),
}
_NAME = _Field(_Str("a non-empty string"))
_FLUID_COMMON = {
    "name": _NAME,
    "shape": _Field(_Str("one of", choices=("sphere", "box")), required=True),
    "velocity": _Field(_Vec("the initial velocity [m/s]")),
}
_FLUID_SHAPES = {
    "sphere": {
        "center": _Field(_Vec("the centre of the sphere [m]"), required=True),
        "radius": _Field(_Num("a positive number of metres", gt=0.0), required=True),
    },
    "box": {
        "lower": _Field(_Vec("the lower corner of the box [m]"), required=True),
        "upper": _Field(_Vec("the upper corner of the box [m]"), required=True),
    },
}
_SOLID_COMMON = {
    "name": _NAME,
    "shape": _Field(_Str("one of", choices=("plane", "box", "mesh")), required=True),
    "contact_angle": _Field(_Num("a number of degrees in (0, 180) (exclusive)", gt=0.0, lt=180.0)),
    "adhesion": _Field(_Num("a number >= 0", ge=0.0)),
}
_SOLID_SHAPES = {
    "plane": {
        "point": _Field(_Vec("a point on the plane [m]"), required=True),
        "normal": _Field(_Vec("the outward plane normal, any length but zero", nonzero=True), required=True),
    },
    "box": {
        "lower": _Field(_Vec("the lower corner of the box [m]"), required=True),
        "upper": _Field(_Vec("the upper corner of the box [m]"), required=True),
    },
    "mesh": {
        "file": _Field(
            _Str("a mesh file name ending in " + ", ".join(MESH_SUFFIXES), suffixes=MESH_SUFFIXES), required=True
        ),
        "prim": _Field(_Str('the absolute path of a USD Mesh prim, e.g. "/World/Leaf"')),
        "translate": _Field(_Vec("the translation of the mesh [m]")),
        "rotate": _Field(_Vec("rotations of the mesh about x, then y, then z [deg]")),
        "scale": _Field(_Num("a positive number (uniform scale of the mesh file's coordinates to metres)", gt=0.0)),
        "thickness": _Field(
            _Num("a positive number of metres (depth of an open mesh's solid behind its faces)", gt=0.0)
        ),
        "crease_angle": _Field(
            _Num(
                "a number of degrees in [0, 180] (normals are smoothed across gentler edges; 0 = flat)",
                ge=0.0,
                le=180.0,
            )
        ),
    },
}


def _union(common: dict, shapes: dict) -> dict:
    out = dict(common)
    for fields in shapes.values():
        out.update(fields)
    return out


_TABLES: dict[str, dict[str, _Field]] = {
    "scene": _SCENE,
    "domain": _DOMAIN,
    "physics": _PHYSICS,
    "numerics": _NUMERICS,
    "output": _OUTPUT,
}
_ARRAYS: dict[str, dict[str, _Field]] = {
    "fluid": _union(_FLUID_COMMON, _FLUID_SHAPES),
    "solid": _union(_SOLID_COMMON, _SOLID_SHAPES),
}
_SECTION_ORDER = ("scene", "domain", "physics", "numerics", "output", "fluid", "solid")
_SECTIONS_TEXT = "[scene], [domain], [physics], [numerics], [output], [[fluid]], [[solid]]"


def _did_you_mean(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


def _section_hint(word: str, header: bool = False) -> str:
    """Suggest a section for an unknown top-level name (a typo, or a key that lost its section header)."""
    hint = _did_you_mean(word, _SECTION_ORDER)
    if hint:
        return hint
    owners = [s for s in _SECTION_ORDER if word in (_TABLES.get(s) or _ARRAYS[s])]
    if not owners:
        return ""
    if header:
        return f" ({word} belongs in [{owners[0]}]; is a section header missing above it?)"
    return f" (did you mean {owners[0]}.{word}?)"


# --------------------------------------------------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Override:
    key: str  # as written
    value: Any
    written: str  # the value as written
    origin: str  # "--set", "--out", ...


def _parse_override_value(text: str) -> Any:
    try:
        doc = tomllib.loads("v = " + text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError):
        return text
    if set(doc) != {"v"}:
        return text
    return doc["v"]


def _normalise_overrides(overrides: Any, source_name: str) -> list[_Override]:
    """Accept ``["a.b=v", ...]``, ``{"a.b": v}`` or ``[("a.b", value[, origin]), ...]``.

    String values are parsed as TOML (falling back to the plain string); other values (including those in
    tuples) are used as they are.
    """
    if overrides is None:
        return []
    out: list[_Override] = []
    if isinstance(overrides, Mapping):
        items: Iterable[Any] = [(k, v, "--set", True) for k, v in overrides.items()]
    elif isinstance(overrides, str):
        items = [overrides]
    else:
        items = overrides
    for item in items:
        if isinstance(item, str):
            key, sep, text = item.partition("=")
            if not sep or not key.strip():
                raise SceneError(
                    f"{source_name} (--set): {_fmt_str(item)}: an override must look like section.key=value, "
                    "e.g. numerics.particle_spacing=0.0005 or fluid.0.radius=0.004",
                    source=f"{source_name} (--set)",
                )
            text = text.strip()
            out.append(_Override(key.strip(), _parse_override_value(text), text, "--set"))
        elif isinstance(item, tuple) and len(item) in (2, 3, 4):
            key, value = str(item[0]).strip(), item[1]
            origin = str(item[2]) if len(item) >= 3 else "--set"
            parse = len(item) == 4 and bool(item[3])
            if parse and isinstance(value, str):
                out.append(_Override(key, _parse_override_value(value.strip()), value.strip(), origin))
            else:
                out.append(_Override(key, value, value if isinstance(value, str) else _fmt(value), origin))
        else:
            raise SceneError(
                f"{source_name} (--set): {_fmt(item)}: an override must be a 'section.key=value' string",
                source=f"{source_name} (--set)",
            )
    return out


_INDEX_RE = re.compile(r"\[\s*(-?\d+)\s*\]")


# --------------------------------------------------------------------------------------------------------------------
# The parser
# --------------------------------------------------------------------------------------------------------------------

_MISSING = object()


def _key_str(path: tuple) -> str:
    s = ""
    for p in path:
        if isinstance(p, int):
            s += f"[{p}]"
        else:
            s += ("." if s else "") + p
    return s


class _Parser:
    def __init__(self, raw: dict, source_name: str) -> None:
        self.raw = raw
        self.src = source_name
        self.overridden: dict[str, _Override] = {}
        self.dim = 3
        self.scale = 1.0
        self.eps = 1e-9
        self.meshes: dict = {}  # solid index -> MeshGeometry of mesh solids

    # ---- errors ------------------------------------------------------------------------------------------------
    def _lookup(self, path: tuple) -> Any:
        node: Any = self.raw
        for p in path:
            if isinstance(p, int):
                if not isinstance(node, list) or not 0 <= p < len(node):
                    return _MISSING
                node = node[p]
            else:
                if not isinstance(node, Mapping) or p not in node:
                    return _MISSING
                node = node[p]
        return node

    def fail(self, path: tuple, reason: str, *, show_value: bool = True, related: Iterable[str] = ()) -> NoReturn:
        """Raise the one-line SceneError for ``path``.

        ``related``: other dotted keys involved in a cross-check; if ``path`` itself was not overridden but one
        of them was, the message says so (and names the override as the source).
        """
        key = _key_str(path)
        ov = self.overridden.get(key)
        src = f"{self.src} ({ov.origin})" if ov is not None else self.src
        if ov is None:
            for rel in related:
                rov = self.overridden.get(rel)
                if rov is not None:
                    src = f"{self.src} ({rov.origin})"
                    reason += f" [{rel} = {_written(rov.written)} comes from {rov.origin}]"
                    break
        if show_value:
            if ov is not None:
                written = _written(ov.written)
            else:
                value = self._lookup(path)
                written = None if value is _MISSING else _fmt(value)
            if written is not None:
                raise SceneError(f"{src}: {key} = {written}: {reason}", source=src, key=key)
        raise SceneError(f"{src}: {key}: {reason}", source=src, key=key)

    def keys(self, *prefixes: str) -> list[str]:
        """Overridden dotted keys at or below any of ``prefixes`` (for ``fail(related=...)``)."""
        return [k for k in self.overridden if any(k == p or k.startswith((p + ".", p + "[")) for p in prefixes)]

    # ---- overrides ---------------------------------------------------------------------------------------------
    def apply_overrides(self, overrides: list[_Override]) -> None:
        for ov in overrides:
            self._apply_override(ov)

    def _override_fail(self, ov: _Override, reason: str) -> NoReturn:
        src = f"{self.src} ({ov.origin})"
        raise SceneError(f"{src}: {ov.key} = {_written(ov.written)}: {reason}", source=src, key=ov.key)

    def _apply_override(self, ov: _Override) -> None:
        parts = [p.strip() for p in _INDEX_RE.sub(r".\1", ov.key).split(".")]
        section = parts[0]
        if section not in _TABLES and section not in _ARRAYS:
            self._override_fail(ov, f"unknown section {section!r}{_section_hint(section)}; allowed: {_SECTIONS_TEXT}")
        if section in _TABLES:
            allowed = _TABLES[section]
            if len(parts) != 2 or not parts[1]:
                self._override_fail(ov, f"expected {section}.<key> with one of: {', '.join(allowed)}")
            name = parts[1]
            if name not in allowed:
                self._override_fail(
                    ov,
                    f"unknown key {name!r} in [{section}]{_did_you_mean(name, allowed)}; allowed: {', '.join(allowed)}",
                )
            table = self.raw.setdefault(section, {})
            if not isinstance(table, dict):
                self.fail((section,), f"must be a table [{section}], not {_type_name(table)}")
            path: tuple = (section, name)
        else:
            allowed = _ARRAYS[section]
            if len(parts) != 3 or not re.fullmatch(r"-?\d+", parts[1]) or not parts[2]:
                self._override_fail(
                    ov, f"expected {section}.<index>.<key> (or {section}[<index>].<key>), e.g. {section}.0.name"
                )
            index, name = int(parts[1]), parts[2]
            if name not in allowed:
                self._override_fail(
                    ov,
                    f"unknown key {name!r} in [[{section}]]{_did_you_mean(name, allowed)}; "
                    f"allowed: {', '.join(allowed)}",
                )
            entries = self.raw.get(section, [])
            if not isinstance(entries, list):
                self.fail((section,), f"must be an array of tables written [[{section}]], not {_type_name(entries)}")
            if not 0 <= index < len(entries):
                self._override_fail(
                    ov,
                    f"there is no {section}[{index}]: the scene has {len(entries)} [[{section}]] "
                    f"entr{'y' if len(entries) == 1 else 'ies'}",
                )
            table = entries[index]
            if not isinstance(table, dict):
                self.fail((section, index), f"must be a table, not {_type_name(table)}")
            path = (section, index, name)
        if section == "output" and name in ("frames", "end_time"):
            other = "end_time" if name == "frames" else "frames"
            if other in table and f"output.{other}" not in self.overridden:
                del table[other]  # an explicit override of the duration replaces the file's choice
        table[name] = ov.value
        self.overridden[_key_str(path)] = ov

    # ---- field validators --------------------------------------------------------------------------------------
    def check_keys(self, table: Mapping, path: tuple, allowed: Mapping, label: str) -> None:
        for k in table:
            if k not in allowed:
                self.fail(
                    (*path, k),
                    f"unknown key in {label}{_did_you_mean(k, allowed)}; allowed keys: {', '.join(allowed)}",
                )

    def value(self, table: Mapping, path: tuple, name: str, field: _Field) -> Any:
        p = (*path, name)
        if name not in table:
            if field.required:
                self.fail(p, f"missing required key; it must be {self._describe(field.kind)}", show_value=False)
            return _MISSING
        v = table[name]
        kind = field.kind
        if isinstance(kind, _Num):
            return self.number(p, v, kind)
        if isinstance(kind, _Str):
            return self.string(p, v, kind)
        if isinstance(kind, _Bool):
            if not isinstance(v, bool):
                self.fail(p, f"must be {kind.what} (true or false), not {_type_name(v)}")
            return v
        if isinstance(kind, _StrList):
            return self.string_list(p, v, kind)
        return self.vector(p, v, kind)

    def string_list(self, p: tuple, v: Any, kind: _StrList) -> tuple[str, ...]:
        allowed = ", ".join(_fmt_str(c) for c in kind.choices)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            self.fail(p, f"must be {kind.what} (any of {allowed}), not {_type_name(v)}")
        for x in v:
            if x not in kind.choices:
                self.fail(p, f"{_fmt_str(x)} is not allowed{_did_you_mean(x, kind.choices)}; allowed: {allowed}")
        if len(set(v)) != len(v):
            self.fail(p, f"must be {kind.what}; {_fmt_str(next(x for x in v if v.count(x) > 1))} is repeated")
        return tuple(v)

    def _describe(self, kind: _Num | _Str | _Vec) -> str:
        if isinstance(kind, _Str) and kind.choices:
            return "one of " + ", ".join(_fmt_str(c) for c in kind.choices)
        if isinstance(kind, _Vec):
            comps = ", ".join(_AXES[: self.dim])
            return f"a list of {self.dim} numbers [{comps}] ({kind.what})"
        return kind.what

    def number(self, p: tuple, v: Any, kind: _Num) -> float | int:
        must = f"must be {kind.what}"
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            hint = " (remove the quotes)" if isinstance(v, str) and _looks_numeric(v) else ""
            self.fail(p, f"{must}, not {_type_name(v)}{hint}")
        if kind.integer:
            if not isinstance(v, int):
                self.fail(p, f"{must}; a whole number without a decimal point is required")
            x: float | int = v
        else:
            try:
                x = float(v)
            except OverflowError:
                self.fail(p, f"{must}; this integer is too large")
        if isinstance(x, float) and not math.isfinite(x):
            self.fail(p, f"{must}; NaN and infinity are not allowed")
        if (
            (kind.gt is not None and not x > kind.gt)
            or (kind.ge is not None and not x >= kind.ge)
            or (kind.lt is not None and not x < kind.lt)
            or (kind.le is not None and not x <= kind.le)
        ):
            self.fail(p, must)
        return x

    def string(self, p: tuple, v: Any, kind: _Str) -> str:
        if not isinstance(v, str):
            self.fail(p, f"must be {self._describe(kind)}, not {_type_name(v)}")
        if kind.choices and v not in kind.choices:
            hint = _did_you_mean(v, kind.choices) if v.lower() not in kind.choices else " (names are lower case)"
            self.fail(p, f"must be {self._describe(kind)}{hint}")
        if kind.suffixes and (not v.lower().endswith(kind.suffixes) or not Path(v).stem):
            self.fail(p, f"must be {kind.what}")
        if kind.what.startswith("a non-empty") and not v.strip():
            self.fail(p, f"must be {kind.what}")
        return v

    def vector(self, p: tuple, v: Any, kind: _Vec) -> Vec3:
        dim = self.dim
        must = f"must be {self._describe(kind)} for a {dim}D scene"
        if not isinstance(v, list):
            self.fail(p, f"{must}, not {_type_name(v)}")
        if len(v) != dim:
            self.fail(p, f"{must}; got {len(v)} component{'s' if len(v) != 1 else ''}")
        comps: list[float] = []
        for i, c in enumerate(v):
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                self.fail(p, f"{must}; component {_AXES[i]} is {_type_name(c)}")
            try:
                x = float(c)
            except OverflowError:
                self.fail(p, f"{must}; component {_AXES[i]} is too large")
            if not math.isfinite(x):
                self.fail(p, f"{must}; component {_AXES[i]} is not finite (NaN and infinity are not allowed)")
            comps.append(x)
        if kind.nonzero:
            norm = math.hypot(*comps)
            if norm == 0.0:
                self.fail(p, f"{must}; the zero vector has no direction")
            comps = [c / norm for c in comps]
        while len(comps) < 3:
            comps.append(0.0)
        return (comps[0], comps[1], comps[2])

    def fields(self, table: Mapping, path: tuple, schema: Mapping[str, _Field]) -> dict[str, Any]:
        out = {}
        for name, field in schema.items():
            v = self.value(table, path, name, field)
            if v is not _MISSING:
                out[name] = v
        return out

    # ---- sections ----------------------------------------------------------------------------------------------
    def table(self, name: str, required: bool, needs: str = "") -> dict:
        if name not in self.raw:
            if required:
                self.fail((name,), f"missing required section [{name}]{needs}", show_value=False)
            return {}
        t = self.raw[name]
        if not isinstance(t, dict):
            self.fail((name,), f"must be a table written [{name}], not {_type_name(t)}")
        self.check_keys(t, (name,), _TABLES[name], f"[{name}]")
        return t

    def array(self, name: str) -> list[dict]:
        if name not in self.raw:
            return []
        a = self.raw[name]
        if isinstance(a, dict):
            self.fail((name,), f"must be an array of tables written [[{name}]] (double brackets), not [{name}]")
        if not isinstance(a, list):
            self.fail((name,), f"must be an array of tables written [[{name}]], not {_type_name(a)}")
        for i, entry in enumerate(a):
            if not isinstance(entry, dict):
                self.fail((name, i), f"must be a table written [[{name}]], not {_type_name(entry)}")
            self.check_keys(entry, (name, i), _ARRAYS[name], f"[[{name}]]")
        return a

    def shaped(self, section: str, i: int, entry: dict, common: dict, shapes: dict) -> dict[str, Any]:
        path = (section, i)
        shape = self.value(entry, path, "shape", common["shape"])
        used = {**common, **shapes[shape]}
        for k in entry:
            if k not in used:
                self.fail(
                    (*path, k),
                    f"is not used by shape {_fmt_str(shape)}, which takes: {', '.join(shapes[shape])}",
                    related=self.keys(f"{section}[{i}].shape"),
                )
        return self.fields(entry, path, used)

    # ---- the whole scene ---------------------------------------------------------------------------------------
    def parse(self, source: Path | None) -> SceneSpec:
        raw = self.raw
        for k in raw:
            if k not in _TABLES and k not in _ARRAYS:
                self.fail((k,), f"unknown section{_section_hint(k, header=True)}; allowed sections: {_SECTIONS_TEXT}")

        scene_t = self.table("scene", True, " (needs name and dimension)")
        dim = self.value(scene_t, ("scene",), "dimension", _SCENE["dimension"])
        if dim not in (2, 3):
            self.fail(("scene", "dimension"), "must be 2 or 3")
        self.dim = dim
        scene = self.fields(scene_t, ("scene",), _SCENE)

        domain_t = self.table("domain", True, " (needs lower and upper)")
        domain = DomainSpec(**self.fields(domain_t, ("domain",), _DOMAIN))
        lo, hi = domain.lower, domain.upper
        for a in range(dim):
            if not lo[a] < hi[a]:
                self.fail(
                    ("domain", "lower"),
                    f"must be below domain.upper = {_vec_str(hi, dim)} in every axis "
                    f"({_AXES[a]}: {_g(lo[a])} >= {_g(hi[a])})",
                    related=self.keys("domain"),
                )
            if not math.isfinite(hi[a] - lo[a]):
                self.fail(("domain", "upper"), f"the domain is too large ({_AXES[a]} extent overflows)")
        self.scale = max(hi[a] - lo[a] for a in range(dim))
        self.eps = 1e-9 * self.scale

        physics = PhysicsSpec(**self.fields(self.table("physics", False), ("physics",), _PHYSICS))

        numerics_t = self.table("numerics", True, " (needs at least particle_spacing)")
        numerics = NumericsSpec(**self.fields(numerics_t, ("numerics",), _NUMERICS))
        if not numerics.dt_min < numerics.dt_max:
            if "dt_min" in numerics_t:
                self.fail(
                    ("numerics", "dt_min"),
                    f"must be smaller than numerics.dt_max = {_g(numerics.dt_max)} s",
                    related=self.keys("numerics.dt_max"),
                )
            self.fail(("numerics", "dt_max"), f"must be larger than numerics.dt_min = {_g(numerics.dt_min)} s")

        output_t = self.table("output", False)
        out = self.fields(output_t, ("output",), _OUTPUT)
        if "frames" in out and "end_time" in out:
            self.fail(
                ("output", "end_time"),
                f"cannot be given together with output.frames = {out['frames']}; give either frames or end_time",
                related=self.keys("output.frames"),
            )
        if "end_time" in out:
            fps = out.get("fps", OutputSpec.fps)
            x = out.pop("end_time") * fps
            frames = max(1, math.ceil(x - 1e-9 * x)) if math.isfinite(x) else MAX_FRAMES + 1
            if frames > MAX_FRAMES:
                self.fail(
                    ("output", "end_time"),
                    f"end_time * fps gives more than {MAX_FRAMES} frames",
                    related=self.keys("output.fps"),
                )
            out["frames"] = frames
        if out.get("mesh") and self.dim != 3:
            self.fail(("output", "mesh"), "needs a 3D scene (scene.dimension = 3): the surface mesh is 3D")
        output = OutputSpec(**out)

        fluids_raw = self.array("fluid")
        if not fluids_raw:
            if "fluid" in raw:
                self.fail(("fluid",), "needs at least one [[fluid]] body")
            self.fail(
                ("fluid",),
                "missing required [[fluid]] section: a scene needs at least one fluid body",
                show_value=False,
            )
        fluids = []
        for i, entry in enumerate(fluids_raw):
            vals = self.shaped("fluid", i, entry, _FLUID_COMMON, _FLUID_SHAPES)
            vals.setdefault("name", f"fluid{i}")
            fluids.append(FluidBodySpec(**vals))

        solids = []
        for i, entry in enumerate(self.array("solid")):
            vals = self.shaped("solid", i, entry, _SOLID_COMMON, _SOLID_SHAPES)
            vals.setdefault("name", f"solid{i}")
            if "file" in vals:  # relative to the scene file (to the working directory without one)
                vals["file"] = str(Path(vals["file"]) if source is None else source.parent / vals["file"])
            solids.append(SolidSpec(**vals))

        self._check_names("fluid", fluids)
        self._check_names("solid", solids)
        self._check_solids(domain, solids)
        self._check_fluids(domain, numerics, fluids, solids)
        self._check_akinci_weight(physics, numerics)
        self._check_wetting_model(physics)

        spec = SceneSpec(
            name=scene["name"],
            dimension=dim,
            domain=domain,
            physics=physics,
            numerics=numerics,
            output=output,
            fluids=tuple(fluids),
            solids=tuple(solids),
            description=scene.get("description", ""),
            source=source,
        )
        count = estimate_fluid_particles(spec)
        if not count <= MAX_FLUID_PARTICLES:
            self.fail(
                ("numerics", "particle_spacing"),
                f"gives about {count:.3g} fluid particles; at most {MAX_FLUID_PARTICLES} are supported",
                related=self.keys("fluid"),
            )
        return spec

    # ---- cross checks ------------------------------------------------------------------------------------------
    def _check_wetting_model(self, physics: PhysicsSpec) -> None:
        if physics.wetting == "contact_angle" and physics.surface_tension_model != "laplace_pressure":
            self.fail(
                ("physics", "wetting"),
                'needs physics.surface_tension_model = "laplace_pressure": the wall images act on the curvature '
                "that becomes the free-surface pressure",
                related=self.keys("physics.surface_tension_model"),
            )

    def _check_akinci_weight(self, physics: PhysicsSpec, numerics: NumericsSpec) -> None:
        """Akinci's K exists only while cohesion outweighs the curvature term on the lattice (K = 1 / sigma per
        gamma > 0); the admissible weight depends on h / dx, the dimension and the zero-virial core."""
        if physics.surface_tension <= 0.0 or physics.surface_tension_model != "akinci2013":
            return
        from .surface_tension_scale import max_curvature_weight

        dx, zv = numerics.particle_spacing, numerics.zero_virial_cohesion
        w_max = max_curvature_weight(dx, numerics.support_ratio * dx, self.dim, physics.density, zv)
        if not numerics.curvature_weight < w_max:
            self.fail(
                ("numerics", "curvature_weight"),
                f"is {_g(numerics.curvature_weight)}; it must be below {w_max:.3g} with the Akinci model at "
                f"support_ratio {_g(numerics.support_ratio)} in {self.dim}D (zero_virial_cohesion = "
                f"{str(zv).lower()}): above it the curvature term outweighs cohesion and no K makes sigma the "
                "physical surface tension",
                related=self.keys("physics.surface_tension_model", "numerics.support_ratio"),
            )

    def _check_names(self, section: str, bodies: list) -> None:
        seen: dict[str, int] = {}
        for i, b in enumerate(bodies):
            if b.name in seen:
                self.fail(
                    (section, i, "name"),
                    f"duplicate name: {section}[{seen[b.name]}] is also called {_fmt_str(b.name)}; "
                    f"{section} names must be unique",
                    show_value="name" in self.raw[section][i],
                )
            seen[b.name] = i

    def _inside(self, p: Vec3, domain: DomainSpec) -> int | None:
        for a in range(self.dim):
            if p[a] < domain.lower[a] - self.eps or p[a] > domain.upper[a] + self.eps:
                return a
        return None

    def _domain_str(self, domain: DomainSpec) -> str:
        return f"{_vec_str(domain.lower, self.dim)} .. {_vec_str(domain.upper, self.dim)}"

    def _check_mesh(self, domain: DomainSpec, i: int, s: SolidSpec) -> None:
        from .mesh_solids import MeshError, mesh_geometry  # numpy: only for scenes with mesh solids

        if self.dim != 3:
            self.fail(("solid", i, "shape"), "mesh solids need a 3D scene (scene.dimension = 3)")
        try:
            geo = mesh_geometry(s)
        except MeshError as exc:
            key = "prim" if "prim" in self.raw["solid"][i] and exc.key == "prim" else "file"
            self.fail(
                ("solid", i, key),
                f"{exc} (read from {s.file}); a mesh solid needs a triangle mesh in an OBJ, PLY or USD file, "
                "its path relative to the scene file",
            )
        if geo.closed and "thickness" in self.raw["solid"][i]:
            self.fail(
                ("solid", i, "thickness"),
                "is only for open meshes (sheets); this mesh is closed, so its solid is its inside",
            )
        lo, hi = geo.vertices.min(axis=0), geo.vertices.max(axis=0)
        for a in range(3):
            if hi[a] < domain.lower[a] - self.eps or lo[a] > domain.upper[a] + self.eps:
                self.fail(
                    ("solid", i, "file"),
                    f"the mesh (after translate, rotate, scale) spans {_AXES[a]} = {_g(lo[a])} .. {_g(hi[a])}, "
                    f"outside the domain {self._domain_str(domain)}; a mesh solid must reach into [domain]",
                    related=self.keys(f"solid[{i}]", "domain"),
                )
        self.meshes[i] = geo

    def _check_solids(self, domain: DomainSpec, solids: list[SolidSpec]) -> None:
        for i, s in enumerate(solids):
            if s.shape == "mesh":
                self._check_mesh(domain, i, s)
            elif s.shape == "plane":
                a = self._inside(s.point, domain)
                if a is not None:
                    self.fail(
                        ("solid", i, "point"),
                        f"lies outside the domain {self._domain_str(domain)} ({_AXES[a]} = {_g(s.point[a])}); "
                        "a plane's point must be inside [domain]",
                        related=self.keys("domain"),
                    )
            else:
                for a in range(self.dim):
                    if not s.lower[a] < s.upper[a]:
                        self.fail(
                            ("solid", i, "lower"),
                            f"must be below solid[{i}].upper = {_vec_str(s.upper, self.dim)} in every axis "
                            f"({_AXES[a]}: {_g(s.lower[a])} >= {_g(s.upper[a])})",
                            related=self.keys(f"solid[{i}]"),
                        )

    def _describe_body(self, section: str, i: int, b: FluidBodySpec | SolidSpec) -> str:
        d = self.dim
        if b.shape == "sphere":
            geo = f"sphere with centre {_vec_str(b.center, d)} and radius {_g(b.radius)}"
        elif b.shape == "plane":
            geo = f"plane through {_vec_str(b.point, d)} with normal {_vec_str(b.normal, d)}"
        elif b.shape == "mesh":
            geo = f"mesh {Path(b.file).name}"
        else:
            geo = f"box {_vec_str(b.lower, d)} .. {_vec_str(b.upper, d)}"
        return f"{section}[{i}] {_fmt_str(b.name)} ({geo})"

    def _check_fluids(
        self, domain: DomainSpec, numerics: NumericsSpec, fluids: list[FluidBodySpec], solids: list[SolidSpec]
    ) -> None:
        d, dx, eps = self.dim, numerics.particle_spacing, self.eps
        for i, f in enumerate(fluids):
            lo, hi, key = _fluid_bounds(f, d)
            # Big enough for the lattice?
            if f.shape == "sphere":
                if f.radius < 2.0 * dx:
                    self.fail(
                        ("fluid", i, "radius"),
                        f"too small for numerics.particle_spacing = {_g(dx)}: a sphere needs radius >= "
                        f"2 * particle_spacing = {_g(2 * dx)} (use particle_spacing <= {_g(f.radius / 2)} "
                        "or a larger radius)",
                        related=self.keys("numerics.particle_spacing"),
                    )
            else:
                for a in range(d):
                    if not f.lower[a] < f.upper[a]:
                        self.fail(
                            ("fluid", i, "lower"),
                            f"must be below fluid[{i}].upper = {_vec_str(f.upper, d)} in every axis "
                            f"({_AXES[a]}: {_g(f.lower[a])} >= {_g(f.upper[a])})",
                            related=self.keys(f"fluid[{i}]"),
                        )
                for a in range(d):
                    edge = f.upper[a] - f.lower[a]
                    if edge < 2.0 * dx:
                        self.fail(
                            ("fluid", i, "upper"),
                            f"box edge {_AXES[a]} = {_g(edge)} is too small for numerics.particle_spacing = "
                            f"{_g(dx)}: box edges must be >= 2 * particle_spacing = {_g(2 * dx)}",
                            related=self.keys(f"fluid[{i}]", "numerics.particle_spacing"),
                        )
            # Clear of the solids? (checked before the domain: a body poking through a floor plane is
            # better reported as overlapping the plane)
            # (numerics.initial_overlap = "remove" allows overlaps: the model drops the overlapping particles)
            overlap_ok = numerics.initial_overlap == "remove"
            for j, s in enumerate(solids):
                gap = _fluid_solid_gap(f, s, d, self.meshes.get(j))
                if gap < -eps and not overlap_ok:
                    self.fail(
                        ("fluid", i, key),
                        f"{self._describe_body('fluid', i, f)} overlaps {self._describe_body('solid', j, s)} "
                        f"by {_g(-gap)} m; fluid must start outside solids (touching is allowed; "
                        'numerics.initial_overlap = "remove" drops the overlapping particles instead)',
                        related=self.keys(f"fluid[{i}]", f"solid[{j}]"),
                    )
            # Inside the domain?
            for a in range(d):
                if lo[a] < domain.lower[a] - eps or hi[a] > domain.upper[a] + eps:
                    what = "reaches" if f.shape == "sphere" else "spans"
                    self.fail(
                        ("fluid", i, key),
                        f"{self._describe_body('fluid', i, f)} {what} {_AXES[a]} = {_g(lo[a])} .. {_g(hi[a])}, "
                        f"outside the domain {self._domain_str(domain)}; fluid bodies must lie entirely inside "
                        "[domain]",
                        related=self.keys(f"fluid[{i}]", "domain"),
                    )
            # Clear of the earlier fluids?
            for j in range(i):
                gap = _fluid_fluid_gap(fluids[j], f, d)
                if gap < -eps and not overlap_ok:
                    self.fail(
                        ("fluid", i, key),
                        f"{self._describe_body('fluid', i, f)} overlaps {self._describe_body('fluid', j, fluids[j])} "
                        f"by {_g(-gap)} m; fluid bodies must not overlap (touching is allowed; "
                        'numerics.initial_overlap = "remove" drops the overlapping particles instead)',
                        related=self.keys(f"fluid[{i}]", f"fluid[{j}]"),
                    )


def _looks_numeric(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------------------------------------------
# Geometry helpers (plain floats; ``d`` is the number of used axes)
# --------------------------------------------------------------------------------------------------------------------


def _fluid_bounds(f: FluidBodySpec, d: int) -> tuple[list[float], list[float], str]:
    if f.shape == "sphere":
        return [f.center[a] - f.radius for a in range(d)], [f.center[a] + f.radius for a in range(d)], "center"
    return [f.lower[a] for a in range(d)], [f.upper[a] for a in range(d)], "lower"


def _sphere_box_gap(c: Vec3, r: float, lo: Vec3, hi: Vec3, d: int) -> float:
    """Clearance between a sphere and a box; negative (minus the penetration depth) when they overlap."""
    if all(lo[a] < c[a] < hi[a] for a in range(d)):  # centre inside: depth to the nearest face plus r
        return -r - min(min(c[a] - lo[a], hi[a] - c[a]) for a in range(d))
    return math.hypot(*(c[a] - min(max(c[a], lo[a]), hi[a]) for a in range(d))) - r


def _box_box_gap(lo1: Vec3, hi1: Vec3, lo2: Vec3, hi2: Vec3, d: int) -> float:
    """Negative (minus the smallest penetration) when the interiors intersect, else >= 0."""
    pen = min(min(hi1[a], hi2[a]) - max(lo1[a], lo2[a]) for a in range(d))
    return -pen


def _corners(lo: Vec3, hi: Vec3, d: int) -> list[tuple[float, ...]]:
    out: list[tuple[float, ...]] = [()]
    for a in range(d):
        out = [(*c, x) for c in out for x in (lo[a], hi[a])]
    return out


def _fluid_solid_gap(f: FluidBodySpec, s: SolidSpec, d: int, mesh=None) -> float:
    """Clearance between a fluid body and a solid [m]; negative means they overlap. A box body's overlap
    with a mesh is checked particle by particle when the model is built (``mesh_solids``)."""
    if s.shape == "mesh":
        from .mesh_solids import sphere_mesh_gap

        return sphere_mesh_gap(f.center, f.radius, mesh) if f.shape == "sphere" else 0.0
    if s.shape == "plane":
        n, p = s.normal, s.point
        if f.shape == "sphere":
            return sum((f.center[a] - p[a]) * n[a] for a in range(d)) - f.radius
        return min(sum((c[a] - p[a]) * n[a] for a in range(d)) for c in _corners(f.lower, f.upper, d))
    if f.shape == "sphere":
        return _sphere_box_gap(f.center, f.radius, s.lower, s.upper, d)
    return _box_box_gap(f.lower, f.upper, s.lower, s.upper, d)


def _fluid_fluid_gap(f: FluidBodySpec, g: FluidBodySpec, d: int) -> float:
    if f.shape == "sphere" and g.shape == "sphere":
        return math.hypot(*(f.center[a] - g.center[a] for a in range(d))) - f.radius - g.radius
    if f.shape == "box" and g.shape == "box":
        return _box_box_gap(f.lower, f.upper, g.lower, g.upper, d)
    sph, box = (f, g) if f.shape == "sphere" else (g, f)
    return _sphere_box_gap(sph.center, sph.radius, box.lower, box.upper, d)


# --------------------------------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------------------------------


def body_volume(body: FluidBodySpec, dimension: int) -> float:
    """Volume [m^3] (area [m^2] in 2D) of a fluid body."""
    if body.shape == "sphere":
        r = body.radius
        return math.pi * r * r if dimension == 2 else 4.0 / 3.0 * math.pi * r * r * r
    v = 1.0
    for a in range(dimension):
        v *= body.upper[a] - body.lower[a]
    return v


def estimate_fluid_particles(spec: SceneSpec) -> float:
    """Estimated number of fluid particles: total body volume / dx^dimension (a float; may be inf)."""
    dx = spec.numerics.particle_spacing
    total = 0.0
    for body in spec.fluids:
        if body.shape == "sphere":
            q = body.radius / dx
            total += math.pi * q * q if spec.dimension == 2 else 4.0 / 3.0 * math.pi * q * q * q
        else:
            v = 1.0
            for a in range(spec.dimension):
                v *= (body.upper[a] - body.lower[a]) / dx
            total += v
    return total


def _load_toml(text: str, source_name: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)\s*$", msg)
        if m:
            line_no, col = int(m.group(1)), int(m.group(2))
            lines = text.splitlines()
            shown = lines[line_no - 1].strip() if 0 < line_no <= len(lines) else ""
            reason = msg[: m.start()]
            where = f"line {line_no}, column {col}"
            tail = f": {_fmt(shown, 80)}" if shown else ""
            raise SceneError(f"{source_name}: {where}: invalid TOML: {reason}{tail}", source=source_name) from None
        msg = msg.replace("(at end of document)", "(at the end of the file)")
        raise SceneError(f"{source_name}: invalid TOML: {msg}", source=source_name) from None
    except RecursionError:
        raise SceneError(f"{source_name}: invalid TOML: nested too deeply", source=source_name) from None


def parse_scene_text(
    text: str,
    source_name: str = "<scene>",
    overrides: Mapping[str, Any] | Iterable[Any] | None = None,
    *,
    source: Path | None = None,
) -> SceneSpec:
    """Parse and validate scene TOML ``text``; ``source_name`` is used in messages, ``source`` stored in the spec.

    ``overrides``: ``["section.key=value", ...]`` or ``{"section.key": value}`` (string values are parsed as
    TOML values, falling back to the plain string), or ``[(key, value), ...]`` / ``[(key, value, origin), ...]``
    whose values are used verbatim (``origin`` such as ``"--out"`` is shown in messages; default ``"--set"``).
    Raises :class:`SceneError` for every problem.
    """
    if not isinstance(text, str):
        raise SceneError(f"{source_name}: scene text must be a string, not {_type_name(text)}", source=source_name)
    ovs = _normalise_overrides(overrides, source_name)
    raw = _load_toml(text, source_name)
    parser = _Parser(raw, source_name)
    parser.apply_overrides(ovs)
    return parser.parse(source)


def parse_scene(path: str | Path, overrides: Mapping[str, Any] | Iterable[Any] | None = None) -> SceneSpec:
    """Read and validate a scene file. The returned spec has ``source=Path(path)``.

    A missing or unreadable file, bad TOML and every invalid value raise :class:`SceneError`.
    """
    p = Path(path)
    name = str(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise SceneError(f"{name}: scene file not found", source=name) from None
    except IsADirectoryError:
        raise SceneError(f"{name}: is a directory, not a scene file", source=name) from None
    except OSError as exc:
        raise SceneError(f"{name}: cannot read scene file: {exc.strerror or exc}", source=name) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"{name}: not a UTF-8 text file (bad byte at offset {exc.start}); TOML scene files must be UTF-8",
            source=name,
        ) from None
    return parse_scene_text(text, name, overrides, source=p)
