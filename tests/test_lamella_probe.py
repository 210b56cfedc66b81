"""benchmarks/lamella_probe.py: the lamella's figures on hand-made positions, and the script on a coarse drop (CPU)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import lamella_probe as bench


def _film(dx: float, spacing: float) -> np.ndarray:
    """A 3-layer square film on the plate, 0.5 dx up, from radius 2 to 10 dx, at ``spacing`` dx."""
    g = np.arange(-10.0, 10.0 + 1e-9, spacing) * dx
    x, z = np.meshgrid(g, g)
    keep = np.hypot(x, z).ravel() > 2.0 * dx
    layers = [np.c_[x.ravel()[keep], np.full(keep.sum(), (0.5 + k * spacing) * dx), z.ravel()[keep]] for k in range(3)]
    return np.vstack(layers)


def test_a_lattice_film_reads_its_spacing_its_height_and_one_piece():
    dx = 1e-4
    x = _film(dx, 1.0)
    fs = np.zeros(len(x), dtype=np.int32)
    fs[x[:, 1] > 2.0 * dx] = 1  # the top layer
    s = bench.lamella_state(x, fs, np.full(len(x), 50.0), dx, r0=2.0 * dx)
    assert s["pieces"] == 1 and s["largest_fraction"] == 1.0 and s["lamella"] == len(x)
    assert s["nn_median_dx"] == pytest.approx(1.0) and s["nn_p5_dx"] == pytest.approx(1.0)
    assert s["lamella_free_surface"] == pytest.approx(1.0 / 3.0) and s["pressure_median_pa"] == 50.0
    assert s["height_p95_dx"] == pytest.approx(2.5)


def test_a_torn_film_counts_its_pieces_and_a_squeezed_one_its_spacing():
    dx = 1e-4
    x = _film(dx, 1.0)
    torn = x[np.abs(x[:, 0]) > 3.5 * dx]  # a gap of 7 dx across the middle: two halves
    s = bench.lamella_state(torn, np.zeros(len(torn)), np.zeros(len(torn)), dx, r0=2.0 * dx)
    assert s["pieces"] == 2 and s["largest_fraction"] == pytest.approx(0.5)
    squeezed = _film(dx, 0.7)
    s = bench.lamella_state(squeezed, np.zeros(len(squeezed)), np.zeros(len(squeezed)), dx, r0=2.0 * dx)
    assert s["nn_median_dx"] == pytest.approx(0.7)


def test_no_lamella_reads_nan_not_an_error():
    dx = 1e-4
    x = np.array([[0.0, 20 * dx, 0.0], [dx, 20 * dx, 0.0]])  # the drop still in the air
    s = bench.lamella_state(x, np.zeros(2), np.zeros(2), dx, r0=2.0 * dx)
    assert s["lamella"] == 0 and math.isnan(s["nn_median_dx"]) and s["pieces"] == 1


def test_the_script_on_a_coarse_drop_writes_its_rows(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "RESULTS", tmp_path)
    argv = ["--device", "cpu", "--level", "5", "--until", "0.4", "--every", "0.2", "--variants", "base", "--tag", "t"]
    assert bench.main(argv) == 0
    rows = json.loads((tmp_path / "lamella_probe_t.json").read_text())["rows"]
    assert [r["t_over_D0_U"] for r in rows] == pytest.approx([0.2, 0.4])
    assert all(r["variant"] == "base" and r["pieces"] >= 1 and 0 < r["largest_fraction"] <= 1 for r in rows)
    assert rows[-1]["lamella"] > 0 and 0.0 < rows[-1]["nn_median_dx"] < 2.0  # the drop has reached the plate


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--every", "0"])
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--variants", "no_such_variant"])
