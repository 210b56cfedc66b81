"""The frontier impact's lamella over time: when it tears, how its particles are spaced, how many are Dirichlet rows.

    python -m benchmarks.lamella_probe --level 12 --variants base wcsph --tag cpu

Every ISPH option of ``benchmarks/impact_variants.py`` tears the lamella into hundreds of pieces where WCSPH's holds
(README "Speed-accuracy frontier", session 28). This samples the frontier's impact (We 50 / Re 200, ISPH CG 1e-4
plus a variant's overrides, frame graph) every ``--every`` D0/U and reports, beside the number of pieces (links of
1.5 dx) and the largest piece's share of the particles, the lamella's own state: its particles (within
``LAMELLA_BAND`` dx of the plate and beyond R0 from the axis), the share of them flagged free surface (Dirichlet rows
in ISPH; the same test feeds WCSPH's surface-tension gauge), their nearest-neighbour distance in dx (median, 5th and
95th percentiles: ~1 on a lattice, ~0.55 for a random packing), their median pressure and the 95th percentile of
their height above the plate. Prints a table; writes ``benchmarks/results/lamella_probe_<tag>.json`` (and a PNG of
pieces and free-surface share against time with matplotlib).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, source_commit, write_json

LAMELLA_BAND = 5.0  # dx above the plate (y = 0)
COLUMNS = [
    "variant",
    "level",
    "t_over_D0_U",
    "pieces",
    "largest_fraction",
    "lamella",
    "lamella_free_surface",
    "nn_median_dx",
    "nn_p5_dx",
    "nn_p95_dx",
    "pressure_median_pa",
    "height_p95_dx",
]


def lamella_state(x: np.ndarray, free_surface: np.ndarray, pressure: np.ndarray, dx: float, r0: float) -> dict:
    """The sample's figures (see the module docstring) from fluid positions [m], flags and pressures [Pa]."""
    from scipy.spatial import cKDTree

    from dropsph_warp.metrics import connected_components

    _, sizes = connected_components(x, 1.5 * dx)
    radial = np.hypot(x[:, 0], x[:, 2])
    lamella = (x[:, 1] < LAMELLA_BAND * dx) & (radial > r0)
    row = {"pieces": int(len(sizes)), "largest_fraction": float(sizes[0]) / len(x), "lamella": int(lamella.sum())}
    if lamella.sum() < 2:
        nan = math.nan
        return {**row, "lamella_free_surface": nan, "nn_median_dx": nan, "nn_p5_dx": nan, "nn_p95_dx": nan,
                "pressure_median_pa": nan, "height_p95_dx": nan}  # fmt: skip
    distance, _ = cKDTree(x).query(x[lamella], k=2)  # the nearest other particle of the whole liquid
    nn = distance[:, 1] / dx
    return {
        **row,
        "lamella_free_surface": float(np.mean(free_surface[lamella] != 0)),
        "nn_median_dx": float(np.median(nn)),
        "nn_p5_dx": float(np.percentile(nn, 5)),
        "nn_p95_dx": float(np.percentile(nn, 95)),
        "pressure_median_pa": float(np.median(pressure[lamella])),
        "height_p95_dx": float(np.percentile(x[lamella, 1], 95) / dx),
    }


def probe(variant: str, level: float, until: float, every: float, device: str, log=print) -> list[dict]:
    """Rows of one variant at R/dx ``level``, one every ``every`` D0/U up to ``until`` D0/U."""
    from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
    from benchmarks.impact_variants import VARIANTS, VariantConfig

    t_unit = IMPACT_D0 / impact_parameters()["U"]
    sim = impact_simulation(VariantConfig(f"isph-{variant}", frame_graph=True, extra=VARIANTS[variant]), level, device)
    dx = sim.spec.numerics.particle_spacing
    rows: list[dict] = []
    t0 = time.perf_counter()
    k = 0
    while sim.time < until * t_unit - 1e-12:
        k += 1
        sim.advance(min(k * every, until) * t_unit - sim.time)
        state = lamella_state(sim.positions(), sim.free_surface(), sim.pressure(), dx, 0.5 * IMPACT_D0)
        row = {"variant": variant, "level": level, "t_over_D0_U": round(sim.time / t_unit, 4), **state,
               "steps": sim.steps, "wall_s": time.perf_counter() - t0}  # fmt: skip
        rows.append(row)
        log(markdown_table([row], COLUMNS).split("\n", 2)[2])
    return rows


def _plot(rows: list[dict], path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the plot is an extra ([viz])
        return
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4))
    for key in dict.fromkeys((r["variant"], r["level"]) for r in rows):
        series = [r for r in rows if (r["variant"], r["level"]) == key]
        t = [r["t_over_D0_U"] for r in series]
        label = f"{key[0]} R/dx {key[1]:g}"
        ax0.plot(t, [r["pieces"] for r in series], "o-", label=label)
        ax1.plot(t, [r["lamella_free_surface"] for r in series], "o-", label=label)
    ax0.set(xlabel="t U / D0", ylabel="pieces (links of 1.5 dx)", yscale="symlog")
    ax1.set(xlabel="t U / D0", ylabel="lamella share flagged free surface")
    ax0.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def main(argv=None) -> int:
    from benchmarks.impact_variants import VARIANTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--level", type=float, default=12.0, help="R/dx")
    ap.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["base", "wcsph"])
    ap.add_argument("--until", type=float, default=1.2, help="D0/U")
    ap.add_argument("--every", type=float, default=0.1, help="D0/U between samples")
    ap.add_argument("--tag", default="cpu")
    args = ap.parse_args(argv)
    if not (args.level > 0 and args.until > 0 and 0 < args.every <= args.until):
        ap.error(
            f"--level {args.level}, --until {args.until}, --every {args.every}: need level > 0, 0 < every <= until"
        )
    device = init_device(args.device)
    out = RESULTS / f"lamella_probe_{args.tag}.json"
    result = {
        "what": "the frontier impact's lamella over time (benchmarks/lamella_probe.py)",
        "device": device,
        "card": device_name(device),
        "commit": source_commit(),
        "lamella_band_dx": LAMELLA_BAND,
        "rows": [],
    }
    print("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS), flush=True)
    for variant in args.variants:
        result["rows"] += probe(variant, args.level, args.until, args.every, device)
        write_json(out, result)
    _plot(result["rows"], out.with_suffix(".png"))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
