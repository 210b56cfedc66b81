"""CellGrid (kernels only, for a CUDA frame loop) gives the wp.HashGrid neighbour rows entry for entry:
the same rows in the same order, compact and sliced, any table size, negative coordinates included."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_lists, build_into_a_third, load_scene, point_cloud

from dropsph_warp import Simulation
from dropsph_warp.cell_grid import CellGrid
from dropsph_warp.kernels import cell_grid as ck
from dropsph_warp.kernels import step as stk
from dropsph_warp.neighbors import NeighborList, brute_force_neighbors


@pytest.mark.parametrize("dimension", [2, 3])
@pytest.mark.parametrize("sliced", [False, True])
@pytest.mark.parametrize("grid_dim", [None, 7, 3])
def test_cell_grid_rows_are_the_hash_grid_rows_in_order(dimension, sliced, grid_dim):
    pts, x = point_cloud(1100, dimension, 2 * dimension + 1, snap=3e-4)
    radius = 0.0012 if dimension == 3 else 0.0006
    kw = {"grid_dim": grid_dim, "sliced": sliced, "serial": False}
    hashed, cells = (
        NeighborList(radius, dimension, "cpu", **kw),
        NeighborList(radius, dimension, "cpu", cell_grid=True, **kw),
    )
    assert cells.kernel_names()[:4] == ["bin_points", "array_scan", "scatter_points", "order_cell_points"]
    for rows in (1100, 777):
        hashed.build(x, rows)
        cells.build(x, rows)
        assert_same_lists(hashed, cells)
    assert cells.as_sets() == brute_force_neighbors(pts, 777, radius)


def test_cells_hold_their_points_in_index_order():
    pts, x = point_cloud(3000, 3, 9, snap=3e-4)
    grid = CellGrid(5, 5, 5, "cpu")  # 125 slots: many cells alias into each
    grid.build(x, 0.0009)
    start, count, points = grid.cell_start.numpy(), grid.cell_count.numpy(), grid.cell_points.numpy()
    assert count.sum() == 3000 and sorted(points.tolist()) == list(range(3000))
    inv = np.float32(1.0) / np.float32(0.0009)  # float32 1 / width, then float32 products, as Warp does
    cell = np.floor(pts.astype(np.float32) * inv).astype(int) % 5
    slot = cell[:, 2] * 25 + cell[:, 1] * 5 + cell[:, 0]
    for s in range(125):
        members = points[start[s] : start[s] + count[s]]
        np.testing.assert_array_equal(members, np.flatnonzero(slot == s))  # ascending index, the slot's points


def test_cell_grid_overflow_is_flagged_like_the_hash_grid():
    pts, x = point_cloud(600, 3, 17, snap=3e-4)
    nl = NeighborList(0.0015, 3, "cpu", cell_grid=True)
    nl.build(x, len(pts))
    full = nl.total
    needed, flags = build_into_a_third(nl, x, len(pts), full)
    assert flags.numpy()[stk.ERROR] == stk.ERROR_NEIGHBORS and needed.numpy()[0] == full
    count = nl.count.numpy()
    assert ((count == 0) | (nl.start.numpy() + count <= full // 3)).all() and (count == 0).any()


@pytest.mark.parametrize("estimator", ["surface_layer", "wide_normal"])
@pytest.mark.parametrize("mode", ["loop", "step"])
def test_frame_loop_on_the_cell_grid_equals_hash_grid_steps(mode, estimator):
    """What a CUDA frame loop runs (run_frame switches to the cell grid there): the whole frame captured with
    the cell grid inside the loop gives the host-driven hash-grid steps bit for bit (CG, wall images; with the
    wide-normal curvature also its support-2h query, compute_wide_normals_cells against the HashGrid form)."""
    spec = load_scene(
        "droplet_on_plate.toml",
        "numerics.particle_spacing=5e-4",
        "output.fps=4000.0",
        "numerics.step_retries=0",
        "physics.surface_tension=0.072",
        'physics.wetting="contact_angle"',
        f'numerics.curvature_estimator="{estimator}"',
    )
    eager, graph = Simulation(spec, "cpu"), Simulation(spec, "cpu", graph=True)
    graph.solver.set_cell_grid(True)
    assert graph.solver.neighbors.cell_grid and not eager.solver.neighbors.cell_grid
    graph.solver.graph_mode = mode
    for _ in range(2):
        eager.advance_frame()
        graph.advance_frame()
    assert graph.steps == eager.steps > 4
    np.testing.assert_array_equal(graph.positions(), eager.positions())
    np.testing.assert_array_equal(graph.pressure(), eager.pressure())


@pytest.mark.parametrize("sliced", [False, True])
def test_cell_grid_row_kernels_build_the_thread_kernels_lists(sliced):
    """count/fill_neighbors_cells as row kernels (the GPU's small scenes: the query's cells in runs, one per lane,
    entries placed by a tile scan of the lanes' counts): on the CPU, a block of one lane, the lists are the thread
    form's, entry for entry, and an overflowing row is emptied the same way."""
    pts, x = point_cloud(900, 3, 23, snap=3e-4)
    lists = []
    for rows in (False, True):
        nl = NeighborList(0.0012, 3, "cpu", cell_grid=True, sliced=sliced, serial=False)
        nl.row_kernels = rows
        nl.build(x, 700)
        lists.append(nl)
    assert_same_lists(*lists)
    assert lists[1].as_sets() == brute_force_neighbors(pts, 700, 0.0012)
    full = lists[0].total
    flagged = [build_into_a_third(nl, x, 700, full) for nl in lists]
    assert [int(f[0].numpy()[0]) for f in flagged] == [full, full]
    np.testing.assert_array_equal(lists[0].count.numpy(), lists[1].count.numpy())


def test_row_build_is_checked_once_and_falls_back_on_a_mismatch(monkeypatch):
    pts, x = point_cloud(500, 3, 29, snap=3e-4)
    good = NeighborList(0.0012, 3, "cpu", cell_grid=True, serial=False)
    good.row_kernels = True
    assert good.check_row_build(x, 400) and good.check_row_build(x, 400)  # agrees (one lane), checked once

    bad = NeighborList(0.0012, 3, "cpu", cell_grid=True, serial=False)
    bad.row_kernels = True
    launch = bad._launch

    def corrupting(kernel, n, inputs, outputs):  # a row form that would write another list
        launch(kernel, n, inputs, outputs)
        if bad._rows_in_use() and kernel is ck.fill_neighbors_cells:
            idx = bad.index.numpy()
            idx[[0, 1]] = idx[[1, 0]]
            bad.index.assign(idx)

    monkeypatch.setattr(bad, "_launch", corrupting)
    with pytest.warns(RuntimeWarning, match="row kernels gave other lists"):
        assert not bad.check_row_build(x, 400)
    assert not bad._rows_in_use()
    bad.build(x, 400)
    assert bad.as_sets() == brute_force_neighbors(pts, 400, 0.0012)
