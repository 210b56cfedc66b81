"""Malformed scenes give one clean error line (exit 2, no traceback) from both ``check`` and ``run``."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

VALID = textwrap.dedent(
    """\
    [scene]
    name = "droplet_on_plate"
    dimension = 3

    [domain]
    lower = [-0.02, 0.0, -0.02]
    upper = [0.02, 0.04, 0.02]

    [physics]
    density = 1000.0
    gravity = [0.0, -9.81, 0.0]

    [numerics]
    particle_spacing = 5.0e-4
    pressure_solver = "cg"
    dt_max = 1e-3

    [output]
    fps = 60.0
    frames = 60
    path = "out/drop.usdc"

    [[fluid]]
    name = "drop"
    shape = "sphere"
    center = [0.0, 0.02, 0.0]
    radius = 0.005
    velocity = [0.0, -1.0, 0.0]

    [[solid]]
    name = "plate"
    shape = "plane"
    point = [0.0, 0.0, 0.0]
    normal = [0.0, 1.0, 0.0]
    """
)

BOX_SOLID = (
    '\n[[solid]]\nname = "block"\nshape = "box"\nlower = [-0.004, 0.012, -0.004]\nupper = [0.004, 0.016, 0.004]\n'
)
# the same box, clear of the drop, but with the plane's name
PLATE_TWICE = BOX_SOLID.replace("block", "plate").replace("0.012", "0.030").replace("0.016", "0.032")
SECOND_DROP = '\n[[fluid]]\nshape = "sphere"\ncenter = [0.0, 0.028, 0.0]\nradius = 0.004\n'

# (id, (old, new) replacement in VALID or None for "no file", extra CLI args, substrings the error must contain)
CASES = [
    (
        "toml_syntax",
        ("radius = 0.005", "radius = = 0.005"),
        [],
        ["line 27, column", "invalid TOML", "radius = = 0.005"],
    ),
    ("unknown_key", ("dt_max = 1e-3", "dt_maximum = 1e-3"), [], ["numerics.dt_maximum = 0.001", "dt_max"]),
    ("unknown_section", ("[output]", "[solver]\nkind = 1\n\n[output]"), [], ["solver = {kind = 1}", "[numerics]"]),
    ("missing_required", ("particle_spacing = 5.0e-4\n", ""), [], ["numerics.particle_spacing", "missing required"]),
    ("string_for_number", ("radius = 0.005", 'radius = "big"'), [], ['fluid[0].radius = "big"', "positive number"]),
    ("nan", ("density = 1000.0", "density = nan"), [], ["physics.density = nan", "NaN"]),
    (
        "negative_spacing",
        ("particle_spacing = 5.0e-4", "particle_spacing = -0.001"),
        [],
        ["numerics.particle_spacing = -0.001", "must be a positive number of metres"],
    ),
    ("dimension_4", ("dimension = 3", "dimension = 4"), [], ["scene.dimension = 4", "2 or 3"]),
    (
        "vector_length",
        ("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, -9.81]"),
        [],
        ["physics.gravity = [0.0, -9.81]"],
    ),
    (
        "fluid_outside_domain",
        ("center = [0.0, 0.02, 0.0]", "center = [0.0, 0.038, 0.0]"),
        [],
        ["fluid[0].center = [0.0, 0.038, 0.0]", "outside the domain"],
    ),
    (
        "fluid_overlaps_plane",
        ("center = [0.0, 0.02, 0.0]", "center = [0.0, 0.003, 0.0]"),
        [],
        ["fluid[0].center = [0.0, 0.003, 0.0]", 'overlaps solid[0] "plate"'],
    ),
    (
        "fluid_overlaps_box",
        ("normal = [0.0, 1.0, 0.0]\n", "normal = [0.0, 1.0, 0.0]\n" + BOX_SOLID),
        [],
        ["fluid[0].center = [0.0, 0.02, 0.0]", 'overlaps solid[1] "block"'],
    ),
    (
        "fluid_overlaps_fluid",
        ("normal = [0.0, 1.0, 0.0]\n", "normal = [0.0, 1.0, 0.0]\n" + SECOND_DROP),
        [],
        ["fluid[1].center = [0.0, 0.028, 0.0]", "overlaps fluid[0]"],
    ),
    (
        "spacing_larger_than_drop",
        ("particle_spacing = 5.0e-4", "particle_spacing = 0.004"),
        [],
        ["fluid[0].radius = 0.005", "particle_spacing = 0.004"],
    ),
    (
        "frames_and_end_time",
        ("frames = 60", "frames = 60\nend_time = 1.5"),
        [],
        ["output.end_time = 1.5", "output.frames = 60"],
    ),
    (
        "unknown_solver",
        ('pressure_solver = "cg"', 'pressure_solver = "multigrid"'),
        [],
        ['numerics.pressure_solver = "multigrid"', '"cg", "jacobi"'],
    ),
    ("dt_min_ge_dt_max", ("dt_max = 1e-3", "dt_max = 1e-3\ndt_min = 0.01"), [], ["numerics.dt_min = 0.01", "dt_max"]),
    ("duplicate_solid", ("normal = [0.0, 1.0, 0.0]\n", "normal = [0.0, 1.0, 0.0]\n" + PLATE_TWICE), [], ["unique"]),
    (
        "plane_outside",
        ("point = [0.0, 0.0, 0.0]", "point = [0.0, -0.1, 0.0]"),
        [],
        ["solid[0].point = [0.0, -0.1, 0.0]"],
    ),
    ("domain_inverted", ("upper = [0.02, 0.04, 0.02]", "upper = [0.02, 0.04, -0.03]"), [], ["domain.lower", "z:"]),
    ("single_bracket_fluid", ("[[fluid]]", "[fluid]"), [], ["fluid = {", "[[fluid]]"]),
    ("bool_for_number", ("fps = 60.0", "fps = true"), [], ["output.fps = true", "boolean"]),
    ("bad_set_key", None, ["--set", "numerics.spacing=0.001"], ["(--set)", "numerics.spacing = 0.001", "unknown key"]),
    ("bad_set_value", None, ["--set", "fluid.0.radius=huge"], ["(--set)", "fluid[0].radius = huge"]),
    ("missing_file", "missing", [], ["does_not_exist.toml", "not found"]),
]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _scene_file(tmp_path: Path, edit) -> str:
    if edit == "missing":
        return "does_not_exist.toml"
    text = VALID
    if edit is not None:
        old, new = edit
        assert old in text, old
        text = text.replace(old, new, 1)
    (tmp_path / "bad.toml").write_text(text, encoding="utf-8")
    return "bad.toml"


@pytest.mark.parametrize("command", ["check", "run"])
@pytest.mark.parametrize(("case", "edit", "args", "expected"), CASES, ids=[c[0] for c in CASES])
def test_malformed_scene(tmp_path, command, case, edit, args, expected):
    name = _scene_file(tmp_path, edit)
    res = subprocess.run(
        [sys.executable, "-m", "dropsph_warp", command, name, *args],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("dropsph: error: "), line
    assert "Traceback" not in res.stderr
    assert line.startswith(f"dropsph: error: {name}"), line  # names the file first
    for part in expected:
        assert part in line, (part, line)
    if command == "run":
        assert res.stdout == "", res.stdout  # failed before any simulation started
    assert not (tmp_path / "out").exists()


def test_valid_scene_checks(tmp_path):
    name = _scene_file(tmp_path, None)
    res = subprocess.run(
        [sys.executable, "-m", "dropsph_warp", "check", name, "--set", "fluid[0].radius=0.004"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    assert "droplet_on_plate" in res.stdout and "3D" in res.stdout
    assert "about 2,145 particles" in res.stdout  # 4/3 pi (0.004 / 0.0005)^3
    assert "cg" in res.stdout and "plate" in res.stdout


def test_usage_errors_exit_2(tmp_path):
    for argv in (["check"], ["frobnicate"], ["run", "x.toml", "--frames", "0"], ["run", "--device", "tpu"]):
        res = subprocess.run(
            [sys.executable, "-m", "dropsph_warp", *argv],
            cwd=tmp_path,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert res.returncode == 2, (argv, res.stderr)
        assert "Traceback" not in res.stderr
        assert "usage: dropsph" in res.stderr
