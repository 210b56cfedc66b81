"""The sliced neighbour layout (rows interleaved in warp-wide slices, the GPU thread kernels' default) holds
the compact layout's rows in the same order, so a step on it gives the same numbers bit for bit; its
capacity check and overflow guard work as the compact list's do; and the plan names its two kernels."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import build_into_a_third, load_scene, point_cloud

from dropsph_warp import Simulation
from dropsph_warp.kernels import step as stk
from dropsph_warp.kernels.neighbors import NEIGHBOR_SLICE
from dropsph_warp.neighbors import NeighborList, brute_force_neighbors
from dropsph_warp.plan import describe_plan, planned_kernels
from dropsph_warp.reductions import DeviceScan


@pytest.mark.parametrize("dimension", [2, 3])
def test_sliced_rows_are_the_compact_rows_in_order(dimension):
    pts, x = point_cloud(1000, dimension, 3 + dimension)
    query = 777  # not a multiple of the slice: the last slice is partial
    radius = 0.0012 if dimension == 3 else 0.0005
    compact, sliced = NeighborList(radius, dimension, "cpu"), NeighborList(radius, dimension, "cpu", sliced=True)
    compact.build(x, query)
    sliced.build(x, query)
    assert compact.stride == 1 and sliced.stride == NEIGHBOR_SLICE
    rows_c, rows_s = compact.rows(), sliced.rows()
    assert all(np.array_equal(a, b) for a, b in zip(rows_c, rows_s, strict=True))
    assert sliced.as_sets() == brute_force_neighbors(pts, query, radius)
    count = compact.count.numpy()
    assert count.sum() > 8 * query  # real neighbourhoods
    # entry m of row i sits at start[i] + 32 m; slice c starts where slice c - 1 ends; width = longest row
    start = sliced.start.numpy()
    i = np.arange(query)
    widths = [count[c : c + NEIGHBOR_SLICE].max() for c in range(0, query, NEIGHBOR_SLICE)]
    offsets = np.concatenate([[0], np.cumsum(widths)[:-1]]) * NEIGHBOR_SLICE
    np.testing.assert_array_equal(start, offsets[i // NEIGHBOR_SLICE] + i % NEIGHBOR_SLICE)
    assert sliced.total == NEIGHBOR_SLICE * sum(widths) >= compact.total == count.sum()
    assert sliced.slots_in_use() == sliced.total and compact.slots_in_use() == compact.total
    # the GPU's allocation-free scan (DeviceScan) builds the same lists
    gpu_style = NeighborList(radius, dimension, "cpu", sliced=True)
    gpu_style._scan = DeviceScan("cpu")
    gpu_style.build(x, query)
    np.testing.assert_array_equal(gpu_style.start.numpy(), start)
    assert all(np.array_equal(a, b) for a, b in zip(gpu_style.rows(), rows_s, strict=True))


def test_sliced_overflow_is_flagged_and_safe():
    pts, x = point_cloud(600, 3, 11)
    nl = NeighborList(0.0015, 3, "cpu", sliced=True)
    nl.build(x, len(pts))
    full = nl.total
    needed, flags = build_into_a_third(nl, x, len(pts), full)
    assert flags.numpy()[stk.ERROR] == stk.ERROR_NEIGHBORS and needed.numpy()[0] == full
    start, count = nl.start.numpy(), nl.count.numpy()
    last_entry = start + (count - 1) * NEIGHBOR_SLICE
    assert ((count == 0) | (last_entry < nl.index.shape[0])).all()  # no row reaches past the list
    assert (count > 0).any() and (count == 0).any()
    nl.reserve(len(pts), full)
    flags.zero_()
    nl.build(x, len(pts), check=(needed, flags))
    assert flags.numpy()[stk.ERROR] == 0
    assert nl.as_sets() == brute_force_neighbors(pts, len(pts), 0.0015)


# every neighbour pass of the ISPH step: geometry, free surface, viscosity, Laplace surface tension with the
# wall images, the contact force, adhesion, PPE (Jacobi and CG), correction, wall guard, shifting
SMALL = ["numerics.particle_spacing=5e-4", "output.fps=4000.0", "numerics.step_retries=0"]
SIGMA = ["physics.surface_tension=0.072", 'physics.surface_tension_model="laplace_pressure"']
CASES = {
    "images_jacobi": [*SIGMA, 'physics.wetting="contact_angle"', 'numerics.pressure_solver="jacobi"'],
    "contact_force_adhesion_cg": [*SIGMA, 'physics.wetting="contact_force"', "solid.0.adhesion=0.3"],
    "akinci_no_solids": [
        "physics.surface_tension=0.072",
        'physics.surface_tension_model="akinci2013"',
        "numerics.curvature_weight=0.1",
    ],
}


def _same_two_frames(reference: Simulation, other: Simulation) -> None:
    for _ in range(2):
        reference.advance_frame()
        other.advance_frame()
    assert other.steps == reference.steps > 4
    np.testing.assert_array_equal(other.positions(), reference.positions())


@pytest.mark.parametrize("case", sorted(CASES))
def test_step_on_sliced_rows_equals_compact_rows(case):
    spec = load_scene("droplet_on_plate.toml", *SMALL, *CASES[case])
    if case.endswith("no_solids"):
        spec = replace(spec, solids=(), physics=replace(spec.physics, gravity=(0.0, 0.0, 0.0)))
    compact = Simulation(spec, "cpu", sliced_neighbors=False, graph=False)
    sliced = Simulation(spec, "cpu", sliced_neighbors=True, record_launches=True, graph=False)
    _same_two_frames(compact, sliced)
    np.testing.assert_array_equal(sliced.velocities(), compact.velocities())
    np.testing.assert_array_equal(sliced.pressure(), compact.pressure())
    assert sliced.solver.neighbors.total >= compact.solver.neighbors.total
    launched = set(sliced.solver.launched)
    assert {"size_neighbor_slices", "start_neighbor_slices"} <= launched <= planned_kernels(spec, True)


def test_graph_frames_on_sliced_rows_equal_compact_eager_steps():
    spec = load_scene("droplet_on_plate.toml", *SMALL, *CASES["images_jacobi"])
    eager = Simulation(spec, "cpu", sliced_neighbors=False, graph=False)
    graph = Simulation(spec, "cpu", sliced_neighbors=True, graph=True)
    _same_two_frames(eager, graph)
    np.testing.assert_array_equal(graph.velocities(), eager.velocities())


def test_layout_choice_and_plan():
    spec = load_scene("droplet_on_plate.toml", *SMALL)
    sim = Simulation(spec, "cpu")
    assert not sim.solver.neighbors.sliced  # the CPU keeps compact rows (one thread walks a row alone)
    sim.solver.set_sliced_neighbors(True)
    assert sim.solver.neighbors.sliced
    sim.solver.set_sliced_neighbors(None)
    assert not sim.solver.neighbors.sliced
    assert "size_neighbor_slices" not in planned_kernels(spec)
    assert {"size_neighbor_slices", "start_neighbor_slices"} <= planned_kernels(spec, True)
    assert "start_neighbor_slices" in describe_plan(spec)
