"""The step profile (dropsph_warp/profile.py, ``dropsph plan SCENE --profile N``): every kernel a step launches
is timed and put in its plan stage, a term that is off shows no time, and the CLI writes the JSON."""

from __future__ import annotations

import json

import pytest
import warp as wp
from conftest import SCENES

import dropsph_warp as dw
from dropsph_warp.cli import main as cli_main
from dropsph_warp.plan import step_plan
from dropsph_warp.profile import HOST, cuda_kernel_name, profile_steps, stage_of

SMALL = ["numerics.particle_spacing=5e-4"]
SIGMA = ["physics.surface_tension=0.07", 'physics.surface_tension_model="laplace_pressure"']


def _profile(overrides, steps=2):
    sim = dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", "cpu", SMALL + overrides)
    return sim, profile_steps(sim, steps)


def test_every_kernel_is_timed_in_its_plan_stage():
    sim, prof = _profile(SIGMA)
    stages = {s.name for s in step_plan(sim.spec)}
    timed = prof.stages()
    assert set(timed) <= stages | {HOST} and "other" not in timed
    assert {"neighbors", "geometry", "ppe_solve_cg", "surface_tension_laplace_pressure"} <= set(timed)
    calls = {k.name: k.calls_per_step for k in prof.kernels}
    assert calls["compute_geometry_plain"] == 1.0 and calls["compute_normals_plain"] == 1.0  # thread twins here
    assert calls["solve_cg_step"] >= 1.0  # CG iterates at least once a step
    assert 0.0 < prof.kernel_ms_per_step <= prof.wall_ms_per_step  # CPU kernels run inside the timed steps
    assert sum(timed.values()) == pytest.approx(prof.wall_ms_per_step)
    assert prof.fluid_particles == sim.fluid_count and prof.steps == 2
    assert prof.graph_ms_per_step > 0 and prof.graph_steps >= 1  # the scene advances as a frame graph
    assert wp.launch.__name__ == "launch"  # Warp's own launch is back


def test_a_term_that_is_off_takes_no_time():
    sim = dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", "cpu", SMALL)  # no surface tension
    prof = profile_steps(sim, 2, graph=False)
    assert prof.graph_ms_per_step is None and sim.steps == 3  # the warm-up step and the two profiled
    assert not [k for k in prof.kernels if k.stage.startswith("surface_tension") or "normals" in k.name]


def test_kernel_names_map_to_planned_kernels():
    planned = {"compute_geometry": "geometry", "solve_jacobi_sweep": "ppe_solve_jacobi"}
    assert stage_of("compute_geometry_plain", planned) == "geometry"
    assert stage_of("solve_jacobi_sweep_cached", planned) == "ppe_solve_jacobi"
    assert stage_of("compute_geometry_extra", planned) == "other"  # not a kernel-form suffix
    assert stage_of("mystery", planned) == "other"
    assert cuda_kernel_name("forward kernel fill_neighbors_3f2a1bc_cuda_kernel_forward") == "fill_neighbors"
    assert cuda_kernel_name("builtin kernel compute_cell_offsets") == "compute_cell_offsets"


def test_bad_step_counts_are_refused():
    sim = dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", "cpu", SMALL)
    with pytest.raises(ValueError, match="steps must be >= 1"):
        profile_steps(sim, 0)


def test_cli_plan_profile_writes_json(tmp_path, capsys):
    out = tmp_path / "profile.json"
    scene = str(SCENES / "droplet_on_plate.toml")
    assert cli_main(["plan", scene, "--set", SMALL[0], "--profile", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "step plan for 'droplet_on_plate'" in text and "ms a step" in text and "ppe_solve_cg" in text
    data = json.loads(out.read_text())
    assert data["steps"] == 2 and data["device"] == "cpu" and data["stages_ms_per_step"]["geometry"] > 0
    assert cli_main(["plan", scene, "--json", str(tmp_path / "x.json")]) == 2  # --json needs --profile
    assert "go with --profile" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
