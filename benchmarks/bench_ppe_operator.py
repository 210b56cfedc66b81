"""The PPE operator's and Jacobi sweep's cost per application on a real impact state: the engine's cached kernels
against session 24's (session 25).

    python -m benchmarks.bench_ppe_operator --device cuda:0 --levels 24 32 48 --tag gpu

The frontier impact at R/dx ``level`` is advanced to ``--until`` D0/U host-driven (so the bound operator, its
neighbour list, cached a_ij and free-surface flags are the scene's own), then each form's launch is captured
``--repeats`` times in one graph and timed (best of 5 replays; on the CPU device Warp's capture replays the same
launches):

- ``masked``: session 24's cached operator, which read each neighbour's free-surface flag to leave the Dirichlet
  rows' values out (kept here as the reference);
- ``unmasked``: the same loop without the flag (valid because the solvers now keep the Dirichlet rows of their
  vector at zero, dropsph_warp/pressure_solvers.py);
- ``engine``: kernels/pressure.py's ``apply_ppe_operator_cached_plain`` (the thread form): unmasked, four entries'
  loads before their adds;
- ``jacobi-masked`` / ``jacobi-engine``: the same pair for the sweep (``solve_jacobi_sweep_cached_plain``).

Every form is applied to the state's pressure with its Dirichlet rows zeroed, as in a solve; the engine's forms must
give the masked ones' values bit for bit (``bitwise``). Prints a table of microseconds an application and the list
bytes streamed per second (8 B an entry: index and a_ij); writes ``benchmarks/results/ppe_operator_<tag>.json`` and a
PNG of the microseconds against the fluid count.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import warp as wp

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, source_commit, write_json
from dropsph_warp.kernels import pressure as pk
from dropsph_warp.kernels.params import SphParams

wp.set_module_options({"enable_backward": False})

COLUMNS = [
    "r_over_dx",
    "form",
    "fluid",
    "entries",
    "surface_rows",
    "us_per_application",
    "list_GB_per_s",
    "speedup",
    "bitwise",
]


def _make_reference_operator(masked: bool):
    # session 24's apply_ppe_operator_cached (a thread kernel then; masked), and the same loop without the
    # neighbour's flag, one entry at a time (unmasked)
    def operator(
        particle_free_surface: wp.array(dtype=wp.int32),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        ppe_coefficient_cache: wp.array(dtype=float),
        params: SphParams,
        ppe_ghost: wp.array(dtype=float),
        pressure: wp.array(dtype=float),
        result: wp.array(dtype=float),
    ):
        i = wp.tid()
        pi = pressure[i]
        ghost = params.ghost_fill != 0
        if particle_free_surface[i] != 0 and not ghost:
            result[i] = pi
            return
        acc = float(0.0)
        start = neighbor_start[i]
        for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
            j = neighbor_index[k]
            if j < params.fluid_count:
                pj = float(0.0)
                if wp.static(masked):
                    if particle_free_surface[j] == 0 or ghost:
                        pj = pressure[j]
                else:
                    pj = pressure[j]
                acc += ppe_coefficient_cache[k] * (pi - pj)
        if ghost:
            acc += ppe_ghost[i] * pi
        result[i] = acc

    return wp.kernel(operator, name="operator_masked" if masked else "operator_unmasked")


operator_masked = _make_reference_operator(True)
operator_unmasked = _make_reference_operator(False)


@wp.kernel
def jacobi_masked(
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    ppe_coefficient_cache: wp.array(dtype=float),
    params: SphParams,
    ppe_rhs: wp.array(dtype=float),
    ppe_diag: wp.array(dtype=float),
    relaxation: float,
    pressure_in: wp.array(dtype=float),
    pressure_out: wp.array(dtype=float),
):
    # session 24's solve_jacobi_sweep_cached (a thread kernel then), the Dirichlet rows written as the engine's sweep
    # writes them (0)
    i = wp.tid()
    ghost = params.ghost_fill != 0
    if particle_free_surface[i] != 0 and not ghost:
        pressure_out[i] = 0.0
        return
    off = float(0.0)
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        if j < params.fluid_count:
            if particle_free_surface[j] == 0 or ghost:
                off += ppe_coefficient_cache[k] * pressure_in[j]
    p_jacobi = (ppe_rhs[i] + off) / ppe_diag[i]
    pressure_out[i] = (1.0 - relaxation) * pressure_in[i] + relaxation * p_jacobi


def time_launch(launch, device: str, repeats: int, replays: int = 5) -> float:
    """Microseconds one launch of ``launch()`` takes: ``repeats`` launches captured in one graph, best replay."""
    launch()
    wp.synchronize_device(device)
    with wp.ScopedCapture(device=device) as cap:
        for _ in range(repeats):
            launch()
    best = float("inf")
    for _ in range(replays):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        wp.capture_launch(cap.graph)
        wp.synchronize_device(device)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / repeats


def measure(level: float, until: float, device: str, repeats: int) -> list[dict]:
    """Every form on the impact state at R/dx ``level`` after ``until`` D0/U."""
    from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
    from benchmarks.frontier.sweep import BASE

    sim = impact_simulation(BASE, level, device)
    sim.advance(until * IMPACT_D0 / impact_parameters()["U"])
    solver = sim.solver
    op = solver.operator
    if not op.cached:
        raise SystemExit(f"R/dx {level}: the operator is not in its cached form on {device} (rows: {op.rows})")
    n = op.n
    flags = op.free_surface.numpy()[:n]
    p_host = np.zeros(n, dtype=np.float32)
    m = min(n, sim.fluid_count)  # the state may have lost particles since the operator was bound
    p_host[:m] = sim.pressure()[:m]
    p_host[flags != 0] = 0.0  # as in a solve: the Dirichlet rows at zero
    p = wp.array(p_host, dtype=float, device=device)
    ghost = op.ghost if op.ghost is not None else p
    out = wp.zeros(n, dtype=float, device=device)
    entries = int(op.args[2].numpy()[:n].sum())
    sweep = [solver.rhs, solver.diag, 0.5, p]

    def launch(kernel, inputs):
        return lambda: wp.launch(kernel, dim=n, inputs=inputs, outputs=[out], device=device)

    forms = {
        "masked": launch(operator_masked, [*op.args, ghost, p]),
        "unmasked": launch(operator_unmasked, [*op.args, ghost, p]),
        "engine": launch(pk.apply_ppe_operator_cached_plain, [*op.args, ghost, p]),
        "jacobi-masked": launch(jacobi_masked, [*op.args, *sweep]),
        "jacobi-engine": launch(pk.solve_jacobi_sweep_cached_plain, [*op.args, *sweep]),
    }
    reference = {}
    rows = []
    for name, fn in forms.items():
        us = time_launch(fn, device, repeats)
        fn()
        values = out.numpy().copy()
        base = "jacobi-masked" if name.startswith("jacobi") else "masked"
        reference.setdefault(base, values)
        row = {
            "r_over_dx": level,
            "form": name,
            "fluid": n,
            "entries": entries,
            "surface_rows": int((flags != 0).sum()),
            "us_per_application": us,
            "list_GB_per_s": entries * 8 / (us * 1e-6) / 1e9,
            "bitwise": bool(np.array_equal(values.view(np.int32), reference[base].view(np.int32))),
        }
        rows.append(row)
    for row in rows:
        base = "jacobi-masked" if row["form"].startswith("jacobi") else "masked"
        ref_us = next(r["us_per_application"] for r in rows if r["form"] == base)
        row["speedup"] = ref_us / row["us_per_application"]
    print(markdown_table(rows, COLUMNS), flush=True)
    return rows


def plot(result: dict, path) -> None:
    """Microseconds an application against the fluid count, one line per form (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    styles = {"masked": "--o", "unmasked": ":o", "engine": "-o", "jacobi-masked": "--s", "jacobi-engine": "-s"}
    for form, style in styles.items():
        rows = [r for r in result["rows"] if r["form"] == form]
        if rows:
            ax.plot([r["fluid"] for r in rows], [r["us_per_application"] for r in rows], style, label=form)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fluid particles (frontier impact, R/dx levels)")
    ax.set_ylabel("µs an application")
    ax.set_title(f"PPE operator and Jacobi sweep, a_ij cached, {result['device']}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--levels", type=float, nargs="+", default=[24.0, 32.0])
    ap.add_argument("--until", type=float, default=0.3, help="D0/U advanced before timing")
    ap.add_argument("--repeats", type=int, default=50, help="launches per timed graph")
    ap.add_argument("--tag", default="cpu")
    args = ap.parse_args(argv)
    device = init_device(args.device)
    rows = []
    result = {"device": device_name(device), "commit": source_commit(), "until_D0_over_U": args.until, "rows": rows}
    out = RESULTS / f"ppe_operator_{args.tag}.json"
    for level in args.levels:
        rows += measure(level, args.until, device, args.repeats)
        write_json(out, result)  # after every level, so a cut-off run keeps what it measured
    plot(result, out.with_suffix(".png"))
    print(markdown_table(rows, COLUMNS))
    print(f"wrote {out} and its PNG")
    return 0


if __name__ == "__main__":
    sys.exit(main())
