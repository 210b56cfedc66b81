"""benchmarks/impact_body_trace.py on a coarse drop: a row a frame, both spreads positive, the drop spreading."""

from __future__ import annotations

import json

import pytest

from benchmarks import impact_body_trace as bench


def test_trace_rows_and_json(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "RESULTS", tmp_path)
    assert bench.main(["--device", "cpu", "--level", "6", "--until", "0.2", "--tag", "t"]) == 0
    rows = json.loads((tmp_path / "impact_body_trace_t-r6.json").read_text())["rows"]
    assert len(rows) == 4 and rows[-1]["t_over_D0_U"] == pytest.approx(0.2)
    for r in rows:
        assert 0.0 < r["beta_body"] and 0.0 < r["beta_all"]
        assert 0.0 < r["body_fraction"] <= 1.0 and r["pieces"] >= 1
    assert rows[-1]["beta_all"] > rows[0]["beta_all"]  # the drop spreads


def test_bad_arguments_are_named():
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--level", "0"])
