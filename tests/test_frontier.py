"""The frontier benchmark suite (benchmarks/frontier) as a smoke test of itself: every case of the --smoke
sweep yields a finite error (never a wall-time assertion), and the analysis helpers on known data."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks.frontier.cases import hydrostatic
from benchmarks.frontier.sweep import (
    BASE,
    GRAPH,
    WCSPH_AV0_GRAPH,
    WCSPH_GRAPH,
    convergence_order,
    merge_results,
    pareto_front,
    plan_runs,
    run_sweep,
    seconds_per_simulated_second,
    wcsph_time_at_error,
)
from dropsph_warp.cli import main as cli_main


def test_smoke_sweep_gives_every_case_a_finite_error(tmp_path):
    result = run_sweep("smoke", "cpu", out_dir=tmp_path, tag="smoke", plots=False, log=lambda *_: None)
    runs = result["runs"]
    assert {r["case"] for r in runs} == {"hydrostatic", "laplace", "oscillation", "sessile", "impact"}
    assert {r["scheme"] for r in runs} == {"isph", "wcsph"}
    for r in runs:
        assert r["status"] == "ok", r
        assert math.isfinite(r["error"]) and r["error"] >= 0, r
        assert r["steps"] > 0 and r["particles"] > 0 and r["time_s"] > 0
        assert r["card"] and r["device"] == "cpu"
    (impact,) = [r for r in runs if r["case"] == "impact" and r["scheme"] == "isph"]
    assert 0.0 < impact["smallest_frame_mean_dt_s"] <= impact["simulated_s"] / impact["steps"] * 1.000001
    assert impact["max_speed_over_U"] >= 0.5 and impact["pieces_at_max"] >= 1  # it falls at U before it spreads
    assert 0.0 < impact["body_fraction_at_max"] <= 1.0
    assert 1.0 <= impact["all_liquid_beta_at_max"] <= impact["all_liquid_beta_max"]  # spread, and the largest
    assert impact["fastest_particle"]["height_over_dx"] > 0.0 and 0.0 < impact["t_of_smallest_dt_over_D0_U"] <= 2.5
    at = impact["at_smallest_dt"]  # what held dt down there: the frame's fastest particle's CFL limit, the guard
    assert 0.0 < at["last_step_dt_s"] and math.isfinite(at["cfl_limit_s"]) and 0.0 < at["guard_scale"] <= 1.0
    # no step may exceed a limit of its own: the last step is at most the smallest of its limits (the CFL one is the
    # frame's fastest particle's, which may be an earlier step's)
    assert at["last_step_dt_s"] <= min(at["acceleration_limit_s"], at["fixed_limit_s"]) * 1.000001
    assert 0.0 < impact["smallest_guard_scale"] <= at["guard_scale"]
    assert set(impact["guard"]["rejected"]) == {"ppe_not_converged", "non_finite", "velocity_jump"}
    saved = json.loads((tmp_path / "frontier_smoke.json").read_text())
    assert len(saved["runs"]) == len(runs) and set(saved["analysis"]) == {r["case"] for r in runs}
    assert (tmp_path / "frontier_smoke.md").read_text().startswith("# Speed-accuracy frontier")


def test_configs_runs_only_the_named_configurations(tmp_path):
    quiet = {"out_dir": tmp_path, "plots": False, "log": lambda *_: None}
    result = run_sweep("smoke", "cpu", ["hydrostatic"], tag="only", configs=["wcsph"], **quiet)
    assert [(r["case"], r["config"], r["status"]) for r in result["runs"]] == [("hydrostatic", "wcsph", "ok")]
    with pytest.raises(SystemExit, match="isph-nonsense"):
        run_sweep("smoke", "cpu", ["hydrostatic"], tag="bad", configs=["isph-nonsense"], **quiet)


def test_pareto_front_and_convergence_order_on_known_points():
    pts = [(1.0, 0.5), (2.0, 0.2), (3.0, 0.3), (4.0, 0.05), (0.5, 1.0), (5.0, 0.05)]
    assert pareto_front(pts) == [4, 0, 1, 3]  # (3, 0.3) and (5, 0.05) are dominated
    rows = [
        {"case": "c", "config": "isph-cg-1e-4", "status": "ok", "level": lv, "error": 2.0 * lv**-2.0}
        for lv in (8, 16, 32)
    ]
    assert convergence_order(rows, "c", "isph-cg-1e-4") == pytest.approx(2.0)


def test_wcsph_time_at_error_interpolates_log_log():
    rows = [
        {"case": "c", "config": "wcsph", "status": "ok", "level": 8, "error": 0.1, "time_s": 1.0},
        {"case": "c", "config": "wcsph", "status": "ok", "level": 16, "error": 0.01, "time_s": 100.0},
    ]
    assert wcsph_time_at_error(rows, "c", math.sqrt(0.1 * 0.01)) == pytest.approx(10.0)
    assert wcsph_time_at_error(rows, "c", 0.5) is None  # outside WCSPH's range: no extrapolation


def test_wcsph_time_at_error_takes_the_first_crossing_in_resolution():
    # the impact's WCSPH in session 24: its error falls to 0.054 at level 32, then rises to 0.133 at 40; an error of
    # 0.117 is first reached between levels 16 and 24, not between 24 and 40 (the neighbours in error)
    series = [(16, 0.265, 5.2), (24, 0.0999, 7.6), (32, 0.0541, 12.7), (40, 0.133, 33.2)]
    ok = {"case": "c", "config": "wcsph", "status": "ok"}
    rows = [{**ok, "level": lv, "error": e, "time_s": t} for lv, e, t in series]
    got = wcsph_time_at_error(rows, "c", 0.117)
    s = math.log(0.117 / 0.265) / math.log(0.0999 / 0.265)
    assert got == pytest.approx(math.exp(math.log(5.2) + s * math.log(7.6 / 5.2)))
    assert 5.2 < got < 7.6
    assert wcsph_time_at_error(rows, "c", 0.03) is None  # below every run's error: never reached


def test_time_ratios_per_simulated_second_discount_a_longer_run(tmp_path):
    # ISPH runs twice as long in simulated time (its maximum came later) and takes 2x the wall time of WCSPH's
    # run at the same level and error: 0.5x in wall time, 1x per simulated second
    def run(cfg, time_s, simulated_s):
        return {
            **cfg.to_dict(),
            "case": "impact",
            "dim": 3,
            "level": 16,
            "card": "card",
            "status": "ok",
            "time_s": time_s,
            "wall_s": time_s,
            "simulated_s": simulated_s,
            "steps": 10,
            "error": 0.1,
            "particles": 100,
        }

    assert seconds_per_simulated_second(run(GRAPH, 4.0, 0.002)) == pytest.approx(2000.0)
    assert seconds_per_simulated_second({"time_s": 1.0}) is None  # rows written before simulated_s was kept
    path = tmp_path / "p.json"
    meta = {"mode": "full", "device": "cuda:0", "card": "card", "warp": "", "commit": ""}
    path.write_text(json.dumps({**meta, "runs": [run(GRAPH, 4.0, 0.002), run(WCSPH_GRAPH, 2.0, 0.001)]}))
    a = merge_results([path], tmp_path, "rate", plots=False, log=lambda *_: None)["analysis"]["impact"]
    same = a["same_level"][0]
    assert same["wcsph_over_isph_time"] == pytest.approx(0.5)
    assert same["wcsph_over_isph_time_per_simulated_s"] == pytest.approx(1.0)
    eq = a["wcsph_over_isph_time_at_equal_error"][0]
    assert eq["ratio"] == pytest.approx(0.5) and eq["ratio_per_simulated_s"] == pytest.approx(1.0)
    assert "16 graph: 0.5 (1)" in (tmp_path / "frontier_rate.md").read_text()


def test_merge_keeps_a_measurement_that_a_later_part_skipped(tmp_path):
    def part(name, runs):
        path = tmp_path / f"{name}.json"
        meta = {"mode": "full", "device": "cpu", "card": "cpu", "warp": "", "commit": ""}
        path.write_text(json.dumps({**meta, "runs": runs}))
        return path

    row = {**BASE.to_dict(), "case": "hydrostatic", "dim": 2, "level": 20, "time_s": 1.0, "wall_s": 1.0, "steps": 10}
    measured = {**row, "status": "ok", "error": 0.01}
    skipped = {**row, "status": "skipped (budget)", "error": None, "time_s": None, "wall_s": None}
    rerun = {**row, "status": "ok", "error": 0.02}
    first, second, third = part("a", [measured]), part("b", [skipped]), part("c", [rerun])
    runs = merge_results([first, second], tmp_path, "ab", plots=False, log=lambda *_: None)["runs"]
    assert [r["error"] for r in runs] == [0.01]  # the skip does not erase the measurement
    runs = merge_results([first, third], tmp_path, "ac", plots=False, log=lambda *_: None)["runs"]
    assert [r["error"] for r in runs] == [0.02]  # a later measurement wins
    assert (tmp_path / "frontier_ab.md").exists()


def test_merged_parts_from_two_cards_compare_times_on_one_card_only(tmp_path):
    def run(config, level, card, time_s, error):
        cfg = next(c for c in (BASE, GRAPH, WCSPH_GRAPH) if c.name == config)
        return {
            **cfg.to_dict(),
            "case": "hydrostatic",
            "dim": 2,
            "level": level,
            "card": card,
            "status": "ok",
            "time_s": time_s,
            "wall_s": time_s,
            "steps": 10,
            "error": error,
            "particles": 100,
        }

    # the slow card holds the bases; a fast card ran one ISPH run that would look 10x faster than WCSPH
    slow = [
        run(BASE.name, 20, "slow", 2.0, 0.012),
        run(GRAPH.name, 20, "slow", 1.0, 0.012),
        run(WCSPH_GRAPH.name, 20, "slow", 3.0, 0.02),
        run(WCSPH_GRAPH.name, 40, "slow", 6.0, 0.01),
    ]
    fast = [run(BASE.name, 40, "fast", 0.3, 0.006)]
    paths = []
    for name, runs in (("slow", slow), ("fast", fast)):
        path = tmp_path / f"{name}.json"
        path.write_text(
            json.dumps({"mode": "full", "device": "cuda:0", "card": name, "warp": "", "commit": "", "runs": runs})
        )
        paths.append(path)
    result = merge_results(paths, tmp_path, "cards", plots=False, log=lambda *_: None)
    a = result["analysis"]["hydrostatic"]
    assert a["card"] == "slow" and result["card"] == "slow + fast"
    assert a["fastest_meeting_goal"]["card"] == "slow" and a["fastest_meeting_goal"]["time_s"] == 1.0
    ratios = {(x["config"], x["level"]): x["ratio"] for x in a["wcsph_over_isph_time_at_equal_error"]}
    assert ratios[(GRAPH.name, 20)] == pytest.approx(3.0 * 2 ** (math.log(0.02 / 0.012) / math.log(2.0)) / 1.0)
    other = a["other_cards"]["fast"]
    assert other["fastest_meeting_goal"]["time_s"] == 0.3
    assert other["wcsph_over_isph_time_at_equal_error"] == []  # no WCSPH on the fast card: no ratio across cards
    assert a["order_isph"] is not None  # orders over both cards (an error does not depend on the card)
    md = (tmp_path / "frontier_cards.md").read_text()
    assert "| hydrostatic | fast |" in md and "| hydrostatic | slow |" in md


def test_full_plan_sweeps_every_factor():
    runs = plan_runs("full", ["impact"])
    configs = {r[3].name for r in runs}
    assert len({r[2] for r in runs}) >= 3  # resolution levels
    assert {"isph-cg-1e-4", "isph-jacobi-1e-4", "isph-cg-1e-3", "isph-cg-1e-5", "isph-h2", "wcsph"} <= configs
    assert {"isph-cfl0.1", "isph-cfl0.5", "isph-cg-1e-3-graph", "isph-h2.5", "wcsph-h2.5"} <= configs
    levels = {r[2] for r in runs}
    for fastest in (GRAPH, WCSPH_GRAPH):  # both schemes' graph forms at every level, like the bases
        assert {r[2] for r in runs if r[3] is fastest} == levels


def test_levels_replace_the_plans_resolutions():
    runs = plan_runs("full", ["impact"], levels=[24, 32])
    assert {r[2] for r in runs} == {24, 32} and {r[2] for r in runs if r[3] is GRAPH} == {24, 32}
    assert {r[2] for r in plan_runs("full", ["impact"])} == {8, 12, 16}  # the plan itself is unchanged


def test_graph_configuration_runs_the_base_steps_as_one_graph():
    assert GRAPH.overrides()[-1] == "numerics.frame_graph=true" and "step_retries" not in str(GRAPH.overrides())
    assert BASE.overrides()[-1] == "numerics.frame_graph=false"  # host-driven, whatever the scene says
    base = hydrostatic(BASE, 10, "cpu")
    graph = hydrostatic(GRAPH, 10, "cpu")
    # the same steps: only the way they are launched differs
    assert graph["steps"] == base["steps"]
    assert graph["error"] == base["error"]


def test_bench_cli_rejects_unknown_case(capsys):
    assert cli_main(["bench", "--smoke", "--cases", "sloshing"]) == 2
    err = capsys.readouterr().err
    assert "--cases sloshing: unknown case; allowed: hydrostatic, laplace, oscillation, sessile, impact" in err


def test_the_sessile_case_runs_until_a_cox_voinov_line_has_settled():
    from benchmarks.frontier.cases import sessile_duration

    # the half-disk on the 60 deg plate: a no-slip line needs ~3.5 tau_c to come within 2 deg (2 tau_c was 6 deg short)
    durations = [sessile_duration(level, 0.05) for level in (8, 14, 20)]
    assert all(4.0 <= d <= 5.5 for d in durations) and durations == sorted(durations)
    assert sessile_duration(10, 1.0) > 20 * sessile_duration(10, 0.05) / 2  # 20x the viscosity: a far slower line


def test_source_commit_prefers_the_callers_name(monkeypatch):
    from benchmarks.common import source_commit

    monkeypatch.setenv("DROPSPH_COMMIT", "abc1234")
    assert source_commit() == "abc1234"
    monkeypatch.delenv("DROPSPH_COMMIT")
    found = source_commit()  # this checkout's describe: a hash, "-dirty" if tracked files changed
    assert found and found.split("-")[0].isalnum()


def test_wcsph_without_artificial_viscosity_runs_at_every_impact_level_only():
    ov = WCSPH_AV0_GRAPH.overrides()
    assert "numerics.artificial_viscosity=0.0" in ov and ov[-1] == "numerics.frame_graph=true"
    assert not any("artificial_viscosity" in o for o in (*GRAPH.overrides(), *WCSPH_GRAPH.overrides()))
    assert WCSPH_AV0_GRAPH.to_dict()["artificial_viscosity"] == 0.0 and GRAPH.to_dict()["artificial_viscosity"] is None
    runs = plan_runs("quick", ["impact", "laplace"])
    assert {r[2] for r in runs if r[3] is WCSPH_AV0_GRAPH and r[0] == "impact"} == {4, 5, 6}
    assert not any(r[3] is WCSPH_AV0_GRAPH for r in runs if r[0] == "laplace")
    assert not any(r[3] is WCSPH_AV0_GRAPH for r in plan_runs("smoke", ["impact"]))


def test_graph_isph_runs_are_also_compared_with_the_av0_series(tmp_path):
    # ISPH graph at R/dx 24 with error 0.08 in 2 s; the alpha = 0 WCSPH series has errors 0.16 / 0.04 at 16 / 32 in
    # 2 / 8 s: log-log at 0.08 gives 4 s, a ratio of 2; the alpha = 0.02 series (one level) gives none
    def run(cfg, level, time_s, error):
        return {**cfg.to_dict(), "case": "impact", "dim": 3, "level": level, "card": "card", "status": "ok",
                "time_s": time_s, "wall_s": time_s, "simulated_s": 0.004, "steps": 10, "error": error,
                "particles": 100}  # fmt: skip

    rows = [run(GRAPH, 24, 2.0, 0.08), run(WCSPH_AV0_GRAPH, 16, 2.0, 0.16), run(WCSPH_AV0_GRAPH, 32, 8.0, 0.04)]
    rows.append(run(WCSPH_GRAPH, 24, 6.0, 0.1))
    path = tmp_path / "p.json"
    meta = {"mode": "full", "device": "cuda:0", "card": "card", "warp": "", "commit": ""}
    path.write_text(json.dumps({**meta, "runs": rows}))
    a = merge_results([path], tmp_path, "av0", plots=False, log=lambda *_: None)["analysis"]["impact"]
    (eq,) = a["wcsph_av0_over_isph_time_at_equal_error"]
    assert eq["config"] == GRAPH.name and eq["ratio"] == pytest.approx(2.0)
    assert a["wcsph_over_isph_time_at_equal_error"] == []
    assert "against wcsph-av0-graph: isph-cg-1e-4-graph@24: 2" in (tmp_path / "frontier_av0.md").read_text()
