"""numerics.reorder_particles: the fluid particles sorted into Morton order of support-sized cells."""

from __future__ import annotations

import numpy as np
from conftest import load_scene

from dropsph_warp import Simulation

SMALL = ["numerics.particle_spacing=2.5e-4", "output.fps=2000.0"]  # 2152 particles, 0.5 ms frames


def _morton(x: np.ndarray, origin: np.ndarray, h: float) -> np.ndarray:
    def spread(v):
        v = v.astype(np.int64) & 0x3FF
        out = np.zeros_like(v)
        for b in range(10):
            out |= ((v >> b) & 1) << (3 * b)
        return out

    c = np.clip(np.floor((x - origin) / h), 0, 1023).astype(np.int64)
    return spread(c[:, 0]) | (spread(c[:, 1]) << 1) | (spread(c[:, 2]) << 2)


def test_reorder_sorts_by_cell_and_moves_every_field_with_its_particle():
    sim = Simulation(load_scene("droplet_on_plate.toml", *SMALL), "cpu")
    for _ in range(2):
        sim.advance_frame()
    before = {
        "x": sim.positions(),
        "v": sim.velocities(),
        "p": sim.pressure(),
        "fs": sim.free_surface(),
        "grad_p": sim.solver.grad_p.numpy().copy(),
    }
    ids_before = sim.ids()
    sim.reorder_particles()  # from the lattice order of the sampled body
    assert len(set(sim.ids())) == sim.fluid_count
    after_ids = sim.ids()
    where = {int(i): k for k, i in enumerate(ids_before)}
    back = np.array([where[int(i)] for i in after_ids])
    np.testing.assert_array_equal(sim.positions(), before["x"][back])  # a gather: exact
    np.testing.assert_array_equal(sim.velocities(), before["v"][back])
    np.testing.assert_array_equal(sim.pressure(), before["p"][back])
    np.testing.assert_array_equal(sim.free_surface(), before["fs"][back])
    np.testing.assert_array_equal(sim.solver.grad_p.numpy(), before["grad_p"][back])
    h = sim.spec.support_radius
    origin = np.asarray(sim.spec.domain.lower) - 2.0 * h
    keys = _morton(sim.positions().astype(np.float64), origin, h)
    assert np.all(np.diff(keys) >= 0), "not in Morton cell order"


def test_reordered_run_matches_the_plain_one_to_round_off():
    # before the impact (whose discrete decisions amplify a 1e-7 relative perturbation to ~0.3 dx within
    # two frames, reordered or not) the reordered run stays within float32 summation-order differences
    runs = {}
    for flag in ("false", "true"):
        sim = Simulation(load_scene("droplet_on_plate.toml", *SMALL, f"numerics.reorder_particles={flag}"), "cpu")
        for _ in range(3):
            sim.advance_frame()
        order = np.argsort(sim.ids())
        runs[flag] = (sim.ids()[order], sim.positions()[order], sim.velocities()[order], sim.steps)
    plain, reordered = runs["false"], runs["true"]
    np.testing.assert_array_equal(plain[0], reordered[0])
    assert plain[3] == reordered[3]
    dx = 2.5e-4
    assert np.abs(plain[1] - reordered[1]).max() < 1e-4 * dx
    assert np.abs(plain[2] - reordered[2]).max() < 1e-4  # m/s, against speeds of ~1 m/s


def test_plan_names_the_reorder_pass_only_when_on():
    from dropsph_warp.plan import describe_plan

    assert "reorder_particles" not in describe_plan(load_scene("droplet_on_plate.toml"))
    text = describe_plan(load_scene("droplet_on_plate.toml", "numerics.reorder_particles=true"))
    assert "after each frame: reorder_particles" in text and "compute_cell_keys" in text
