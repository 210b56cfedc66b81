"""The TD loop example (examples/td_loop.py) runs tiny variants through the public API; the public API is stable."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest
from conftest import REPO

import dropsph_warp as dw
from dropsph_warp.io.usd_checks import read_metadata

EXAMPLE = REPO / "examples" / "td_loop.py"


def test_td_loop_runs_and_writes_valid_usd(tmp_path):
    spec = importlib.util.spec_from_file_location("td_loop", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.main(
        device="cpu",
        sigmas=(0.07,),
        thetas=(60.0, 120.0),
        frames=1,
        out=tmp_path,
        extra=["numerics.particle_spacing=5e-4"],
    )
    assert [r["variant"] for r in rows] == ["sigma0.07_theta60", "sigma0.07_theta120"]
    assert all(r["valid"] and r["frames"] == 1 and r["particles"] > 200 for r in rows)
    meta = read_metadata(rows[1]["cache"])["customLayerData"]["dropsph"]
    assert meta["physics"]["surface_tension"] == pytest.approx(0.07)
    assert (tmp_path / "sigma0.07_theta120" / "drop.clips").is_dir()


def test_public_api_names_resolve_and_are_documented():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Python API") :]
    section = section[: section.index("\n## ", 10)]
    for name in dw.__all__:
        assert getattr(dw, name) is not None
        assert f"`{name}" in section, f"{name} is in dropsph_warp.__all__ but not in the README's Python API section"
    listed = set(re.findall(r"^\| `(\w+)", section, flags=re.M))
    assert listed == set(dw.__all__), f"README API table vs __all__: {sorted(listed ^ set(dw.__all__))}"
    with pytest.raises(AttributeError):
        dw.not_a_name  # noqa: B018


def test_import_is_lazy():
    # importing the package loads neither Warp nor USD (dropsph check stays fast)
    code = "import sys, dropsph_warp; print('warp' in sys.modules, 'pxr' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.split() == ["False", "False"]
