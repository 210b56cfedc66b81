"""benchmarks/validate_wetting.py, the sessile-drop table: the start shapes (and their shift along the plate) and a
coarse, short run through the script's whole path (R0/dx 6, 0.3 capillary times: the path, not the physics)."""

from __future__ import annotations

import json
import math

import benchmarks.validate_wetting as vw


def test_a_shifted_start_moves_along_the_plate_only():
    dx = vw.R0 / 12
    sphere, extra = vw.start_block(90.0, 2, dx, shift=0.5)
    assert f"center = [{0.5 * dx}, 0.0]" in sphere and extra  # a clipped sphere drops its overlap
    box, _ = vw.start_block(15.0, 2, dx, shift=0.25)
    plain, _ = vw.start_block(15.0, 2, dx)
    side, height = vw.box_size(15.0, 2)
    assert f"lower = [{0.25 * dx - side}, 0.0]" in box and f"upper = [{0.25 * dx + side}, {height}]" in box
    assert plain != box


def test_a_coarse_table_writes_a_row_per_case_and_shift(tmp_path, monkeypatch):
    monkeypatch.setattr(vw, "RESULTS", tmp_path)
    argv = ["--device", "cpu", "--r-over-dx", "6", "--duration", "0.3", "--cases", "90:120", "--shift", "0", "0.5"]
    assert vw.main([*argv, "--tag", "t"]) == 0
    runs = json.loads((tmp_path / "wetting_t.json").read_text())["runs"]
    assert [r["shift_dx"] for r in runs] == [0.0, 0.5]
    for r in runs:
        assert r["error"] is None and r["lost_particles"] == 0 and math.isfinite(r["theta_cap"])
    assert runs[0]["particles"] > 50


def test_auto_duration_waits_for_the_cox_voinov_line():
    # fast cases keep the 9 tau_c floor; the 30 deg plate from 60 deg needs 4/3 of its ~27 tau_c Cox-Voinov time
    assert vw.auto_duration(90.0, 120.0, 2, 12.0) == vw.MIN_DURATION
    slow = vw.auto_duration(30.0, 60.0, 2, 12.0)
    assert 30.0 < slow < 45.0 and slow * 2 == int(slow * 2)
    assert vw.auto_duration(30.0, 60.0, 3, 12.0) < slow  # a 3D line has less liquid to move


def test_a_bad_duration_is_named(capsys):
    import pytest

    with pytest.raises(SystemExit):
        vw.main(["--duration", "long"])
    assert "--duration: 'long'" in capsys.readouterr().err


def test_contact_line_speed_writes_its_history(tmp_path, monkeypatch):
    """benchmarks/contact_line_speed.py: a short coarse run writes one row per sample with finite angle, base and
    both speeds, and the Cox-Voinov speed has the sign of theta - theta_eq."""
    from benchmarks import contact_line_speed as cls

    monkeypatch.setattr(cls, "RESULTS", tmp_path)
    argv = ["--device", "cpu", "--r-over-dx", "6", "--duration", "0.25", "--theta-eq", "60", "--theta0", "90"]
    assert cls.main([*argv, "--tag", "t"]) == 0
    result = json.loads((tmp_path / "contact_line_speed_t.json").read_text())
    rows = result["rows"]
    assert len(rows) == 4 and (tmp_path / "contact_line_speed_t.png").stat().st_size > 0
    for r in rows:
        assert all(math.isfinite(r[k]) for k in ("theta_cap", "base_over_dx", "line_speed", "cox_voinov_speed"))
        assert (r["cox_voinov_speed"] > 0) == (r["theta_cap"] > 60.0)
    assert cls.cox_voinov_speed(90.0, 60.0, 1e-3, 1e-5) > 0 > cls.cox_voinov_speed(30.0, 60.0, 1e-3, 1e-5)
