"""The step plan: which passes and kernels one step of a scene launches, decided from the scene alone.

The solver launches exactly these (a test compares its recorded launches with :func:`step_plan`);
a term that is off appears nowhere, allocates nothing and its kernels are never compiled.
"""

from __future__ import annotations

from dataclasses import dataclass

from .spec import SceneSpec


@dataclass(frozen=True)
class PlanStage:
    """One stage of a step: a name, the kernels it launches, and why it is there."""

    name: str
    kernels: tuple[str, ...]
    reason: str


SOLVER_KERNELS = {
    "cg": (
        "zero_dirichlet_rows",
        "apply_ppe_operator",
        "solve_residual",
        "solve_cg_precondition",
        "solve_cg_step",
        "solve_cg_direction",
        "set_dirichlet_rows",
        "array_inner",
    ),
    # a GPU's CG (kernels/cg_fused.py): the inner products' passes fused with the updates and the scalar steps
    "cg_fused": (
        "zero_dirichlet_rows",
        "apply_ppe_operator",
        "solve_residual",
        "solve_cg_precondition",
        "dot_tiles",
        "cg_alpha_from_partials",
        "cg_step_partials",
        "cg_check_beta_from_partials",
        "solve_cg_direction",
        "set_dirichlet_rows",
        "array_inner",
    ),
    "jacobi": (
        "zero_dirichlet_rows",
        "apply_ppe_operator",
        "solve_residual",
        "solve_jacobi_sweep",
        "set_dirichlet_rows",
        "array_inner",
    ),
}


def solver_kernels(name: str, fused: bool = False) -> tuple[str, ...]:
    """The kernels a PPE solve with the named solver launches (``fused``: CG's GPU form, kernels/cg_fused.py)."""
    return SOLVER_KERNELS["cg_fused" if fused and name == "cg" else name]


def step_plan(spec: SceneSpec, sliced_neighbors: bool = False, cpu: bool = True) -> list[PlanStage]:
    """The stages of one step of ``spec``, in launch order.

    sliced_neighbors: the neighbour list's layout (the solver slices it on a GPU with thread kernels,
    :class:`dropsph_warp.neighbors.NeighborList`); the CPU and the GPU's row kernels use compact rows.
    cpu: the CPU device, which builds compact rows in one serial pass (a GPU: one pass at fixed row places,
    :class:`dropsph_warp.neighbors.NeighborList`) and runs CG's plain loop (a GPU: its fused form,
    kernels/cg_fused.py)."""
    from .neighbors import neighbor_kernel_names
    from .terms import active_terms

    layout = "rows interleaved in warp-wide slices" if sliced_neighbors else "compact rows (CSR)"
    if cpu and not sliced_neighbors:
        layout += ", one serial pass"
    elif not cpu:
        layout += ", one pass at fixed row places"
    names = neighbor_kernel_names(sliced_neighbors, cpu, fixed_width=not cpu)
    stages = [
        PlanStage("neighbors", names, f"hash grid -> neighbour list, {layout}"),
        PlanStage("geometry", ("compute_geometry",), "density, div r, colour gradient, renormalisation"),
        PlanStage(
            "free_surface",
            ("compute_free_surface",),
            ("surface tension, metrics" if spec.numerics.scheme == "wcsph" else "Dirichlet rows of the PPE")
            + f", umbrella scan {spec.numerics.free_surface_scan_radius:g} dx",
        ),
    ]
    if any(g != 0.0 for g in spec.physics.gravity):
        stages.append(PlanStage("gravity", ("apply_gravity",), f"g = {spec.physics.gravity} m/s^2"))
    else:
        stages.append(PlanStage("clear_acceleration", ("clear_vec3",), "no gravity"))
    for term in active_terms(spec):
        stages.append(PlanStage(term.name, term.kernels_for(spec), term.plan_note(spec)))
    stages += _wcsph_stages(spec) if spec.numerics.scheme == "wcsph" else _isph_stages(spec, cpu)
    if spec.numerics.step_retries > 0:
        stages.append(
            PlanStage(
                "step_guard",
                ("compute_state_check",),
                f"reject and retry (up to {spec.numerics.step_retries}x at half dt): PPE, NaN, velocity jump",
            )
        )
    return stages


def _isph_stages(spec: SceneSpec, cpu: bool) -> list[PlanStage]:
    """The projection tail of a step (dropsph_warp/solver.py): dt, prediction, PPE, correction (CG's fused
    form on a GPU)."""
    stages = [
        PlanStage("time_step", ("compute_step_maxima", "compute_time_step"), "adaptive dt on the device, NaN guard")
    ]
    stages.append(PlanStage("predict", ("integrate_velocity",), "u* = u + dt a"))
    rows = (
        "free-surface rows ghost-filled (Nair & Tomar 2014)"
        if spec.numerics.free_surface_condition == "ghost_fill"
        else "free-surface rows Dirichlet"
    )
    stages.append(PlanStage("ppe_system", ("compute_ppe_system",), f"source, diagonal, wall ghosts; {rows}"))
    solve = solver_kernels(spec.numerics.pressure_solver, fused=not cpu)
    stages.append(
        PlanStage(
            f"ppe_solve_{spec.numerics.pressure_solver}",
            solve,
            f"to relative residual {spec.numerics.pressure_tolerance:g}",
        )
    )
    stages.append(PlanStage("pressure_correction", ("apply_pressure_correction",), "u = u* - dt grad p / rho0"))
    if spec.solids:
        stages.append(PlanStage("integrate", ("integrate_positions",), "x = x + dt u, wall guard"))
    else:
        stages.append(PlanStage("integrate", ("advect_positions",), "x = x + dt u (no solids: no wall guard)"))
    if spec.numerics.shifting > 0.0:
        stages.append(PlanStage("shifting", ("apply_shifting",), _shifting_note(spec)))
    return stages


def _shifting_note(spec: SceneSpec) -> str:
    band = spec.numerics.shifting_surface_band
    where = "within the support" if band is None else f"within {band:g} dx"
    if spec.numerics.shifting_surface_normal == "surface":
        note = f"Lind 2012, A = {spec.numerics.shifting:g}, tangential to the free surface {where} of it"
    else:  # the normal removed is the shift's own direction (kernels/shifting.py)
        note = f"Lind 2012, A = {spec.numerics.shifting:g}, none {where} of the free surface"
    if spec.numerics.shifting_repulsion > 0.0:
        note += f"; Xu 2009 close-pair shift, C = {spec.numerics.shifting_repulsion:g}"
    return note


def _wcsph_stages(spec: SceneSpec) -> list[PlanStage]:
    """The weakly compressible tail of a step (dropsph_warp/wcsph_solver.py): no pressure solve."""
    stages = [
        PlanStage(
            "time_step",
            ("compute_step_maxima", "compute_time_step"),
            "acoustic CFL dt = cfl dx / (c0 + |u|max) on the device, NaN guard",
        ),
        PlanStage(
            "wcsph_rates",
            ("eval_wcsph_rates",),
            "Tait p(rho), symmetric pressure force, continuity + delta-SPH, artificial viscosity",
        ),
        PlanStage("integrate_wcsph", ("integrate_wcsph_state",), "u, rho: symplectic Euler"),
        PlanStage("integrate", ("integrate_positions",), "x = x + dt u, wall guard"),
    ]
    if spec.numerics.shifting > 0.0:
        stages.append(PlanStage("shifting", ("apply_shifting",), _shifting_note(spec)))
    return stages


def planned_kernels(spec: SceneSpec, sliced_neighbors: bool = False, cpu: bool = True) -> set[str]:
    """All kernel names one step of ``spec`` may launch (``sliced_neighbors``, ``cpu``: see :func:`step_plan`)."""
    return {k for stage in step_plan(spec, sliced_neighbors, cpu) for k in stage.kernels}


def describe_plan(spec: SceneSpec) -> str:
    """A human-readable step plan (``dropsph plan SCENE.toml``)."""
    how = "WCSPH, no pressure solve" if spec.numerics.scheme == "wcsph" else f"solver {spec.numerics.pressure_solver}"
    lines = [f"step plan for {spec.name!r} ({spec.dimension}D, {how}):"]
    for i, stage in enumerate(step_plan(spec), 1):
        lines.append(f"{i:3d}. {stage.name:<24} {', '.join(stage.kernels):<60} # {stage.reason}")
    if spec.numerics.frame_graph:
        retries = spec.numerics.step_retries
        guard = (
            f"; the step guard's check there too (compute_state_check, guard_decide: up to {retries} retries "
            "decided on the device)"
            if retries > 0
            else ""
        )
        restore = ", restore_vec3 (the lagged grad p of a failed step)" if spec.numerics.scheme == "isph" else ""
        lines.append(
            "each frame as one device graph (numerics.frame_graph): the stages above in a capture_while loop with "
            "set_frame_cap before, check_neighbor_total after the neighbour stage (a list overflow stops the "
            f"frame and grows the list), and commit_state{restore}, finish_step after "
            f"each step (the clock and error flags on the device, one host synchronisation a frame){guard}"
        )
    if spec.numerics.reorder_particles:
        lines.append(
            "after each frame: reorder_particles  compute_cell_keys, radix_sort_pairs, gather_vec3, gather_float, "
            "gather_int  # Morton cell order (numerics.reorder_particles)"
        )
    lines.append(
        "on a GPU the neighbour stage is one pass at fixed row places, fill_fixed_neighbors, finish_fixed_rows "
        "(compact rows for the row kernels; with thread kernels, from Solver.ROW_KERNEL_MAX_PARTICLES fluid "
        "particles up, rows interleaved in warp-wide slices: coalesced reads; set_fixed_width_neighbors(False): "
        "count_neighbors, array_scan, fill_neighbors, with size_neighbor_slices, start_neighbor_slices for the "
        "slices); a CUDA frame loop "
        "(Simulation(graph=True), numerics.frame_graph) bins with the kernels-only CellGrid instead of wp.HashGrid: "
        "bin_points, array_scan, scatter_points, order_cell_points, fill_fixed_neighbors_cells, finish_fixed_rows"
    )
    lines.append(
        "on a GPU below Solver.ROW_KERNEL_MAX_PARTICLES fluid particles the neighbour passes run as warp rows "
        "(Solver.DEFAULT_ROW_FORM = WARPS: each kernel's _warps twin, a warp of 32 lanes per particle, 8 particles "
        "a block, warp-shuffle sums; kernels/lanes.py); on the CPU and from that size up, a thread per particle"
    )
    return "\n".join(lines)
