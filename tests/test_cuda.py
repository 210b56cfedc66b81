"""The same short scene on CUDA matches the CPU run (skipped without a GPU; run on the H100/H200)."""

from __future__ import annotations

import numpy as np
from conftest import load_scene

from dropsph_warp import Simulation

STEPS = 20


def _run(device):
    spec = load_scene("droplet_on_plate.toml", "numerics.particle_spacing=4e-4")
    sim = Simulation(spec, device)
    for _ in range(STEPS):
        sim.step(dt=2.0e-5)
    return sim


def test_cuda_matches_cpu(cuda_device):
    cpu, gpu = _run("cpu"), _run(cuda_device)
    assert cpu.fluid_count == gpu.fluid_count
    dx = cpu.spec.numerics.particle_spacing
    err = np.abs(cpu.positions() - gpu.positions()).max() / dx
    print(f"max |x_cpu - x_cuda| after {STEPS} steps = {err:.2e} dx")
    assert err < 1e-2
    np.testing.assert_allclose(cpu.pressure(), gpu.pressure(), atol=1e-3 * np.abs(cpu.pressure()).max())
