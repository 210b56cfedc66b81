"""benchmarks/energy_budget.py: the stage ledger closes, viscosity only dissipates, a free drop's pressure does not
feed it energy, and the sessile reference energy is least at the equilibrium angle (Young)."""

from __future__ import annotations

import json
import math

import pytest

import benchmarks.energy_budget as eb
from benchmarks import validate_wetting as vw


def test_the_ledger_closes_and_a_free_drop_only_loses_energy(tmp_path, monkeypatch):
    monkeypatch.setattr(eb, "RESULTS", tmp_path)
    # about one capillary time of the strained free drop (R0/dx 12, 2D): KE goes into surface energy and viscosity
    assert eb.main(["--device", "cpu", "--cases", "free:60", "--duration", "0.01", "--samples", "4", "--tag", "t"]) == 0
    (row,) = json.loads((tmp_path / "energy_budget_t.json").read_text())["runs"]
    assert (tmp_path / "energy_budget_t.png").stat().st_size > 0
    ke0 = row["kinetic_energy_0"]
    assert row["error"] is None and row["steps"] > 100 and ke0 > 0.0
    assert abs(row["closure"]) < 1e-6 * ke0  # KE(t) - KE(0) is the sum of the three stage works
    forces = [h["work_forces"] for h in row["history"]]
    assert forces[0] < 0.0 and all(
        b < a for a, b in zip(forces, forces[1:], strict=False)
    )  # no gravity: viscosity only
    # the Laplace pressure turns the drop's motion into surface energy: it must not add energy (the sessile drop
    # receding from 60 to 90 deg gets 3.8x the surface energy it releases, README "Wetting")
    assert row["work_pressure_peak"] < 0.05 * ke0
    assert row["work_wall"] == 0.0  # no solid


@pytest.mark.parametrize("theta_eq", [30.0, 60.0, 90.0, 120.0, 150.0])
def test_the_cap_surface_energy_is_least_at_the_equilibrium_angle(theta_eq):
    e = lambda t: eb.cap_surface_energy(t, theta_eq, 0.07, 0.002)  # noqa: E731
    assert e(theta_eq) < e(theta_eq - 10.0) and e(theta_eq) < e(theta_eq + 10.0)


def test_a_bad_case_is_named():
    with pytest.raises(ValueError, match="'spin:3'"):
        eb.build_case("spin:3", "cpu", [])


def test_the_rectangle_case_closes_and_names_its_released_energy():
    """rect:ASPECT:MU (a free 5:1 rectangle relaxing towards the disk): the ledger closes over a short run and the
    reference is the perimeter's surface energy above the disk's (the README reports the long run: its pressure work
    exceeds that reference several times)."""
    row = eb.run_case("rect:0.2:0.2", "cpu", 2, 0.05 * vw.TAU_C, [])
    assert row["error"] is None and row["steps"] > 0
    released = row["reference"]["surface_energy_released"]
    assert released == pytest.approx(0.07 * (2 * (7.927e-3 + 1.585e-3) - 2 * math.pi * 2e-3), rel=1e-3)
    assert abs(row["closure"]) < 1e-6 * max(abs(row["work_pressure"]), 1e-12) + 1e-15
    assert row["work_pressure"] > 0.0  # the rims start to retract: surface energy becomes motion
