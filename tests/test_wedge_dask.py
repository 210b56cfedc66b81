"""A wedge of 4 variants through a ``distributed.LocalCluster`` started here (2 single-threaded worker
processes), with every output checked: each variant's USD cache and metrics JSON, the done markers,
``wedges.usda`` (UsdValidation, and each variant selection composing that variant's cache) and the summary."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
from conftest import SCENES
from pxr import Usd, UsdGeom

from dropsph_warp.io.usd_checks import read_frames, validate_cache
from dropsph_warp.wedge import plan_wedge, run_wedge
from dropsph_warp.wedge.stage import PRIM_PATH, VARIANT_SET, validate_wedge_stage

distributed = pytest.importorskip("distributed")

VARY = ["fluid.0.velocity=[0.0,-0.5],[0.0,-1.5]", "physics.viscosity=1e-3,1e-2"]


@pytest.fixture(scope="module")
def dask_wedge(tmp_path_factory):
    out = tmp_path_factory.mktemp("wedge_dask")
    variants = plan_wedge(SCENES / "wedge_impact_2d.toml", VARY, out, ["output.frames=3"])
    logs = []
    result = run_wedge(variants, out, "dask", workers=2, device="cpu", log=logs.append)
    return out, variants, result, logs


def test_every_variant_ran_on_a_dask_worker(dask_wedge):
    out, variants, result, logs = dask_wedge
    assert len(variants) == 4 and not result.failed, result.failed
    assert result.executor.startswith("dask at tcp://")
    assert len(result.assignment) == 2 and all(" -> cpu" in a for a in result.assignment)
    workers = {a.split(" ")[0] for a in result.assignment}
    for r in result.results:
        assert r["status"] == "ok" and r["device"] == "cpu" and r["worker"] in workers
        assert r["pid"] != os.getpid()  # ran in a worker process, not here
    assert any(line.startswith("[4/4] ") for line in logs)


def test_variant_outputs(dask_wedge):
    out, variants, result, _ = dask_wedge
    for v, r in zip(variants, result.results, strict=True):
        assert r["usd_path"] == str(v.usd_path) and v.usd_path.parent == out.resolve() / v.name
        assert validate_cache(v.usd_path, velocity_rtol=None) == []
        frames = read_frames(v.usd_path)
        assert len(frames) == 4 and len(frames[0]["positions"]) > 50
        metrics = json.loads(open(r["metrics_path"]).read())
        assert len(metrics["frames"]) == 4
        speed = -metrics["frames"][0]["com_velocity"][1]
        assert speed == pytest.approx(abs(v.parsed["fluid.0.velocity"][1]), rel=1e-3)
        done = json.loads(v.done_path.read_text())
        assert done["scene_hash"] == v.scene_hash and done["result"]["status"] == "ok"
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"


def test_wedge_stage_switches_between_the_caches(dask_wedge):
    out, variants, result, _ = dask_wedge
    assert result.stage_path == out.resolve() / "wedges.usda" and result.stage_problems == []
    assert validate_wedge_stage(result.stage_path, {v.name: v.usd_path for v in variants}) == []
    stage = Usd.Stage.Open(str(result.stage_path))
    prim = stage.GetPrimAtPath(PRIM_PATH)
    vset = prim.GetVariantSets().GetVariantSet(VARIANT_SET)
    assert vset.GetVariantNames() == [v.name for v in variants]
    assert vset.GetVariantSelection() == variants[0].name
    for v in variants:
        vset.SetVariantSelection(v.name)
        inst = UsdGeom.PointInstancer(stage.GetPrimAtPath(f"{PRIM_PATH}/Droplets"))
        last = read_frames(v.usd_path)[-1]
        composed = np.array(inst.GetPositionsAttr().Get(last["frame"]), dtype=np.float32)
        assert np.array_equal(composed, last["positions"])  # the selection shows this variant's cache
        assert prim.GetCustomDataByKey("dropsph:wedge") == v.values


def test_stage_check_catches_a_wrong_reference(dask_wedge, tmp_path):
    out, variants, result, _ = dask_wedge
    copy = tmp_path / "w"
    shutil.copytree(out, copy)
    text = (copy / "wedges.usda").read_text()
    a, b = variants[0].name, variants[1].name
    swapped = text.replace(f"./{a}/", "./@@A@@/").replace(f"./{b}/", f"./{a}/").replace("./@@A@@/", f"./{b}/")
    (copy / "wedges.usda").write_text(swapped)
    problems = validate_wedge_stage(copy / "wedges.usda", {v.name: copy / v.name / v.usd_path.name for v in variants})
    assert any(p.startswith(f"variant {a}: references ") for p in problems), problems


def test_summary(dask_wedge):
    out, variants, result, _ = dask_wedge
    summary = json.loads((out / "wedge_summary.json").read_text())
    assert summary["keys"] == ["fluid.0.velocity", "physics.viscosity"] and summary["stage_problems"] == []
    rows = {r["name"]: r for r in summary["variants"]}
    assert list(rows) == [v.name for v in variants]
    for v in variants:
        r = rows[v.name]
        assert r["values"] == v.values and r["status"] == "ok"
        assert r["impact_speed"] == pytest.approx(abs(v.parsed["fluid.0.velocity"][1]))
        assert r["d0"] == pytest.approx(2e-3, rel=0.05)  # the drop's 2 mm diameter
        assert r["beta_max"] == pytest.approx(r["max_spread_diameter"] / r["d0"]) and r["beta_max"] > 1.0
        assert r["reynolds"] == pytest.approx(1000 * r["impact_speed"] * r["d0"] / v.spec.physics.viscosity)
    md = (out / "wedge_summary.md").read_text().splitlines()
    assert md[2].startswith("| variant | fluid.0.velocity | physics.viscosity | status |")
    assert sum(line.startswith("| v00") for line in md) == 4
    assert (out / "wedge_summary.png").read_bytes()[:4] == b"\x89PNG"
