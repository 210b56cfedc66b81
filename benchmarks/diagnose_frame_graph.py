"""Which part of the step stops CUDA from instantiating the frame's ``loop`` graph (issue 5).

    python -m benchmarks.diagnose_frame_graph --device cuda:0

On the H100 (Warp 1.19, session 4) the frame loop -- the whole step inside ``wp.capture_while`` --
captured but its first launch failed with "invalid argument".  This script captures growing pieces of
the step, each inside a ``capture_while`` that runs its body once, launches each graph and prints
which instantiate; pieces: an empty body, the hash grid build alone, the neighbour list, the forces
(list + geometry + free surface + accelerations + dt), and the whole step with a fixed-sweep Jacobi
and with a converging CG (a nested ``capture_while``).  Writes benchmarks/results/frame_graph_<tag>.json.

The suspect, from Warp's source: ``wp_hash_grid_update_device`` (every ``HashGrid.build``) copies the grid
descriptor host -> device from a static, pageable host struct; CUDA forbids memcpy nodes on pageable host
memory inside a conditional body and reports it only at instantiation, as "invalid argument" (NVIDIA/warp
issues #866 and #924 show the same message for the other forbidden node kinds).  If so, "hash_grid" fails
here and "empty" does not, and the ``cell_grid_*`` pieces (the kernels-only
:class:`~dropsph_warp.cell_grid.CellGrid` in its place, which ``run_frame`` switches to for a CUDA frame loop)
instantiate.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import warp as wp

from benchmarks.bench_gpu_speed import _scene_file

ROOT = Path(__file__).resolve().parents[1]


@wp.kernel
def stop(flag: wp.array(dtype=wp.int32)):
    flag[0] = 0


def _pieces(sim):
    """name -> body callable (each ends by clearing the loop flag, so the loop runs it once)."""
    from dropsph_warp.kernels import step as stk

    solver = sim.solver
    a, b = sim._state, sim._next
    n = sim.model.fluid_count
    limits = solver._limits()
    running = solver.flags[stk.RUNNING : stk.RUNNING + 1]
    check = (solver.neighbors_needed, solver.flags)

    def once(body):
        def run():
            body()
            wp.launch(stop, dim=1, inputs=[running], device=solver.device)

        return run

    nb = solver.neighbors
    pieces = {
        "empty": once(lambda: None),
        "hash_grid": once(lambda: nb.grid.build(a.particle_x, nb.radius)),
        "neighbor_list": once(lambda: nb.build(a.particle_x, n, check)),
        "forces": once(lambda: solver._forces(a, b, limits, check)),
        "step_body": once(lambda: solver._step_body(a, b, limits)),
    }
    return pieces, running


def _try(name, body, running, device) -> dict:
    row = {"piece": name}
    try:
        with wp.ScopedCapture(device=device, force_module_load=False) as capture:
            wp.capture_while(running, body)
        row["captured"] = True
    except Exception as exc:  # noqa: BLE001  the diagnosis is which piece fails and how
        row.update(captured=False, error=f"{type(exc).__name__}: {exc}")
        return row
    running.fill_(1)
    try:
        wp.capture_launch(capture.graph)
        wp.synchronize_device(device)
        row["launched"] = True
    except Exception as exc:  # noqa: BLE001
        row.update(launched=False, error=f"{type(exc).__name__}: {exc}")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--size", type=float, default=1e4)
    ap.add_argument("--tag", default="latest")
    args = ap.parse_args(argv)

    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene

    wp.config.quiet = True
    wp.init()
    rows = []
    for solver_name in ("jacobi", "cg"):
        with tempfile.TemporaryDirectory() as tmp:
            path = _scene_file(args.size, Path(tmp))
            text = path.read_text().replace('pressure_solver = "jacobi"', f'pressure_solver = "{solver_name}"')
            if solver_name == "cg":
                text = text.replace("pressure_tolerance = 1e-12", "pressure_tolerance = 1e-6")
            path.write_text(text)
            spec = parse_scene(path)
        sim = Simulation(spec, args.device, graph=True, fixed_ppe_iterations=20 if solver_name == "jacobi" else None)
        sim.step()
        sim.step()
        snapshot = sim.state_dict()
        pieces, running = _pieces(sim)
        sim.solver.neighbors.reserve_rows(sim.model.fluid_count)
        prepare = getattr(sim.solver.pressure_solver, "prepare_capture", None)
        if prepare is not None:
            prepare(sim.model.fluid_count)
        if sim.solver.grad_p_saved is None:
            sim.solver.grad_p_saved = wp.zeros(sim.model.fluid_count, dtype=wp.vec3, device=args.device)
        for name, body in pieces.items():
            if solver_name == "cg" and name not in ("step_body",):
                continue
            sim.solver._set_clock(sim.time, sim.time + 1.0e-3)
            row = _try(name, body, running, args.device)
            row["solver"] = solver_name
            rows.append(row)
            print(json.dumps(row), flush=True)
        # the same with the kernels-only CellGrid in place of wp.HashGrid (what run_frame's loop uses on CUDA)
        sim.solver.set_cell_grid(True)
        sim.solver.neighbors.reserve_rows(sim.model.fluid_count)
        cell_pieces, running = _pieces(sim)
        for name in ("neighbor_list", "step_body"):
            sim.load_state_dict(snapshot)
            if sim.solver.grad_p_saved is None:
                sim.solver.grad_p_saved = wp.zeros(sim.model.fluid_count, dtype=wp.vec3, device=args.device)
            sim.solver._set_clock(sim.time, sim.time + 1.0e-3)
            row = _try("cell_grid_" + name, cell_pieces[name], running, args.device)
            row["solver"] = solver_name
            rows.append(row)
            print(json.dumps(row), flush=True)
        sim.solver.set_cell_grid(False)
        # the engine's own path: run_frame (falls back and warns if the loop graph is refused)
        import warnings

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sim.load_state_dict(snapshot)
            sim.solver.graph_mode = None
            sim.advance(5.0e-4)
        rows.append(
            {
                "piece": "run_frame",
                "solver": solver_name,
                "graph_mode": sim.solver.graph_mode,
                "warnings": [str(w.message) for w in caught],
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    out = ROOT / "benchmarks" / "results" / f"frame_graph_{args.tag}.json"
    out.write_text(
        json.dumps({"device": wp.get_device(args.device).name, "warp": wp.__version__, "rows": rows}, indent=1)
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
