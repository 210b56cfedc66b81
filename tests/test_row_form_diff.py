"""benchmarks/row_form_diff.py: every row-kernel launch of a step run in two row forms from one state and compared
(session 27's probe for the WARPS form's one-ulp differences on a GPU).  Here on the CPU, where THREADS and TILES are
bit for bit: the tool finds every launch of the contact-force scene equal, tells a one-ulp change apart, and refuses
the WARPS form."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import row_form_diff


def test_compare_outputs_counts_an_ulp():
    a = np.linspace(0.0, 1.0, 12, dtype=np.float32).reshape(4, 3)
    b = a.copy()
    assert row_form_diff.compare_outputs([a], [b]) == (0, 0.0)
    b[2, 1] = np.nextafter(b[2, 1], np.float32(2.0))
    ints = np.arange(3, dtype=np.int32)
    elements, largest = row_form_diff.compare_outputs([a, ints], [b, ints.copy()])
    assert elements == 1 and 0.0 < largest < 1e-6  # one vec3 element, one ulp of ~0.5


def test_threads_against_tiles_on_the_cpu(tmp_path, capsys):
    assert row_form_diff.main(["--device", "cpu", "--forms", "threads", "tiles", "--steps", "2", "--tag", "t",
                               "--out", str(tmp_path)]) == 0  # fmt: skip
    data = json.loads((tmp_path / "row_form_diff_t.json").read_text())
    kernels = {r["kernel"] for r in data["rows"]}
    assert {"eval_contact_force_breinlinger", "spread_contact_force", "compute_ppe_system"} <= kernels
    assert data["all_equal"] and all(r["launches"] >= 2 for r in data["rows"])
    assert "all launches equal: True" in capsys.readouterr().out


def test_warps_refused_on_the_cpu():
    with pytest.raises(SystemExit):
        row_form_diff.main(["--device", "cpu", "--forms", "tiles", "warps"])
