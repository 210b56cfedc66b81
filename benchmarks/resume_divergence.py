"""Which hidden array makes a live run's next step differ from the same state resumed from a checkpoint.

Session 23 on an H200: after the frontier impact's frames to 1.15 D0/U (R/dx 32, graph form), one host step of the
live simulation and one of a new Simulation loaded with its ``state_dict()`` differed by 0.2 dx in position and
8.7 kPa in pressure, and only the live run went on to the PPE stall that collapses its dt; on the CPU the two are
bit for bit the same. (The cause, found afterwards: the GPU dot product's buffer of tile sums, which kept a longer
call's sums past the current tile count once particles had left and added them in; fixed in dropsph_warp/reductions.py.
The walk below now reaches that buffer.) This script runs the frames live to ``--live-until`` D0/U, then

1. compares the live neighbour list (the CellGrid a CUDA frame loop switches to) with a fresh HashGrid list built on
   the same positions, row for row;
2. takes one host step in the live run and in fresh runs loaded from its state (the HashGrid and the CellGrid list)
   and compares positions, velocities and pressures;
   and, after that step, every array the live run and the fresh CellGrid run both hold (the step's scratch: where
   in the step they part);
3. if the live step is not matched, copies the live run's arrays (the solver's, both states', the model's; taken
   before its step) into a fresh run and bisects them: the smallest set whose transplant makes the fresh step
   equal the live one is the state a checkpoint misses (or a stale buffer the live run reads).

    python -m benchmarks.resume_divergence --device cuda:0 --r-over-dx 32 --live-until 1.15 --tag gpu-r32

Writes ``benchmarks/results/resume_divergence_<tag>.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from benchmarks.common import RESULTS, write_json
from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation
from benchmarks.frontier.sweep import GRAPH
from benchmarks.impact_dt_trace import CONFIGS, advance_frames, run_header

FIELDS = ("particle_x", "particle_v", "particle_density", "particle_pressure", "particle_free_surface")


def solver_arrays(solver) -> dict[str, wp.array]:
    """Every wp.array the solver holds (its own, its terms', and those of the engine's helper objects it holds: the
    neighbour list and grid, the PPE solver, its workspace and dot product, the scans), by dotted path. (Before
    session 23 it walked a fixed list of names and missed the GPU dot's tile sums, where the divergence was.)"""
    found: dict[str, wp.array] = {}

    def walk(obj, path, depth):
        if depth > 3 or obj is None:
            return
        items = vars(obj).items() if hasattr(obj, "__dict__") else []
        for k, v in items:
            p = f"{path}.{k}" if path else k
            if isinstance(v, wp.array):
                found[p] = v
            elif isinstance(v, list) and k == "terms":
                for i, t in enumerate(v):
                    walk(t, f"{p}[{i}]", depth + 1)
            elif k != "model" and type(v).__module__.startswith("dropsph_warp") and hasattr(v, "__dict__"):
                walk(v, p, depth + 1)  # the engine's own helpers: lists, grids, PPE solver, its dot (tile sums), scans

    walk(solver, "", 0)
    return found


def simulation_arrays(sim) -> dict[str, wp.array]:
    """The solver's arrays (:func:`solver_arrays`, as ``solver.<path>``), both states' (``_state.<field>``,
    ``_next.<field>``) and the model's (``model.<name>``): everything a step can read."""
    found = {f"solver.{p}": a for p, a in solver_arrays(sim.solver).items()}
    for holder in ("_state", "_next", "model"):
        for k, v in vars(getattr(sim, holder)).items():
            if isinstance(v, wp.array):
                found[f"{holder}.{k}"] = v
    return found


def _resolve(sim, path):
    obj = sim
    parts = path.split(".")
    for part in parts[:-1]:
        if part.endswith("]"):
            name, idx = part[:-1].split("[")
            obj = getattr(obj, name)[int(idx)]
        else:
            obj = getattr(obj, part)
    return obj, parts[-1]


def _present(sim, path):
    """True: an array at ``path``; False: its holder is there, the array not (yet); None: no holder."""
    try:
        obj, name = _resolve(sim, path)
    except (AttributeError, IndexError):
        return None
    return isinstance(getattr(obj, name, None), wp.array)


def _plain_values(sim) -> dict[str, str]:
    """The non-array state a step can read: the model's SphParams fields, and the plain (number, string, bool)
    attributes of the solver, its terms, its neighbour list and the step guard, as strings."""
    out = {}
    params = sim.model.params
    for name in params._cls.vars:
        v = getattr(params, name)
        if not isinstance(v, wp.array):
            out[f"params.{name}"] = repr(v)
    holders = {"solver": sim.solver, "neighbors": sim.solver.neighbors, "guard": sim.guard, "sim": sim}
    holders.update({f"terms[{i}]": t for i, t in enumerate(sim.solver.terms)})
    for hname, h in holders.items():
        for k, v in vars(h).items() if h is not None else []:
            if isinstance(v, (int, float, str, bool)) or v is None:
                out[f"{hname}.{k}"] = repr(v)
    return out


def _after_step(sim) -> dict[str, np.ndarray]:
    sim.step()
    n = sim.fluid_count
    return {f: getattr(sim._state, f).numpy()[:n].copy() for f in FIELDS}


def compare_arrays(live: dict[str, np.ndarray], other: dict[str, wp.array]) -> dict[str, dict]:
    """Per array both runs hold with the same shape: how many entries differ and the largest |difference|."""
    out = {}
    for p in sorted(set(live) & set(other)):
        a, b = live[p], other[p].numpy()
        if a.shape != b.shape:
            out[p] = {"shapes": [list(a.shape), list(b.shape)]}
            continue
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.abs(a.astype(np.float64) - b.astype(np.float64)).reshape(len(a), -1) if a.size else np.zeros((0, 1))
        bad = ~(d == 0).all(axis=1) if len(d) else np.zeros(0, bool)
        out[p] = {"rows_differing": int(bad.sum()), "max_abs": float(np.nanmax(d)) if d.size else 0.0}
    return out


def compare_one_step(sim, fresh) -> dict:
    """Load ``sim``'s state into ``fresh`` (a new Simulation of the scene), take one host step in both and compare:
    max |difference| per field and whether all agree bit for bit (a resumed run goes on exactly where they do)."""
    fresh.load_state_dict(sim.state_dict())
    return _diff(_after_step(fresh), _after_step(sim))


def _diff(a: dict, b: dict) -> dict:
    out = {f: float(np.max(np.abs(a[f].astype(np.float64) - b[f]))) for f in FIELDS}
    out["bitwise"] = all(v == 0.0 for v in out.values())
    return out


def run(level: float, config_name: str, device: str, live_until: float) -> dict:
    from dropsph_warp.neighbors import NeighborList, grid_dim_for

    config = CONFIGS[config_name]
    t_unit = IMPACT_D0 / impact_parameters()["U"]
    live = impact_simulation(config, level, device)
    t0 = time.perf_counter()
    advance_frames(live, live_until, t_unit)
    result = {
        **run_header("live against resumed next step (benchmarks/resume_divergence.py)", config, level, device),
        "t_over_D0_U": live.time / t_unit,
        "live_frames_s": time.perf_counter() - t0,
        "graph_mode": getattr(live.solver, "graph_mode", None),
        "live_cell_grid": bool(live.solver.neighbors.cell_grid),
        "live_sliced": bool(live.solver.neighbors.sliced),
        "live_rows": bool(live.solver.rows),
        "live_allocated_for": int(live.solver.allocated_for),
        "fluid_count": live.fluid_count,
    }
    state = live.state_dict()
    n = live.fluid_count
    # 1. the live list against a HashGrid list on the same positions
    nb = live.solver.neighbors
    nb.build(live._state.particle_x, n)
    live_rows = nb.rows()
    ref = NeighborList(nb.radius, live.spec.dimension, device, grid_dim=grid_dim_for(live.spec))
    ref.build(live._state.particle_x, n)
    ref_rows = ref.rows()
    differ = [i for i in range(n) if not np.array_equal(live_rows[i], ref_rows[i])]
    same_sets = sum(set(live_rows[i].tolist()) == set(ref_rows[i].tolist()) for i in differ)
    result["neighbour_rows_differing"] = len(differ)
    result["neighbour_rows_differing_as_sets"] = len(differ) - same_sets
    result["neighbour_row_examples"] = [
        {
            "row": i,
            "live_count": len(live_rows[i]),
            "hashgrid_count": len(ref_rows[i]),
            "only_live": sorted(set(live_rows[i].tolist()) - set(ref_rows[i].tolist()))[:8],
            "only_hashgrid": sorted(set(ref_rows[i].tolist()) - set(live_rows[i].tolist()))[:8],
        }
        for i in differ[:5]
    ]
    # 2. one host step: live, and fresh runs of the same state (HashGrid, CellGrid)
    live_arrays = simulation_arrays(live)
    before = {p: a.numpy().copy() for p, a in live_arrays.items()}
    live_dtypes = {p: a.dtype for p, a in live_arrays.items()}
    live_plain_before = _plain_values(live)
    live_step = _after_step(live)
    live_after = {p: a.numpy().copy() for p, a in simulation_arrays(live).items()}

    def fresh(transplant=(), cell_grid=None):
        sim = impact_simulation(config, level, device)
        sim.load_state_dict(state)
        if cell_grid is not None:
            sim.solver.set_cell_grid(cell_grid)
        # arrays a step allocates lazily (the live run has them, a fresh one not yet) go in with every set: a
        # fresh term that finds some of its arrays sized may skip allocating the rest
        lazy = {p for p in before if transplant and _present(sim, p) is False}
        for p in sorted(set(transplant) | lazy):
            if _present(sim, p) is None:
                continue  # its holder is not there (a HashGrid where the live run has a CellGrid)
            obj, name = _resolve(sim, p)
            arr = getattr(obj, name, None)
            if isinstance(arr, wp.array) and arr.shape == before[p].shape:
                arr.assign(before[p])
            else:
                setattr(obj, name, wp.array(before[p], dtype=live_dtypes[p], device=device))
        return sim

    probe_fresh = fresh(cell_grid=True)
    live_plain, fresh_plain = live_plain_before, _plain_values(probe_fresh)
    result["plain_values_differing"] = {
        k: [live_plain.get(k), fresh_plain.get(k)]
        for k in sorted(set(live_plain) | set(fresh_plain))
        if live_plain.get(k) != fresh_plain.get(k)
    }
    # round-off nondeterminism (atomic sums) would part two fresh runs of the same state as well
    result["fresh_vs_fresh"] = _diff(_after_step(fresh(cell_grid=True)), _after_step(fresh(cell_grid=True)))
    result["fresh_hashgrid_vs_live"] = _diff(_after_step(fresh(cell_grid=False)), live_step)
    twin = fresh(cell_grid=True)
    result["fresh_cellgrid_vs_live"] = _diff(_after_step(twin), live_step)
    # where in the step they part: every array both hold after it (scratch written by the step's passes)
    result["arrays_after_the_step"] = compare_arrays(live_after, simulation_arrays(twin))
    # 3. bisect the live arrays whose transplant makes the fresh step the live one
    if not (result["fresh_hashgrid_vs_live"]["bitwise"] or result["fresh_cellgrid_vs_live"]["bitwise"]):
        cell = result["live_cell_grid"]
        candidates = sorted(before)
        result["transplant_all_vs_live"] = _diff(_after_step(fresh(candidates, cell_grid=cell)), live_step)
        suspects = candidates
        if result["transplant_all_vs_live"]["bitwise"]:
            while len(suspects) > 1:
                half = suspects[: len(suspects) // 2]
                if _diff(_after_step(fresh(half, cell_grid=cell)), live_step)["bitwise"]:
                    suspects = half
                else:
                    rest = suspects[len(suspects) // 2 :]
                    if _diff(_after_step(fresh(rest, cell_grid=cell)), live_step)["bitwise"]:
                        suspects = rest
                    else:
                        break  # needs arrays from both halves: report the set
        result["transplant_suspects"] = suspects
        result["candidates"] = {p: list(before[p].shape) for p in candidates}
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--r-over-dx", type=float, default=32.0)
    ap.add_argument("--config", default=GRAPH.name, choices=sorted(CONFIGS))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--live-until", type=float, default=1.15)
    ap.add_argument("--tag", default="latest")
    args = ap.parse_args(argv)
    if args.r_over_dx <= 0 or args.live_until <= 0:
        ap.error(f"--r-over-dx and --live-until must be > 0 (got {args.r_over_dx}, {args.live_until})")
    result = run(args.r_over_dx, args.config, args.device, args.live_until)
    out = RESULTS / f"resume_divergence_{args.tag}.json"
    write_json(out, result)
    for k, v in result.items():
        if k == "arrays_after_the_step":
            v = {p: d for p, d in v.items() if d.get("rows_differing", 1)}
        if k not in ("candidates", "config"):
            print(f"{k}: {v}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
