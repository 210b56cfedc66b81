"""Which kernel makes two row forms differ? Host-driven steps of a scene in which every row-kernel launch runs in
both forms from the same inputs and outputs, and the two results are compared bit for bit.

    python -m benchmarks.row_form_diff --device cuda:0 --forms tiles warps --case laplace_wetting --steps 3

Session 27: on an H100 the WARPS form (kernels/lanes.py) gave the TILES form's frames bit for bit in two test scenes
and differed by one float32 ulp in a few coordinates of the Laplace-pressure scene with the contact force; this finds
the launch where that starts.  For each launch of a row kernel: copy its output arrays, launch form A, keep A's
outputs, put the copies back, launch form B and compare; the step goes on with B's outputs, so later launches see
one history.  On the CPU ``--forms threads tiles`` (bit for bit there: one lane) checks the tool itself
(tests/test_row_form_diff.py).  Prints a table (kernel, launches, launches that differ, elements that differ, largest
absolute difference) and writes ``benchmarks/results/row_form_diff_<tag>.json``.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from benchmarks.check_same_results import CASES, ROOT, SMALL
from benchmarks.common import RESULTS, device_name, init_device, markdown_table, source_commit, write_json
from dropsph_warp.kernels.lanes import ROW_FORM_NAMES as FORMS


def _element_rows(values: np.ndarray) -> np.ndarray:
    """An array's elements as rows of bytes (a vec3 or mat33 element is one row)."""
    flat = np.ascontiguousarray(values)
    return flat.view(np.uint8).reshape(flat.shape[0], -1) if flat.ndim else flat.view(np.uint8).reshape(1, -1)


def compare_outputs(a: list[np.ndarray], b: list[np.ndarray]) -> tuple[int, float]:
    """(elements that differ in their bytes, largest absolute difference of a float output) over the arrays."""
    differing, largest = 0, 0.0
    for x, y in zip(a, b, strict=True):
        if x.size == 0:
            continue
        rows = np.any(_element_rows(x) != _element_rows(y), axis=1)
        differing += int(rows.sum())
        if rows.any() and np.issubdtype(x.dtype, np.floating):
            largest = max(largest, float(np.nanmax(np.abs(x.astype(np.float64) - y.astype(np.float64)))))
    return differing, largest


@contextmanager
def both_forms(form_a: int, form_b: int, record: dict):
    """Run every row-kernel launch (``launch_rows``) in ``form_a`` and ``form_b`` from the same state, counting the
    launches whose outputs differ in ``record`` (kernel key -> [launches, differing launches, elements, max diff])."""
    import warp as wp

    from dropsph_warp import pressure_solvers, solver

    original = pressure_solvers.launch_rows

    def launch(kernel, n, inputs, outputs, device, rows):
        if getattr(kernel, "dropsph_row_lanes", None) is None:
            return original(kernel, n, inputs, outputs, device, rows)
        outputs = list(outputs)
        saved = [wp.clone(o) if isinstance(o, wp.array) else None for o in outputs]
        original(kernel, n, inputs, outputs, device, form_a)
        first = [o.numpy().copy() for o in outputs if isinstance(o, wp.array)]
        for o, s in zip(outputs, saved, strict=True):
            if s is not None:
                wp.copy(o, s)
        original(kernel, n, inputs, outputs, device, form_b)
        second = [o.numpy() for o in outputs if isinstance(o, wp.array)]
        elements, largest = compare_outputs(first, second)
        entry = record.setdefault(kernel.key, [0, 0, 0, 0.0])
        entry[0] += 1
        entry[1] += int(elements > 0)
        entry[2] += elements
        entry[3] = max(entry[3], largest)

    pressure_solvers.launch_rows = launch
    solver.launch_rows = launch  # solver.py imported the name
    try:
        yield record
    finally:
        pressure_solvers.launch_rows = original
        solver.launch_rows = original


def diff_case(case: str, device: str, forms: tuple[str, str], steps: int) -> list[dict]:
    """Rows of the table for ``steps`` host-driven steps of check_same_results' case ``case``."""
    from dropsph_warp import Simulation
    from dropsph_warp.spec import SceneSpec

    overrides = dict((name, o) for name, o, _ in CASES)[case]
    spec = SceneSpec.from_toml(ROOT / "scenes" / "droplet_on_plate.toml", [*SMALL, *overrides])
    form_a, form_b = FORMS[forms[0]], FORMS[forms[1]]
    sim = Simulation(spec, device, graph=False, row_kernels=max(form_a, form_b, 1))  # compact rows for the row forms
    record: dict = {}
    with both_forms(form_a, form_b, record):
        for _ in range(steps):
            sim.step()
    return [
        {
            "case": case,
            "kernel": k,
            "launches": v[0],
            "launches_differing": v[1],
            "elements_differing": v[2],
            "max_abs_difference": v[3],
        }
        for k, v in sorted(record.items())
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--forms", nargs=2, default=["tiles", "warps"], choices=sorted(FORMS), help="the two row forms")
    ap.add_argument("--case", nargs="+", default=["laplace_wetting"], choices=[name for name, _, _ in CASES])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--out", type=Path, default=None, help="folder for the JSON (default benchmarks/results)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps: {args.steps}; allowed: an integer >= 1")
    device = init_device(args.device)
    import warp as wp

    if "warps" in args.forms and not wp.get_device(device).is_cuda:
        ap.error(f"--forms {' '.join(args.forms)}: the warps form needs a CUDA device, not {device}")
    rows = [r for case in args.case for r in diff_case(case, device, tuple(args.forms), args.steps)]
    print(markdown_table(rows, ["case", "kernel", "launches", "launches_differing", "elements_differing",
                                "max_abs_difference"]))  # fmt: skip
    tag = args.tag or ("gpu" if wp.get_device(device).is_cuda else "cpu")
    data = {
        "card": device_name(device),
        "device": device,
        "commit": source_commit(),
        "forms": args.forms,
        "steps": args.steps,
        "all_equal": all(r["elements_differing"] == 0 for r in rows),
        "rows": rows,
    }
    path = write_json((args.out or RESULTS) / f"row_form_diff_{tag}.json", data)
    print(f"all launches equal: {data['all_equal']} ({data['card']}; wrote {path})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
