"""Surface mesh: a static sphere drop's mesh has the drop's volume (3%) and is closed; written into every layout."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene
from pxr import Usd, UsdGeom

from dropsph_warp.io.usd_cache import UsdCacheWriter
from dropsph_warp.io.usd_checks import mesh_edge_problems, read_mesh, validate_cache
from dropsph_warp.sampling import lattice_offsets
from dropsph_warp.surface_mesh import SurfaceMesher, mesh_area, mesh_volume

DX = 2.5e-4
R = 8 * DX  # the default scene's drop: R/dx = 8


def test_sphere_drop_mesh_volume_closed_and_outward(device):
    x = lattice_offsets(R, DX, 3, cell_centred=True) + np.array([0.001, 0.002, -0.0005])
    mesh = SurfaceMesher(DX, device=device).mesh(x)
    volume = mesh_volume(mesh.points, mesh.faces)
    # the liquid's volume (N particles of dx^3) and the sphere's, within 3%
    assert volume == pytest.approx(len(x) * DX**3, rel=0.03)
    assert volume == pytest.approx(4.0 / 3.0 * np.pi * R**3, rel=0.03)
    assert mesh_area(mesh.points, mesh.faces) == pytest.approx(4.0 * np.pi * R**2, rel=0.05)
    # closed: every edge in exactly two faces, once each way (so the orientation is consistent)
    assert mesh_edge_problems(np.full(len(mesh.faces), 3), mesh.faces) is None
    # outward: vertex normals point away from the centre and agree with the right-handed face normals
    c = x.mean(axis=0)
    radial = mesh.points - c
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    assert np.einsum("ij,ij->i", mesh.normals, radial).min() > 0.8
    tri = mesh.points[mesh.faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert (np.einsum("ij,ij->i", face_n, tri.mean(axis=1) - c) > 0).all()
    r = np.linalg.norm(mesh.points - c, axis=1)
    assert np.abs(r - R).max() < 0.5 * DX


def test_two_drops_give_two_closed_shells_and_empty_input_an_empty_mesh():
    ball = lattice_offsets(4 * DX, DX, 3, cell_centred=True)
    x = np.concatenate([ball, ball + np.array([20 * DX, 0.0, 0.0])])
    mesh = SurfaceMesher(DX).mesh(x)
    assert mesh_edge_problems(np.full(len(mesh.faces), 3), mesh.faces) is None
    left = mesh.points[:, 0] < 10 * DX
    assert 0 < left.sum() < len(mesh.points)
    empty = SurfaceMesher(DX).mesh(np.zeros((0, 3)))
    assert empty.points.shape == (0, 3) and empty.faces.shape == (0, 3)


def test_grid_too_large_is_a_clear_error():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match="raise output.mesh_cell"):
        SurfaceMesher(DX).mesh(x)


def test_writer_checks_mesh_arguments(tmp_path):
    pos = np.zeros((1, 3))
    with UsdCacheWriter(tmp_path / "a.usda", 24, 0.01, primvars=(), mesh=True) as w:
        with pytest.raises(ValueError, match="mesh=True"):
            w.add_frame(0, pos, pos, [0])
        with pytest.raises(ValueError, match="face indices outside"):
            w.add_frame(0, pos, pos, [0], mesh=(np.zeros((3, 3)), [[0, 1, 3]], np.zeros((3, 3))))
        w.add_frame(0, pos, pos, [0], mesh=(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros((0, 3))))
    with UsdCacheWriter(tmp_path / "b.usda", 24, 0.01, primvars=()) as w:
        with pytest.raises(ValueError, match="mesh=False"):
            w.add_frame(0, pos, pos, [0], mesh=(np.zeros((0, 3)), [], np.zeros((0, 3))))
        w.add_frame(0, pos, pos, [0])


@pytest.mark.parametrize("layout", ["single", "clips"])
def test_run_writes_a_valid_time_sampled_surface(tmp_path, layout):
    from dropsph_warp.runner import run_scene

    out = tmp_path / layout / "drop.usdc"
    spec = load_scene(
        "droplet_on_plate.toml",
        "physics.gravity=[0.0, 0.0, 0.0]",
        "fluid.0.velocity=[0.0, 0.0, 0.0]",
        "output.frames=2",
        f'output.layout="{layout}"',
        'output.geometry="points"',
        "output.mesh=true",
        f'output.path="{out}"',
    )
    result = run_scene(spec, device="cpu", progress=False)
    assert validate_cache(result.usd_path) == []
    stage = Usd.Stage.Open(str(result.usd_path))
    surface = UsdGeom.Mesh(stage.GetPrimAtPath("/Sim/Surface"))
    assert surface.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    assert surface.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    n = len(UsdGeom.Points(stage.GetPrimAtPath("/Sim/Droplets")).GetPointsAttr().Get(2))
    for frame in (0, 2):
        m = read_mesh(result.usd_path, frame)
        assert mesh_volume(m["points"], m["faces"]) == pytest.approx(n * DX**3, rel=0.03)
