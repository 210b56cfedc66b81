"""A real consumer: Blender (the ``bpy`` package, extra ``[blender]``) imports our caches with ``wm.usd_import``.

bpy 5.0.1 pins numpy < 2, so it lives in its own virtual environment: ``.ci/run`` creates ``.venv-blender``
and sets ``DROPSPH_BLENDER_PYTHON`` to its interpreter; without that variable the test is skipped (with it,
a broken Blender is a failure). The script ``tests/blender/import_cache.py`` runs in that interpreter: the
instance positions per frame come back as .npy files and are compared here with what the cache holds,
after Blender's Y-up -> Z-up conversion (x, y, z) -> (x, -z, y).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dropsph_warp.io.usd_cache import UsdCacheWriter
from dropsph_warp.io.usd_checks import read_frames, read_mesh, validate_cache
from dropsph_warp.io.usd_clips import UsdClipCacheWriter
from dropsph_warp.sampling import lattice_offsets
from dropsph_warp.surface_mesh import SurfaceMesher

SCRIPT = Path(__file__).parent / "blender" / "import_cache.py"
FRAMES = [1, 5, 10, 14]  # particles 0-2 are removed from frame 10 on: the count changes
FPS = 24.0
DX = 0.004


def _blender_python() -> str:
    exe = os.environ.get("DROPSPH_BLENDER_PYTHON")
    if not exe:
        pytest.skip("DROPSPH_BLENDER_PYTHON is not set (.ci/run sets it to .venv-blender/bin/python with bpy)")
    assert Path(exe).is_file(), f"DROPSPH_BLENDER_PYTHON={exe} does not exist"
    return exe


def drop(frame: int):
    """A lattice ball of spacing DX falling and spinning; its first 3 particles leave at frame 10."""
    x0 = lattice_offsets(5 * DX, DX, 3, cell_centred=True)
    t = frame / FPS
    spin = np.cross([0.0, 2.0, 0.0], x0)  # rad/s about y
    v = spin + np.array([0.0, -0.05, 0.0]) + np.array([0.0, -9.81 * t, 0.0])
    x = x0 + spin * t + np.array([0.0, 0.05 - 0.05 * t - 4.905 * t * t, 0.0])
    ids = np.arange(len(x0))
    keep = slice(3, None) if frame >= 10 else slice(None)
    return x[keep], v[keep], ids[keep]


def _write(path: Path, cls, geometry: str):
    wall = np.stack(np.meshgrid(np.arange(-8, 9) * DX, [-0.5 * DX], np.arange(-8, 9) * DX), -1).reshape(-1, 3)
    mesher = SurfaceMesher(DX)
    with cls(path, FPS, 0.5 * DX, geometry=geometry, solid_positions=wall, primvars=("speed",), mesh=True) as w:
        for f in range(1, 15):
            x, v, ids = drop(f)
            w.add_frame(f, x, v, ids, speed=np.linalg.norm(v, axis=1), mesh=mesher.mesh(x))
    assert validate_cache(path) == []
    return path


@pytest.mark.parametrize("layout, geometry", [("single", "instancer"), ("clips", "instancer"), ("clips", "points")])
def test_blender_imports_the_cache(tmp_path, layout, geometry):
    exe = _blender_python()
    cls = UsdClipCacheWriter if layout == "clips" else UsdCacheWriter
    cache = _write(tmp_path / "cache" / "drop.usdc", cls, geometry)
    out = tmp_path / "blender"
    proc = subprocess.run(
        [exe, str(SCRIPT), str(cache), str(out), *map(str, FRAMES)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["import"] == ["FINISHED"]
    assert report["objects"]["Droplets"] == "POINTCLOUD" and report["objects"]["Surface"] == "MESH"
    ours = {f["frame"]: f["positions"] for f in read_frames(cache)}
    for f in FRAMES:
        seen = report["frames"][str(f)]
        n = len(drop(f)[2])
        assert len(ours[f]) == n
        if geometry == "instancer":
            assert seen["instances"] == n
            blender = np.load(out / f"frame_{f}.npy")
        else:
            assert seen["instances"] == 0 and seen["geometry"]["Droplets"]["points"] == n
            blender = np.load(out / f"points_{f}.npy")
        usd = np.stack([blender[:, 0], blender[:, 2], -blender[:, 1]], axis=1)  # Z-up back to the cache's Y-up
        dist, _ = cKDTree(ours[f]).query(usd)
        assert len(usd) == n and dist.max() < 1e-6, f"frame {f}: a Blender point is {dist.max():.3g} m off"
        assert seen["geometry"]["Surface"]["faces"] == len(read_mesh(cache, f)["faces"])
        assert seen["geometry"]["Solids"]["points"] == 17 * 17
    from matplotlib.image import imread

    img = imread(out / "render.png")
    assert img.shape[:2] == (72, 96) and img[..., :3].std() > 0.01  # a picture, not a blank frame
