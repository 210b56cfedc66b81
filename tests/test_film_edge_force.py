"""benchmarks/film_edge_force.py: the rest-step force on a film edge, 2D, two layers (seconds).

Asserts what holds at this size and what any wetting model must get right: at 90 deg the wall is a mirror, so the
film's edge carries Young's sigma (1 - cos 90) = sigma like half of a free sheet of twice its thickness (measured
1.14 sigma; the free sheet 1.11 x 2 sigma); the retraction grows with theta; the two halves cancel.  The size of the
angle dependence -- about a third of Young's, the README's table -- is reported, not asserted."""

from __future__ import annotations

import json

import pytest

import benchmarks.film_edge_force as fef

RELAX = 5.0e-5  # s


@pytest.fixture(scope="module")
def films():
    return {theta: fef.film_edge(2, theta, relax_s=RELAX) for theta in (60.0, 90.0, 120.0)}


def test_a_film_on_a_90_degree_wall_carries_sigma(films):
    r = films[90.0]
    assert r["young"] == pytest.approx(-fef.vw.SIGMA)
    assert r["ratio"] == pytest.approx(1.0, abs=0.25)


def test_the_free_sheet_edge_carries_two_sigma():
    s = fef.free_sheet(4, relax_s=RELAX)
    assert s["ratio"] == pytest.approx(1.0, abs=0.2)


def test_retraction_grows_with_the_contact_angle_and_the_halves_cancel(films):
    forces = [films[t]["force_per_edge"] for t in (60.0, 90.0, 120.0)]
    assert all(f < 0.0 for f in forces)  # every edge is pulled back towards the film
    assert forces[0] > forces[1] > forces[2]  # and harder on a less wetting plate
    for r in films.values():
        assert abs(r["force_total_per_edge"]) < 0.01 * abs(r["force_per_edge"])


def test_the_script_writes_its_table(tmp_path, monkeypatch):
    monkeypatch.setattr(fef, "RESULTS", tmp_path)
    argv = ["--device", "cpu", "--layers", "2", "--theta", "90", "--relax", "0.05", "--tag", "t"]
    assert fef.main(argv) == 0
    data = json.loads((tmp_path / "film_edge_force_t.json").read_text())
    assert [(r["theta"], r["layers"]) for r in data["rows"]] == [(90.0, 2)]
    assert [s["layers"] for s in data["free_sheets"]] == [4]
    assert (tmp_path / "film_edge_force_t.png").stat().st_size > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--theta", "190"], "--theta: 190 deg is outside (0, 180)"),
        (["--layers", "1"], "--layers: 1 is below 2"),
        (["--relax", "-1"], "--relax: -1 ms is negative"),
    ],
)
def test_bad_arguments_are_named(argv, message, capsys):
    with pytest.raises(SystemExit):
        fef.main(argv)
    assert message in capsys.readouterr().err
