"""The one-pass fixed-width neighbour build (the GPU's default, session 26): row i at a place fixed by i and the
list's width, so no count pass and no scan.  It holds the count -> scan -> fill build's rows in the same order
(so every step on it is the same bit for bit), sizes itself on the host path, and on the graph path empties the
rows that did not fit and flags the step with the slots the layout needs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_scene, point_cloud

from dropsph_warp import Simulation
from dropsph_warp.kernels import step as stk
from dropsph_warp.kernels.neighbors import NEIGHBOR_SLICE
from dropsph_warp.neighbors import NeighborList, brute_force_neighbors
from dropsph_warp.plan import planned_kernels

RADIUS = 0.0012
QUERY = 777  # not a multiple of the slice: the last slice is partial


def _lists(sliced: bool, cell_grid: bool, rows: bool = False):
    two_pass, one_pass = (
        NeighborList(RADIUS, 3, "cpu", sliced=sliced, cell_grid=cell_grid, serial=False, fixed_width=fixed)
        for fixed in (False, True)
    )
    for nl in (two_pass, one_pass):
        nl.row_kernels = rows
    return two_pass, one_pass


@pytest.mark.parametrize(
    "sliced, cell_grid, rows",
    [(False, False, False), (True, False, False), (False, True, False), (True, True, False), (False, True, True)],
)
def test_fixed_width_rows_are_the_two_pass_rows_in_order(sliced, cell_grid, rows):
    pts, x = point_cloud(1000, 3, 7)
    two_pass, one_pass = _lists(sliced, cell_grid, rows)
    two_pass.build(x, QUERY)
    one_pass.build(x, QUERY)  # the first build has no width: it fills, widens and fills again
    assert one_pass.fixed and not two_pass.fixed
    assert all(np.array_equal(a, b) for a, b in zip(two_pass.rows(), one_pass.rows(), strict=True))
    np.testing.assert_array_equal(one_pass.entries(), two_pass.entries())
    assert one_pass.as_sets() == brute_force_neighbors(pts, QUERY, RADIUS)
    count = one_pass.count.numpy()
    assert count.sum() > 8 * QUERY  # real neighbourhoods
    # row i starts at i * W (compact) or in its slice's block of 32 W slots (sliced), W = the list's width
    width = one_pass.width(QUERY)
    assert width >= count.max()
    i = np.arange(QUERY)
    if sliced:
        want = i // NEIGHBOR_SLICE * NEIGHBOR_SLICE * width + i % NEIGHBOR_SLICE
    else:
        want = i * width
    np.testing.assert_array_equal(one_pass.start.numpy(), want)
    rows_padded = one_pass.padded_rows(QUERY)
    assert rows_padded == (QUERY if not sliced else 800)
    assert one_pass.total == count.max() * rows_padded == one_pass.slots_in_use()
    fill = "fill_fixed_neighbors" + ("_cells" if cell_grid else "")
    assert one_pass.kernel_names()[-2:] == [fill, "finish_fixed_rows"]


def test_fixed_width_list_widens_on_the_host_path():
    pts, x = point_cloud(1000, 3, 7)
    nl = NeighborList(RADIUS, 3, "cpu", serial=False, fixed_width=True)
    nl.build(x, QUERY)
    longest = int(nl.count.numpy().max())
    assert nl.width(QUERY) == longest + longest // 8 + 4  # the headroom of _fit
    wide = NeighborList(RADIUS * 1.3, 3, "cpu", serial=False, fixed_width=True)
    wide.index = nl.index  # too narrow for the wider support: the build widens it and fills again
    wide.build(x, QUERY)
    assert wide.width(QUERY) > nl.width(QUERY)
    assert wide.as_sets() == brute_force_neighbors(pts, QUERY, RADIUS * 1.3)


@pytest.mark.parametrize("sliced", [False, True])
def test_fixed_width_overflow_is_flagged_and_safe(sliced):
    import warp as wp

    pts, x = point_cloud(600, 3, 11)
    n = len(pts)
    nl = NeighborList(0.0015, 3, "cpu", sliced=sliced, serial=False, fixed_width=True)
    nl.build(x, n)
    count = nl.count.numpy().copy()
    longest = int(count.max())
    narrow = int(np.median(count))  # about half the rows do not fit
    nl.index = wp.zeros(nl.padded_rows(n) * narrow, dtype=wp.int32, device="cpu")
    needed = wp.zeros(1, dtype=wp.int32, device="cpu")
    flags = wp.zeros(stk.FLAG_COUNT, dtype=wp.int32, device="cpu")
    nl.build(x, n, check=(needed, flags))
    assert flags.numpy()[stk.ERROR] == stk.ERROR_NEIGHBORS
    assert needed.numpy()[0] == longest * nl.padded_rows(n)
    got = nl.count.numpy()
    np.testing.assert_array_equal(got, np.where(count > narrow, 0, count))  # the rows that did not fit: emptied
    assert (got > 0).any() and (got == 0).any()
    nl.reserve(n, int(needed.numpy()[0]))
    flags.zero_()
    nl.build(x, n, check=(needed, flags))
    assert flags.numpy()[stk.ERROR] == 0
    assert nl.as_sets() == brute_force_neighbors(pts, n, 0.0015)


SMALL = ["numerics.particle_spacing=5e-4", "output.fps=4000.0", "numerics.step_retries=0"]
SIGMA = ["physics.surface_tension=0.072", 'physics.surface_tension_model="laplace_pressure"']


def _sims(graph: bool):
    spec = load_scene("droplet_on_plate.toml", *SMALL, *SIGMA, 'physics.wetting="contact_force"')
    # sliced rows: the parallel build on the CPU (the serial one-pass build is the CPU's own)
    two_pass = Simulation(spec, "cpu", sliced_neighbors=True, graph=False)
    one_pass = Simulation(spec, "cpu", sliced_neighbors=True, graph=graph, record_launches=not graph)
    two_pass.solver.set_fixed_width_neighbors(False)
    one_pass.solver.set_fixed_width_neighbors(True)
    return spec, two_pass, one_pass


def _same_two_frames(reference: Simulation, other: Simulation) -> None:
    for _ in range(2):
        reference.advance_frame()
        other.advance_frame()
    assert other.steps == reference.steps > 4
    np.testing.assert_array_equal(other.positions(), reference.positions())
    np.testing.assert_array_equal(other.velocities(), reference.velocities())
    np.testing.assert_array_equal(other.pressure(), reference.pressure())


def test_steps_on_fixed_width_rows_equal_two_pass_rows():
    spec, two_pass, one_pass = _sims(graph=False)
    _same_two_frames(two_pass, one_pass)
    assert one_pass.solver.neighbors.fixed and not two_pass.solver.neighbors.fixed
    launched = set(one_pass.solver.launched)
    assert {"fill_fixed_neighbors", "finish_fixed_rows"} <= launched
    assert "count_neighbors" not in launched and "size_neighbor_slices" not in launched
    gpu_plan = planned_kernels(spec, True, cpu=False)
    assert {"fill_fixed_neighbors", "finish_fixed_rows"} <= gpu_plan and "count_neighbors" not in gpu_plan


def test_graph_frames_on_fixed_width_rows_widen_and_equal_eager_steps():
    import warp as wp

    _, two_pass, one_pass = _sims(graph=True)
    two_pass.advance_frame()
    one_pass.advance_frame()
    nb = one_pass.solver.neighbors
    n = one_pass.fluid_count
    # a list a few slots too narrow for the next frame's rows: the graph flags the step, the list widens, it goes on
    nb.index = wp.zeros(nb.padded_rows(n) * (int(nb.count.numpy().max()) - 3), dtype=wp.int32, device="cpu")
    nb.total = 0
    one_pass.solver._graphs.clear()
    narrow = nb.index.shape[0]
    _same_two_frames(two_pass, one_pass)
    assert one_pass.solver.neighbors.index.shape[0] > narrow


def test_a_list_past_the_int32_slot_index_is_refused():
    nl = NeighborList(RADIUS, 3, "cpu", serial=False, fixed_width=True)
    with pytest.raises(RuntimeError, match="int32 slot index"):
        nl.reserve(10, 2**31)
