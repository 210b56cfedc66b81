"""dropsph preview: PNG frames (and an MP4 with imageio-ffmpeg) of particles and the surface mesh, headless."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from dropsph_warp.cli import main
from dropsph_warp.io.usd_cache import UsdCacheWriter
from dropsph_warp.io.usd_clips import UsdClipCacheWriter
from dropsph_warp.preview_cache import render_cache
from dropsph_warp.sampling import lattice_offsets
from dropsph_warp.surface_mesh import SurfaceMesher

pytest.importorskip("matplotlib")
DX = 5e-4
FPS = 100.0


def _write(path, cls=UsdCacheWriter, mesh=True, frames=3, dimension=3):
    ball = lattice_offsets(5 * DX, DX, dimension, cell_centred=True)
    mesher = SurfaceMesher(DX) if mesh else None
    wall = np.stack(np.meshgrid(np.arange(-8, 9) * DX, [-5.5 * DX], np.arange(-8, 9) * DX), -1).reshape(-1, 3)
    if dimension == 2:
        wall = wall[wall[:, 2] == 0]
    with cls(path, FPS, 0.5 * DX, mesh=mesh, solid_positions=wall, primvars=("speed",)) as w:
        for f in range(frames):
            v = np.tile([0.0, -0.02, 0.0], (len(ball), 1))
            x = ball + v * f / FPS
            w.add_frame(
                f, x, v, np.arange(len(x)), speed=np.linalg.norm(v, axis=1), mesh=mesher.mesh(x) if mesh else None
            )
    return path


@pytest.mark.parametrize("cls", [UsdCacheWriter, UsdClipCacheWriter])
def test_preview_renders_particles_and_mesh(tmp_path, cls):
    from matplotlib.image import imread

    cache = _write(tmp_path / "drop.usdc", cls)
    result = render_cache(cache, tmp_path / "pv", mp4=False, size=200)
    assert [p.name for p in result["pngs"]] == ["drop.00000.png", "drop.00001.png", "drop.00002.png"]
    img = imread(result["pngs"][1])
    assert img.shape[0] == 200 and img.shape[1] > 300  # two panels side by side
    right = img[:, img.shape[1] // 2 :, :3]
    blue = (right[..., 2] > right[..., 0] + 0.2).mean()  # the shaded blue mesh covers part of its panel
    assert 0.01 < blue < 0.6
    assert result["mp4"] is None


def test_preview_of_2d_particles_only(tmp_path):
    cache = _write(tmp_path / "flat.usda", mesh=False, frames=2, dimension=2)
    result = render_cache(cache, None, mp4=False, size=120, show="auto")
    assert len(result["pngs"]) == 2 and result["pngs"][0].parent.name == "flat_preview"
    with pytest.raises(ValueError, match="no surface mesh"):
        render_cache(cache, None, show="mesh", mp4=False)


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None, reason="needs imageio-ffmpeg ([video])")
def test_preview_writes_an_mp4(tmp_path):
    cache = _write(tmp_path / "drop.usdc")
    result = render_cache(cache, tmp_path / "pv", size=120)
    assert result["mp4"] is not None and result["mp4"].stat().st_size > 1000
    assert result["mp4"].read_bytes()[4:8] == b"ftyp"


def test_cli_preview(tmp_path, capsys):
    cache = _write(tmp_path / "drop.usdc", frames=4)
    assert (
        main(["preview", str(cache), "--out", str(tmp_path / "pv"), "--frames", "0,3", "--no-mp4", "--size", "100"])
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "pv").iterdir()) == ["drop.00000.png", "drop.00003.png"]
    assert main(["preview", str(tmp_path / "missing.usdc")]) == 2
    assert "no such cache file" in capsys.readouterr().err
    assert main(["preview", str(cache), "--frames", "a,b"]) == 2
