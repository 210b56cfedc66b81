"""The allocation-free scan and dot product (a GPU's captured frame loop holds them; dropsph_warp/reductions.py)
equal numpy's, on the CPU device, across tile boundaries and past one block of tile totals."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from dropsph_warp.kernels.reductions import REDUCE_TILE
from dropsph_warp.reductions import DeviceDot, DeviceScan

# empty, one, a tile -1 / exact / +1, several tiles, more than REDUCE_TILE tiles (the totals' scan loops)
SIZES = [0, 1, REDUCE_TILE - 1, REDUCE_TILE, REDUCE_TILE + 1, 7 * REDUCE_TILE + 5, REDUCE_TILE * REDUCE_TILE + 77]


@pytest.mark.parametrize("n", SIZES)
def test_device_scan_equals_numpy(n):
    values = np.random.default_rng(n).integers(0, 90, size=n).astype(np.int32)
    a = wp.array(values, dtype=wp.int32, device="cpu")
    out = wp.full(n, -1, dtype=wp.int32, device="cpu")
    scan = DeviceScan("cpu")
    scan.exclusive(a, out)
    want = np.concatenate([[0], np.cumsum(values)[:-1]]).astype(np.int32) if n else values
    np.testing.assert_array_equal(out.numpy(), want)
    scan.exclusive(a, out)  # buffers reused: the same again
    np.testing.assert_array_equal(out.numpy(), want)


@pytest.mark.parametrize("n", SIZES)
def test_device_dot_equals_numpy(n):
    rng = np.random.default_rng(100 + n)
    x, y = rng.normal(size=n).astype(np.float32), rng.normal(size=n).astype(np.float32)
    out = wp.full(1, 123.0, dtype=float, device="cpu")
    dot = DeviceDot("cpu")
    dot(wp.array(x, dtype=float, device="cpu"), wp.array(y, dtype=float, device="cpu"), out)
    want = float(np.dot(x.astype(np.float64), y.astype(np.float64)))
    assert abs(float(out.numpy()[0]) - want) <= 1e-6 * max(1.0, float(np.abs(x * y).sum()))


DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])  # the GPU the fix is for, where there is one


@pytest.mark.parametrize("device", DEVICES)
def test_device_dot_and_scan_after_the_arrays_shrank(device):
    """The buffers keep a longer call's tile sums / totals past this call's tiles once n shrinks (particles left the
    domain); only this call's may enter the result. Until session 23 the dot added them in: the frontier impact at
    R/dx 32 fell from 135 to 134 tiles at 1.15 D0/U and every CG inner product carried the stale term after."""
    rng = np.random.default_rng(7)
    dot, scan = DeviceDot(device), DeviceScan(device)
    out = wp.zeros(1, dtype=float, device=device)
    for n in (3 * REDUCE_TILE + 5, 2 * REDUCE_TILE + 3, REDUCE_TILE + 500, 700):
        x, y = rng.normal(size=n).astype(np.float32), rng.normal(size=n).astype(np.float32)
        dot(wp.array(x, dtype=float, device=device), wp.array(y, dtype=float, device=device), out)
        want = float(np.dot(x.astype(np.float64), y.astype(np.float64)))
        assert abs(float(out.numpy()[0]) - want) <= 1e-6 * max(1.0, float(np.abs(x * y).sum())), n
        values = rng.integers(0, 90, size=n).astype(np.int32)
        scanned = wp.full(n, -1, dtype=wp.int32, device=device)
        scan.exclusive(wp.array(values, dtype=wp.int32, device=device), scanned)
        np.testing.assert_array_equal(scanned.numpy(), np.concatenate([[0], np.cumsum(values)[:-1]]).astype(np.int32))


def test_cg_with_the_gpu_dot_after_particles_left_matches_the_host_dot():
    """The engine's CG with the GPU's dot product (run on the CPU device) through a removal that drops the tile
    count (2176 -> 1876 fluid particles: 3 -> 2 tiles): the same iterations and residuals as with the host's
    ``array_inner``, positions within 1e-4 dx. With the stale tile sum (before session 23) the first solve after
    the removal hit the 500-iteration cap at a relative residual of 1.3e-3 and the positions parted by 1.2 dx."""
    from benchmarks.frontier.cases import IMPACT_D0, impact_simulation
    from benchmarks.frontier.sweep import GRAPH

    runs = []
    for gpu_dot in (False, True):
        sim = impact_simulation(GRAPH, 8, "cpu")
        if gpu_dot:
            dots = sim.solver.pressure_solver.dots
            dots.into, dots.cpu = DeviceDot("cpu"), False
        for _ in range(30):
            sim.step()
        keep = np.ones(sim.fluid_count, dtype=bool)
        keep[-300:] = False
        sim._keep_fluid(keep)
        infos = [sim.step() for _ in range(3)]
        runs.append((sim.positions(), [i.ppe_iterations for i in infos], [i.ppe_residual for i in infos]))
    (x_host, it_host, res_host), (x_gpu, it_gpu, res_gpu) = runs
    assert it_gpu == it_host and max(it_gpu) < 100
    np.testing.assert_allclose(res_gpu, res_host, rtol=1e-3)
    assert np.abs(x_gpu - x_host).max() <= 1e-4 * (0.5 * IMPACT_D0 / 8)
