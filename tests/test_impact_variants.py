"""benchmarks/impact_variants.py: the frontier impact with one scene option changed, on a coarse drop (CPU)."""

from __future__ import annotations

import json
import math

from benchmarks.impact_variants import VARIANTS, VariantConfig, run


def test_a_variant_adds_its_overrides_after_the_base_configuration():
    cfg = VariantConfig("isph-ghost_fill", extra=VARIANTS["ghost_fill"])
    ov = cfg.overrides()
    assert ov[-1] == 'numerics.free_surface_condition="ghost_fill"' and 'numerics.scheme="isph"' in ov
    assert VariantConfig("isph-base").overrides() == [*VariantConfig("x").overrides()]


def test_two_variants_on_a_coarse_drop_write_their_rows(tmp_path):
    out = tmp_path / "v.json"
    result = run(["base", "morris_walls"], [4.0], "cpu", out)
    rows = json.loads(out.read_text())["rows"]
    assert [r["variant"] for r in rows] == ["base", "morris_walls"] == [r["variant"] for r in result["rows"]]
    for r in rows:
        assert r["status"] == "ok" and math.isfinite(r["beta"]) and r["beta"] >= 1.0 and r["pieces_at_max"] >= 1
    assert rows[1]["overrides"] == ['numerics.wall_velocity="morris"']
