"""The step plan is decided by the scene, and the solver launches exactly the planned kernels."""

from __future__ import annotations

from dataclasses import replace

import pytest
from conftest import load_scene

from dropsph_warp import Simulation
from dropsph_warp.plan import describe_plan, planned_kernels
from dropsph_warp.terms import (
    AdhesionAkinci2013,
    ContactAngleWallImages,
    ContactForceBreinlinger2013,
    SurfaceTensionAkinci2013,
    SurfaceTensionLaplacePressure,
)

SMALL = ["numerics.particle_spacing=5e-4", "output.frames=1"]
SIGMA = ["physics.surface_tension=0.072", 'physics.surface_tension_model="laplace_pressure"']
WETTING = [*SIGMA, 'physics.wetting="contact_force"']
NO_SOLIDS = "<no solids>"  # the default scene without its plate
WIDE = {"compute_wide_normals"}  # numerics.curvature_estimator = "wide_normal" only
THIN = {"zero_thin_sheet_faces"}  # numerics.thin_sheet_faces (on by default)
LAPLACE = set(SurfaceTensionLaplacePressure.kernel_names) - WIDE
AKINCI = set(SurfaceTensionAkinci2013.kernel_names) - LAPLACE
CONTACT = set(ContactForceBreinlinger2013.kernel_names)
ADHESION = set(AdhesionAkinci2013.kernel_names)
IMAGES = set(ContactAngleWallImages.kernel_names)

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
    # sigma = 0: no normals, no cohesion, no curvature, no triple line
    "sigma_zero": ([], {"integrate_positions"}, LAPLACE | AKINCI | CONTACT | ADHESION | WIDE | THIN),
    "laplace_no_wetting": (SIGMA, LAPLACE, AKINCI | CONTACT | ADHESION | WIDE),
    "thin_sheet_faces_off": ([*SIGMA, "numerics.thin_sheet_faces=false"], LAPLACE - THIN, THIN | WIDE),
    "wide_normal": ([*SIGMA, 'numerics.curvature_estimator="wide_normal"'], LAPLACE | WIDE, AKINCI | CONTACT),
    "wide_normal_contact_force": (
        [*WETTING, 'numerics.curvature_estimator="wide_normal"'],
        LAPLACE | WIDE | CONTACT,
        AKINCI,
    ),
    # Akinci adhesion: only where a solid asks for it, with or without a wetting model
    "adhesion": ([*SIGMA, "solid.0.adhesion=0.5"], LAPLACE | ADHESION, AKINCI | CONTACT),
    "laplace_wetting": (WETTING, LAPLACE | CONTACT, AKINCI | IMAGES),
    "contact_angle": ([*SIGMA, 'physics.wetting="contact_angle"'], LAPLACE | IMAGES, AKINCI | CONTACT),
    # no solids: no wall guard in the position update, no triple-line pass even with wetting asked for
    "no_solids": ([*WETTING, NO_SOLIDS], {"advect_positions"} | LAPLACE, {"integrate_positions"} | CONTACT),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_plan_follows_scene_and_matches_launches(case):
    overrides, must_have, must_not = CASES[case]
    spec = load_scene("droplet_on_plate.toml", *SMALL, *(o for o in overrides if o != NO_SOLIDS))
    if NO_SOLIDS in overrides:
        spec = replace(spec, solids=())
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


@pytest.mark.parametrize("scheme", ["isph", "wcsph"])
@pytest.mark.parametrize("retries", [0, 2])
def test_plan_names_what_a_frame_graph_launches(retries, scheme):
    """With numerics.frame_graph the plan says how a frame runs: every kernel the captured frame launches
    beyond the step's stages (the clock, the commits, and the step guard's device check when it is on) is in the
    plan's text, and the guard's kernels only when there are retries."""
    spec = load_scene(
        "droplet_on_plate.toml",
        *SMALL,
        "numerics.frame_graph=true",
        f"numerics.step_retries={retries}",
        f'numerics.scheme="{scheme}"',
    )
    sim = Simulation(spec, "cpu", record_launches=True)
    sim.advance_frame()  # the first step host-driven, the rest captured (recorded as they are captured)
    launched = set(sim.solver.launched)
    text = describe_plan(spec)
    extra = launched - planned_kernels(spec)
    assert {"set_frame_cap", "commit_state", "finish_step"} <= extra
    for kernel in extra:
        assert kernel in text, kernel
    assert ("guard_decide" in launched) == (retries > 0) == ("guard_decide" in text)
