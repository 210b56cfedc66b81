"""What a simulation holds in device memory (resources.held_arrays, benchmarks/memory_inventory.py): a term
that is off holds no array, the PPE solver holds only its own workspace, and the inventory's split into
per-pair and per-particle bytes adds up."""

from __future__ import annotations

import math

import pytest
from conftest import SCENES

import dropsph_warp as dw
from benchmarks.memory_inventory import inventory
from dropsph_warp.resources import held_arrays

SMALL = ["numerics.particle_spacing=5e-4"]
SIGMA = ["physics.surface_tension=0.07", 'physics.surface_tension_model="laplace_pressure"']


def _paths(overrides: list[str]) -> set[str]:
    sim = dw.Simulation.from_scene(SCENES / "droplet_on_plate.toml", "cpu", SMALL + overrides)
    sim.step()
    return {a.path for a in held_arrays(sim)}


@pytest.fixture(scope="module")
def plain() -> set[str]:
    return _paths([])


def test_terms_that_are_off_hold_no_arrays(plain):
    assert not [p for p in plain if ".terms[" in p]  # no surface tension, no wetting: no term buffers
    with_sigma = _paths(SIGMA)
    assert "sim.solver.terms[1].normals" in with_sigma
    assert not [p for p in with_sigma if "plane_" in p]  # no contact angle: no wall-image planes
    wetting = _paths([*SIGMA, 'physics.wetting="contact_angle"'])
    assert {"sim.solver.terms[2].plane_normal", "sim.solver.terms[2].plane_cos"} <= wetting


def test_each_pressure_solver_holds_only_its_workspace(plain):
    cg = {p.rsplit(".", 1)[1] for p in plain if ".pressure_solver.ws." in p}
    jacobi = {p.rsplit(".", 1)[1] for p in _paths(['numerics.pressure_solver="jacobi"']) if ".ws." in p}
    assert cg == {"r", "z", "d", "ad"}  # CG's residual, preconditioned residual, direction and A d
    assert jacobi == {"ap", "other", "res"}
    assert not cg & jacobi


def test_inventory_splits_pair_and_particle_bytes(tmp_path):
    row = inventory(2e3, "cpu", tmp_path)
    assert row["fluid"] > 1000 and row["arrays"] > 20
    assert row["neighbour_index_bytes_per_fluid"] == pytest.approx(4 * row["neighbor_slots_per_fluid"])
    assert row["cached_a_ij_bytes_per_fluid"] == pytest.approx(row["neighbour_index_bytes_per_fluid"])  # float32
    parts = row["pair_bytes_per_fluid"] + row["other_bytes_per_fluid"]
    assert parts == pytest.approx(row["bytes_per_fluid"])
    assert math.isfinite(row["hash_grid_bytes_estimate_per_fluid"]) and row["hash_grid_bytes_estimate_per_fluid"] > 0
    assert sum(row["by_owner_bytes_per_fluid"].values()) == pytest.approx(row["bytes_per_fluid"])
