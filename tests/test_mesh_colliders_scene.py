"""The packaged mesh-collider scene (a drop on a tilted, curved leaf), reduced for the CPU: nobody crosses
the leaf, the drop runs downhill, and the shot (value clips) holds the leaf as a validated collider."""

from __future__ import annotations

import importlib.util
import math
import sys
from importlib import resources

import numpy as np
import pytest
from conftest import REPO, load_scene

pytest.importorskip("trimesh")

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def test_leaf_asset_is_packaged_and_matches_its_generator():
    spec = importlib.util.spec_from_file_location("make_assets", REPO / "scenes" / "assets" / "make_assets.py")
    make_assets = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_assets)
    assert (REPO / "scenes" / "assets" / "leaf.obj").read_text() == make_assets.leaf_obj()
    setup = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "dropsph_warp.scenes.assets" in setup["packages"]
    assert "*.obj" in setup["package-data"]["dropsph_warp.scenes.assets"]
    assert (resources.files("dropsph_warp.scenes") / "assets" / "leaf.obj").is_file()


def test_drop_slides_down_the_leaf_without_crossing_it(tmp_path):
    from pxr import Usd

    from dropsph_warp.io.usd_checks import read_frames, validate_cache
    from dropsph_warp.io.usd_colliders import read_colliders
    from dropsph_warp.mesh_solids import mesh_geometry, mesh_signed_distance
    from dropsph_warp.runner import run_scene

    out = tmp_path / "leaf.usda"
    spec = load_scene(
        "drop_on_leaf.toml",
        "numerics.particle_spacing=3e-4",  # R/dx = 5: ~550 fluid and ~3200 wall particles
        "output.frames=2",  # 4 ms, ~66 steps
        'output.layout="clips"',
        f"output.path={str(out)!r}",
    )
    run_scene(spec, device="cpu", progress=False)
    # the drop starts at rest on a lattice that first relaxes (shifting moves particles without a
    # velocity), so the frames' finite differences are not its velocities yet: skip that one check
    assert validate_cache(out, velocity_rtol=None) == []
    frames = read_frames(out)
    assert [f["frame"] for f in frames] == [0, 1, 2]

    leaf = spec.solids[0]
    geo = mesh_geometry(leaf)
    dx = spec.numerics.particle_spacing
    tilt = math.radians(leaf.rotate[2])
    downhill = np.array([-math.cos(tilt), -math.sin(tilt), 0.0])  # the leaf's -x axis, rotated
    normal = np.array([-math.sin(tilt), math.cos(tilt), 0.0])
    x0 = frames[0]["positions"].astype(np.float64)
    for f in frames:
        x = f["positions"].astype(np.float64)
        assert len(x) == len(x0)  # nobody left
        sd, _, _ = mesh_signed_distance(geo, x, 10.0 * dx)
        assert sd.min() > 0.1 * dx, f"frame {f['frame']}: a particle within {sd.min() / dx:.3f} dx of the leaf"
    shift = frames[-1]["positions"].astype(np.float64).mean(axis=0) - x0.mean(axis=0)
    t = 2 / spec.output.fps
    free = 0.5 * 9.81 * math.sin(tilt) * t * t  # frictionless sliding distance [m]
    assert 0.3 * free < shift @ downhill < 1.1 * free, (shift @ downhill, free)
    # it settles by the 0.05 mm it starts above the leaf (and sags), and stays on the midline
    assert -0.5 * dx < shift @ normal < 0.0 and abs(shift[2]) < 0.05 * dx
    print(f"downhill {shift @ downhill:.3e} m (frictionless {free:.3e} m), normal {shift @ normal:.3e} m")

    colliders = read_colliders(Usd.Stage.Open(str(out)))
    assert list(colliders) == ["leaf"]
    assert colliders["leaf"]["contact_angle"] == pytest.approx(leaf.contact_angle)
    assert np.abs(colliders["leaf"]["points"] - geo.vertices).max() < 1e-7
    assert (colliders["leaf"]["faces"] == geo.faces).all()
