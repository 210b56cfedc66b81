"""The PPE's islands: interior particle sets that no free-surface (Dirichlet) value reaches, a singular block."""

from __future__ import annotations

import numpy as np
import pytest

from dropsph_warp.ppe_islands import find_ppe_islands

DX = 1.0e-3
H = 3.0 * DX


def _block(nx=6, ny=6, nz=6):
    g = np.stack(np.meshgrid(*(np.arange(k) for k in (nx, ny, nz)), indexing="ij"), axis=-1).reshape(-1, 3)
    return g.astype(np.float64) * DX


def test_a_block_with_its_top_layer_on_the_surface_has_no_island():
    x = _block()
    fs = x[:, 1] >= 5 * DX - 1e-12
    isl = find_ppe_islands(x, fs, H)
    assert isl.count == 0 and len(isl.isolated) == 0
    assert isl.interior == int((~fs).sum()) and isl.components == 1


def test_an_interior_set_out_of_reach_of_the_surface_is_an_island_and_a_lone_one_a_zero_row():
    block = _block()
    fs = block[:, 1] >= 5 * DX - 1e-12
    far = _block(2, 2, 2) + np.array([0.05, 0.0, 0.0])  # 8 interior particles 44 dx away: no surface neighbour
    lone = np.array([[0.0, 0.05, 0.0]])  # one interior particle with no fluid neighbour at all
    x = np.concatenate([block, far, lone])
    flags = np.concatenate([fs, np.zeros(len(far) + 1, dtype=bool)])
    isl = find_ppe_islands(x, flags, H)
    assert sorted(isl.sizes.tolist()) == [1, 8]
    assert isl.isolated.tolist() == [len(x) - 1]
    assert isl.mask.sum() == 9 and not isl.mask[: len(block)].any()


def test_one_surface_particle_anchors_its_set():
    x = _block(2, 2, 2) + np.array([0.05, 0.0, 0.0])
    fs = np.zeros(len(x), dtype=bool)
    fs[0] = True
    assert find_ppe_islands(x, fs, H).count == 0


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="must be"):
        find_ppe_islands(np.zeros((4, 3)), np.zeros(3), H)
    with pytest.raises(ValueError, match="support must be > 0"):
        find_ppe_islands(np.zeros((4, 3)), np.zeros(4), 0.0)
