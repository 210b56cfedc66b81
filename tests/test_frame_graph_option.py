"""numerics.frame_graph: ``run_scene`` (``dropsph run``) advances each frame as one device graph, with the
same cache as host-driven steps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ESCAPE_2D, load_scene

from dropsph_warp import Simulation, read_frames, run_scene

FAST = ["output.frames=3", "numerics.step_retries=0", "numerics.particle_spacing=6e-4"]


@pytest.mark.parametrize("scheme", ["isph", "wcsph"])
def test_frame_graph_cache_equals_host_driven_steps(tmp_path, scheme):
    caches = {}
    for flag in ("false", "true"):
        spec = load_scene("droplet_on_plate.toml", *FAST, f"numerics.frame_graph={flag}", f'numerics.scheme="{scheme}"')
        result = run_scene(spec, "cpu", progress=False, out=str(tmp_path / f"drop_{flag}.usdc"))
        assert result.frames == 3
        caches[flag] = (result, read_frames(result.usd_path))
    (r_off, frames_off), (r_on, frames_on) = caches["false"], caches["true"]
    # the CPU device has no conditional graph nodes: a graph per step
    assert (r_off.frame_mode, r_on.frame_mode) == ("host", "step")
    assert r_on.steps == r_off.steps > 3
    assert r_on.ppe_iterations_mean == r_off.ppe_iterations_mean
    assert len(frames_on) == len(frames_off) == 4  # frame 0 and three more
    for a, b in zip(frames_off, frames_on, strict=True):
        np.testing.assert_array_equal(a["positions"], b["positions"])
        np.testing.assert_array_equal(a["velocities"], b["velocities"])
    assert not np.array_equal(frames_on[0]["positions"], frames_on[-1]["positions"]), "the drop moved"


def test_simulation_takes_the_scene_setting_unless_told():
    spec = load_scene("droplet_on_plate.toml", *FAST, "numerics.frame_graph=true")
    assert Simulation(spec, "cpu").graph is True
    assert Simulation(spec, "cpu", graph=False).graph is False
    assert Simulation(load_scene("droplet_on_plate.toml", *FAST, "numerics.frame_graph=false"), "cpu").graph is False
    assert Simulation(load_scene("droplet_on_plate.toml", *FAST), "cpu").graph is True  # the scenes' default


def test_frame_graph_after_particles_left_equals_host_driven_steps():
    """A changed particle count gives the solver fresh (zeroed) scratch at the next step on the host; the graph
    path must do the same (its first step after the change runs on the host), and after a checkpoint load too."""
    spec = load_scene("droplet_on_plate.toml", *ESCAPE_2D)
    host, graph = Simulation(spec, "cpu", graph=False), Simulation(spec, "cpu", graph=True)
    for _ in range(8):
        host.advance_frame()
        graph.advance_frame()
    assert host.removed_count > 0 and graph.removed_count == host.removed_count
    assert graph.steps == host.steps
    np.testing.assert_array_equal(graph.positions(), host.positions())
    np.testing.assert_array_equal(graph.velocities(), host.velocities())
    resumed = Simulation(spec, "cpu", graph=True)
    resumed.load_state_dict(graph.state_dict())
    for sim in (host, resumed):
        sim.advance_frame()
        sim.advance_frame()
    np.testing.assert_array_equal(resumed.positions(), host.positions())
