"""benchmarks/ppe_failure_probe.py and benchmarks/resume_divergence.py on a coarse impact (CPU, R/dx 6)."""

from __future__ import annotations

import json

import numpy as np

from benchmarks import ppe_failure_probe as probe_mod
from benchmarks import resume_divergence
from benchmarks.frontier import cases

CONFIG = "isph-cg-1e-4-graph"


def test_resumed_run_takes_the_live_runs_next_step_on_the_cpu():
    r = resume_divergence.run(6, CONFIG, "cpu", 0.1)
    assert r["neighbour_rows_differing"] == 0
    assert r["fresh_vs_fresh"]["bitwise"] and r["fresh_hashgrid_vs_live"]["bitwise"]
    assert "transplant_suspects" not in r  # nothing to bisect where the steps agree


def test_probe_stops_at_the_first_unconverged_ppe_and_writes_the_state_before_it(tmp_path, monkeypatch):
    """A PPE held to 2 CG iterations cannot converge: the probe stops at the first step, reports the stop and the
    rows, and its checkpoint is the state before that step (the probe resumed from it fails the same way)."""
    real = cases.impact_simulation

    def starved(config, level, device):
        sim = real(config, level, device)
        sim.solver.pressure_solver.max_iterations = 2
        return sim

    from benchmarks.impact_dt_trace import trace

    start = tmp_path / "start.npz"
    trace(CONFIG, 6, 0.05, "cpu", float("inf"), checkpoint=start)  # the trace's checkpoint, as on the card
    monkeypatch.setattr(probe_mod, "impact_simulation", starved)
    before = tmp_path / "before.npz"
    r = probe_mod.probe(start, 6, CONFIG, "cpu", 5, before)
    f = r["failure"]
    assert f is not None and not f["ppe_converged"] and f["stop"] == "cap" and f["ppe_iterations"] == 2
    assert len(f["top_residual_rows"]) == probe_mod.TOP_ROWS
    assert f["islands"] == 0 and f["residual_norm"] > 0
    json.dumps(r)  # the result is JSON as it stands
    again = probe_mod.probe(before, 6, CONFIG, "cpu", 1, None)
    assert again["failure"] is not None
    assert np.isclose(again["failure"]["ppe_residual"], f["ppe_residual"], rtol=0, atol=0)
