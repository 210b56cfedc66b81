"""The frontier impact's spread frame by frame: the body the frontier measures against all the liquid on the plate.

    python -m benchmarks.impact_body_trace --level 24 --until 1.1 --tag cpu

The frontier's impact case (benchmarks/frontier/cases.py) takes beta_max as the widest spread of the largest
connected component (particles within 1.5 dx) in the band 2 dx above the plate, so a rim that tears off stops
counting. This traces, every 0.05 D0/U, that body's spread (``beta_body``), the spread of every particle in the band
(``beta_all``), the number of pieces, the body's share of the particles and the second-largest piece — to tell a
spread that stalls from a sheet that sheds its rim (session 25: ISPH at R/dx 24 peaks at 0.5 D0/U as its rim
detaches, while the liquid on the plate keeps spreading). Prints a row a frame; writes
``benchmarks/results/impact_body_trace_<tag>-r<level>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from benchmarks.common import RESULTS, device_name, init_device, source_commit, write_json


def trace(level: float, until: float, device: str, graph: bool = True, log=print) -> list[dict]:
    """Rows of the impact at R/dx ``level`` to ``until`` D0/U, one per 0.05 D0/U (ISPH CG 1e-4)."""
    from benchmarks.frontier.cases import IMPACT_D0, impact_parameters, impact_simulation, impact_spreads
    from benchmarks.frontier.sweep import BASE, GRAPH

    t_unit = IMPACT_D0 / impact_parameters()["U"]
    dx = 0.5 * IMPACT_D0 / level
    sim = impact_simulation(GRAPH if graph else BASE, level, device)
    rows: list[dict] = []
    t0 = time.perf_counter()
    while sim.time < until * t_unit - 1e-12:
        sim.advance(0.05 * t_unit)
        d_body, d_all, sizes = impact_spreads(sim.positions(), dx)  # the frontier's measurement
        row = {
            "t_over_D0_U": round(sim.time / t_unit, 4),
            "beta_body": d_body / IMPACT_D0,
            "beta_all": d_all / IMPACT_D0,
            "pieces": int(len(sizes)),
            "body_fraction": float(sizes[0]) / max(int(sizes.sum()), 1),
            "second_piece": int(sizes[1]) if len(sizes) > 1 else 0,
            "steps": sim.steps,
            "wall_s": time.perf_counter() - t0,
        }
        rows.append(row)
        log(json.dumps(row))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--level", type=float, default=24.0, help="R/dx")
    ap.add_argument("--until", type=float, default=1.1, help="D0/U")
    ap.add_argument("--host-driven", action="store_true", help="host-driven steps instead of the frame graph")
    ap.add_argument("--tag", default="cpu")
    args = ap.parse_args(argv)
    if args.level <= 0 or args.until <= 0:
        ap.error(f"--level and --until must be > 0, got {args.level} and {args.until}")
    device = init_device(args.device)
    rows = trace(args.level, args.until, device, graph=not args.host_driven)
    out = RESULTS / f"impact_body_trace_{args.tag}-r{args.level:g}.json"
    write_json(
        out,
        {
            "what": "frontier impact (We 50 / Re 200, ISPH CG 1e-4): the body's spread and all the plate's liquid's",
            "device": device_name(device),
            "commit": source_commit(),
            "r_over_dx": args.level,
            "rows": rows,
        },
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
