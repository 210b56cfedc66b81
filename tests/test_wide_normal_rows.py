"""The wide-normal colour gradient's row kernels (session 20: a block of lanes per particle splits the ~3400
candidates of the support-2h query in 3D; the GPU's small scenes) sum in the thread kernels' order on the CPU,
where a block is one lane: the HashGrid form host-driven and the CellGrid form inside a frame loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import ESCAPE_2D, load_scene

from dropsph_warp import Simulation
from dropsph_warp.kernels.curvature import lane_offset

WIDE = [
    "numerics.particle_spacing=5e-4",
    "output.fps=4000.0",
    "numerics.step_retries=0",
    "physics.surface_tension=0.072",
    'physics.surface_tension_model="laplace_pressure"',
    'physics.wetting="contact_angle"',
    'numerics.curvature_estimator="wide_normal"',
]


def _wide(sim) -> np.ndarray:
    return next(t.wide_normals for t in sim.solver.terms if getattr(t, "wide_normals", None) is not None).numpy()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cell_grid", [False, True])
def test_wide_normal_row_kernels_equal_thread_kernels_on_cpu(cell_grid, dim):
    """Also the CellGrid form's skipped cells (wholly beyond the wide support, session 22): the same sums; in 2D the
    z span wraps the one-cell table, where nothing may be skipped by z."""
    spec = load_scene("droplet_on_plate.toml", *WIDE, *(ESCAPE_2D[1:] if dim == 2 else []))
    threads = Simulation(spec, "cpu", row_kernels=False)
    rows = Simulation(spec, "cpu", graph=cell_grid, row_kernels=True)
    if cell_grid:
        rows.solver.set_cell_grid(True)  # what a CUDA frame loop runs: compute_wide_normals_cells
        rows.solver.graph_mode = "loop"
    for _ in range(2):
        threads.advance_frame()
        rows.advance_frame()
    assert rows.steps == threads.steps > 4
    assert np.abs(_wide(threads)).max() > 0  # the wide normals were computed
    np.testing.assert_array_equal(_wide(rows), _wide(threads))
    np.testing.assert_array_equal(rows.positions(), threads.positions())
    np.testing.assert_array_equal(rows.pressure(), threads.pressure())


def test_wide_normal_cell_rows_equal_hash_grid_rows_on_cuda(cuda_device):
    """On a GPU a block has many lanes: the CellGrid row form (each lane jumps to its own candidates of each cell,
    session 22) must give the HashGrid row form's partial sums, bit for bit, so a frame loop is the host step."""
    spec = load_scene("droplet_on_plate.toml", *WIDE)
    hashed = Simulation(spec, cuda_device, graph=False, row_kernels=True)  # host-driven: wp.HashGrid
    cells = Simulation(spec, cuda_device, graph=True, row_kernels=True)  # a CUDA frame loop bins with a CellGrid
    for _ in range(2):
        hashed.advance_frame()
        cells.advance_frame()
    assert cells.solver.graph_mode == "loop" and cells.solver.neighbors.cell_grid
    assert cells.steps == hashed.steps > 4
    assert np.abs(_wide(hashed)).max() > 0
    np.testing.assert_array_equal(_wide(cells), _wide(hashed))
    np.testing.assert_array_equal(cells.positions(), hashed.positions())


@wp.kernel
def _lanes_of_cells(
    cell_count: wp.array(dtype=wp.int32), stride: int, lane_of: wp.array(dtype=wp.int32), hits: wp.array(dtype=int)
):
    # one thread plays every lane of a block: each lane takes its candidates cell by cell as the CellGrid row form
    lane = wp.tid()
    k = int(0)
    for c in range(cell_count.shape[0]):
        for m in range(k + lane_offset(k, lane, stride), k + cell_count[c], stride):
            lane_of[m] = lane
            wp.atomic_add(hits, m, 1)
        k += cell_count[c]


@pytest.mark.parametrize("stride", [1, 3, 32, 64])
def test_lane_offset_gives_each_candidate_to_lane_k_mod_block_dim(stride):
    """The CellGrid row form's jump to a lane's candidates (a block of many lanes on a GPU only) hands the query's
    k-th candidate to lane k % block_dim, as the HashGrid form's walk over the whole query does, and each once."""
    counts = np.random.default_rng(7).integers(0, 40, size=125).astype(np.int32)  # 5^3 cells, empty ones too
    total = int(counts.sum())
    lane_of = wp.full(total, -1, dtype=wp.int32, device="cpu")
    hits = wp.zeros(total, dtype=int, device="cpu")
    wp.launch(_lanes_of_cells, dim=stride, inputs=[wp.array(counts, device="cpu"), stride, lane_of, hits], device="cpu")
    np.testing.assert_array_equal(hits.numpy(), 1)
    np.testing.assert_array_equal(lane_of.numpy(), np.arange(total) % stride)
