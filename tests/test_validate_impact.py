"""benchmarks/validate_impact.py, the 3D impact study: a coarse run (R/dx = 4, a few hundred particles) goes through
the script's whole path and leaves its JSON with every field the README's tables quote, written after each run so
that a time limit keeps finished cases.  Physics is not judged at this resolution (the study itself runs R/dx 16+)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import benchmarks.validate_impact as vi


def test_a_coarse_run_writes_its_row(tmp_path, monkeypatch):
    monkeypatch.setattr(vi, "RESULTS", tmp_path)
    assert vi.main(["--device", "cpu", "--r-over-dx", "4", "--cases", "30:200", "--tag", "t"]) == 0
    data = json.loads((tmp_path / "impact_t.json").read_text())
    (row,) = data["runs"]
    assert row["error"] is None and row["We"] == 30.0 and row["R_over_dx"] == 4.0
    assert math.isfinite(row["beta_max"]) and row["beta_max"] >= 1.0  # it spreads at least to D0
    assert 0.0 < row["beta_max_body"] <= row["beta_max"] + 1e-9  # the largest body is part of all particles
    assert row["band_min"] < row["band_max"] and row["steps"] > 0
    assert row["body_history"] and all(0.0 <= b["body_fraction"] <= 1.0 for b in row["body_history"])
    assert row["partial"] is False and math.isclose(row["t_end_ms"], 12.0, rel_tol=1e-6)  # 3 D0 / U
    # the scene's numerics are recorded (beta depends on h/dx: README, session 24)
    assert row["support_ratio"] == 3.0 and row["scheme"] == "isph" and row["free_surface_condition"] == "dirichlet"


def test_a_run_cut_short_keeps_its_partial_rows(tmp_path, monkeypatch):
    seen = []
    row = vi.impact(30.0, 200.0, 4.0, "cpu", t_end_over_tc=0.3, on_progress=seen.append)  # 1.2 ms
    assert row["partial"] is False and math.isclose(row["t_end_ms"], 1.2, rel_tol=1e-6)
    assert len(seen) == 2 and all(r["partial"] for r in seen)  # one row per body sample, at 0.5 and 1.0 ms
    assert [round(r["t_end_ms"], 6) for r in seen] == [0.5, 1.0]
    assert [len(r["body_history"]) for r in seen] == [1, 2] and len(row["body_history"]) == 2
    # the script rewrites its JSON with the running row: cut off mid-run, the file still holds it
    monkeypatch.setattr(vi, "RESULTS", tmp_path)

    def cut_off(*args, on_progress, **kwargs):
        on_progress(seen[0])
        raise TimeoutError  # what a time limit does to the run

    monkeypatch.setattr(vi, "impact", cut_off)
    with pytest.raises(TimeoutError):
        vi.main(["--device", "cpu", "--r-over-dx", "4", "--cases", "30:200", "--tag", "cut"])
    (kept,) = json.loads((tmp_path / "impact_cut.json").read_text())["runs"]
    assert kept["partial"] is True and kept["t_end_ms"] == seen[0]["t_end_ms"]


def test_body_sample_of_two_drops_and_of_none():
    dx = 1.0e-4
    lattice = np.stack(np.meshgrid(*[np.arange(4) * dx] * 3, indexing="ij"), -1).reshape(-1, 3) + [0, 0.5 * dx, 0]
    x = np.concatenate([lattice, lattice[:8] + [0, 20 * dx, 0]])  # a 64-particle body on the plate, 8 flying
    body, components, fraction = vi.body_sample(x, dx)
    assert components == 2 and math.isclose(fraction, 64 / 72)
    assert body > 3 * dx  # the body's 4-particle-wide footprint
    assert vi.body_sample(np.zeros((0, 3)), dx) == (0.0, 0, 0.0)  # all particles lost: no IndexError


def test_sheet_profile_tells_a_sheet_on_the_wall_from_one_riding_above_it():
    dx = 1.0e-4
    grid = np.stack(np.meshgrid(np.arange(-40, 41), np.arange(3), np.arange(-40, 41), indexing="ij"), -1).reshape(-1, 3)
    for lift, first in ((0.5, 0), (1.25, 1)):  # rows at 0.5, 1.5, 2.5 dx, or lifted to 1.25, 2.25, 3.25 dx
        x = (grid + [0, lift, 0]) * dx
        r = np.hypot(x[:, 0], x[:, 2])
        v = np.zeros_like(x)
        v[:, 0], v[:, 2] = x[:, 0] / np.maximum(r, 1e-30) * x[:, 1] / dx, x[:, 2] / np.maximum(r, 1e-30) * x[:, 1] / dx
        prof = vi.sheet_profile(x, v, dx)
        assert math.isclose(prof["radius_dx"], 40.0 * math.sqrt(2.0), rel_tol=1e-6)
        counts = [b["count"] for b in prof["bands"]]
        assert counts[first] > 0 and (first == 0 or counts[0] == 0)  # lifted: nobody in the first band
        speeds = [b["u_r"] for b in prof["bands"] if b["u_r"] is not None]
        assert speeds == sorted(speeds)  # u_r = y / dx grows with height
    assert vi.sheet_profile(np.zeros((0, 3)), np.zeros((0, 3)), dx) == {"radius_dx": 0.0, "bands": []}
