"""The fast paths give the results of the plain one: the graph-replayed frame equals host-driven steps bit
for bit, the device time step equals the host formula, the neighbour list survives overflow, and the
engine reproduces the positions of the engine before the speed work (main at f316f07)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from conftest import assert_same_frames, load_scene

from dropsph_warp import Simulation
from dropsph_warp.kernels import step as stk
from dropsph_warp.neighbors import NeighborList, brute_force_neighbors

DATA = Path(__file__).parent / "data"
# no step guard: these compare the bare step (the guard in a graph: tests/test_guards.py)
# h/dx 2.5: the scene's when the old engine's reference positions (tests/data) were recorded
SMALL = ["numerics.particle_spacing=5e-4", "numerics.support_ratio=2.5", "output.fps=4000.0", "numerics.step_retries=0"]
JACOBI = ['numerics.pressure_solver="jacobi"', "numerics.pressure_max_iterations=20"]
SCENES = {
    "plain": [],
    "laplace_wetting": [
        "physics.surface_tension=0.072",
        'physics.surface_tension_model="laplace_pressure"',
        'physics.wetting="contact_force"',
    ],
    "akinci_no_solids": [
        "physics.surface_tension=0.072",
        "physics.gravity=[0.0, 0.0, 0.0]",
        "numerics.curvature_weight=0.0",
    ],
}


def _pair(overrides, no_solids=False, fixed=20):
    spec = load_scene("droplet_on_plate.toml", *SMALL, *JACOBI, *overrides)
    if no_solids:
        spec = replace(spec, solids=())
    eager = Simulation(spec, "cpu", fixed_ppe_iterations=fixed, graph=False)
    graph = Simulation(spec, "cpu", fixed_ppe_iterations=fixed, graph=True)
    return eager, graph


@pytest.mark.parametrize("case", sorted(SCENES))
def test_graph_frames_equal_eager_steps(case):
    eager, graph = _pair(SCENES[case], no_solids=case.endswith("no_solids"))
    assert_same_frames(eager, graph)


@pytest.mark.parametrize("mode", ["loop", "step", "eager"])
def test_graph_modes_equal_eager_steps(mode):
    """The frame as one graph (the step loop in capture_while; CUDA's default), a graph per step with a host
    check (the default where the device has no conditional graph nodes, this CPU included), host-driven steps
    (the last resort)."""
    eager, graph = _pair([])
    graph.solver.graph_mode = mode
    assert_same_frames(eager, graph)


def test_graph_that_cannot_be_instantiated_falls_back(monkeypatch):
    """CUDA instantiates a graph at its first launch; the H100 captured the frame loop but refused to instantiate
    it ("invalid argument"). Nothing has run then, so the frame falls back to a graph per step, same results."""
    eager, graph = _pair([])
    graph.solver.graph_mode = "loop"
    real = wp.capture_launch
    refused = []

    def launch(g, *args, **kwargs):
        if not refused:
            refused.append(g)
            raise RuntimeError("Graph creation error: Warp CUDA error 1: invalid argument")
        return real(g, *args, **kwargs)

    monkeypatch.setattr(wp, "capture_launch", launch)
    with pytest.warns(UserWarning, match="loop graph launch failed"):
        assert_same_frames(eager, graph)
    assert refused and graph.solver.graph_mode == "step"


@pytest.mark.parametrize("mode", ["loop", "step"])
def test_graph_convergence_loop_equals_host_loop(mode):
    """The Jacobi PPE to a tolerance: the device's capture_while/capture_if loop stops where the host's does."""
    eager, graph = _pair(["numerics.pressure_tolerance=1e-3", "numerics.pressure_max_iterations=45"], fixed=None)
    graph.solver.graph_mode = mode
    assert_same_frames(eager, graph)
    assert graph.last_step.ppe_iterations > 0 and math.isfinite(graph.last_step.ppe_residual)


@pytest.mark.parametrize("mode", ["loop", "step"])
def test_graph_cg_loop_equals_host_cg(mode):
    """CG with its loop, inner products, alpha and beta on the device takes the host loop's iterates (also
    nested in the frame's step loop)."""
    eager, graph = _pair(['numerics.pressure_solver="cg"', "numerics.pressure_tolerance=1e-4"], fixed=None)
    graph.solver.graph_mode = mode
    assert_same_frames(eager, graph)
    assert graph.last_step.ppe_iterations > 0 and graph.last_step.ppe_residual <= 1e-4


def test_row_kernels_equal_thread_kernels_on_cpu():
    """The GPU's row kernels (a block per particle; one lane on the CPU) sum in the thread kernels' order."""
    spec = load_scene("droplet_on_plate.toml", *SMALL, *SCENES["laplace_wetting"])
    rows, threads = Simulation(spec, "cpu", row_kernels=True), Simulation(spec, "cpu", row_kernels=False)
    for _ in range(3):
        assert rows.step().dt == threads.step().dt
    np.testing.assert_array_equal(rows.positions(), threads.positions())
    np.testing.assert_array_equal(rows.pressure(), threads.pressure())


def test_graph_grows_an_overflowing_neighbor_list():
    eager, graph = _pair([])
    eager.advance_frame()
    graph.step()
    nb = graph.solver.neighbors
    nb.index = wp.zeros(nb.total // 2, dtype=wp.int32, device="cpu")  # far too small for the next step
    nb.total = 0
    graph.advance_frame()
    assert nb.index.shape[0] > eager.solver.neighbors.total
    np.testing.assert_array_equal(graph.positions(), eager.positions())


@pytest.mark.parametrize("scheme", ["isph", "wcsph"])
def test_device_time_step_equals_host_formula(scheme):
    # WCSPH: the acoustic CFL cfl dx / (c0 + |u|) through StepLimits.sound_speed
    laplace = 'physics.surface_tension_model="laplace_pressure"'
    spec = load_scene(
        "droplet_on_plate.toml", *SMALL, "physics.surface_tension=0.05", laplace, f'numerics.scheme="{scheme}"'
    )
    sim = Simulation(spec, "cpu")
    solver = sim.solver
    rng = np.random.default_rng(5)
    maxima = wp.zeros(2, dtype=float, device="cpu")
    for speed, acc in [(0.0, 0.0), (1.0, 9.81), *rng.uniform(0.0, 50.0, size=(20, 2)), (3e3, 1e9)]:
        for cap in (math.inf, 1.3e-5, 3e-6):
            m = np.array([speed, acc], dtype=np.float32)
            maxima.assign(m)
            hs = np.zeros(stk.SCALAR_COUNT)
            hs[stk.DT_CAP] = cap
            hs[stk.DT_SCALE] = 1.0
            solver.scalars.assign(hs)
            solver.flags.zero_()
            outputs = [solver.scalars, solver.flags]
            wp.launch(stk.compute_time_step, 1, [maxima, solver._limits()], outputs, device="cpu")
            got = solver.scalars.numpy()
            want = solver.time_step_limit(float(m[0]), float(m[1]))
            dt = want
            if cap < dt:
                dt = cap
            elif cap < 2.0 * dt:
                dt = 0.5 * cap
            assert got[stk.DT] == dt and got[stk.DENSITY_DT] == max(dt, want)


def test_neighbor_overflow_is_flagged_and_safe():
    rng = np.random.default_rng(11)
    pts = rng.uniform(-0.004, 0.004, size=(600, 3))
    x = wp.array(pts.astype(np.float32), dtype=wp.vec3, device="cpu")
    nl = NeighborList(0.0015, 3, "cpu")
    want = brute_force_neighbors(pts, len(pts), 0.0015)
    total = sum(len(s) for s in want)
    nl.reserve(len(pts), total // 3)
    needed = wp.zeros(1, dtype=wp.int32, device="cpu")
    flags = wp.zeros(stk.FLAG_COUNT, dtype=wp.int32, device="cpu")
    nl.build(x, len(pts), check=(needed, flags))
    assert flags.numpy()[stk.ERROR] == stk.ERROR_NEIGHBORS and needed.numpy()[0] == total
    start, count = nl.start.numpy(), nl.count.numpy()
    assert ((count == 0) | (start + count <= nl.index.shape[0])).all()  # no row reaches past the list
    assert (count > 0).any()
    nl.reserve(len(pts), total)
    flags.zero_()
    nl.build(x, len(pts), check=(needed, flags))
    assert flags.numpy()[stk.ERROR] == 0
    assert nl.as_sets() == want


@pytest.mark.parametrize("solver", ["cg", "jacobi"])
def test_same_steps_as_engine_before_speed_work(solver):
    """Six adaptive steps of the default scene match the engine before the speed work (main at f316f07,
    generated there on this project's 2-core Xeon CPU; bit for bit on it, 1e-6 dx allowed for another CPU's
    floating-point contraction). Regenerate only when the physics of these passes changes on purpose: it
    did in session 4, when a free-surface particle's tangential wall gradient became capped by the gravity
    along that wall (0 on the floor) instead of |g| (CG: 5.9e-4 dx and 8e-4 of p from f316f07's; Jacobi
    unchanged), so ``engine_floor_cap_steps.npz`` is f316f07's six steps with that change only (the speed
    paths reproduced ``engine_f316f07_steps.npz``, in the history before this change, bit for bit)."""
    ref = np.load(DATA / "engine_floor_cap_steps.npz")
    extra = [] if solver == "cg" else ['numerics.pressure_solver="jacobi"', "numerics.pressure_max_iterations=30"]
    # h/dx 2.5: the default scene's when the reference was recorded (3.0 since session 21)
    spec = load_scene("droplet_on_plate.toml", "numerics.particle_spacing=5e-4", "numerics.support_ratio=2.5", *extra)
    sim = Simulation(spec, "cpu")
    dts = [sim.step().dt for _ in range(6)]
    dx = spec.numerics.particle_spacing
    np.testing.assert_allclose(dts, ref[f"{solver}_dt"], rtol=1e-6, atol=0)
    assert np.abs(sim.positions() - ref[f"{solver}_x"]).max() <= 1e-6 * dx
    p_ref = ref[f"{solver}_p"]
    assert np.abs(sim.pressure() - p_ref).max() <= 1e-5 * np.abs(p_ref).max()
