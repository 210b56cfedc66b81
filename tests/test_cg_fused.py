"""The GPU's CG iteration in six launches (kernels/cg_fused.py), run here on the CPU device: the host-driven and
the captured solve take the same iterates bit for bit, they solve as the plain loop does (the same iterations,
positions within round-off) also after particles left (fewer tiles), and the plan names what it launches."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import assert_same_frames, load_scene

from dropsph_warp import Simulation
from dropsph_warp.plan import step_plan
from dropsph_warp.pressure_solvers import ConjugateGradientSolver

SMALL = ["numerics.particle_spacing=5e-4", "numerics.support_ratio=2.5", "output.fps=4000.0", "numerics.step_retries=0"]
CG = ['numerics.pressure_solver="cg"', "numerics.pressure_tolerance=1e-4"]
FUSED_KERNELS = {"cg_alpha_from_partials", "cg_step_partials", "cg_check_beta_from_partials"}


def _fused(sim: Simulation) -> Simulation:
    num = sim.spec.numerics
    sim.solver.pressure_solver = ConjugateGradientSolver(
        "cpu", num.pressure_tolerance, num.pressure_max_iterations, fused=True
    )
    return sim


@pytest.mark.parametrize("mode", ["loop", "step"])
def test_fused_cg_graph_equals_fused_cg_eager(mode):
    spec = load_scene("droplet_on_plate.toml", *SMALL, *CG)
    eager = _fused(Simulation(spec, "cpu", graph=False))
    graph = _fused(Simulation(spec, "cpu", graph=True))
    graph.solver.graph_mode = mode
    assert_same_frames(eager, graph)
    assert graph.ppe_iterations_total > 0 and graph.last_step.ppe_residual <= 1e-4


def test_fused_cg_solves_as_the_plain_loop_through_a_removal():
    """The frontier impact at R/dx 8 (2176 fluid particles, 3 tiles of 1024) for 25 steps, 300 particles removed
    (2 tiles), 3 more steps: per step the plain loop's iteration count (or one off: the sums' order differs), the
    same converged residuals, positions within 1e-4 dx."""
    from benchmarks.frontier.cases import IMPACT_D0, impact_simulation
    from benchmarks.frontier.sweep import BASE

    runs = []
    for fused in (False, True):
        sim = impact_simulation(BASE, 8, "cpu")
        if fused:
            _fused(sim)
        infos = [sim.step() for _ in range(25)]
        keep = np.ones(sim.fluid_count, dtype=bool)
        keep[-300:] = False
        sim._keep_fluid(keep)
        infos += [sim.step() for _ in range(3)]
        runs.append((sim.positions(), [i.ppe_iterations for i in infos], [i.ppe_residual for i in infos]))
    (x_plain, it_plain, res_plain), (x_fused, it_fused, res_fused) = runs
    assert max(abs(a - b) for a, b in zip(it_fused, it_plain, strict=True)) <= 1
    assert max(res_fused) <= 1e-4 and max(it_fused) < 100
    assert np.abs(x_fused - x_plain).max() <= 1e-4 * (0.5 * IMPACT_D0 / 8)


def test_the_gpu_plan_names_the_fused_kernels():
    spec = load_scene("droplet_on_plate.toml", *SMALL, *CG)
    gpu = {s.name: set(s.kernels) for s in step_plan(spec, cpu=False)}
    cpu = {s.name: set(s.kernels) for s in step_plan(spec, cpu=True)}
    assert FUSED_KERNELS <= gpu["ppe_solve_cg"] and "solve_cg_step" not in gpu["ppe_solve_cg"]
    assert not FUSED_KERNELS & cpu["ppe_solve_cg"] and "solve_cg_step" in cpu["ppe_solve_cg"]
    sim = _fused(Simulation(spec, "cpu", graph=False))
    assert FUSED_KERNELS <= set(sim.solver._solver_kernel_names())
    jacobi = load_scene("droplet_on_plate.toml", *SMALL, 'numerics.pressure_solver="jacobi"')
    assert not FUSED_KERNELS & {k for s in step_plan(jacobi, cpu=False) for k in s.kernels}


def test_bench_cg_fused_runs_both_forms(tmp_path):
    from benchmarks.bench_cg_fused import bench

    out = tmp_path / "cg.json"
    result = bench([4.0], 0.1, "cpu", ["graph"], out)
    plain, fused = result["rows"]
    assert (plain["fused"], fused["fused"]) == (False, True) and plain["steps"] == fused["steps"] > 0
    assert fused["max_dx_apart"] <= 1e-4 and np.isfinite(fused["speedup"]) and out.exists()


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a GPU (the fused CG is a GPU's default)")
def test_on_a_gpu_the_fused_cg_is_the_default_and_graph_equals_eager():
    spec = load_scene("droplet_on_plate.toml", *SMALL, *CG)
    eager = Simulation(spec, "cuda:0", graph=False)
    graph = Simulation(spec, "cuda:0", graph=True)
    plain = Simulation(spec, "cuda:0", graph=False)
    num = spec.numerics
    plain.solver.pressure_solver = ConjugateGradientSolver(
        "cuda:0", num.pressure_tolerance, num.pressure_max_iterations, fused=False
    )
    assert eager.solver.pressure_solver.fused and graph.solver.pressure_solver.fused
    for sim in (eager, graph, plain):
        sim.advance_frame()
    np.testing.assert_array_equal(graph.positions(), eager.positions())
    assert graph.ppe_iterations_total == eager.ppe_iterations_total > 0
    assert np.abs(plain.positions() - eager.positions()).max() <= 1e-4 * 5e-4
