"""Guards that stop a run cleanly: non-finite state and time-step collapse name the step, time and particles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import SCENES

import dropsph_warp as dw
from dropsph_warp.errors import InputError


def _sim():
    return dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml", device="cpu", overrides=["numerics.particle_spacing=5e-4"]
    )


def test_non_finite_velocity_stops_with_step_time_and_ids():
    sim = _sim()
    sim.step()
    v = sim.velocities()
    v[7] = np.nan
    sim.set_velocities(np.nan_to_num(v, nan=0.0))  # set_velocities refuses NaN itself
    with pytest.raises(ValueError, match="finite"):
        sim.set_velocities(v)
    sim._state.particle_v.assign(v.astype(np.float32))  # corrupt the state behind the API's back
    x_before = sim.positions()
    with pytest.raises(dw.SimulationError, match=r"step 2 at t = .* non-finite .* 1 particle\(s\); first ids \[7\]"):
        sim.step()
    assert np.array_equal(sim.positions(), x_before)  # the last good state is kept
    assert sim.steps == 1


def test_time_step_collapse_is_reported():
    sim = dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml",
        device="cpu",
        overrides=["numerics.particle_spacing=5e-4", "numerics.dt_min=1e-3", "numerics.dt_max=2e-3"],
    )
    with pytest.raises(dw.SimulationError, match=r"step 1 at t = 0 s: time step .* fell below numerics.dt_min"):
        sim.step()


def test_a_stopped_run_keeps_its_completed_frames(tmp_path, monkeypatch):
    from dropsph_warp.io.usd_checks import read_frames, validate_cache
    from dropsph_warp.runner import run_scene
    from dropsph_warp.simulation import Simulation

    out = tmp_path / "stopped.usda"
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml", ["numerics.particle_spacing=5e-4", "output.frames=5", f'output.path="{out}"']
    )
    real = Simulation.advance_frame

    def failing(self, callback=None):
        if self.frame == 2:
            raise dw.SimulationError("injected failure")
        return real(self, callback)

    monkeypatch.setattr(Simulation, "advance_frame", failing)
    with pytest.raises(dw.SimulationError, match="injected"):
        run_scene(spec, device="cpu", progress=False)
    assert validate_cache(out, velocity_rtol=None) == []
    assert [f["frame"] for f in read_frames(out)] == [0, 1, 2]
    assert out.with_name("stopped.metrics.json").exists()


# -- the step guard: reject, restore, retry ------------------------------------------------------------------------


def _guarded(*overrides, retries=2, graph=False):
    return dw.Simulation.from_scene(
        SCENES / "droplet_on_plate.toml",
        device="cpu",
        # h/dx 2.5 (the scene's until session 21): the PPE-iteration and displacement limits below are set for it
        overrides=[
            "numerics.particle_spacing=5e-4",
            "numerics.support_ratio=2.5",
            f"numerics.step_retries={retries}",
            *overrides,
        ],
        graph=graph,
    )


def _assert_same_guarded_run(host, graph):
    assert graph.guard.counters.to_dict() == host.guard.counters.to_dict()
    assert graph.guard.scale == host.guard.scale
    assert graph.steps == host.steps and graph.ppe_iterations_total == host.ppe_iterations_total
    for field in ("positions", "velocities", "pressure"):
        np.testing.assert_array_equal(getattr(graph, field)(), getattr(host, field)())


def test_frame_graph_retries_an_unconverged_ppe_as_the_host_guard_does():
    """In a frame graph the guard's decisions run on the device (kernels/guards.py guard_decide): a rejected
    attempt is not committed and the step is redone at half dt. With the PPE held to 8 CG iterations one step of
    the first two frames misses the tolerance and is retried; the graph takes the host guard's steps bit for bit."""
    host, graph = (_guarded("numerics.pressure_max_iterations=8", graph=g) for g in (False, True))
    for sim in (host, graph):
        sim.step()  # the graph's first step runs on the host anyway (it compiles and allocates)
    assert graph.guard.counters.retries == 0  # so the retry below happens inside the graph
    for sim in (host, graph):
        sim.advance_frame()
        sim.advance_frame()
    assert host.guard.counters.rejected["ppe_not_converged"] >= 1
    _assert_same_guarded_run(host, graph)


def test_frame_graph_backs_off_a_velocity_jump_as_the_host_guard_does(monkeypatch):
    """A displacement limit far below the CFL step (0.005 dx) makes the guard reject velocity jumps and grow the
    dt back between them; the graph (its limit taken at capture) and the host guard agree on every step."""
    import dropsph_warp.frame_graph as fg
    import dropsph_warp.guards as guards

    monkeypatch.setattr(guards, "MAX_STEP_DISPLACEMENT", 0.005)
    monkeypatch.setattr(fg, "MAX_STEP_DISPLACEMENT", 0.005)
    host, graph = _guarded(retries=4), _guarded(retries=4, graph=True)
    for sim in (host, graph):
        sim.advance_frame()
    assert host.guard.counters.rejected["velocity_jump"] > 0
    _assert_same_guarded_run(host, graph)


def test_unconverged_ppe_is_retried_from_the_untouched_input_state():
    """Two retries at half dt each, then the third attempt is accepted and counted; it equals, bit for bit, a
    plain step of that dt from the same state (the input state and the lagged gradient were restored)."""
    a, b = _guarded(retries=2), _guarded(retries=0)
    for _ in range(2):  # converged steps: both runs take the same adaptive steps
        assert a.step().dt == b.step().dt
    assert a.guard.counters.retries == 0
    for sim in (a, b):
        sim.solver.pressure_solver.max_iterations = 1  # the PPE cannot converge in one CG iteration
    info = a.step()
    assert a.guard.counters.rejected["ppe_not_converged"] == 2
    assert a.guard.counters.accepted_failing["ppe_not_converged"] == 1
    b.step(dt=info.dt)
    assert np.array_equal(a.positions(), b.positions())
    assert np.array_equal(a.pressure(), b.pressure())
    assert a.steps == b.steps == 3 and a.time == b.time
    assert a.guard.scale == 0.25 * 1.25  # the controller keeps the backed-off dt and grows it back


def test_a_retry_right_after_particles_were_removed():
    """Removing particles makes the next step reallocate the solver's scratch; its retry must start from the
    same (zeroed) lagged arrays as the failed attempt (found by the stress grid)."""
    a, b = (
        _guarded(
            "scene.dimension=2",
            "domain.lower=[-0.004, 0.0]",
            "domain.upper=[0.004, 0.008]",
            "physics.gravity=[0.0, 0.0]",
            "fluid.0.center=[0.0, 0.004]",
            "fluid.0.velocity=[2.0, 0.0]",
            "solid.0.point=[0.0, 0.0]",
            "solid.0.normal=[0.0, 1.0]",
            retries=r,
        )
        for r in (2, 0)
    )
    for sim in (a, b):
        while sim.remove_escaped() == 0:
            sim.step()
        sim.solver.pressure_solver.max_iterations = 1
    info = a.step()
    assert a.guard.counters.rejected["ppe_not_converged"] == 2
    b.step(dt=info.dt)
    assert np.array_equal(a.positions(), b.positions())


def test_forced_dt_ten_times_the_cfl_limit_is_backed_off():
    """dt = 10x the CFL limit of the 1 m/s impact moves particles 2.5 dx per step: rejected as a velocity jump
    twice, accepted at a quarter (0.625 dx)."""
    sim = _guarded(retries=4)
    dx = 5e-4
    forced = 10 * 0.25 * dx / 1.0
    info = sim.step(dt=forced)
    assert info.dt == forced * 0.25
    assert sim.guard.counters.rejected == {"ppe_not_converged": 0, "non_finite": 0, "velocity_jump": 2}
    assert np.abs(sim.velocities()).max() * info.dt <= dx


def test_non_finite_step_output_stops_after_the_retries_and_keeps_the_input():
    """A finite state stepped with an absurd forced dt (1e30 s) overflows float32 positions: every attempt is
    non-finite, so the run stops naming the step, time and particles, and keeps the input state."""
    sim = _guarded(retries=2)
    sim.step()
    x_before = sim.positions()
    with pytest.raises(
        dw.SimulationError,
        match=r"step 2 at t = .* s: non-finite position, velocity or pressure in \d+ particle\(s\) after the step; "
        r"first ids \[0, 1, 2, .*\] \(also after 2 retries down to dt = 2.500e\+29 s\)",
    ):
        sim.step(dt=1e30)
    assert sim.guard.counters.rejected["non_finite"] == 2
    assert np.array_equal(sim.positions(), x_before) and sim.steps == 1


def test_particles_leaving_the_domain_are_removed_counted_and_reported(tmp_path):
    from dropsph_warp.runner import run_scene

    out = tmp_path / "escape.usda"
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml",
        [
            "numerics.particle_spacing=5e-4",
            "scene.dimension=2",
            "domain.lower=[-0.004, 0.0]",
            "domain.upper=[0.004, 0.008]",
            "physics.gravity=[0.0, 0.0]",
            "fluid.0.center=[0.0, 0.004]",
            "fluid.0.velocity=[2.0, 0.0]",
            "solid.0.point=[0.0, 0.0]",
            "solid.0.normal=[0.0, 1.0]",
            "output.frames=2",
            f'output.path="{out}"',
        ],
    )
    result = run_scene(spec, device="cpu", progress=False)
    assert 0 < result.removed_particles
    import json

    frames = json.loads(out.with_name("escape.metrics.json").read_text())["frames"]
    removed = [f["removed_particles"] for f in frames]
    assert removed[0] == 0 and removed[-1] == result.removed_particles
    assert frames[0]["n_particles"] - frames[-1]["n_particles"] == result.removed_particles


# -- overlaps at the start --------------------------------------------------------------------------------------------

TWO_DROPS_2D = [
    "scene.dimension=2",
    "numerics.particle_spacing=5e-4",
    "domain.lower=[-0.008, 0.0]",
    "domain.upper=[0.008, 0.008]",
    "physics.gravity=[0.0, -9.81]",
    "fluid.0.center=[-0.0015, 0.004]",
    "fluid.0.radius=0.0015",
    "fluid.0.velocity=[0.0, 0.0]",
    "solid.0.point=[0.0, 0.0]",
    "solid.0.normal=[0.0, 1.0]",
]


def _two_drops(second_center, mode):
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml", TWO_DROPS_2D + [f'numerics.initial_overlap="{mode}"']
    )
    second = replace(spec.fluids[0], name="drop2", center=(*second_center, 0.0))
    return replace(spec, fluids=(spec.fluids[0], second))


def test_overlapping_bodies_built_through_the_api_are_an_input_error_by_default():
    """The parser refuses overlapping bodies in a file; a spec assembled in Python (dataclasses.replace) skips
    it, and the particle-level check before the first step reports them instead."""
    spec = _two_drops((0.001, 0.004), "error")  # circles of r = 1.5 mm whose centres are 2.5 mm apart
    with pytest.raises(InputError) as err:
        dw.Simulation(spec, "cpu")
    msg = str(err.value)
    assert 'numerics.initial_overlap = "error"' in msg and "within 0.5 dx of another fluid particle" in msg
    assert 'numerics.initial_overlap = "remove"' in msg and len(msg.splitlines()) == 1


def test_overlapping_drop_and_wall_are_resolved_before_the_first_step():
    spec = dw.SceneSpec.from_toml(
        SCENES / "droplet_on_plate.toml",
        TWO_DROPS_2D
        + ['numerics.initial_overlap="remove"', "fluid.0.center=[0.0, 0.001]", "domain.lower=[-0.008, -0.002]"],
    )
    full = dw.Simulation(replace(spec, solids=()), "cpu").fluid_count
    sim = dw.Simulation(spec, "cpu")
    assert sim.initial_overlap_removed > 0 and sim.fluid_count == full - sim.initial_overlap_removed
    assert sim.positions()[:, 1].min() > 0.0  # nothing starts inside the plate
    sim.step()
    assert np.isfinite(sim.positions()).all()


def test_a_non_finite_particle_is_not_removed_as_if_it_had_left_the_domain():
    sim = _guarded(retries=0)
    sim.step()
    x = sim._state.particle_x.numpy()
    x[5] = np.nan  # behind the API's back
    sim._state.particle_x.assign(x)
    with pytest.raises(dw.SimulationError, match=r"step 1 at t = .*: non-finite position or velocity in 1 particle"):
        sim.remove_escaped()
    assert sim.removed_count == 0


@pytest.mark.parametrize("graph", [False, True])
def test_non_finite_output_stops_a_frame_graph_as_the_host_guard(graph):
    """A NaN lagged pressure gradient (restored before every retry) makes every attempt's output non-finite
    while the input stays finite: host-driven and frame-graph runs both retry twice, stop naming the same
    particles and the last dt, and keep the state of the last good step."""
    sim = _guarded(graph=graph)
    sim.step()
    x_before = sim.positions()
    gp = sim.solver.grad_p.numpy()
    gp[:] = np.nan
    sim.solver.grad_p.assign(gp)
    with pytest.raises(
        dw.SimulationError,
        match=r"step \d+ at t = .* s: non-finite position, velocity or pressure in \d+ particle\(s\) after the step; "
        r"first ids \[\d+, .*\] \(also after 2 retries down to dt = 2.500e-05 s\)",
    ):
        sim.advance_frame()
    assert sim.guard.counters.rejected["non_finite"] == 2
    assert np.array_equal(sim.positions(), x_before) and sim.steps == 1


def test_guarded_frame_graph_without_a_graph_steps_on_the_host():
    """Where no graph can be made (run_frame's "eager" mode) a guarded frame is handed back to the host loop,
    which applies the guard as always: the same steps as a host-driven run."""
    host, graph = (_guarded("numerics.pressure_max_iterations=8", graph=g) for g in (False, True))
    graph.solver.graph_mode = "eager"
    for sim in (host, graph):
        sim.advance_frame()
        sim.advance_frame()
    assert host.guard.counters.rejected["ppe_not_converged"] >= 1
    _assert_same_guarded_run(host, graph)
