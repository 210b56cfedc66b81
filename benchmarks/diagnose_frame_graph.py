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
from benchmarks.common import RESULTS, write_json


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


def _run_piece(sim, snapshot: dict, name: str, label: str, solver_name: str, device) -> dict:
    """One piece from the snapshot state (its closures made after the restore, so on the fresh arrays), with
    the buffers a capture may not allocate; the row is printed and returned."""
    sim.load_state_dict(snapshot)
    sim.solver.neighbors.reserve_rows(sim.model.fluid_count)
    if sim.solver.grad_p_saved is None:
        sim.solver.grad_p_saved = wp.zeros(sim.model.fluid_count, dtype=wp.vec3, device=device)
    sim.solver._set_clock(sim.time, sim.time + 1.0e-3)
    pieces, running = _pieces(sim)
    row = {**_try(label, pieces[name], running, device), "solver": solver_name}
    print(json.dumps(row), flush=True)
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
        prepare = getattr(sim.solver.pressure_solver, "prepare_capture", None)
        if prepare is not None:
            prepare(sim.model.fluid_count)
        for name in ("empty", "hash_grid", "neighbor_list", "forces", "step_body"):
            if solver_name == "jacobi" or name == "step_body":
                rows.append(_run_piece(sim, snapshot, name, name, solver_name, args.device))
        # the same with the kernels-only CellGrid in place of wp.HashGrid (what run_frame's loop uses on CUDA)
        sim.solver.set_cell_grid(True)
        for name in ("neighbor_list", "step_body"):
            rows.append(_run_piece(sim, snapshot, name, "cell_grid_" + name, solver_name, args.device))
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
    out = write_json(
        RESULTS / f"frame_graph_{args.tag}.json",
        {"device": wp.get_device(args.device).name, "warp": wp.__version__, "rows": rows},
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
