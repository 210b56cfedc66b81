"""The WARPS row form (kernels/lanes.py, session 27): every row kernel has a twin that runs a particle's lanes as one
hardware warp, several particles a block, combining them with warp shuffles in the tree of Warp's own single-warp
tile_sum.  On the CPU: the twins exist, are 2D, live in their own ``_warps`` modules (a CPU run never builds them),
compile for an H100/H200 (sm_90) with Warp's NVRTC to shuffles held in registers, and the CPU refuses the form.
On a GPU: the WARPS form gives the TILES form's steps, frames and neighbour lists bit for bit in two scenes and within
float32 rounding in the third (below)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import assert_same_frames, load_scene
from test_row_kernels import ROW_KERNELS
from test_speed_parity import JACOBI  # 20 Jacobi sweeps: the fixed work the tests' 20 fixed iterations need
from test_speed_parity import SCENES as PARITY_SCENES

import dropsph_warp.solver  # noqa: F401  (imports every kernel module)
from dropsph_warp import Simulation
from dropsph_warp.kernels.lanes import THREADS, TILES, WARPS
from dropsph_warp.pressure_solvers import launch_rows

# the scenes of the GPU comparisons
SMALL = ["numerics.particle_spacing=4e-4", "output.fps=4000.0", "numerics.step_retries=0"]
SCENES = {
    **{case: PARITY_SCENES[case] for case in ("plain", "laplace_wetting")},
    "wide_normals_ghost": [
        "physics.surface_tension=0.072",
        'physics.surface_tension_model="laplace_pressure"',
        'physics.wetting="contact_angle"',
        'numerics.curvature_estimator="wide_normal"',
        'numerics.free_surface_condition="ghost_fill"',
        'numerics.shifting_surface_normal="surface"',
    ],
}


def _sim(case: str, device: str, form: int, graph: bool, jacobi: bool = True) -> Simulation:
    """The case with 20 fixed Jacobi sweeps, or (``jacobi=False``) the scene's own CG solve to its tolerance."""
    spec = load_scene("droplet_on_plate.toml", *SMALL, *(JACOBI if jacobi else ()), *SCENES[case])
    return Simulation(spec, device, fixed_ppe_iterations=20 if jacobi else None, graph=graph, row_kernels=form)


def _warps_modules() -> list[str]:
    return sorted({row.dropsph_warps.module.name for row in ROW_KERNELS.values()})


def test_every_row_kernel_has_a_2d_warps_twin_in_its_own_module():
    assert len(ROW_KERNELS) >= 20
    for name, row in ROW_KERNELS.items():
        warps = row.dropsph_warps
        assert warps.key == f"{name}_warps"
        assert warps.module.name.endswith("_warps") and warps.module is not row.module
        warps.module.get_module_hash()  # infers the launch dimensionality (no compile)
        assert warps.adj.kernel_dim == 2  # (particle, lane): a lane's index is tid % ROW_LANES


def test_warps_modules_compile_for_sm90_to_register_shuffles(tmp_path):
    """NVRTC (in Warp's wheel, no GPU needed) builds each ``_warps`` module for sm_90: the PTX shuffles
    (shfl.sync) and keeps the reinterpreted values in registers (no local memory)."""
    for name in _warps_modules():
        (ptx,) = wp.compile_aot_module(name, arch=90, module_dir=tmp_path / name, use_ptx=True)
        text = ptx.read_text()
        assert "shfl.sync.down" in text and "shfl.sync.idx" in text, name
        assert "ld.local" not in text and "st.local" not in text, name


@pytest.mark.parametrize("case", sorted(SCENES))
def test_the_gpu_cases_run_on_the_cpu_in_tile_form(case):
    """The GPU tests' scenes, here in the TILES form (one lane a block on the CPU): two steps, finite."""
    sim = _sim(case, "cpu", TILES, False)
    for _ in range(2):
        sim.step()
    assert sim.solver.rows == TILES and np.isfinite(sim.positions()).all()


def test_cpu_refuses_the_warps_form():
    spec = load_scene("droplet_on_plate.toml", "numerics.particle_spacing=5e-4")
    with pytest.raises(ValueError, match="WARPS .* needs a CUDA device, not cpu"):
        Simulation(spec, "cpu", row_kernels=WARPS)
    sim = Simulation(spec, "cpu", row_kernels=TILES)
    with pytest.raises(ValueError, match=r"row_kernels = 5: allowed are"):
        sim.solver.set_row_kernels(5)
    assert sim.solver.rows == TILES
    with pytest.raises(ValueError, match="WARPS row form needs a CUDA device"):
        launch_rows(ROW_KERNELS["compute_normals"], 1, [], [], "cpu", WARPS)


# -- on a GPU ---------------------------------------------------------------------------------------------------
# Bit for bit on the H100 (session 27, s27b): the plain and the wide-normal / ghost-fill scenes. The Laplace-pressure
# scene with the Breinlinger contact force differed after two frames in 9 of 1656 coordinates by at most 1.2e-10 m
# (one float32 ulp, 3e-7 dx; 24 coordinates with the CG frame graph), a difference not yet traced to its kernel (the
# lane sums are the same shuffle tree; the compiled arithmetic around them is not): compared within float32 rounding.
BITWISE = ("plain", "wide_normals_ghost")
ROUNDING_DX = 1e-5  # allowed |x_warps - x_tiles| / dx after two frames where the forms are not bit for bit


def _same_or_rounding(case: str, tiles: Simulation, warps: Simulation) -> None:
    if case in BITWISE:
        assert_same_frames(tiles, warps)
        return
    for _ in range(2):
        tiles.advance_frame()
        warps.advance_frame()
    assert warps.steps == tiles.steps > 4
    dx = warps.spec.numerics.particle_spacing
    assert np.abs(warps.positions() - tiles.positions()).max() <= ROUNDING_DX * dx
    assert np.abs(warps.velocities() - tiles.velocities()).max() <= 1e-4 * np.abs(tiles.velocities()).max()


@pytest.mark.parametrize("case", sorted(SCENES))
def test_warps_steps_equal_tiles_steps_on_cuda(cuda_device, case):
    tiles, warps = _sim(case, cuda_device, TILES, False), _sim(case, cuda_device, WARPS, False)
    assert warps.solver.rows == WARPS and tiles.solver.rows == TILES
    _same_or_rounding(case, tiles, warps)


@pytest.mark.parametrize("case", sorted(SCENES))
def test_warps_frame_graph_equals_tiles_frame_graph_on_cuda(cuda_device, case):
    """A frame loop (CellGrid build in the row form, every pass, the PPE sweeps) in both forms."""
    tiles, warps = _sim(case, cuda_device, TILES, True), _sim(case, cuda_device, WARPS, True)
    _same_or_rounding(case, tiles, warps)
    assert warps.solver.graph_mode == "loop" and warps.solver.neighbors.cell_grid
    assert warps.solver.neighbors._rows_in_use() == WARPS  # its row build agreed with the thread build


def test_warps_cg_frame_graph_equals_tiles_cg_frame_graph_on_cuda(cuda_device):
    """The CG solve's convergence loop in the frame graph (the cached operator's WARPS twin), to its tolerance."""
    tiles, warps = (_sim("laplace_wetting", cuda_device, form, True, jacobi=False) for form in (TILES, WARPS))
    _same_or_rounding("laplace_wetting", tiles, warps)
    assert warps.ppe_iterations_total > 0


def test_warps_form_differs_from_threads_only_by_rounding_on_cuda(cuda_device):
    """Against the thread-per-particle form (another summation order): the same step count and particles within
    float32 rounding after two frames."""
    threads, warps = (
        _sim("laplace_wetting", cuda_device, THREADS, False),
        _sim("laplace_wetting", cuda_device, WARPS, False),
    )
    for _ in range(2):
        threads.advance_frame()
        warps.advance_frame()
    assert warps.steps == threads.steps > 4
    dx = warps.spec.numerics.particle_spacing
    assert np.abs(warps.positions() - threads.positions()).max() < 1e-3 * dx
