"""The step plan is decided by the scene, and the solver launches exactly the planned kernels."""

from __future__ import annotations

import pytest
from conftest import load_scene

from dropsph_warp import Simulation
from dropsph_warp.plan import describe_plan, planned_kernels

SMALL = ["numerics.particle_spacing=5e-4", "output.frames=1"]

CASES = {
    "default": (
        [],
        {"eval_viscosity_morris", "apply_gravity", "apply_shifting", "solve_cg_step", "compute_state_check"},
        set(),
    ),
    "no_step_guard": (["numerics.step_retries=0"], set(), {"compute_state_check"}),
    "inviscid": (["physics.viscosity=0.0"], {"apply_gravity"}, {"eval_viscosity_morris"}),
    "no_gravity": (["physics.gravity=[0.0, 0.0, 0.0]"], {"clear_vec3"}, {"apply_gravity"}),
    "no_shifting": (["numerics.shifting=0.0"], set(), {"apply_shifting"}),
    "jacobi": (['numerics.pressure_solver="jacobi"'], {"solve_jacobi_sweep"}, {"solve_cg_step", "solve_cg_direction"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_plan_follows_scene_and_matches_launches(case):
    overrides, must_have, must_not = CASES[case]
    spec = load_scene("droplet_on_plate.toml", *SMALL, *overrides)
    plan = planned_kernels(spec)
    assert must_have <= plan, f"missing {must_have - plan}"
    assert not (must_not & plan), f"unexpected {must_not & plan}"
    sim = Simulation(spec, "cpu", record_launches=True)
    for _ in range(3):
        sim.step()
    launched = set(sim.solver.launched)
    assert launched <= plan, f"launched but not planned: {launched - plan}"
    # every planned kernel runs (CG/Jacobi kernels run whenever the PPE has a non-zero source)
    assert plan <= launched, f"planned but never launched: {plan - launched}"
    assert not any(t.name == "viscosity_morris1997" for t in sim.solver.terms) or "eval_viscosity_morris" in plan
    text = describe_plan(spec)
    for kernel in plan:
        assert kernel in text
