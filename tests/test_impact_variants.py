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


def test_every_variant_builds_a_valid_scene():
    # a misspelt key or value in a variant would only show on the card, after the runs before it
    from benchmarks.frontier.cases import impact_simulation

    for name, extra in VARIANTS.items():
        sim = impact_simulation(VariantConfig(f"isph-{name}", extra=extra), 4.0, "cpu")
        num = sim.spec.numerics
        expected = "wcsph" if name.startswith("wcsph") else "isph"
        assert num.scheme == expected, name
        for override in extra:  # each override reached the spec
            key, value = override.split("=", 1)
            got = getattr(sim.spec.numerics if key.startswith("numerics.") else sim.spec.physics, key.split(".")[1])
            assert str(got).lower() == value.strip('"').lower() or float(got) == float(value), (name, key, got)


def test_the_graph_flag_reaches_the_configuration(tmp_path):
    result = run(["base"], [4.0], "cpu", tmp_path / "g.json", frame_graph=True)
    assert result["frame_graph"] is True and result["rows"][0]["status"] == "ok"
