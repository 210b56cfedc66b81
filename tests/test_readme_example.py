"""The README's Python API example (examples/api_quickstart.py) runs, writes a valid USD cache, and is
the code the README shows."""

from __future__ import annotations

import importlib.util

from conftest import REPO

from dropsph_warp.io.usd_checks import read_frames, validate_cache

EXAMPLE = REPO / "examples" / "api_quickstart.py"


def _load_example():
    spec = importlib.util.spec_from_file_location("api_quickstart", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_shows_the_example():
    text = EXAMPLE.read_text(encoding="utf-8")
    code = text[text.index("import argparse") :].strip()  # the file without its docstring
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert f"```python\n{code}\n```" in readme, "README's Python API block differs from examples/api_quickstart.py"


def test_readme_example_runs(tmp_path, capsys):
    example = _load_example()
    out = tmp_path / "quickstart.usdc"
    # the built-in default scene, coarsened so the example runs in seconds
    result = example.main(device="cpu", frames=2, out=out, overrides=["numerics.particle_spacing=5e-4"])
    assert result["frames"] == 2 and result["steps"] > 2
    assert result["time"] > 2.0e-3  # two 1 ms frames, then half a frame
    assert result["min_height"] > 0.0  # nobody crossed the plate
    assert validate_cache(out, velocity_rtol=None) == []
    frames = read_frames(out)
    assert [f["frame"] for f in frames] == [0, 1, 2]
    assert {"density", "pressure", "free_surface"} <= set(frames[-1]["primvars"])
    printed = capsys.readouterr().out
    assert "frame 2:" in printed and "particles left the domain" in printed
