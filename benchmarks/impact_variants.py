"""The frontier's impact case (We 50, Re 200, 90 deg, h/dx 3) with one scene option changed at a time: which of
them moves ISPH's beta_max and the number of pieces the lamella tears into (ISPH sits above the band at R/dx 24-40
in 97-809 pieces where WCSPH tears into 7-34; README "Speed-accuracy frontier", session 24).

    python -m benchmarks.impact_variants --levels 12 16 --device cpu --tag cpu
    python -m benchmarks.impact_variants --variants base ghost_fill --levels 24 --device cuda:0 --graph --tag gpu

Each variant runs :func:`benchmarks.frontier.cases.impact` (the frontier's own measurement: the largest piece's
spread within 2 dx of the plate, stopping 0.5 D0/U after its maximum) with the base ISPH configuration (CG 1e-4)
plus the variant's overrides (``--graph``: in the frontier's graph form, each frame one device graph; the same
steps). Prints a table; writes ``benchmarks/results/impact_variants_<tag>.json`` after every
run.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, write_json
from benchmarks.frontier.cases import Config, impact, impact_parameters

VARIANTS = {
    "base": (),
    "ghost_fill": ('numerics.free_surface_condition="ghost_fill"',),
    "morris_walls": ('numerics.wall_velocity="morris"',),
    "surface_normal_shifting": ('numerics.shifting_surface_normal="surface"',),
    "shifting_1": ("numerics.shifting=1.0",),
    "scan_radius_1.5": ("numerics.free_surface_scan_radius=1.5",),
    "wcsph": ('numerics.scheme="wcsph"',),
    # session 28: which option sets ISPH's beta rising with resolution (2.12 / 2.27 / 2.35 at R/dx 24 / 32 / 40)
    # while WCSPH's falls (2.16 / 1.86 / 1.70)
    "no_shifting": ("numerics.shifting=0.0",),
    "no_density_relaxation": ("numerics.density_relaxation=0.0",),
    "half_dt": ("numerics.cfl=0.125", "numerics.capillary_number=0.125", "numerics.force_number=0.125"),
    "cg_1e-6": ("numerics.pressure_tolerance=1e-6",),
    "thin_sheet_off": ("numerics.thin_sheet_faces=false",),
    "wall_images_90": ('physics.wetting="contact_angle"',),
    "wcsph_no_av": ('numerics.scheme="wcsph"', "numerics.artificial_viscosity=0.0"),
    "wcsph_c20": ('numerics.scheme="wcsph"', "numerics.sound_speed_factor=20.0"),
    "wcsph_no_delta": ('numerics.scheme="wcsph"', "numerics.delta_sph=0.0"),
    # the two options whose beta moved least (surface-normal shifting) and fell with resolution (ghost fill), together
    "ghost_fill_sns": ('numerics.free_surface_condition="ghost_fill"', 'numerics.shifting_surface_normal="surface"'),
}
COLUMNS = [
    "variant",
    "level",
    "particles",
    "beta",
    "all_liquid_beta_at_max",
    "all_liquid_beta_max",
    "error",
    "t_max_over_D0_U",
    "pieces_at_max",
    "steps",
    "time_s",
]


@dataclass(frozen=True)
class VariantConfig(Config):
    """The base configuration with extra scene overrides (applied after its own)."""

    extra: tuple = ()

    def overrides(self) -> list[str]:
        return [*super().overrides(), *self.extra]


def run(variants: list[str], levels: list[float], device: str, out_json=None, frame_graph: bool = False) -> dict:
    """Every variant at every level, in that order; a run the step guard stops is recorded with its message.
    ``frame_graph``: each frame as one device graph (the frontier's ``-graph`` configurations: the same steps)."""
    import warp as wp

    from dropsph_warp.frame_graph import SimulationError

    result = {
        "what": "the frontier impact with one option changed (benchmarks/impact_variants.py)",
        "device": device,
        "card": device_name(device),
        "warp": wp.__version__,
        "band": impact_parameters()["band"],
        "frame_graph": frame_graph,
        "rows": [],
    }
    for level in levels:
        for name in variants:
            cfg = VariantConfig(f"isph-{name}", frame_graph=frame_graph, extra=VARIANTS[name])
            row = {"variant": name, "level": level, "overrides": list(VARIANTS[name])}
            try:
                r = impact(cfg, level, device)
                row.update(
                    particles=r["particles"],
                    beta=r["measured"],
                    error=r["error"],
                    t_max_over_D0_U=r["t_max_over_D0_U"],
                    pieces_at_max=r["pieces_at_max"],
                    all_liquid_beta_at_max=r["all_liquid_beta_at_max"],
                    all_liquid_beta_max=r["all_liquid_beta_max"],
                    steps=r["steps"],
                    time_s=r["time_s"],
                    status="ok",
                )
            except SimulationError as exc:
                row.update(status=f"stopped: {' '.join(str(exc).split())[:160]}", beta=math.nan, error=math.nan)
            result["rows"].append(row)
            print(markdown_table([row], COLUMNS).split("\n", 2)[2], flush=True)
            if out_json is not None:
                write_json(out_json, result)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--levels", type=float, nargs="+", default=[12.0, 16.0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--graph", action="store_true", help="each frame as one device graph (the same steps, faster)")
    args = ap.parse_args(argv)
    if any(level <= 0 for level in args.levels):
        ap.error(f"--levels {args.levels}: R/dx must be positive")
    device = init_device(args.device)
    out = RESULTS / f"impact_variants_{args.tag or device.replace(':', '')}.json"
    print("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS), flush=True)
    run(args.variants, args.levels, device, out, frame_graph=args.graph)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
