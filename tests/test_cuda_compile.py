"""Every kernel module compiles for a GPU (sm_90, an H100's) on this machine too, through Warp's ahead-of-time
path and NVRTC, no driver needed: a CUDA-only code path (tile reductions of the row kernels, the CellGrid forms
of a frame loop) that does not compile is caught here, not on a lent card."""

from __future__ import annotations

import importlib
import pkgutil

import pytest
import warp as wp

import dropsph_warp.kernels as kernel_package

MODULES = [m.name for m in pkgutil.iter_modules(kernel_package.__path__)]
NO_KERNELS = {"params", "sph_kernels", "lanes"}  # structs and functions only: nothing to compile on their own
# (the row kernels' WARPS twins build in modules of their own: tests/test_warp_rows.py compiles those)


def test_every_module_with_kernels_is_listed():
    assert {"curvature", "density", "pressure", "neighbors", "cell_grid", "wall_images"} <= set(MODULES)
    assert NO_KERNELS <= set(MODULES)


@pytest.mark.parametrize("name", sorted(set(MODULES) - NO_KERNELS))
def test_module_compiles_for_sm90(name, tmp_path):
    module = importlib.import_module(f"dropsph_warp.kernels.{name}")
    wp.init()
    try:
        paths = wp.compile_aot_module(module, arch=90, module_dir=tmp_path)
    except RuntimeError as exc:
        if "nvrtc" in str(exc).lower() and "not" in str(exc).lower():
            pytest.skip(f"this Warp build has no NVRTC: {exc}")
        raise
    assert paths and all(p.suffix in (".cubin", ".ptx") and p.stat().st_size > 0 for p in paths)
