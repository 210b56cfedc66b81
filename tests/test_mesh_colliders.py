"""Mesh solids: their boundary particles against the analytic plane and box solids, the readers (OBJ, PLY,
USD), per-solid contact angles, the USD colliders, and one-line errors for bad mesh input."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from dropsph_warp.sampling import sample_solids
from dropsph_warp.scene_parser import parse_scene_text

pytest.importorskip("trimesh")

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]
DX = 2.5e-4  # m
BASE = """
[scene]
name = "mesh_test"
dimension = 3
[domain]
lower = [-0.003, -0.002, -0.003]
upper = [0.003, 0.004, 0.003]
[numerics]
particle_spacing = 2.5e-4
support_ratio = 2.5
[[fluid]]
shape = "sphere"
center = [0.0, 0.0031, 0.0]
radius = 0.0008
"""


def _quad_obj(path, half=0.05, y=0.0):
    """A square in y = ``y`` (2 triangles), normal +y, ``half`` [m] wide on each side."""
    h = half
    path.write_text(f"v {-h} {y} {-h}\nv {h} {y} {-h}\nv {h} {y} {h}\nv {-h} {y} {h}\nf 1 3 2\nf 1 4 3\n")
    return path


BOX_V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
BOX_F = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [3, 7, 6], [3, 6, 2]]
BOX_F += [[0, 4, 7], [0, 7, 3], [1, 2, 6], [1, 6, 5]]


def _box_obj(path, lo, hi, inside_out=False):
    v = (np.asarray(lo) + np.asarray(BOX_V) * (np.asarray(hi) - np.asarray(lo))).tolist()
    faces = [f[::-1] if inside_out else f for f in BOX_F]
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _scene(tmp_path, solid: str, extra: str = "", dimension_2d: bool = False):
    text = BASE + extra + "[[solid]]\n" + solid
    return parse_scene_text(text, str(tmp_path / "s.toml"), source=tmp_path / "s.toml")


def _samples(spec):
    return sample_solids(spec.solids, spec.domain, DX, spec.support_radius, 3)


def _sorted(b):
    order = np.lexsort(np.round(b.positions / (0.01 * DX)).T)
    return b.positions[order], b.normals[order], b.depths[order]


@pytest.mark.parametrize("offset", [0.0, 0.00075])
def test_mesh_plane_matches_analytic_plane(tmp_path, offset):
    _quad_obj(tmp_path / "quad.obj")
    plane = _scene(tmp_path, f'shape = "plane"\npoint = [0.0, {offset}, 0.0]\nnormal = [0.0, 1.0, 0.0]\n')
    mesh = _scene(tmp_path, f'shape = "mesh"\nfile = "quad.obj"\ntranslate = [0.0, {offset}, 0.0]\n')
    a, b = _samples(plane), _samples(mesh)
    assert len(a.positions) == len(b.positions) > 1000
    pa, na, da = _sorted(a)
    pb, nb, db = _sorted(b)
    assert np.abs(pa - pb).max() < 1e-6
    assert np.abs(na - nb).max() < 1e-6
    assert np.abs(da - db).max() < 1e-6


def test_tilted_mesh_plate_normals_follow_the_tilt(tmp_path):
    _quad_obj(tmp_path / "quad.obj")
    tilt = 30.0
    mesh = _scene(tmp_path, f'shape = "mesh"\nfile = "quad.obj"\nrotate = [0.0, 0.0, {tilt}]\n')
    b = _samples(mesh)
    n = np.array([-math.sin(math.radians(tilt)), math.cos(math.radians(tilt)), 0.0])
    assert np.abs(b.normals - n).max() < 1e-5
    # the lattice lives in the plate's frame: depths are the layer depths (k + 1/2) dx, like a plane's
    layers = np.round(b.depths / DX - 0.5)
    assert np.abs(b.depths - (layers + 0.5) * DX).max() < 1e-9
    assert set(layers.astype(int)) == {0, 1, 2}
    # every particle lies behind the tilted surface by its depth
    assert np.abs(b.positions @ n + b.depths).max() < 1e-9
    # a tilt about z keeps the plane's own in-plane axes (n x x, n x (n x x)) on the plate's frame axes,
    # so the analytic tilted plane has the very same particles
    normal = f"[{float(n[0])!r}, {float(n[1])!r}, 0.0]"
    plane = _scene(tmp_path, f'shape = "plane"\npoint = [0.0, 0.0, 0.0]\nnormal = {normal}\n')
    pa, _, da = _sorted(_samples(plane))
    pb, _, db = _sorted(b)
    assert len(pa) == len(pb) and np.abs(pa - pb).max() < 1e-6 and np.abs(da - db).max() < 1e-9


@pytest.mark.parametrize("inside_out", [False, True])
def test_closed_box_mesh_matches_box_solid(tmp_path, inside_out):
    lo, hi = [-0.002, -0.002, -0.0015], [0.0015, 0.0, 0.002]
    _box_obj(tmp_path / "box.obj", lo, hi, inside_out=inside_out)
    box = _scene(tmp_path, f'shape = "box"\nlower = {lo}\nupper = {hi}\n')
    mesh = _scene(tmp_path, 'shape = "mesh"\nfile = "box.obj"\n')
    a, b = _samples(box), _samples(mesh)
    assert len(a.positions) == len(b.positions) > 500
    pa, na, da = _sorted(a)
    pb, nb, db = _sorted(b)
    assert np.abs(pa - pb).max() < 1e-6
    assert np.abs(da - db).max() < 1e-6
    # normals agree wherever the nearest face is unique (on a diagonal both faces are right)
    dist = np.concatenate([pa - lo, hi - pa], axis=1)
    second = np.sort(dist, axis=1)[:, 1]
    unique = second - dist.min(axis=1) > 1e-3 * DX
    assert unique.sum() > 0.7 * len(pa)
    assert np.abs(na[unique] - nb[unique]).max() < 1e-6


def _box_usda(path, lo, hi, translate, quads=False):
    v = (np.asarray(lo) + np.asarray(BOX_V) * (np.asarray(hi) - np.asarray(lo))).tolist()
    pts = ", ".join(f"({x!r}, {y!r}, {z!r})" for x, y, z in v)
    if quads:
        counts, idx = [4] * 6, [0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 3, 7, 6, 2, 0, 4, 7, 3, 1, 2, 6, 5]
    else:
        counts, idx = [3] * 12, [i for f in BOX_F for i in f]
    path.write_text(
        "#usda 1.0\n(\n    metersPerUnit = 0.001\n)\n"
        'def Xform "World"\n{\n'
        f"    double3 xformOp:translate = ({translate[0]}, {translate[1]}, {translate[2]})\n"
        '    uniform token[] xformOpOrder = ["xformOp:translate"]\n'
        '    def Mesh "Box"\n    {\n'
        f"        int[] faceVertexCounts = {counts}\n        int[] faceVertexIndices = {idx}\n"
        f"        point3f[] points = [{pts}]\n    }}\n"
        '    def Xform "Other" {}\n}\n'
    )
    return path


def test_ply_and_usd_meshes_give_the_same_particles(tmp_path):
    import trimesh

    lo, hi = [-0.002, -0.002, -0.0015], [0.0015, 0.0, 0.002]
    _box_obj(tmp_path / "box.obj", lo, hi)
    trimesh.load(tmp_path / "box.obj", force="mesh").export(tmp_path / "box.ply")
    # the USD box: millimetres (metersPerUnit = 0.001), its points 1 mm off in x and its Xform moving them back
    lo_mm = [1e3 * c - (1.0 if a == 0 else 0.0) for a, c in enumerate(lo)]
    hi_mm = [1e3 * c - (1.0 if a == 0 else 0.0) for a, c in enumerate(hi)]
    _box_usda(tmp_path / "box.usda", lo_mm, hi_mm, (1.0, 0.0, 0.0))
    ref = _sorted(_samples(_scene(tmp_path, 'shape = "mesh"\nfile = "box.obj"\n')))
    for solid in (
        'shape = "mesh"\nfile = "box.ply"\n',
        'shape = "mesh"\nfile = "box.usda"\nprim = "/World/Box"\n',
    ):
        got = _sorted(_samples(_scene(tmp_path, solid)))
        assert len(got[0]) == len(ref[0])
        for x, y in zip(ref, got, strict=True):
            assert np.abs(x - y).max() < 1e-6


def test_two_solids_keep_their_own_contact_angles(tmp_path):
    from dropsph_warp.model import build_model
    from dropsph_warp.terms.wetting import solid_cosines

    _quad_obj(tmp_path / "quad.obj", half=0.05, y=-0.001)
    spec = _scene(
        tmp_path,
        'shape = "mesh"\nfile = "quad.obj"\ncontact_angle = 120.0\nname = "sheet"\n',
        extra='[[solid]]\nshape = "box"\nlower = [0.001, -0.001, -0.003]\nupper = [0.003, 0.001, 0.003]\n'
        "contact_angle = 45.0\n",
    )
    model = build_model(spec, "cpu")
    solid_of_wall = model.wall_solid.numpy()
    cos_of_wall = solid_cosines(spec)[solid_of_wall]  # what the wetting kernels read per wall particle
    for index, theta in ((0, 45.0), (1, 120.0)):
        mine = solid_of_wall == index
        assert mine.sum() > 100
        assert np.allclose(cos_of_wall[mine], math.cos(math.radians(theta)), atol=1e-6)
    # the box sits on the sheet: where they overlap, each point is kept once
    pts = model.boundary.positions
    assert len(np.unique(np.round(pts / (0.1 * DX)), axis=0)) == len(pts)


def test_open_sheet_thickness_and_rim(tmp_path):
    _quad_obj(tmp_path / "small.obj", half=0.001)  # a 2 mm square sheet well inside the domain
    thin = _samples(_scene(tmp_path, 'shape = "mesh"\nfile = "small.obj"\nthickness = 0.0003\n'))
    assert set(np.round(thin.depths / DX - 0.5).astype(int)) == {0}  # one layer in 0.3 mm
    full = _samples(_scene(tmp_path, 'shape = "mesh"\nfile = "small.obj"\n'))
    assert np.all(np.abs(full.positions[:, [0, 2]]) < 0.001)  # nothing beside the rim
    assert len(full.positions) == 3 * 8 * 8


def test_colliders_in_usd_stage_validate(tmp_path):
    from pxr import Usd

    from dropsph_warp.io.usd_cache import UsdCacheWriter
    from dropsph_warp.io.usd_checks import validate_cache
    from dropsph_warp.io.usd_colliders import read_colliders, write_colliders

    _box_obj(tmp_path / "box.obj", [-0.002, -0.002, -0.0015], [0.0015, 0.0, 0.002])
    spec = _scene(
        tmp_path,
        'shape = "mesh"\nfile = "box.obj"\ncontact_angle = 70.0\nname = "block 1"\n',
        extra='[[solid]]\nshape = "plane"\npoint = [0.0, -0.001, 0.0]\nnormal = [0.0, 1.0, 0.2]\n'
        "contact_angle = 110.0\n"
        '[[solid]]\nshape = "box"\nlower = [0.002, -0.002, -0.003]\nupper = [0.003, 0.001, 0.003]\n',
    )
    path = tmp_path / "c.usda"
    x = np.zeros((2, 3), dtype=np.float32)
    x[1, 1] = 0.003
    with UsdCacheWriter(path, 100.0, 0.5 * DX, static_writers=(lambda stage: write_colliders(stage, spec),)) as w:
        w.add_frame(0, x, np.zeros_like(x), np.arange(2))
        w.add_frame(1, x, np.zeros_like(x), np.arange(2))
    assert validate_cache(path) == []
    got = read_colliders(Usd.Stage.Open(str(path)))
    assert sorted(got) == ["block_1", "solid0", "solid1"]  # solid names become valid prim names
    assert got["block_1"]["contact_angle"] == 70.0 and got["block_1"]["shape"] == "mesh"
    assert got["solid0"]["contact_angle"] == 110.0 and got["solid1"]["contact_angle"] == 90.0
    assert len(got["block_1"]["faces"]) == 12 and len(got["solid1"]["faces"]) == 12
    # the plane is the polygon where it cuts the domain: every vertex on the plane and inside the domain
    n = np.array([0.0, 1.0, 0.2]) / math.hypot(1.0, 0.2)
    pv = got["solid0"]["points"]
    assert np.abs((pv - [0.0, -0.001, 0.0]) @ n).max() < 1e-8
    assert np.all(pv >= np.array(spec.domain.lower) - 1e-7) and np.all(pv <= np.array(spec.domain.upper) + 1e-7)


def _check(tmp_path, capsys, solid: str, dim2: bool = False, subprocess_run: bool = False) -> str:
    """``dropsph check`` of BASE with ``solid``: must exit 2 with one line naming the scene file."""
    from dropsph_warp.cli import main

    text = BASE + "[[solid]]\n" + solid
    if dim2:
        text = text.replace("dimension = 3", "dimension = 2").replace("[-0.003, -0.002, -0.003]", "[-0.003, -0.002]")
        text = text.replace("[0.003, 0.004, 0.003]", "[0.003, 0.004]").replace("[0.0, 0.0031, 0.0]", "[0.0, 0.0031]")
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    if subprocess_run:  # the real CLI: exit status and no traceback
        env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        cmd = [sys.executable, "-m", "dropsph_warp", "check", str(scene)]
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
        rc, err = res.returncode, res.stderr
    else:
        capsys.readouterr()
        rc = main(["check", str(scene)])
        err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"dropsph: error: {scene}: "), lines[0]
    return lines[0]


def test_bad_mesh_input_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "garbage.obj").write_text("this is not an obj file\n")
    (tmp_path / "empty.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (tmp_path / "lines.ply").write_bytes(b"\x00\x01binary junk\xff")
    _box_usda(tmp_path / "quads.usda", [0, 0, 0], [1, 1, 1], (0, 0, 0), quads=True)
    _box_usda(tmp_path / "tri.usda", [0, 0, 0], [1, 1, 1], (0, 0, 0))
    _box_obj(tmp_path / "box.obj", [-0.001, -0.001, -0.001], [0.001, 0.0, 0.001])
    _quad_obj(tmp_path / "quad.obj")
    cases = [
        ('shape = "mesh"\nfile = "missing.obj"\n', 'solid[0].file = "missing.obj": mesh file not found'),
        ('shape = "mesh"\nfile = "garbage.obj"\n', 'solid[0].file = "garbage.obj": '),
        ('shape = "mesh"\nfile = "empty.obj"\n', "no triangles"),
        ('shape = "mesh"\nfile = "lines.ply"\n', 'solid[0].file = "lines.ply": '),
        ('shape = "mesh"\nfile = "leaf.stl"\n', "must be a mesh file name ending in .obj, .ply, .usd, .usda, .usdc"),
        ('shape = "mesh"\nfile = "quads.usda"\n', "6 faces that are not triangles"),
        ('shape = "mesh"\nfile = "tri.usda"\nprim = "/World/Nope"\n', 'solid[0].prim = "/World/Nope": has no prim'),
        ('shape = "mesh"\nfile = "tri.usda"\nprim = "/World/Other"\n', "is a Xform, not a Mesh"),
        ('shape = "mesh"\nfile = "quad.obj"\nprim = "/World/Box"\n', "prim is only for USD files"),
        ('shape = "mesh"\nfile = "box.obj"\nthickness = 0.001\n', "solid[0].thickness = 0.001: is only for open"),
        ('shape = "mesh"\nfile = "quad.obj"\nscale = 0.0\n', "solid[0].scale = 0.0: must be a positive number"),
        ('shape = "mesh"\nfile = "quad.obj"\ntranslate = [0.0, 1.0, 0.0]\n', "outside the domain"),
        ('shape = "mesh"\nfile = "quad.obj"\ntranslate = [0.0, 0.003, 0.0]\n', 'overlaps solid[0] "solid0" (mesh'),
        (
            'shape = "mesh"\nlower = [0.0, 0.0, 0.0]\nfile = "quad.obj"\n',
            "solid[0].lower = [0.0, 0.0, 0.0]: is not used",
        ),
    ]
    for k, (solid, expected) in enumerate(cases):
        line = _check(tmp_path, capsys, solid, subprocess_run=k == 0)
        sys.__stderr__.write(line + "\n")
        assert expected in line, line
    assert "need a 3D scene" in _check(tmp_path, capsys, 'shape = "mesh"\nfile = "quad.obj"\n', dim2=True)


def test_box_fluid_inside_mesh_is_one_line_exit_2_or_removed(tmp_path):
    from dropsph_warp.cli import main
    from dropsph_warp.errors import InputError
    from dropsph_warp.simulation import Simulation

    _box_obj(tmp_path / "box.obj", [-0.001, -0.001, -0.001], [0.001, 0.001, 0.001])
    body = 'shape = "box"\nlower = [0.0005, 0.0005, 0.0005]\nupper = [0.002, 0.002, 0.002]'
    text = BASE.replace('shape = "sphere"\ncenter = [0.0, 0.0031, 0.0]\nradius = 0.0008', body)
    scene = tmp_path / "boxfluid.toml"
    scene.write_text(text + '[output]\npath = "o.usda"\n[[solid]]\nshape = "mesh"\nfile = "box.obj"\n')
    # a box body is checked particle by particle once the model is built (the parser checks spheres)
    with pytest.raises(InputError, match=r"overlap at the start \(8 inside a solid"):
        Simulation.from_scene(scene, device="cpu")
    assert main(["run", str(scene), "--device", "cpu", "--quiet", "--out", str(tmp_path / "o.usda")]) == 2
    sim = Simulation.from_scene(scene, device="cpu", overrides=['numerics.initial_overlap="remove"'])
    assert sim.initial_overlap_removed >= 8 and sim.fluid_count == 6**3 - sim.initial_overlap_removed


def test_curved_closed_mesh_follows_the_analytic_ball(tmp_path):
    import trimesh

    radius, centre = 0.0016, np.array([0.0, -0.0002, 0.0])
    ball = trimesh.creation.icosphere(subdivisions=4, radius=radius)  # 5120 faces, within 2 um of the sphere
    ball.apply_translation(centre)
    ball.export(tmp_path / "ball.obj")
    b = _samples(_scene(tmp_path, 'shape = "mesh"\nfile = "ball.obj"\n'))
    r = np.linalg.norm(b.positions - centre, axis=1)
    # largest gap between a flat triangle and the sphere: at its circumcentre (circumradius ~ edge / sqrt 3)
    sag = radius * (1.0 - math.cos(math.asin(np.max(ball.edges_unique_length) / (math.sqrt(3.0) * radius))))
    assert np.all(r < radius + 1e-12) and np.all(r >= radius - 3 * DX - sag)
    # depth = distance to the faceted surface: the analytic R - r within the chords' sagitta
    assert np.abs(b.depths - (radius - r)).max() < sag + 1e-9
    # wall normals: smoothed over the faces around each vertex (crease_angle 30 deg by default) they follow
    # the sphere's radial direction closely; flat face normals (crease_angle = 0) are off by up to a facet angle
    radial = (b.positions - centre) / r[:, None]
    off = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", b.normals, radial), -1, 1)))
    flat = _samples(_scene(tmp_path, 'shape = "mesh"\nfile = "ball.obj"\ncrease_angle = 0.0\n'))
    assert np.array_equal(flat.positions, b.positions)
    off_flat = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", flat.normals, radial), -1, 1)))
    print(f"normal error: smoothed {off.max():.2f} deg, flat {off_flat.max():.2f} deg")
    assert off.max() < 0.5 * off_flat.max() and off_flat.max() < 6.0 and np.mean(off) < 0.25 * np.mean(off_flat)
    # the same lattice points as the analytic ball shell R - 3 dx <= r < R, but for those within the sagitta
    lattice = np.stack(np.meshgrid(*[(np.arange(-8, 8) + 0.5) * DX] * 3, indexing="ij"), -1).reshape(-1, 3)
    rr = np.linalg.norm(lattice - centre, axis=1)
    sure = np.sum((rr < radius - sag) & (rr >= radius - 3 * DX + sag))
    maybe = np.sum((rr < radius) & (rr >= radius - 3 * DX - sag))
    assert sure <= len(b.positions) <= maybe


def test_memory_estimate_counts_mesh_wall_particles(tmp_path):
    from dropsph_warp.resources import estimate_wall_particles

    _quad_obj(tmp_path / "small.obj", half=0.001)
    spec = _scene(tmp_path, 'shape = "mesh"\nfile = "small.obj"\n')
    actual = len(_samples(spec).positions)  # 3 layers of 8 x 8
    assert actual <= estimate_wall_particles(spec) <= 1.2 * actual
