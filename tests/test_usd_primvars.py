"""UsdGeomPoints output, per-particle primvars chosen in the scene, the wall's wetness, and the checks' faults."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import load_scene
from pxr import Usd, UsdGeom, Vt
from test_usd_cache import FPS, FRAMES, RADIUS, ballistic, primvars_for

from dropsph_warp.cache_output import FrameOutput, wall_wetness
from dropsph_warp.io.usd_cache import UsdCacheWriter
from dropsph_warp.io.usd_checks import read_frames, validate_cache
from dropsph_warp.kernels.sph_kernels import cubic_w_host
from dropsph_warp.metrics import connected_components
from dropsph_warp.model import lattice_kernel_sum
from dropsph_warp.sampling import box_lattice, lattice_offsets
from dropsph_warp.surface_mesh import SurfaceMesher

DX = 1.0e-3
H = 2.5 * DX
VOLUME = 1.0 / lattice_kernel_sum(DX, H, 3)


def test_points_cache_validates_and_has_diameter_widths(tmp_path):
    path = tmp_path / "pts.usda"
    wall = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 4), [0.0], np.linspace(-0.05, 0.05, 4)), -1).reshape(-1, 3)
    with UsdCacheWriter(path, FPS, RADIUS, geometry="points", solid_positions=wall, solid_primvars=("wetness",)) as w:
        for f in FRAMES:
            pos, vel, ids = ballistic(f)
            w.add_frame(f, pos, vel, ids, solid_values={"wetness": np.full(16, 0.1 * f)}, **primvars_for(len(ids), f))
    assert validate_cache(path) == []
    stage = Usd.Stage.Open(str(path))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/Sim/Droplets"))
    assert list(pts.GetWidthsAttr().Get()) == pytest.approx([2 * RADIUS])  # widths are diameters
    assert pts.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    frames = read_frames(path)
    assert [f["frame"] for f in frames] == FRAMES and frames[0]["proto_indices"] is None
    np.testing.assert_allclose(frames[-1]["positions"], ballistic(FRAMES[-1])[0], atol=1e-6)
    wet = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Sim/Solids")).GetPrimvar("wetness")
    assert wet.GetInterpolation() == UsdGeom.Tokens.vertex
    assert np.array(wet.Get(3)) == pytest.approx(np.full(16, 0.3))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda p: p.GetIdsAttr().Set(Vt.Int64Array([1, 2]), 5), "ids has 2 entries"),
        (lambda p: p.GetVelocitiesAttr().Set(Vt.Vec3fArray(3), 5), "velocities has 3 entries"),
        (lambda p: p.GetPointsAttr().Set(p.GetPointsAttr().Get(5) * 1.5, 5), "extent does not contain"),
    ],
)
def test_points_checks_catch_faults(tmp_path, edit, message):
    src = tmp_path / "pts.usda"
    with UsdCacheWriter(src, FPS, RADIUS, geometry="points") as w:
        for f in FRAMES:
            pos, vel, ids = ballistic(f)
            w.add_frame(f, pos, vel, ids, **primvars_for(len(ids), f))
    dst = tmp_path / "bad.usda"
    shutil.copy(src, dst)
    stage = Usd.Stage.Open(str(dst))
    edit(UsdGeom.Points(stage.GetPrimAtPath("/Sim/Droplets")))
    stage.GetRootLayer().Save()
    assert any(message in p for p in validate_cache(dst, velocity_rtol=None))


def test_mesh_checks_catch_an_open_surface(tmp_path):
    path = tmp_path / "mesh.usda"
    ball = np.stack(np.meshgrid(*[np.arange(-3, 4) * DX] * 3), -1).reshape(-1, 3)
    ball = ball[np.linalg.norm(ball, axis=1) < 3.2 * DX]
    mesh = SurfaceMesher(DX).mesh(ball)
    with UsdCacheWriter(path, FPS, RADIUS, primvars=(), mesh=True) as w:
        w.add_frame(0, ball, np.zeros_like(ball), np.arange(len(ball)), mesh=mesh)
    assert validate_cache(path) == []
    stage = Usd.Stage.Open(str(path))
    m = UsdGeom.Mesh(stage.GetPrimAtPath("/Sim/Surface"))
    m.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.faces[1:].reshape(-1))), 0)
    m.GetFaceVertexCountsAttr().Set(Vt.IntArray([3] * (len(mesh.faces) - 1)), 0)
    stage.GetRootLayer().Save()
    assert any("not shared by exactly two faces" in p for p in validate_cache(path))
    assert not any("two faces" in p for p in validate_cache(path, mesh_closed=False))
    m.GetFaceVertexCountsAttr().Set(Vt.IntArray([3] * len(mesh.faces)), 0)
    stage.GetRootLayer().Save()
    assert any("faceVertexCounts sum to" in p for p in validate_cache(path))


def test_wall_wetness_is_the_liquid_share_of_the_support():
    wall = box_lattice((-0.01, -0.003, -0.01), (0.01, 0.0, 0.01), DX, 3)  # three rows below y = 0
    fluid = box_lattice((-0.005, 0.0, -0.005), (0.005, 0.004, 0.005), DX, 3)  # a liquid slab resting on it
    wet = wall_wetness(wall, fluid, H, VOLUME, 3)
    # brute force
    d = np.linalg.norm(wall[:, None, :] - fluid[None, :, :], axis=2)
    ref = (cubic_w_host(d, H, 3) * VOLUME).sum(axis=1)
    np.testing.assert_allclose(wet, ref, rtol=1e-5, atol=1e-7)
    top = (wall[:, 1] > -DX) & (np.abs(wall[:, 0]) < 0.002) & (np.abs(wall[:, 2]) < 0.002)
    # under the liquid: the lattice rows above its own one, sum over offsets with dy >= dx of V W (~0.22 here)
    off = lattice_offsets(H, DX, 3)
    half = (cubic_w_host(np.linalg.norm(off, axis=1), H, 3) * VOLUME)[off[:, 1] > 0.5 * DX].sum()
    np.testing.assert_allclose(wet[top], half, rtol=1e-5)
    assert 0.2 < half < 0.25
    assert wet[np.abs(wall[:, 0]) > 0.008].max() == 0.0  # far from the liquid: dry
    assert wall_wetness(wall, np.zeros((0, 3)), H, VOLUME, 3).max() == 0.0


def test_frame_output_primvars_are_the_scenes_choice():
    spec = load_scene("droplet_on_plate.toml", 'output.primvars=["speed", "droplet_id", "free_surface"]')
    out = FrameOutput(spec, VOLUME)
    rng = np.random.default_rng(0)
    ball = box_lattice((0, 0, 0), (0.002, 0.002, 0.002), spec.numerics.particle_spacing, 3)
    x = np.concatenate([ball, ball + 0.004, ball[:5] - 0.003])
    v = rng.normal(size=x.shape).astype(np.float32)
    asked = []

    def field(name):
        def get():
            asked.append(name)
            return np.zeros(len(x), dtype=bool if name == "free_surface" else np.float32)

        return get

    pv = out.primvars(x, v, field("density"), field("pressure"), field("free_surface"))
    assert list(pv) == ["speed", "droplet_id", "free_surface"] and asked == ["free_surface"]  # nothing else read
    np.testing.assert_allclose(pv["speed"], np.linalg.norm(v, axis=1), rtol=1e-6)
    labels, counts = connected_components(x, 1.5 * spec.numerics.particle_spacing)
    np.testing.assert_array_equal(pv["droplet_id"], labels)
    assert pv["droplet_id"].dtype == np.int32 and sorted(np.bincount(pv["droplet_id"]))[-2:] == [len(ball)] * 2


@pytest.mark.parametrize("layout", ["single", "clips"])
@pytest.mark.parametrize("geometry", ["instancer", "points"])
def test_every_output_kind_validates(tmp_path, layout, geometry):
    """UsdValidation + the structural checks on each layout x geometry, with every primvar, the wall's wetness
    and the surface mesh, written by a real (tiny) run."""
    from dropsph_warp.runner import run_scene

    out = tmp_path / "drop.usdc"
    spec = load_scene(
        "droplet_on_plate.toml",
        "numerics.particle_spacing=5e-4",
        "output.frames=2",
        f'output.layout="{layout}"',
        f'output.geometry="{geometry}"',
        'output.primvars=["density", "pressure", "speed", "free_surface", "droplet_id", "wetness"]',
        "output.mesh=true",
        f'output.path="{out}"',
    )
    result = run_scene(spec, device="cpu", progress=False)
    assert validate_cache(result.usd_path, velocity_rtol=None) == []
    stage = Usd.Stage.Open(str(result.usd_path))
    droplets = stage.GetPrimAtPath("/Sim/Droplets")
    assert droplets.GetTypeName() == {"instancer": "PointInstancer", "points": "Points"}[geometry]
    names = {pv.GetPrimvarName() for pv in UsdGeom.PrimvarsAPI(droplets).GetPrimvarsWithValues()}
    assert names == {"density", "pressure", "speed", "free_surface", "droplet_id"}
    wet = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Sim/Solids")).GetPrimvar("wetness")
    assert np.array(wet.Get(2)).max() > 0.05  # the drop touches the plate by frame 2
    assert UsdGeom.Mesh(stage.GetPrimAtPath("/Sim/Surface")).GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
