"""benchmarks/impact_dt_trace.py: the frontier impact's time step against its limits, frame by frame, on a coarse
drop (R/dx 4, 0.15 D0/U; ~5 s): the rows and their limits, the JSON and the plot."""

from __future__ import annotations

import json

import pytest

from benchmarks import impact_dt_trace as tr


def test_trace_rows_respect_their_limits(tmp_path, monkeypatch):
    monkeypatch.setattr(tr, "RESULTS", tmp_path)
    assert tr.main(["--r-over-dx", "4", "--until", "0.15", "--tag", "t"]) == 0
    data = json.loads((tmp_path / "impact_dt_trace_t.json").read_text())
    frames = data["frames"]
    assert len(frames) == 3 and frames[-1]["t_over_D0_U"] == pytest.approx(0.15)
    for f in frames:
        assert f["steps"] > 0 and f["particles"] > 0 and f["pieces"] >= 1
        # every step is at most the fixed limit (the CFL and acceleration limits vary from step to step)
        assert 0.0 < f["mean_dt_us"] <= f["fixed_limit_us"] * 1.000001
        assert f["cfl_limit_us"] > 0.0 and f["acceleration_limit_us"] > 0.0 and f["max_speed_over_U"] > 0.5
        assert f["guard_scale"] == 1.0 and f["retries_ppe_nan_jump"] == "0/0/0"  # a gentle start: no retries
    assert data["config"]["config"] == "isph-cg-1e-4-graph" and data["card"]
    assert (tmp_path / "impact_dt_trace_t.png").stat().st_size > 0


def test_bad_arguments_are_refused(capsys):
    with pytest.raises(SystemExit):
        tr.main(["--r-over-dx", "0"])
    assert "--r-over-dx and --until must be > 0" in capsys.readouterr().err


def test_a_resumed_trace_continues_the_same_run(tmp_path, monkeypatch):
    """--checkpoint / --resume: a trace stopped at 0.1 D0/U and resumed to 0.15 gives the uninterrupted trace's
    frames (the CPU resumes bit for bit)."""
    monkeypatch.setattr(tr, "RESULTS", tmp_path)
    ckpt = tmp_path / "trace.npz"
    assert tr.main(["--r-over-dx", "4", "--until", "0.15", "--tag", "whole"]) == 0
    assert tr.main(["--r-over-dx", "4", "--until", "0.1", "--tag", "parts", "--checkpoint", str(ckpt)]) == 0
    assert (
        tr.main(["--r-over-dx", "4", "--until", "0.15", "--tag", "parts", "--checkpoint", str(ckpt), "--resume"]) == 0
    )
    whole = json.loads((tmp_path / "impact_dt_trace_whole.json").read_text())["frames"]
    parts = json.loads((tmp_path / "impact_dt_trace_parts.json").read_text())["frames"]
    assert parts == whole and len(parts) == 3


def test_resume_without_a_checkpoint_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(tr, "RESULTS", tmp_path)
    with pytest.raises(SystemExit):
        tr.main(["--resume"])
    assert "--resume needs --checkpoint" in capsys.readouterr().err
    assert tr.main(["--r-over-dx", "4", "--checkpoint", str(tmp_path / "none.npz"), "--resume"]) == 2
    assert "no checkpoint to resume from" in capsys.readouterr().err
