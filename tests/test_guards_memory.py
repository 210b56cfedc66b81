"""Memory guard: the estimate matches the buffers a simulation allocates, and a scene that cannot fit is
refused with one clear line before anything is allocated."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import SCENES

import dropsph_warp as dw
from dropsph_warp import resources
from dropsph_warp.errors import InputError

# h/dx 2.5 (the scene's until session 21): the refusal's sizes below are counted for it
SMALL = ["numerics.particle_spacing=5e-4", "numerics.support_ratio=2.5"]


def _array_bytes(sim) -> int:
    """Bytes of every wp.array reachable from the simulation (its own buffers)."""
    return sum(a.nbytes for a in resources.held_arrays(sim))


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["physics.surface_tension=0.07", 'physics.surface_tension_model="laplace_pressure"'],
        ['numerics.pressure_solver="jacobi"', "numerics.step_retries=0"],
    ],
)
def test_estimate_matches_the_allocated_buffers(overrides):
    sim = dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", "cpu", SMALL + overrides)
    for _ in range(2):
        sim.step()
    measured = _array_bytes(sim)
    est = resources.estimate_memory(sim.spec)
    # per-particle bytes at the real counts (the hash grid, not a wp.array attribute, is in the estimate only)
    grid = 8 * sim.model.particle_count
    estimated = sim.fluid_count * est.device_bytes_per_fluid + sim.model.boundary_count * est.device_bytes_per_wall
    assert measured <= estimated - grid + 0.05 * measured  # never under-counts
    assert estimated - grid <= 1.35 * measured  # the neighbour list's headroom and lattice count overestimate a bit
    # and the count estimates bound the real counts
    assert est.wall_particles >= sim.model.boundary_count
    assert abs(est.fluid_particles / sim.fluid_count - 1.0) < 0.1


def test_a_scene_too_big_for_the_free_memory_is_refused(monkeypatch):
    spec = dw.SceneSpec.from_toml(SCENES / "droplet_on_plate.toml", SMALL)
    monkeypatch.setattr(resources, "available_memory", lambda device: (1.0e6, "a test's 1 MB"))
    built = []
    monkeypatch.setattr("dropsph_warp.simulation.build_model", lambda *a: built.append(a))
    with pytest.raises(InputError) as err:
        dw.Simulation(spec, "cpu")
    msg = str(err.value)
    assert not built  # refused before the model (and any buffer) exists
    assert msg.startswith(f"{spec.source}: numerics.particle_spacing = 0.0005: the scene has about 268 fluid")
    assert "is free (a test's 1 MB; at most 80% is used)" in msg and "a smaller [domain]" in msg
    assert len(msg.splitlines()) == 1


def test_free_memory_is_read_from_proc_meminfo_on_the_cpu():
    free, source = resources.available_memory(wp.get_device("cpu"))
    assert source == "MemAvailable in /proc/meminfo" and 0 < free < np.inf
