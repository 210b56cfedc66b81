"""The CPU's one-pass neighbour build (``build_neighbors_serial``) gives the count -> scan -> fill build's
rows, starts and order exactly, flags overflow the same way, and the hash grid's size does not change the
rows or their order."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_lists, build_into_a_third, point_cloud

from dropsph_warp.kernels import step as stk
from dropsph_warp.neighbors import NeighborList, brute_force_neighbors


@pytest.mark.parametrize("dimension", [2, 3])
def test_serial_build_equals_count_scan_fill(dimension):
    pts, x = point_cloud(1200, dimension, 5 + dimension)
    radius = 0.0012 if dimension == 3 else 0.0005
    serial, parallel = NeighborList(radius, dimension, "cpu"), NeighborList(radius, dimension, "cpu", serial=False)
    assert serial.serial and not parallel.serial
    assert serial.kernel_names() == ["build_neighbors_serial"]
    assert parallel.kernel_names() == ["count_neighbors", "array_scan", "fill_neighbors"]
    for rows in (1200, 901, 0):  # every particle, a prefix (walls as non-rows), none
        serial.build(x, rows)
        parallel.build(x, rows)
        assert_same_lists(serial, parallel)
    serial.build(x, 901)
    assert serial.as_sets() == brute_force_neighbors(pts, 901, radius)
    assert serial.count.numpy().sum() > 8 * 901


def test_serial_build_grows_the_list_and_flags_overflow_like_the_fill():
    pts, x = point_cloud(700, 3, 13)
    serial, parallel = NeighborList(0.0015, 3, "cpu"), NeighborList(0.0015, 3, "cpu", serial=False)
    serial.build(x, len(pts))  # host path: starts empty, grows, rebuilds
    full = serial.total
    assert serial.index.shape[0] >= full > 0
    assert serial.as_sets() == brute_force_neighbors(pts, len(pts), 0.0015)
    needed, flags = {}, {}
    for key, nl in (("s", serial), ("p", parallel)):
        needed[key], flags[key] = build_into_a_third(nl, x, len(pts), full)
        assert flags[key].numpy()[stk.ERROR] == stk.ERROR_NEIGHBORS
        assert needed[key].numpy()[0] == full
    np.testing.assert_array_equal(serial.count.numpy(), parallel.count.numpy())  # the same rows emptied
    np.testing.assert_array_equal(serial.index.numpy(), parallel.index.numpy())
    start, count = serial.start.numpy(), serial.count.numpy()
    assert ((count == 0) | (start + count <= full // 3)).all() and (count == 0).any() and (count > 0).any()
    serial.reserve(len(pts), full)
    flags["s"].zero_()
    serial.build(x, len(pts), check=(needed["s"], flags["s"]))
    assert flags["s"].numpy()[stk.ERROR] == 0
    assert serial.as_sets() == brute_force_neighbors(pts, len(pts), 0.0015)


@pytest.mark.parametrize("grid_dim", [3, 7, 40])
def test_grid_size_does_not_change_rows_or_their_order(grid_dim):
    pts, x = point_cloud(900, 3, 21)
    reference, small = NeighborList(0.0012, 3, "cpu"), NeighborList(0.0012, 3, "cpu", grid_dim=grid_dim)
    reference.build(x, 800)
    small.build(x, 800)
    assert_same_lists(reference, small)
