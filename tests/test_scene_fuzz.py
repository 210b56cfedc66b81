"""Property-based: mutated scenes either parse or raise SceneError (one line), never anything else."""

from __future__ import annotations

import copy
import math
import re
import sys

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dropsph_warp.scene_parser import SceneError, parse_scene_text
from dropsph_warp.spec import SceneSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BASE_3D = {
    "scene": {"name": "droplet_on_plate", "description": "fuzz", "dimension": 3},
    "domain": {"lower": [-0.02, 0.0, -0.02], "upper": [0.02, 0.04, 0.02]},
    "physics": {
        "density": 1000.0,
        "viscosity": 1.0e-3,
        "gravity": [0.0, -9.81, 0.0],
        "surface_tension": 0.072,
        "wetting": "contact_force",
    },
    "numerics": {
        "particle_spacing": 5.0e-4,
        "support_ratio": 3.0,
        "pressure_solver": "cg",
        "pressure_tolerance": 1e-4,
        "pressure_max_iterations": 2000,
        "jacobi_relaxation": 0.8,
        "cfl": 0.25,
        "viscous_number": 0.125,
        "force_number": 0.25,
        "capillary_number": 0.5,
        "dt_max": 1e-3,
        "dt_min": 1e-8,
        "density_relaxation": 0.05,
        "shifting": 2.0,
        "free_surface_threshold": 0.75,
    },
    "output": {"fps": 60.0, "frames": 60, "path": "out/drop.usdc"},
    "fluid": [
        {"name": "drop", "shape": "sphere", "center": [0.0, 0.02, 0.0], "radius": 0.005, "velocity": [0.0, -1.0, 0.0]},
        {"name": "pool", "shape": "box", "lower": [-0.02, 0.0, 0.01], "upper": [-0.01, 0.004, 0.02]},
    ],
    "solid": [
        {"name": "plate", "shape": "plane", "point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0], "contact_angle": 70},
        {"name": "block", "shape": "box", "lower": [0.01, 0.0, -0.01], "upper": [0.015, 0.005, 0.01], "adhesion": 0.1},
    ],
}

BASE_2D = {
    "scene": {"name": "drop_2d", "dimension": 2},
    "domain": {"lower": [0.0, 0.0], "upper": [0.1, 0.05]},
    "physics": {"gravity": [0.0, -9.81]},
    "numerics": {"particle_spacing": 1e-3, "pressure_solver": "jacobi"},
    "output": {"end_time": 0.5, "fps": 30},
    "fluid": [{"shape": "sphere", "center": [0.05, 0.03], "radius": 0.004, "velocity": [0.5, 0.0]}],
    "solid": [{"shape": "plane", "point": [0.0, 0.0], "normal": [0.0, 1.0]}],
}


# ---------------------------------------------------------------------------------------------------------------------
# A tiny TOML writer (enough for what the strategies produce)
# ---------------------------------------------------------------------------------------------------------------------

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(doc: dict) -> str:
    lines = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and not _is_table_array(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items())
        elif _is_table_array(v):
            for entry in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in entry.items())
    return "\n".join(lines) + "\n"


def test_writer_round_trips():
    for base in (BASE_3D, BASE_2D):
        assert tomllib.loads(to_toml(base)) == base
        assert isinstance(parse_scene_text(to_toml(base), "base.toml"), SceneSpec)


# ---------------------------------------------------------------------------------------------------------------------
# Mutations
# ---------------------------------------------------------------------------------------------------------------------


def _paths(node, prefix=()):
    """Every path to a value (tables, arrays and leaves alike)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


scalars = st.one_of(
    st.booleans(),
    st.integers(),
    st.integers(-3, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, -1.0, 1e308, -1e308, 5e-324, 1e-300, 1e300, math.nan, math.inf, -math.inf]),
    st.sampled_from([0, -1, 2**63 - 1, -(2**63), 10**30, 1]),
    st.text(max_size=12),
    st.sampled_from(["", "cg", "jacobi", "box", "sphere", "plane", "none", "contact_force", "a.usd", "nan", "1e-3"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(["a", "name", "shape", "x"]), inner, max_size=3)
    ),
    max_leaves=6,
)
SECTION_KEYS = ["scene", "domain", "physics", "numerics", "output", "fluid", "solid", "extra", "radius"]

mutation = st.one_of(
    st.tuples(st.just("delete"), st.integers(0, 10_000)),
    st.tuples(st.just("set"), st.integers(0, 10_000), values),
    st.tuples(st.just("scale"), st.integers(0, 10_000), st.sampled_from([-1.0, 0.0, 1e-12, 0.5, 2.0, 1e6, 1e300])),
    st.tuples(
        st.just("add"), st.integers(0, 10_000), st.sampled_from(["bogus", "name", "radius", "shape", "1"]), values
    ),
    st.tuples(st.just("top"), st.sampled_from(SECTION_KEYS), values),
)


def _parent(doc, path):
    node = doc
    for p in path[:-1]:
        node = node[p]
    return node


def _mutate(doc: dict, m) -> None:
    kind = m[0]
    if kind == "top":
        doc[m[1]] = m[2]
        return
    paths = _paths(doc)
    if not paths:
        return
    path = paths[m[1] % len(paths)]
    parent, last = _parent(doc, path), path[-1]
    if kind == "delete":
        del parent[last]
    elif kind == "set":
        parent[last] = m[2]
    elif kind == "scale":
        v = parent[last]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            parent[last] = v * m[2]
        elif isinstance(v, list):
            parent[last] = [x * m[2] if isinstance(x, (int, float)) and not isinstance(x, bool) else x for x in v]
    elif kind == "add":
        target = parent[last]
        if isinstance(target, dict):
            target[m[2]] = m[3]
        elif isinstance(target, list):
            target.append(m[3])


def _check(text: str, overrides=None) -> None:
    try:
        spec = parse_scene_text(text, "fuzz.toml", overrides)
    except SceneError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml"), msg
        assert len(msg.splitlines()) == 1, msg
        return
    assert isinstance(spec, SceneSpec)
    assert spec.dimension in (2, 3)
    assert spec.fluids and spec.output.frames >= 1 and spec.numerics.particle_spacing > 0
    for v in (spec.domain.lower, spec.domain.upper, spec.physics.gravity, *(f.center for f in spec.fluids)):
        assert len(v) == 3 and all(isinstance(c, float) and math.isfinite(c) for c in v)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from([BASE_3D, BASE_2D]), mutations=st.lists(mutation, min_size=1, max_size=4))
def test_mutated_scene_parses_or_raises_scene_error(base, mutations):
    doc = copy.deepcopy(base)
    for m in mutations:
        _mutate(doc, m)
    try:
        text = to_toml(doc)
    except TypeError:
        return
    _check(text)


@settings(max_examples=200, deadline=None)
@given(
    base=st.sampled_from([BASE_3D, BASE_2D]),
    overrides=st.lists(
        st.one_of(
            st.text(max_size=30),
            st.builds(
                lambda k, v: f"{k}={v}",
                st.sampled_from(
                    [
                        "numerics.particle_spacing",
                        "fluid.0.radius",
                        "fluid[0].center",
                        "fluid[1].lower",
                        "solid.0.normal",
                        "output.frames",
                        "output.end_time",
                        "scene.dimension",
                        "physics",
                        "fluid.x.radius",
                        "nope.key",
                        "numerics.cfl",
                    ]
                ),
                st.one_of(st.text(max_size=15), values.map(_value)),
            ),
        ),
        max_size=3,
    ),
)
def test_overrides_parse_or_raise_scene_error(base, overrides):
    _check(to_toml(base), overrides)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_garbage_text_raises_scene_error(text):
    _check(text)


# ---------------------------------------------------------------------------------------------------------------------
# Through the CLI: scene files on disk -> `dropsph check` / `dropsph run`: exit 2 with one line, never a traceback
# ---------------------------------------------------------------------------------------------------------------------

BAD_NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, -1e300, 0.0, 1e300])
BAD_VALUES = st.one_of(
    BAD_NUMBERS,
    st.sampled_from(["", "0.001", "nan", "cg ", True, False, [], [1.0], {"a": 1}, 2**63 - 1, -(2**63)]),
)


def _leaf_paths(doc):
    return [p for p in _paths(doc) if not isinstance(_parent(doc, p)[p[-1]], (dict, list))]


def _cli(args, capsys):
    from dropsph_warp import cli

    status = cli.main(args)
    captured = capsys.readouterr()
    return status, captured.err


def _assert_clear_error(status, err, path):
    assert "Traceback" not in err
    assert status == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dropsph: error: "), err
    assert str(path) in lines[0] or path.name in lines[0], err


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    base=st.sampled_from([BASE_3D, BASE_2D]),
    index=st.integers(0, 10_000),
    bad=BAD_VALUES,
    more=st.lists(mutation, max_size=2),
)
def test_scene_files_with_bad_values_exit_2_with_one_line(tmp_path_factory, capsys, base, index, bad, more):
    """NaN/inf/negative/zero/huge numbers and wrong types in any leaf (plus random mutations): `dropsph check`
    either accepts the file or exits 2 with one line naming it; NaN and inf are never accepted."""
    doc = copy.deepcopy(base)
    for m in more:
        _mutate(doc, m)
    leaves = _leaf_paths(doc)
    if leaves:
        path = leaves[index % len(leaves)]
        _parent(doc, path)[path[-1]] = bad
    try:
        text = to_toml(doc)
    except TypeError:
        return
    f = tmp_path_factory.mktemp("bad") / "scene.toml"
    f.write_text(text, encoding="utf-8")
    status, err = _cli(["check", str(f)], capsys)
    if status == 0 and not (isinstance(bad, float) and not math.isfinite(bad) and leaves):
        return  # a valid scene (a mutation may well produce one)
    _assert_clear_error(status, err, f)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda t: t.encode("utf-8"))))
def test_malformed_scene_files_exit_2_with_one_line(tmp_path_factory, capsys, data):
    f = tmp_path_factory.mktemp("junk") / "junk.toml"
    f.write_bytes(data)
    status, err = _cli(["check", str(f)], capsys)
    _assert_clear_error(status, err, f)


HUGE = st.one_of(
    # spacing so fine that the drop alone needs ~1e9 or more particles (or more than 2^31: the parser's limit)
    st.floats(1e-8, 2.5e-6).map(lambda dx: {"numerics.particle_spacing": dx}),
    # a plate under a domain of 10 m .. 10 km: billions of wall particles at dx = 0.25 mm
    st.floats(10.0, 1e4).map(
        lambda w: {"domain.lower": [-w, 0.0, -w], "domain.upper": [w, 0.04, w], "numerics.particle_spacing": 2.5e-4}
    ),
    # a pool of 1 .. 100 m^3
    st.floats(1.0, 100.0).map(
        lambda s: {
            "domain.lower": [-s, 0.0, -s],
            "domain.upper": [s, 1.0, s],
            "fluid.0.shape": "box",
            "fluid.0.lower": [-s, 0.0, -s],
            "fluid.0.upper": [s, 0.5, s],
            "solid": [],
        }
    ),
)


def _set_dotted(doc, key, value):
    parts = key.split(".")
    node = doc
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    node[int(parts[-1]) if isinstance(node, list) else parts[-1]] = value


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=HUGE)
def test_huge_scenes_are_refused_before_allocating(tmp_path_factory, capsys, change):
    """`dropsph run` on a scene far beyond this machine's memory: exit 2 naming the estimate, no allocation."""
    doc = copy.deepcopy(BASE_3D)
    doc["fluid"] = [dict(doc["fluid"][0])]
    doc["solid"] = [dict(doc["solid"][0])]
    doc["physics"]["wetting"] = "none"
    for k, v in change.items():
        if k == "solid":
            doc["solid"] = v
        else:
            _set_dotted(doc, k, v)
    if doc["fluid"][0]["shape"] == "box":
        for k in ("center", "radius", "velocity"):
            doc["fluid"][0].pop(k, None)
    if not doc["solid"]:
        del doc["solid"]
    d = tmp_path_factory.mktemp("huge")
    f = d / "huge.toml"
    f.write_text(to_toml(doc), encoding="utf-8")
    status, err = _cli(["run", str(f), "--device", "cpu", "--quiet", "--out", str(d / "huge.usdc")], capsys)
    _assert_clear_error(status, err, f)
    assert "particles" in err and ("is free" in err or "at most" in err), err
    assert not (d / "huge.usdc").exists()
