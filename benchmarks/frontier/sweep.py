"""The speed-accuracy frontier: sweep resolution, PPE solver and tolerance, support ratio, CFL number and the
WCSPH baseline over the validation cases; write JSON, a markdown table and one PNG per case.

    python -m benchmarks.frontier [--quick | --smoke] [--device cuda] [--budget S] [--out DIR] [--tag TAG]
    dropsph bench ...                       (the same, from a source checkout)

Sweep (one factor at a time around the base configuration ISPH, CG, tolerance 1e-4, support ratio
h/dx = 3, CFL 0.25): the base ISPH and the base WCSPH, each also advanced as one device graph per advance
(``isph-cg-1e-4-graph``, ``wcsph-graph``: their fastest form, the same steps), at every resolution level of a
case, then the variants (CG at 1e-3 in graph form; Jacobi; CG at 1e-3 and 1e-5; support ratio 2 and 2.5;
CFL 0.1 and 0.5; WCSPH at support 2 and 2.5 and at CFL 0.1) at the middle level.  Runs are ordered so that the
levels come first and the variants after them; with ``--budget`` a run that would not fit the remaining time (predicted
from the coarser level) is skipped and recorded as such, and results are written after every run, so a cut-off
sweep still leaves its files.

Analysis: per case the Pareto front of (wall time, error); the convergence order in resolution (least-
squares slope of log error against log dx, base ISPH and base WCSPH); the fastest configuration meeting the
case's goal (cases.meets_goal); and the ISPH-vs-WCSPH wall-time ratio at equal error (WCSPH's time at the
ISPH point's error, log-log interpolated at the first crossing along WCSPH's resolution series, coarse to fine; None
where it never reaches it), host-driven ISPH against host-driven WCSPH and graph against graph; beside each time
ratio the same ratio of wall time per simulated second (the impact case stops 0.5 D0/U after its own maximum, so two
runs may cover different spans).
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, source_commit, write_json
from benchmarks.frontier.cases import CASES, Config, goal, impact_parameters, meets_goal

BASE = Config("isph-cg-1e-4")
WCSPH = Config("wcsph", scheme="wcsph")
# both base schemes in their fastest form: the same steps advanced as one device graph per advance (a CUDA
# graph with the step loop, and ISPH's PPE loop, in capture_while on a GPU; Warp's API capture on the CPU)
GRAPH = Config("isph-cg-1e-4-graph", frame_graph=True)
WCSPH_GRAPH = Config("wcsph-graph", scheme="wcsph", frame_graph=True)
# the WCSPH series each ISPH form is compared with: host-driven with host-driven, graph with graph
WCSPH_OF = {False: WCSPH, True: WCSPH_GRAPH}
# WCSPH without artificial viscosity, in graph form (session 28: on the impact the more accurate WCSPH, in the
# correlations' band at R/dx 32 on an H200): a second series the graph-form ISPH runs are compared with where it ran
# at two levels or more (gpu_batch.sh frontier-impact runs it at every level)
WCSPH_AV0_GRAPH = Config("wcsph-av0-graph", scheme="wcsph", artificial_viscosity=0.0, frame_graph=True)
VARIANTS = [
    # first, so a budget cut keeps it: the looser tolerance in the scenes' form, the candidate for their default
    Config("isph-cg-1e-3-graph", tolerance=1.0e-3, frame_graph=True),
    Config("isph-jacobi-1e-4", solver="jacobi"),
    Config("isph-cg-1e-3", tolerance=1.0e-3),
    Config("isph-cg-1e-5", tolerance=1.0e-5),
    Config("isph-h2", support=2.0),
    Config("isph-h2.5", support=2.5),  # the impact scenes' own h/dx (droplet_on_plate.toml, drop_on_leaf.toml)
    Config("isph-cfl0.1", cfl=0.1),
    Config("isph-cfl0.5", cfl=0.5),
    Config("wcsph-h2", scheme="wcsph", support=2.0),
    Config("wcsph-h2.5", scheme="wcsph", support=2.5),
    Config("wcsph-cfl0.1", scheme="wcsph", cfl=0.1),
]
# configurations run at every level of one case beside the base schemes (an equal-error series needs levels)
EVERY_LEVEL = {"impact": [WCSPH_AV0_GRAPH]}

# (dimension, resolution levels) per case and mode; the level is H/dx, R/dx or R0/dx (see cases.py)
PLANS = {
    "smoke": {
        "hydrostatic": (2, [10]),
        "laplace": (2, [6]),
        "oscillation": (2, [6]),
        "sessile": (2, [8]),
        "impact": (3, [4]),
    },
    "quick": {
        "hydrostatic": (2, [10, 20, 30]),
        "laplace": (2, [8, 12, 16]),
        "oscillation": (2, [8, 12, 16]),
        "sessile": (2, [8, 10, 14]),
        "impact": (3, [4, 5, 6]),
    },
    "full": {
        "hydrostatic": (2, [20, 40, 80]),
        "laplace": (3, [8, 12, 16]),
        "oscillation": (2, [8, 16, 24]),
        "sessile": (2, [10, 15, 20]),
        "impact": (3, [8, 12, 16]),
    },
}
# run order of the cases, for the levels and again for the variants: a budget cut loses the last ones (the
# impact carries the ISPH-vs-WCSPH target; the sessile case reaches theta_eq only where its line advances)
PRIORITY = ["hydrostatic", "impact", "laplace", "oscillation", "sessile"]


def plan_runs(mode: str, cases: list[str], levels: list[float] | None = None) -> list[tuple[str, int, float, Config]]:
    """(case, dimension, level, config) in execution order; ``levels`` replaces every case's resolution levels
    (a finer level added to a sweep, then merged)."""
    plan = {c: (dim, list(levels) if levels else lv) for c, (dim, lv) in PLANS[mode].items()}
    runs = []
    cases = [c for c in PRIORITY if c in cases]
    for case in cases:
        dim, levels = plan[case]
        for level in levels:
            runs.append((case, dim, level, BASE))
            runs.append((case, dim, level, WCSPH))
            if mode == "smoke":
                break
            runs.append((case, dim, level, GRAPH))
            runs.append((case, dim, level, WCSPH_GRAPH))
            runs += [(case, dim, level, c) for c in EVERY_LEVEL.get(case, [])]
    if mode == "smoke":
        return [r for r in runs if r[3] is BASE or r[0] == "hydrostatic"]
    for case in cases:
        dim, levels = plan[case]
        middle = levels[len(levels) // 2]
        runs += [(case, dim, middle, v) for v in VARIANTS]
    return runs


def warm_up(device: str) -> float:
    """Compile or load every kernel module once (a few steps of tiny scenes with each scheme and solver and with
    surface tension and wetting on), so run wall times measure stepping only. Returns the seconds it took."""
    from benchmarks.frontier.cases import _simulation

    t0 = time.perf_counter()
    for extra in (
        ['numerics.pressure_solver="cg"'],
        ['numerics.pressure_solver="jacobi"'],
        ['numerics.scheme="wcsph"'],
    ):
        sim = _simulation("sessile_2d.toml", ["numerics.particle_spacing=4e-4", *extra], device)
        for _ in range(2):
            sim.step()
    import warp as wp

    wp.synchronize_device(device)
    return time.perf_counter() - t0


def _predicted_seconds(rows: list[dict], case: str, config: str, level: float, dim: int) -> float | None:
    """Time of a run extrapolated from the same case and config at the next coarser level (particles scale as
    level^d, steps as level^1.5: the capillary limit), or for a variant from its scheme's base run at the same
    level; None when there is nothing to extrapolate from."""
    done = [r for r in rows if r["case"] == case and r["config"] == config and r.get("status") == "ok"]
    coarser = [r for r in done if r["level"] < level]
    if coarser:
        prev = max(coarser, key=lambda r: r["level"])
        return prev["time_s"] * (level / prev["level"]) ** (dim + 1.5)
    # a variant: its base scheme's run at the same level, times a guess of the variant's extra cost
    ref = WCSPH.name if config.startswith("wcsph") else BASE.name
    same = [r for r in rows if r["case"] == case and r["config"] == ref and r["level"] == level]
    if not same or same[0].get("status") != "ok":
        return None
    factor = {"cfl0.1": 3.0, "jacobi": 6.0, "1e-5": 1.5}
    return same[0]["time_s"] * next((f for k, f in factor.items() if k in config), 1.2)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (time, error) no other point beats in both (lower or equal, one strictly)."""
    idx = []
    for i, (t, e) in enumerate(points):
        if not (math.isfinite(t) and math.isfinite(e)):
            continue
        dominated = any(
            (t2 <= t and e2 <= e) and (t2 < t or e2 < e)
            for j, (t2, e2) in enumerate(points)
            if j != i and math.isfinite(t2) and math.isfinite(e2)
        )
        if not dominated:
            idx.append(i)
    return sorted(idx, key=lambda i: points[i][0])


def convergence_order(rows: list[dict], case: str, config: str) -> float | None:
    """Slope of log(error) against log(dx) over a config's resolution levels (error ~ dx^order)."""
    pts = [
        (r["level"], r["error"])
        for r in rows
        if r["case"] == case and r["config"] == config and r.get("status") == "ok" and r["error"] > 0
    ]
    if len({p[0] for p in pts}) < 2:
        return None
    lv, err = np.array(pts).T
    slope = np.polyfit(np.log(1.0 / lv), np.log(err), 1)[0]
    return float(slope)


def seconds_per_simulated_second(row: dict) -> float | None:
    """A run's wall time per second of simulated time (None without both): the time ratio's share that does not
    depend on how long a run goes on (the impact case stops 0.5 D0/U after its maximum, which each run finds at
    its own time)."""
    sim = row.get("simulated_s")
    return row["time_s"] / sim if sim and row.get("time_s") and math.isfinite(row["time_s"]) else None


def wcsph_time_at_error(
    rows: list[dict], case: str, error: float, config: str = WCSPH.name, time_of=lambda r: r["time_s"]
) -> float | None:
    """WCSPH wall time (or ``time_of`` a run) at ``error``: walking ``config``'s runs from the coarsest level to the
    finest, the first pair of neighbouring levels whose errors bracket ``error``, log-log interpolated (None if no
    pair does: no extrapolation). By level, not by error: a series whose error is not monotone in resolution (the
    impact's WCSPH passes through the band and out, session 24) would otherwise pair two runs that are not
    neighbours; the first crossing is the cheapest WCSPH resolution that reaches the error."""
    pts = sorted(
        (r["level"], r["error"], time_of(r))
        for r in rows
        if r["case"] == case
        and r["config"] == config
        and r.get("status") == "ok"
        and r["error"] > 0
        and time_of(r) is not None
    )
    if not pts or error <= 0:
        return None
    for (_, e1, t1), (_, e2, t2) in zip(pts, pts[1:], strict=False):
        if min(e1, e2) <= error <= max(e1, e2):
            if e2 == e1:
                return min(t1, t2)
            s = (math.log(error) - math.log(e1)) / (math.log(e2) - math.log(e1))
            return math.exp(math.log(t1) + s * (math.log(t2) - math.log(t1)))
    if len(pts) == 1 and pts[0][1] == error:
        return pts[0][2]
    return None


def analyse(rows: list[dict]) -> dict:
    """Per case: Pareto front, convergence orders, fastest run meeting the goal, ISPH/WCSPH time ratios.

    Times are compared only between runs on the same card: a sweep merged from parts run on different cards
    (an H100 and an H200) is analysed on each card's runs alone; the case's entry is its primary card's (the one
    with the most runs), the others are under ``other_cards``."""
    out = {}
    for case in CASES:
        mine = [r for r in rows if r["case"] == case and r.get("status") == "ok"]
        if not mine:
            continue
        runs_on = {}
        for r in mine:
            runs_on.setdefault(r.get("card"), []).append(r)
        cards = sorted(runs_on, key=lambda c: -len(runs_on[c]))
        per_card = {card: _analyse_case(case, runs_on[card], mine) for card in cards}
        out[case] = {**per_card[cards[0]], "card": cards[0]}
        if len(cards) > 1:
            out[case]["other_cards"] = {card: per_card[card] for card in cards[1:]}
    return out


def _analyse_case(case: str, mine: list[dict], every_card: list[dict]) -> dict:
    """The analysis of one case over runs of one card (status ok); convergence orders over ``every_card`` (an
    error does not depend on the card)."""
    dim = mine[0]["dim"]
    front = pareto_front([(r["time_s"], r["error"]) for r in mine])
    meeting = [r for r in mine if meets_goal(case, dim, r)]
    best = min(meeting, key=lambda r: r["time_s"]) if meeting else None
    isph_meeting = [r for r in meeting if r["scheme"] == "isph"]
    wcsph_meeting = [r for r in meeting if r["scheme"] == "wcsph"]
    ratios, ratios_av0 = [], []
    for r in mine:
        if r["scheme"] != "isph" or r["error"] <= 0:
            continue
        # the paired WCSPH series (host-driven or graph, as the ISPH run), and for a graph run the alpha = 0 one too
        series = [(WCSPH_OF[bool(r.get("frame_graph"))].name, ratios)]
        if r.get("frame_graph"):
            series.append((WCSPH_AV0_GRAPH.name, ratios_av0))
        for wcsph, into in series:
            tw = wcsph_time_at_error(mine, case, r["error"], wcsph)
            if tw is None:
                continue
            entry = {"config": r["config"], "wcsph_config": wcsph, "level": r["level"], "error": r["error"],
                     "ratio": tw / r["time_s"]}  # fmt: skip
            if into is ratios:  # per simulated second for the paired series (the summary's bracketed figure)
                rate_w = wcsph_time_at_error(mine, case, r["error"], wcsph, seconds_per_simulated_second)
                rate = seconds_per_simulated_second(r)
                entry["ratio_per_simulated_s"] = rate_w / rate if rate_w and rate else None
            into.append(entry)
    same_level = []
    for r in mine:
        if r["config"] in (BASE.name, GRAPH.name):
            wcsph = WCSPH_OF[r["config"] == GRAPH.name].name
            w = [x for x in mine if x["config"] == wcsph and x["level"] == r["level"]]
            if w:
                rate, rate_w = seconds_per_simulated_second(r), seconds_per_simulated_second(w[0])
                same_level.append(
                    {
                        "config": r["config"],
                        "wcsph_config": wcsph,
                        "level": r["level"],
                        "isph_error": r["error"],
                        "wcsph_error": w[0]["error"],
                        "wcsph_over_isph_time": w[0]["time_s"] / r["time_s"],
                        "wcsph_over_isph_steps": w[0]["steps"] / max(r["steps"], 1),
                        "wcsph_over_isph_time_per_simulated_s": rate_w / rate if rate and rate_w else None,
                    }
                )
    fastest_isph = min(isph_meeting, key=lambda r: r["time_s"]) if isph_meeting else None
    fastest_wcsph = min(wcsph_meeting, key=lambda r: r["time_s"]) if wcsph_meeting else None
    return {
        "dim": dim,
        "goal": "beta_max inside the correlation band" if case == "impact" else goal(case, dim),
        "pareto": [_label(mine[i]) for i in front],
        "order_isph": convergence_order(every_card, case, BASE.name),
        "order_wcsph": convergence_order(every_card, case, WCSPH.name),
        "fastest_meeting_goal": _label(best) if best else None,
        "fastest_isph_meeting_goal": _label(fastest_isph) if fastest_isph else None,
        "fastest_wcsph_meeting_goal": _label(fastest_wcsph) if fastest_wcsph else None,
        "wcsph_over_isph_time_meeting_goal": (
            fastest_wcsph["time_s"] / fastest_isph["time_s"] if fastest_isph and fastest_wcsph else None
        ),
        "wcsph_over_isph_time_at_equal_error": ratios,
        "wcsph_av0_over_isph_time_at_equal_error": ratios_av0,
        "same_level": same_level,
    }


def _label(r: dict) -> dict:
    keys = (
        "config",
        "level",
        "error",
        "time_s",
        "wall_s",
        "steps",
        "particles",
        "ppe_iterations_mean",
        "measured",
        "card",
    )
    return {k: r.get(k) for k in keys}


COLUMNS = [
    "case",
    "dim",
    "level",
    "config",
    "particles",
    "steps",
    "ppe_iterations_mean",
    "wall_s",
    "time_s",
    "measured",
    "error",
    "goal_met",
    "status",
]


def summary_markdown(result: dict) -> str:
    rows = result["runs"]
    several_cards = len({r.get("card") for r in rows if r.get("card")}) > 1
    lines = [
        f"# Speed-accuracy frontier ({result['mode']}, {result['card']}, commit {result['commit']})",
        "",
        markdown_table([{**r, "goal_met": r.get("goal_met", "")} for r in rows], COLUMNS + ["card"] * several_cards),
        "",
        "| case | card | goal | fastest meeting the goal | order ISPH | order WCSPH | WCSPH/ISPH time (both at goal) "
        "| WCSPH/ISPH time at equal error (per simulated second) | WCSPH/ISPH time, same level (per simulated "
        "second) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def g(v, f="{:.3g}"):
        return "n/a" if v is None else f.format(v)

    for case, primary in result["analysis"].items():
        for card, a in [(primary.get("card"), primary), *primary.get("other_cards", {}).items()]:
            best = a["fastest_meeting_goal"]
            best_s = (
                f"{best['config']} @ {best['level']:g} ({best['time_s']:.3g} s, err {best['error']:.3g})"
                if best
                else "none"
            )
            eq = a["wcsph_over_isph_time_at_equal_error"]
            eq_s = (
                ", ".join(
                    f"{x['config']}@{x['level']:g}: {x['ratio']:.2g} ({g(x.get('ratio_per_simulated_s'), '{:.2g}')})"
                    for x in eq
                )
                or "no overlap"
            )
            eq0 = a.get("wcsph_av0_over_isph_time_at_equal_error") or []
            if eq0:  # the second WCSPH series (artificial viscosity 0), where it ran at two levels or more
                eq_s += "; against wcsph-av0-graph: " + ", ".join(
                    f"{x['config']}@{x['level']:g}: {x['ratio']:.2g}" for x in eq0
                )
            sl = (
                ", ".join(
                    f"{x['level']:g}{' graph' if x.get('config') == GRAPH.name else ''}: "
                    f"{x['wcsph_over_isph_time']:.2g} ({g(x.get('wcsph_over_isph_time_per_simulated_s'), '{:.2g}')})"
                    for x in a["same_level"]
                )
                or "n/a"
            )
            lines.append(
                f"| {case} | {card} | {a['goal']} | {best_s} | {g(a['order_isph'])} | {g(a['order_wcsph'])} | "
                f"{g(a['wcsph_over_isph_time_meeting_goal'])} | {eq_s} | {sl} |"
            )
    return "\n".join(lines)


def plot_cases(result: dict, out_dir: Path, tag: str) -> list[Path]:
    """One PNG per case: error against wall time, each config its marker, the Pareto front as a line."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        return []
    from dropsph_warp.io.atomic import atomic_open

    paths = []
    rows = [r for r in result["runs"] if r.get("status") == "ok"]
    for case, a in result["analysis"].items():
        mine = [r for r in rows if r["case"] == case]
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        # a merged sweep's other cards: their own series, hollow markers (times compare within a card only)
        series = sorted({(r.get("card") != a.get("card"), r.get("card"), r["config"]) for r in mine})
        for other, card, cfg in series:
            pts = sorted(
                (r["time_s"], max(r["error"], 1e-6), r["level"])
                for r in mine
                if r["config"] == cfg and r.get("card") == card
            )
            style = "s--" if cfg.startswith("wcsph") else "o-"
            label = f"{cfg} ({card})" if other else cfg
            ax.plot(
                [p[0] for p in pts],
                [p[1] for p in pts],
                style,
                label=label,
                ms=5,
                lw=0.8,
                mfc="none" if other else None,
            )
            if cfg in (BASE.name, WCSPH.name) and not other:
                for t, e, lv in pts:
                    ax.annotate(f"{lv:g}", (t, e), textcoords="offset points", xytext=(4, 3), fontsize=7)
        front = sorted((p["time_s"], max(p["error"], 1e-6)) for p in a["pareto"])
        tf, ef = [p[0] for p in front], [p[1] for p in front]
        ax.step(tf, ef, "k-", where="post", lw=2.5, alpha=0.35)
        ax.plot(tf, ef, "o", ms=11, mfc="none", mec="k", alpha=0.6, label="Pareto front")
        if case != "impact":
            ax.axhline(a["goal"], color="g", ls=":", label=f"goal {a['goal']:g}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time [s] (" + ("wall" if result["device"].startswith("cuda") else "process CPU") + ")")
        ax.set_ylabel("error" + (" [deg]" if case == "sessile" else " [-]"))
        ax.set_title(f"{case} ({a['dim']}D) - {a.get('card') or result['card']}; Pareto front on it", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / f"frontier_{tag}_{case}.png"
        with atomic_open(path, "wb") as f:
            fig.savefig(f, format="png", dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def run_sweep(
    mode: str = "full",
    device: str = "cpu",
    cases: list[str] | None = None,
    budget: float | None = None,
    out_dir: Path | None = None,
    tag: str | None = None,
    plots: bool = True,
    log=print,
    configs: list[str] | None = None,
    levels: list[float] | None = None,
) -> dict:
    """Run the sweep and write frontier_<tag>.json / .md / _<case>.png under ``out_dir``. Returns the result.
    ``configs``: run only the planned runs of these configuration names (a sweep completed in parts, then
    ``--merge``d; without the base runs a variant's budget prediction is unknown and it always runs);
    ``levels``: these resolution levels instead of the mode's (see :func:`plan_runs`)."""
    import warp as wp

    from dropsph_warp.frame_graph import SimulationError

    wp.config.log_level = 30
    wp.config.quiet = True
    wp.init()
    device = str(wp.get_device(device))
    cases = cases or list(CASES)
    out_dir = Path(out_dir) if out_dir else RESULTS
    tag = tag or f"{device.replace(':', '')}-{mode}"
    t_start = time.perf_counter()
    warm = warm_up(device)
    log(f"warm-up (kernel compilation/loading) {warm:.1f} s on {device}")
    result = {
        "mode": mode,
        "device": device,
        "card": device_name(device),
        "warp": wp.config.version,
        "python": platform.python_version(),
        "commit": source_commit(),
        "budget_s": budget,
        "warm_up_s": warm,
        "impact": {k: v for k, v in impact_parameters().items()},
        "runs": [],
    }
    rows = result["runs"]
    planned = plan_runs(mode, cases, levels)
    if configs:
        unknown = sorted(set(configs) - {cfg.name for *_, cfg in planned})
        if unknown:
            raise SystemExit(f"--configs: {', '.join(unknown)} not in the {mode} plan of {', '.join(cases)}")
        planned = [run for run in planned if run[3].name in configs]
    for case, dim, level, cfg in planned:
        row = {"case": case, "dim": dim, "level": level, **cfg.to_dict(), "device": device, "card": result["card"]}
        elapsed = time.perf_counter() - t_start
        predicted = _predicted_seconds(rows, case, cfg.name, level, dim)
        if budget is not None and (elapsed >= budget or (predicted is not None and elapsed + predicted > budget)):
            row.update(
                status="skipped (budget)", error=math.nan, wall_s=math.nan, time_s=math.nan, predicted_s=predicted
            )
            rows.append(row)
            log(f"skip {case} {cfg.name} @ {level:g}: budget (predicted {predicted})")
            continue
        try:
            row.update(CASES[case](cfg, level, device, dim))
            row["status"] = "ok" if math.isfinite(row["error"]) else "no measurement"
        except SimulationError as exc:
            row.update(
                status=f"stopped: {' '.join(str(exc).split())[:160]}", error=math.nan, wall_s=math.nan, time_s=math.nan
            )
        row["goal_met"] = meets_goal(case, dim, row) if row["status"] == "ok" else False
        rows.append(row)
        log(
            f"{case:11s} {dim}D {level:>4g} {cfg.name:18s} err {row['error']:.4g} "
            f"wall {row.get('wall_s', math.nan):.3g} s time {row.get('time_s', math.nan):.3g} s "
            f"steps {row.get('steps', '-')} ppe {row.get('ppe_iterations_mean', math.nan):.3g} [{row['status']}]"
        )
        result["analysis"] = analyse(rows)
        result["total_wall_s"] = time.perf_counter() - t_start
        write_json(out_dir / f"frontier_{tag}.json", _finite(result))
    result["analysis"] = analyse(rows)
    result["total_wall_s"] = time.perf_counter() - t_start
    write_json(out_dir / f"frontier_{tag}.json", _finite(result))
    md = summary_markdown(result)
    from dropsph_warp.io.atomic import atomic_open

    with atomic_open(out_dir / f"frontier_{tag}.md", "w") as f:
        f.write(md + "\n")
    if plots:
        plot_cases(result, out_dir, tag)
    log(md)
    log(f"total {result['total_wall_s']:.1f} s; wrote {out_dir}/frontier_{tag}.*")
    return result


def _skipped(row: dict) -> bool:
    return str(row.get("status", "")).startswith("skipped")


def merge_results(paths: list[Path], out_dir: Path, tag: str, plots: bool = True, log=print) -> dict:
    """Combine the runs of several frontier JSON files (later files win for the same case, level and config,
    except that a run one part skipped keeps another part's measurement),
    re-analyse and write frontier_<tag>.json/.md/_<case>.png: a sweep done in parts."""
    import json

    merged, meta = {}, None
    for path in paths:
        data = json.loads(Path(path).read_text())
        meta = meta or data
        for r in data["runs"]:
            r = {k: (math.nan if v is None and k in ("error", "wall_s", "time_s") else v) for k, v in r.items()}
            key = (r["case"], r["level"], r["config"])
            if _skipped(r) and key in merged and not _skipped(merged[key]):
                continue  # a part that skipped a run (budget) does not erase another part's measurement
            merged[key] = r
    order = {c: i for i, c in enumerate(CASES)}
    rows = sorted(merged.values(), key=lambda r: (order[r["case"]], r["config"] != BASE.name, r["config"], r["level"]))
    result = {k: v for k, v in meta.items() if k not in ("runs", "analysis")}
    cards = sorted({r["card"] for r in rows if r.get("card")}, key=lambda c: -sum(r.get("card") == c for r in rows))
    result.update(runs=rows, merged_from=[str(p) for p in paths], analysis=analyse(rows))
    if cards:
        result["card"] = " + ".join(cards)
    out_dir = Path(out_dir)
    write_json(out_dir / f"frontier_{tag}.json", _finite(result))
    from dropsph_warp.io.atomic import atomic_open

    md = summary_markdown(result)
    with atomic_open(out_dir / f"frontier_{tag}.md", "w") as f:
        f.write(md + "\n")
    if plots:
        plot_cases(result, out_dir, tag)
    log(md)
    return result


def _finite(obj):
    """JSON without NaN/inf (null instead), recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return _finite(obj.item())
    return obj


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description="speed-accuracy frontier of the validation cases (ISPH and WCSPH)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="small CPU sizes (minutes)")
    mode.add_argument("--smoke", action="store_true", help="one coarse run per case (CI smoke test of the suite)")
    ap.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--cases", nargs="*", choices=list(CASES), default=None, help="subset of the cases")
    ap.add_argument("--budget", type=float, default=None, help="wall-time budget [s]: later runs are skipped")
    ap.add_argument("--configs", nargs="+", default=None, help="run only these configurations (e.g. isph-h2)")
    ap.add_argument("--levels", type=float, nargs="+", default=None, help="resolution levels instead of the mode's")
    ap.add_argument("--out", default=None, help=f"output folder (default {RESULTS})")
    ap.add_argument("--tag", default=None, help="file tag (default <device>-<mode>)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON", help="combine earlier result files, no runs")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    mode = "quick" if args.quick else "smoke" if args.smoke else "full"
    if args.merge:
        merge_results(args.merge, Path(args.out) if args.out else RESULTS, args.tag or "merged", not args.no_plots)
        return 0
    result = run_sweep(
        mode,
        args.device,
        args.cases,
        args.budget,
        args.out,
        args.tag,
        plots=not args.no_plots,
        configs=args.configs,
        levels=args.levels,
    )
    ok = [r for r in result["runs"] if r.get("status") == "ok"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
