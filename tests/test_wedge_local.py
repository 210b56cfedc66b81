"""A wedge through the CLI on the local (spawn) process pool: a failing variant is reported and does not stop
the others, and a re-run skips what is finished (the done marker carries the scene hash)."""

from __future__ import annotations

import concurrent.futures as cf
import json

import pytest
from conftest import SCENES

from dropsph_warp.cli import main
from dropsph_warp.io.usd_checks import validate_cache
from dropsph_warp.wedge import plan_wedge, run_wedge
from dropsph_warp.wedge.task import is_done

SCENE = SCENES / "wedge_impact_2d.toml"
# dt_min = 9e-5 s is above the first step's CFL dt (5e-5 s at 1 m/s): those variants stop at step 1
VARY = ["physics.viscosity=1e-3,1e-2", "numerics.dt_min=1e-8,9e-5"]
SET = ["--set", "output.frames=2"]


@pytest.fixture(scope="module")
def local_wedge(tmp_path_factory):
    out = tmp_path_factory.mktemp("wedge_local")
    argv = ["wedge", str(SCENE), "--out", str(out), "--device", "cpu", "--workers", "2", "--quiet", *SET]
    for v in VARY:
        argv += ["--vary", v]
    code = main(argv)
    return out, code, argv


def _summary(out):
    return json.loads((out / "wedge_summary.json").read_text())


def test_local_wedge_outputs(local_wedge):
    out, code, _ = local_wedge
    assert code == 1  # some variants failed
    summary = _summary(out)
    assert summary["executor"] == "local" and summary["stage_problems"] == []
    ok = [r for r in summary["variants"] if r["status"] == "ok"]
    assert [r["name"] for r in ok] == ["v000_viscosity_1e-3_dt_min_1e-8", "v002_viscosity_1e-2_dt_min_1e-8"]
    for r in ok:
        assert r["device"] == "cpu" and r["worker"].startswith("local-") and r["steps"] > 0
        assert validate_cache(r["usd_path"], velocity_rtol=None) == [] and r["usd_problems"] == []
        frames = json.loads(open(r["metrics_path"]).read())["frames"]
        assert len(frames) == 3 and r["beta_max"] > 1.0
        assert (out / r["name"] / "done.json").is_file()
    assert (out / "wedges.usda").is_file() and (out / "wedge_summary.png").read_bytes()[:4] == b"\x89PNG"


def test_failures_are_isolated_and_reported(local_wedge):
    out, _, _ = local_wedge
    summary = _summary(out)
    failed = [r for r in summary["variants"] if r["status"] == "failed"]
    assert [r["name"] for r in failed] == ["v001_viscosity_1e-3_dt_min_9e-5", "v003_viscosity_1e-2_dt_min_9e-5"]
    for r in failed:
        assert r["error"].startswith("SimulationError: step 1 at t = 0 s: time step")
        assert "fell below numerics.dt_min" in r["error"]
        assert not (out / r["name"] / "done.json").exists()
    md = (out / "wedge_summary.md").read_text()
    assert md.count("| failed |") == 2 and md.count("| ok |") == 2 and "fell below numerics.dt_min" in md


def test_rerun_skips_finished_variants(local_wedge):
    out, _, argv = local_wedge
    submitted = []

    class Recording(cf.ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            submitted.append(args[0]["name"])
            return super().submit(fn, *args, **kwargs)

    variants = plan_wedge(SCENE, VARY, out, ["output.frames=2"])
    before = {v.name: (v.done_path.read_bytes() if v.done_path.exists() else None) for v in variants}
    with Recording(max_workers=1) as pool:
        result = run_wedge(variants, out, pool, device="cpu")
    assert sorted(submitted) == ["v001_viscosity_1e-3_dt_min_9e-5", "v003_viscosity_1e-2_dt_min_9e-5"]
    assert [r.get("skipped", False) for r in result.results] == [True, False, True, False]
    for v in variants:
        if before[v.name] is not None:
            assert v.done_path.read_bytes() == before[v.name]  # untouched
    assert result.stage_problems == [] and len(result.failed) == 2


def test_changed_scene_reruns(local_wedge):
    out, _, _ = local_wedge
    variants = plan_wedge(SCENE, VARY, out, ["output.frames=2"])
    changed = plan_wedge(SCENE, VARY, out, ["output.frames=2", "physics.density=998.0"])
    assert is_done(variants[0].folder, variants[0].scene_hash) is not None
    assert is_done(changed[0].folder, changed[0].scene_hash) is None  # same folder, other scene: not done
    # a done marker whose hash no longer matches is rerun (and rewritten with the new hash)
    marker = json.loads(variants[2].done_path.read_text())
    marker["scene_hash"] = "0" * 64
    variants[2].done_path.write_text(json.dumps(marker))
    with cf.ThreadPoolExecutor(max_workers=1) as pool:
        result = run_wedge([variants[0], variants[2]], out, pool, device="cpu")
    assert [r.get("skipped", False) for r in result.results] == [True, False]
    assert result.results[1]["status"] == "ok"
    assert json.loads(variants[2].done_path.read_text())["scene_hash"] == variants[2].scene_hash
