"""Wedge planning: --vary parsing, the cross product, one-line errors before anything runs, scene hashes."""

from __future__ import annotations

import pytest
from conftest import SCENES

from dropsph_warp.cli import main
from dropsph_warp.scene_parser import SceneError
from dropsph_warp.wedge.variants import parse_vary, plan_wedge, scene_hash

SCENE = SCENES / "wedge_impact_2d.toml"


def test_vary_splits_at_top_level_commas():
    vs = parse_vary("fluid.0.velocity=[0.0,-0.5], [0.0,-1.0]", "s.toml")
    assert vs.key == "fluid.0.velocity" and vs.values == ("[0.0,-0.5]", "[0.0,-1.0]")
    assert parse_vary('scene.description="a, b","c"', "s.toml").values == ('"a, b"', '"c"')
    assert parse_vary("physics.viscosity=1e-3", "s.toml").values == ("1e-3",)


@pytest.mark.parametrize(
    "text, match",
    [
        ("physics.viscosity", r"s\.toml \(--vary\): 'physics\.viscosity': a --vary must look like section\.key=v1,v2"),
        ("physics.viscosity=1e-3,,2e-3", r"empty value in the list"),
        ("physics.viscosity=1e-3,1e-3", r"physics\.viscosity = 1e-3: value listed twice"),
    ],
)
def test_malformed_vary_is_one_line_error(text, match):
    with pytest.raises(SceneError, match=match) as err:
        parse_vary(text, "s.toml")
    assert "\n" not in str(err.value)


def test_cross_product_order_names_and_specs(tmp_path):
    variants = plan_wedge(
        SCENE, ["fluid.0.velocity=[0.0,-0.5],[0.0,-1.5]", "physics.viscosity=1e-3,2e-3,4e-3"], tmp_path / "w"
    )
    assert len(variants) == 6
    assert [v.name for v in variants][:2] == [
        "v000_velocity_0p0_-0p5_viscosity_1e-3",
        "v001_velocity_0p0_-0p5_viscosity_2e-3",
    ]
    assert len({v.name for v in variants}) == 6 and len({v.scene_hash for v in variants}) == 6
    last = variants[-1]
    assert last.values == {"fluid.0.velocity": "[0.0,-1.5]", "physics.viscosity": "4e-3"}
    assert last.parsed == {"fluid.0.velocity": [0.0, -1.5], "physics.viscosity": 0.004}
    assert last.spec.fluids[0].velocity == (0.0, -1.5, 0.0) and last.spec.physics.viscosity == 0.004
    assert last.usd_path == (tmp_path / "w" / last.name / "wedge_impact_2d.usdc").resolve()
    assert not (tmp_path / "w").exists()  # planning writes nothing


def test_scene_hash_follows_the_scene_not_the_output_path(tmp_path):
    a = plan_wedge(SCENE, ["physics.viscosity=1e-3"], tmp_path / "a")[0]
    b = plan_wedge(SCENE, ["physics.viscosity=1e-3"], tmp_path / "b")[0]
    c = plan_wedge(SCENE, ["physics.viscosity=1e-3"], tmp_path / "a", ["output.frames=3"])[0]
    assert a.scene_hash == b.scene_hash == scene_hash(a.spec)
    assert c.scene_hash != a.scene_hash


def test_scene_hash_covers_mesh_file_contents(tmp_path):
    import dataclasses

    from dropsph_warp.spec import SolidSpec

    mesh = tmp_path / "leaf.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    base = plan_wedge(SCENE, ["physics.viscosity=1e-3"], tmp_path / "w")[0].spec
    spec = dataclasses.replace(base, solids=(*base.solids, SolidSpec(shape="mesh", name="leaf", file=str(mesh))))
    before = scene_hash(spec)
    assert scene_hash(spec) == before
    mesh.write_text("v 0 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\n")  # same path, other mesh
    assert scene_hash(spec) != before


@pytest.mark.parametrize(
    "varies, match",
    [
        (
            ["physics.viscosty=1e-3,2e-3"],
            r"\(--vary\): physics\.viscosty = 1e-3: unknown key 'viscosty' in \[physics\]",
        ),
        (["physics.viscosity=1e-3,-1"], r"\(--vary\): physics\.viscosity = -1: "),
        (["fluid.3.radius=0.001"], r"\(--vary\): fluid\.3\.radius = 0\.001: there is no fluid\[3\]"),
        (["physics.viscosity=1e-3", "physics.viscosity=2e-3"], r"physics\.viscosity: varied twice"),
        (["output.path=a.usdc,b.usdc"], r"output\.path: cannot be varied"),
    ],
)
def test_bad_variants_are_scene_errors(tmp_path, varies, match):
    with pytest.raises(SceneError, match=match) as err:
        plan_wedge(SCENE, varies, tmp_path / "w")
    assert "\n" not in str(err.value)


def test_cli_bad_vary_exits_2_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "w"
    code = main(["wedge", str(SCENE), "--vary", "physics.viscosity=1e-3,-1", "--out", str(out), "--device", "cpu"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("dropsph: error: ") and "physics.viscosity = -1" in err
    assert "Traceback" not in err and not out.exists()


def test_cli_scheduler_needs_dask(tmp_path, capsys):
    code = main(
        [
            "wedge",
            str(SCENE),
            "--vary",
            "physics.viscosity=1e-3",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--out",
            str(tmp_path / "w"),
        ]
    )
    assert code == 2 and "--scheduler tcp://127.0.0.1:1: only with --executor dask" in capsys.readouterr().err


def test_dask_missing_is_an_input_error(monkeypatch):
    import sys

    from dropsph_warp.errors import InputError
    from dropsph_warp.wedge.executors import dask_executor

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(InputError, match=r"--executor dask needs Dask distributed.*pip install 'dropsph-warp\[dask\]'"):
        with dask_executor(2):
            pass
