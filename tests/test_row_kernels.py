"""The row kernels and their thread-per-particle twins are built from one source (kernels/params.py,
``row_kernel_pair``): the row form is 2D (particle, lane), its ``_plain`` twin stays 1D.  A 2D ``_plain``
kernel gives the same results but loses the CPU's linear-index fast path (passes 3-14 % slower at 1e4
particles on the project's 2-core Xeon), and nothing else would notice.  (Row = thread results:
test_speed_parity.)"""

from __future__ import annotations

import importlib
import pkgutil

import pytest
import warp as wp

import dropsph_warp.kernels as kernels_pkg
from dropsph_warp.kernels.params import ROW_LANES


def _row_kernels():
    found = {}
    for info in pkgutil.iter_modules(kernels_pkg.__path__):
        module = importlib.import_module(f"{kernels_pkg.__name__}.{info.name}")
        for value in vars(module).values():
            if isinstance(value, wp.Kernel) and hasattr(value, "dropsph_row_lanes"):
                found[value.key] = value
    return found


ROW_KERNELS = _row_kernels()


def test_the_neighbour_passes_have_row_forms():
    assert {
        "compute_geometry",
        "compute_free_surface",
        "eval_viscosity_morris",
        "compute_ppe_system",
        "apply_ppe_operator",
        "solve_jacobi_sweep",
        "apply_pressure_correction",
        "apply_shifting",
        "find_contact_line",  # session 26: one thread's chain of its row's loads was the step's slowest at 1e4
        "eval_contact_force_breinlinger",
        "spread_contact_force",
    } <= set(ROW_KERNELS)


@pytest.mark.parametrize("name", sorted(ROW_KERNELS))
def test_row_kernel_and_its_thread_twin(name):
    row = ROW_KERNELS[name]
    plain = row.dropsph_plain
    assert row.dropsph_row_lanes == ROW_LANES
    assert plain.key == f"{name}_plain" and not hasattr(plain, "dropsph_row_lanes")
    assert getattr(importlib.import_module(row.func.__module__), f"{name}_plain") is plain
    row.module.get_module_hash()  # hashing infers each kernel's launch dimensionality (no compile)
    assert row.adj.kernel_dim == 2, "the row form is launched tiled: (particle, lane)"
    assert plain.adj.kernel_dim == 1, "a 2D wp.tid() reached the thread form (see row_kernel_pair)"
