"""Scene files parse into the right SceneSpec values; overrides; geometric validation."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dropsph_warp.errors import InputError
from dropsph_warp.scene_parser import SceneError, estimate_fluid_particles, parse_scene, parse_scene_text
from dropsph_warp.spec import (
    DomainSpec,
    FluidBodySpec,
    NumericsSpec,
    OutputSpec,
    PhysicsSpec,
    SceneSpec,
    SolidSpec,
)

REPO = Path(__file__).resolve().parents[1]

SCENE_3D = textwrap.dedent(
    """\
    [scene]
    name = "droplet_on_plate"
    description = "A water drop falls onto a plate"
    dimension = 3

    [domain]
    lower = [-0.02, 0.0, -0.02]
    upper = [0.02, 0.04, 0.02]

    [physics]
    density = 998
    viscosity = 1.0e-3
    gravity = [0.0, -9.81, 0.0]
    surface_tension = 0.072
    wetting = "contact_force"

    [numerics]
    particle_spacing = 5.0e-4
    support_ratio = 2.5
    pressure_solver = "jacobi"
    pressure_tolerance = 1e-5
    pressure_max_iterations = 500
    jacobi_relaxation = 0.6
    cfl = 0.2
    viscous_number = 0.1
    force_number = 0.2
    capillary_number = 0.4
    dt_max = 2e-4
    dt_min = 1e-9
    density_relaxation = 0.1
    shifting = 1.5
    free_surface_threshold = 0.7

    [output]
    fps = 120
    frames = 48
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
    normal = [0.0, 2.0, 0.0]
    contact_angle = 60
    adhesion = 0.5

    [[solid]]
    shape = "box"
    lower = [0.01, 0.0, -0.01]
    upper = [0.015, 0.005, 0.01]
    """
)

SCENE_2D = textwrap.dedent(
    """\
    [scene]
    name = "dam_2d"
    dimension = 2

    [domain]
    lower = [0, 0]
    upper = [0.1, 0.05]

    [physics]
    gravity = [0.0, -9.81]

    [numerics]
    particle_spacing = 1e-3

    [output]
    end_time = 0.1
    fps = 30

    [[fluid]]
    shape = "box"
    lower = [0.0, 0.0]
    upper = [0.02, 0.01]

    [[fluid]]
    shape = "sphere"
    center = [0.05, 0.03]
    radius = 0.004
    velocity = [0.5, 0.0]

    [[solid]]
    name = "wall"
    shape = "plane"
    point = [0.08, 0.0]
    normal = [-3.0, 4.0]
    """
)


def _write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_3d_scene_values(tmp_path):
    path = _write(tmp_path, SCENE_3D)
    spec = parse_scene(path)
    assert isinstance(spec, SceneSpec)
    assert spec.source == Path(path)
    assert spec.name == "droplet_on_plate"
    assert spec.description == "A water drop falls onto a plate"
    assert spec.dimension == 3
    assert spec.domain == DomainSpec(lower=(-0.02, 0.0, -0.02), upper=(0.02, 0.04, 0.02))
    assert spec.physics == PhysicsSpec(
        density=998.0, viscosity=1e-3, gravity=(0.0, -9.81, 0.0), surface_tension=0.072, wetting="contact_force"
    )
    assert isinstance(spec.physics.density, float)
    assert spec.numerics == NumericsSpec(
        particle_spacing=5e-4,
        support_ratio=2.5,
        pressure_solver="jacobi",
        pressure_tolerance=1e-5,
        pressure_max_iterations=500,
        jacobi_relaxation=0.6,
        cfl=0.2,
        viscous_number=0.1,
        force_number=0.2,
        capillary_number=0.4,
        dt_max=2e-4,
        dt_min=1e-9,
        density_relaxation=0.1,
        shifting=1.5,
        free_surface_threshold=0.7,
    )
    assert isinstance(spec.numerics.pressure_max_iterations, int)
    assert spec.output == OutputSpec(fps=120.0, frames=48, path="out/drop.usdc")
    assert spec.fluids == (
        FluidBodySpec(shape="sphere", center=(0.0, 0.02, 0.0), radius=0.005, velocity=(0.0, -1.0, 0.0), name="drop"),
    )
    assert spec.solids == (
        SolidSpec(
            shape="plane",
            name="plate",
            point=(0.0, 0.0, 0.0),
            normal=(0.0, 1.0, 0.0),
            contact_angle=60.0,
            adhesion=0.5,
        ),
        SolidSpec(shape="box", name="solid1", lower=(0.01, 0.0, -0.01), upper=(0.015, 0.005, 0.01)),
    )
    for v in (spec.domain.lower, spec.physics.gravity, spec.fluids[0].center, spec.solids[0].normal):
        assert isinstance(v, tuple) and len(v) == 3 and all(type(c) is float for c in v)
    assert spec.support_radius == pytest.approx(2.5 * 5e-4)
    assert estimate_fluid_particles(spec) == pytest.approx(4.0 / 3.0 * math.pi * 10**3)
    assert SceneSpec.from_toml(path) == spec


def test_2d_scene_values_and_end_time(tmp_path):
    spec = parse_scene(_write(tmp_path, SCENE_2D))
    assert spec.dimension == 2
    assert spec.domain == DomainSpec(lower=(0.0, 0.0, 0.0), upper=(0.1, 0.05, 0.0))
    assert spec.physics.gravity == (0.0, -9.81, 0.0)
    assert spec.physics == PhysicsSpec()  # everything else is a default
    assert spec.numerics == NumericsSpec(particle_spacing=1e-3)
    # end_time 0.1 s at 30 fps is 3 frames (0.1 * 30 = 3.0000000000000004 must not round up to 4)
    assert spec.output == OutputSpec(fps=30.0, frames=3, path=OutputSpec.path)
    box, sphere = spec.fluids
    assert box == FluidBodySpec(shape="box", lower=(0.0, 0.0, 0.0), upper=(0.02, 0.01, 0.0), name="fluid0")
    assert sphere.center == (0.05, 0.03, 0.0) and sphere.radius == 0.004 and sphere.velocity == (0.5, 0.0, 0.0)
    assert sphere.name == "fluid1"
    (wall,) = spec.solids
    assert wall.normal == pytest.approx((-0.6, 0.8, 0.0)) and wall.normal[2] == 0.0
    assert wall.contact_angle == 90.0 and wall.adhesion == 0.0
    assert estimate_fluid_particles(spec) == pytest.approx(20 * 10 + math.pi * 16)


@pytest.mark.parametrize(
    ("end_time", "fps", "frames"),
    [(1.0, 60.0, 60), (0.1, 30.0, 3), (0.101, 30.0, 4), (1e-6, 60.0, 1), (2.5, 24.0, 60), (0.7, 10, 7)],
)
def test_end_time_to_frames(end_time, fps, frames):
    text = SCENE_2D.replace("end_time = 0.1", f"end_time = {end_time!r}").replace("fps = 30", f"fps = {fps!r}")
    assert parse_scene_text(text, "x.toml").output.frames == frames


def test_overrides_list_and_dict(tmp_path):
    path = _write(tmp_path, SCENE_3D)
    spec = parse_scene(
        path,
        [
            "numerics.particle_spacing=4e-4",
            "fluid.0.radius=0.004",
            "fluid[0].velocity=[0, -2.5, 0]",
            "solid[0].name=floor",  # not valid TOML: kept as the plain string
            'scene.name="renamed"',
            "physics.wetting = none",
            "output.path=out/other.usda",
            "numerics.pressure_solver=cg",
        ],
    )
    assert spec.numerics.particle_spacing == 4e-4
    assert spec.fluids[0].radius == 0.004
    assert spec.fluids[0].velocity == (0.0, -2.5, 0.0)
    assert spec.solids[0].name == "floor"
    assert spec.name == "renamed"
    assert spec.physics.wetting == "none"
    assert spec.output.path == "out/other.usda"
    assert spec.numerics.pressure_solver == "cg"
    assert spec.source == path

    spec2 = parse_scene(path, {"numerics.cfl": "0.1", "output.frames": 5, "physics.surface_tension": 0})
    assert spec2.numerics.cfl == 0.1 and spec2.output.frames == 5 and spec2.physics.surface_tension == 0.0
    # a section the file does not have is created
    spec3 = parse_scene_text(SCENE_2D, "x.toml", ["physics.density=1200", "solid.0.adhesion=0.3"])
    assert spec3.physics.density == 1200.0 and spec3.solids[0].adhesion == 0.3
    # overriding the duration replaces the file's other choice instead of contradicting it
    assert parse_scene_text(SCENE_2D, "x.toml", ["output.frames=7"]).output.frames == 7
    assert parse_scene_text(SCENE_3D, "x.toml", ["output.end_time=0.5"]).output.frames == 60
    # verbatim tuple overrides (what the CLI uses for --out / --frames)
    spec4 = parse_scene(path, [("output.path", "true.usd", "--out"), ("output.frames", 9, "--frames")])
    assert spec4.output.path == "true.usd" and spec4.output.frames == 9


def test_override_errors_name_the_override(tmp_path):
    path = _write(tmp_path, SCENE_3D)
    cases = {
        "numerics.spacing=1e-3": "numerics.spacing = 1e-3",
        "fluid[0].radus=0.004": "fluid[0].radus = 0.004",
        "fluid.5.radius=0.004": "fluid.5.radius = 0.004",
        "solver.type=cg": "solver.type = cg",
        "numerics.cfl=fast": "numerics.cfl = fast",
        "fluid.0.radius=0.0001": "fluid[0].radius = 0.0001",
        "physics.gravity=[0, 1]": "physics.gravity = [0, 1]",
        "nonsense": "nonsense",
    }
    for override, shown in cases.items():
        with pytest.raises(SceneError) as info:
            parse_scene(path, [override])
        msg = str(info.value)
        assert msg.startswith(f"{path} (--set): "), msg
        assert shown in msg, msg
        assert "\n" not in msg
    with pytest.raises(SceneError, match=r"\(--out\): output\.path = a\.txt: must be"):
        parse_scene(path, [("output.path", "a.txt", "--out")])
    # both durations given by --set is still a contradiction
    with pytest.raises(SceneError, match="output.end_time"):
        parse_scene(path, ["output.frames=3", "output.end_time=1.0"])
    # a cross-check failing because of an override says so
    with pytest.raises(SceneError, match=r"\(--set\): fluid\[0\]\.center = .*comes from --set"):
        parse_scene(path, ["fluid.0.radius=0.03"])


def test_scene_error_is_input_error():
    assert issubclass(SceneError, InputError) and issubclass(InputError, ValueError)
    with pytest.raises(InputError):
        parse_scene_text("[scene", "x.toml")


def test_touching_is_allowed():
    # sphere resting on the plane, touching the domain walls, and a box solid touching it from the side
    text = SCENE_3D.replace("center = [0.0, 0.02, 0.0]", "center = [0.005, 0.005, 0.0]")
    spec = parse_scene_text(text, "x.toml")
    assert spec.fluids[0].center == (0.005, 0.005, 0.0)
    text = SCENE_3D.replace("center = [0.0, 0.02, 0.0]", "center = [0.015, 0.035, 0.015]")
    assert parse_scene_text(text, "x.toml").fluids[0].center == (0.015, 0.035, 0.015)
    # 2D: two bodies touching each other
    text = SCENE_2D.replace("center = [0.05, 0.03]", "center = [0.024, 0.004]")
    assert parse_scene_text(text, "x.toml").fluids[1].center == (0.024, 0.004, 0.0)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("center = [0.0, 0.02, 0.0]", "center = [0.0, 0.0049, 0.0]", "overlaps solid[0]"),
        ("center = [0.0, 0.02, 0.0]", "center = [0.0, -0.001, 0.0]", "overlaps solid[0]"),
        ("center = [0.0, 0.02, 0.0]", "center = [0.018, 0.02, 0.0]", "x = 0.013 .. 0.023, outside the domain"),
        ("center = [0.0, 0.02, 0.0]", "center = [0.0125, 0.0075, 0.0]", "overlaps solid[1]"),
        ("lower = [0.01, 0.0, -0.01]", "lower = [0.02, 0.0, -0.01]", "solid[1].lower"),
        ("point = [0.0, 0.0, 0.0]", "point = [0.0, -0.5, 0.0]", "solid[0].point = [0.0, -0.5, 0.0]"),
        ("lower = [-0.02, 0.0, -0.02]", "lower = [-0.02, 0.04, -0.02]", "domain.lower"),
        ("dt_min = 1e-9", "dt_min = 2e-4", "numerics.dt_min = 0.0002: must be smaller"),
        ('name = "plate"', 'name = "solid1"', "solid[1].name: duplicate name"),
        ("radius = 0.005", "radius = 0.0009", "fluid[0].radius = 0.0009: too small"),
        (
            "radius = 0.005",
            "radius = 0.005\nlower = [0, 0, 0]",
            'fluid[0].lower = [0, 0, 0]: is not used by shape "sphere"',
        ),
        ('shape = "sphere"', 'shape = "cylinder"', 'fluid[0].shape = "cylinder": must be one of "sphere", "box"'),
        ("frames = 48", "frames = 48.0", "output.frames = 48.0: must be a whole number"),
        (
            "density = 998",
            "density = true",
            "physics.density = true: must be a positive number of kg/m^3, not a boolean",
        ),
        ("dimension = 3", "dimension = 2", "domain.lower = [-0.02, 0.0, -0.02]: must be a list of 2 numbers"),
        ('path = "out/drop.usdc"', 'path = "out/drop.abc"', "must be a file name ending in .usd"),
        ("normal = [0.0, 2.0, 0.0]", "normal = [0.0, 0.0, 0.0]", "the zero vector"),
        ("[output]", "[output]\nend_time = 2.0", "output.end_time = 2.0: cannot be given together"),
        ("cfl = 0.2", "cfl = 1e400", "numerics.cfl = inf"),
    ],
)
def test_invalid_3d(old, new, expected):
    text = SCENE_3D.replace(old, new, 1)
    assert text != SCENE_3D
    with pytest.raises(SceneError) as info:
        parse_scene_text(text, "bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: "), msg
    assert expected in msg, msg
    assert "\n" not in msg


def test_fluid_overlaps():
    two = SCENE_2D.replace("center = [0.05, 0.03]", "center = [0.023, 0.004]")
    with pytest.raises(SceneError, match=r"fluid\[1\]\.center = \[0\.023, 0\.004\]: .* overlaps fluid\[0\]"):
        parse_scene_text(two, "x.toml")
    spheres = SCENE_2D.replace(
        'shape = "box"\nlower = [0.0, 0.0]\nupper = [0.02, 0.01]',
        'shape = "sphere"\ncenter = [0.05, 0.024]\nradius = 0.003',
    )
    assert spheres != SCENE_2D
    with pytest.raises(SceneError, match=r"fluid\[1\]\.center .* overlaps fluid\[0\]"):
        parse_scene_text(spheres, "x.toml")
    assert parse_scene_text(spheres.replace("radius = 0.003", "radius = 0.002"), "x.toml").fluids[0].radius == 0.002


def test_box_fluid_behind_plane():
    text = SCENE_2D.replace("point = [0.08, 0.0]", "point = [0.015, 0.0]").replace(
        "normal = [-3.0, 4.0]", "normal = [-1, 0]"
    )
    with pytest.raises(SceneError, match=r"fluid\[0\]\.lower = .*overlaps solid\[0\] \"wall\""):
        parse_scene_text(text, "x.toml")


def test_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(SceneError, match=r"^x\.toml: line 3, column \d+: invalid TOML: .*dimension = = 3"):
        parse_scene_text('[scene]\nname = "a"\ndimension = = 3\n', "x.toml")
    missing = tmp_path / "nope.toml"
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe[scene]\n")
    with pytest.raises(SceneError, match="nope.toml: scene file not found"):
        parse_scene(missing)
    with pytest.raises(SceneError, match="not a UTF-8"):
        parse_scene(binary)


def test_check_does_not_import_warp(tmp_path):
    path = _write(tmp_path, SCENE_3D)
    code = (
        "import sys\n"
        "from dropsph_warp.cli import main\n"
        f"rc = main(['check', {str(path)!r}])\n"
        "assert rc == 0, rc\n"
        "heavy = sorted(m for m in ('warp', 'numpy', 'scipy', 'pxr') if m in sys.modules)\n"
        "print('HEAVY', heavy)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "HEAVY []" in res.stdout, res.stdout
    assert "droplet_on_plate" in res.stdout and "4,189 particles" in res.stdout


def test_boolean_key_accepts_only_booleans(tmp_path):
    scene = tmp_path / "b.toml"
    scene.write_text(SCENE_3D)
    assert parse_scene(scene, ["numerics.zero_virial_cohesion=false"]).numerics.zero_virial_cohesion is False
    assert parse_scene(scene).numerics.zero_virial_cohesion is True
    with pytest.raises(SceneError, match=r"numerics.zero_virial_cohesion = 1: must be a boolean .* not an integer"):
        parse_scene(scene, ["numerics.zero_virial_cohesion=1"])


SCENES = Path(__file__).resolve().parents[1] / "scenes"


def test_akinci_curvature_weight_beyond_the_lattice_bound_is_a_scene_error():
    sigma = ["physics.surface_tension=0.07", 'physics.surface_tension_model="akinci2013"']
    with pytest.raises(SceneError, match=r"numerics\.curvature_weight: is 1; it must be below 0\.11\d* .* 3D"):
        parse_scene(SCENES / "droplet_on_plate.toml", sigma)
    spec = parse_scene(SCENES / "droplet_on_plate.toml", [*sigma, "numerics.curvature_weight=0.1"])
    assert spec.numerics.curvature_weight == 0.1
    # the default model is the validated Laplace-pressure one, which has no such bound
    assert parse_scene(SCENES / "droplet_on_plate.toml", sigma[:1]).physics.surface_tension_model == "laplace_pressure"
