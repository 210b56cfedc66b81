"""Quick CPU subset of the stability stress grid (benchmarks/stress): 2D cases, 40 steps each.

The full grid (more steps, 3D, 20k-step runs) is ``python -m benchmarks.stress.run_stress``; these assert what
must hold in every case: no NaN in any accepted state, and for the cases that are expected to run (forced
dt with the guard, 1000x water viscosity, the start configurations) completion, volume drift < 1%, no
energy growth beyond 5% and converged PPE solves.
"""

from __future__ import annotations

import re

import pytest

from benchmarks.stress.cases import grid, run_case

QUICK = {c.name: c for c in grid(2) if c.quick}
STABLE = [
    "dt = 1x CFL",
    "dt = 10x CFL",
    "mu = 1000x water",
    "resting on the plate",
    "two drops touching",
    "overlapping the plate by R/2",
]
STEPS = 40


@pytest.fixture(scope="module")
def results():
    return {name: run_case(case, 2, "cpu", steps=STEPS, samples=8) for name, case in QUICK.items()}


def test_quick_subset_covers_every_group():
    assert {c.group for c in QUICK.values()} == {"dt", "We", "viscosity", "start"}
    assert set(STABLE) <= set(QUICK)


@pytest.mark.parametrize("name", sorted(QUICK))
def test_no_nan_and_a_clear_outcome(results, name):
    r = results[name]
    assert r.nan == 0
    assert r.outcome in ("finished", "stopped")
    if r.outcome == "stopped":  # a clear one-line reason naming the step and time
        assert re.match(r"step \d+ at t = \S+ s: ", r.reason) and "\n" not in r.reason, r.reason
    else:
        assert r.steps == STEPS


@pytest.mark.parametrize("name", STABLE)
def test_stable_cases_keep_volume_and_energy(results, name):
    r = results[name]
    assert r.outcome == "finished", r.reason
    assert r.volume_drift < 0.01
    # E = kinetic + potential (+ surface) never rises by more than 5% of E(0) above its running minimum: the
    # impact cases rise by 1.3% (1x CFL) and 2.4% (10x CFL) here, the projection at the wall contact is not
    # exactly energy-conserving (3.2% with shifting and the density source off); the resting and start
    # cases do not rise at all
    assert r.energy_growth <= 0.05, f"energy grew by {r.energy_growth:.2%}"
    assert r.ppe_converged == 1.0


def test_forced_dt_is_backed_off_by_the_guard_and_fails_without_it(results):
    guarded, bare = results["dt = 10x CFL"], results["dt = 10x CFL, no guard"]
    assert guarded.retries["velocity_jump"] > 0
    assert guarded.simulated_time < STEPS * 10 * 0.25 * 1.25e-4 / 1.0  # steps were shortened
    assert bare.outcome == "stopped" and "non-finite" in bare.reason, "the unguarded 10x CFL run no longer fails"


def test_overlapping_start_is_resolved(results):
    assert results["overlapping the plate by R/2"].overlap_removed > 0
    assert results["two drops touching"].overlap_removed == 0
