"""The PPE solvers keep the Dirichlet (free-surface) rows out of the iteration (session 25): they zero them at the
start, the cached operator and sweep then read every fluid neighbour without its flag, and the rows get p_D at the
end. So a warm start's stale value on a surface row changes nothing, the rows end at p_D exactly, and the cached
kernels give session 24's masked loops' values bit for bit (benchmarks/bench_ppe_operator.py, run here)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
from benchmarks.frontier.sweep import BASE
from dropsph_warp.pressure_solvers import ConjugateGradientSolver, JacobiSolver


@pytest.fixture(scope="module")
def impact_state():
    """The frontier impact at R/dx 6 after 0.3 D0/U (surface rows with the Laplace pressure as p_D)."""
    sim = impact_simulation(BASE, 6, "cpu")
    sim.advance(0.3 * IMPACT_D0 / impact_parameters()["U"])
    return sim


SOLVERS = {
    "cg": lambda: ConjugateGradientSolver("cpu", 1e-6, 200),
    "cg_fused": lambda: ConjugateGradientSolver("cpu", 1e-6, 200, fused=True),
    "jacobi": lambda: JacobiSolver("cpu", 1e-4, 400, 0.5, check_every=10),
    "jacobi_fixed": lambda: JacobiSolver("cpu", 1e-4, 400, 0.5, fixed_iterations=20),
}


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_stale_warm_start_on_surface_rows_changes_nothing(impact_state, name):
    solver = impact_state.solver
    op, rhs, diag = solver.operator, solver.rhs, solver.diag
    n = op.n
    surface = op.free_surface.numpy()[:n] != 0
    assert 0 < surface.sum() < n
    b = rhs.numpy()[:n]
    assert np.abs(b[surface]).max() > 0.0  # Laplace-pressure p_D on the surface rows
    warm = 0.5 * impact_state.pressure()[:n].astype(np.float32)  # half the last pressure: the solve has work
    stale = warm.copy()
    stale[surface] = np.random.default_rng(3).uniform(-5e3, 5e3, int(surface.sum()))
    results = []
    for start in (warm, stale):
        p = wp.array(start, dtype=float, device="cpu")
        res = SOLVERS[name]().solve(op, rhs, diag, p)
        results.append((res, p.numpy()))
    (r0, p0), (r1, p1) = results
    assert r0.iterations == r1.iterations and r0.iterations > 0
    assert np.array_equal(p0.view(np.int32), p1.view(np.int32))
    assert np.array_equal(p0[surface], b[surface])  # the Dirichlet rows end at p_D exactly
    if name.startswith("cg"):
        assert r0.converged
        ap = wp.zeros(n, dtype=float, device="cpu")
        p_iter = p0.copy()
        p_iter[surface] = 0.0
        op.apply(wp.array(p_iter, dtype=float, device="cpu"), ap)
        interior = ~surface
        res = b[interior] - ap.numpy()[interior]
        assert np.linalg.norm(res) <= 2e-6 * np.linalg.norm(b)


def test_engine_kernels_equal_the_masked_loops(tmp_path, monkeypatch):
    from benchmarks import bench_ppe_operator as bench

    monkeypatch.setattr(bench, "RESULTS", tmp_path)
    assert bench.main(["--device", "cpu", "--levels", "6", "--until", "0.3", "--repeats", "2", "--tag", "t"]) == 0
    import json

    rows = json.loads((tmp_path / "ppe_operator_t.json").read_text())["rows"]
    assert {r["form"] for r in rows} == {"masked", "unmasked", "engine", "jacobi-masked", "jacobi-engine"}
    assert all(r["bitwise"] for r in rows)
    assert all(r["us_per_application"] > 0 and np.isfinite(r["speedup"]) for r in rows)
    assert (tmp_path / "ppe_operator_t.png").stat().st_size > 0


def _cached_equals_recomputed(device: str, rows: bool) -> None:
    from conftest import load_scene

    from dropsph_warp import Simulation

    for solver in ('"cg"', '"jacobi"'):
        spec = load_scene(
            "droplet_on_plate.toml",
            "numerics.particle_spacing=5e-4",
            "output.fps=4000.0",
            "physics.surface_tension=0.07",
            'physics.surface_tension_model="laplace_pressure"',
            f"numerics.pressure_solver={solver}",
        )
        cached, recomputed = (Simulation(spec, device, row_kernels=rows) for _ in range(2))
        cached.solver.set_coefficient_cache(True)
        recomputed.solver.set_coefficient_cache(False)
        for _ in range(4):
            assert cached.step().dt == recomputed.step().dt
        assert cached.ppe_iterations_total == recomputed.ppe_iterations_total > 0
        np.testing.assert_array_equal(cached.positions(), recomputed.positions())
        np.testing.assert_array_equal(cached.pressure(), recomputed.pressure())


@pytest.mark.parametrize("rows", [True, False])
def test_cached_kernels_equal_the_recomputing_ones(rows):
    """The a_ij cache (row and thread forms) gives the recomputing operator's and sweep's steps bit for bit, CG
    and Jacobi."""
    _cached_equals_recomputed("cpu", rows)


@pytest.mark.cuda
@pytest.mark.parametrize("rows", [True, False])
def test_cached_kernels_equal_the_recomputing_ones_on_a_gpu(cuda_device, rows):
    """The same on a GPU: the row forms split a row among the lanes alike, the thread forms add in list order."""
    _cached_equals_recomputed(cuda_device, rows)
