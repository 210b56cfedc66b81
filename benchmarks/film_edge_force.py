"""The retraction force a liquid film's edge carries on a solid: Young's sigma (1 - cos theta) per unit edge.

    python -m benchmarks.film_edge_force [--device cuda:0] [--dim 2] [--layers 2 3 4 6]
        [--theta 30 60 90 120 150] [--relax 0.2] [--wetting contact_angle] [--r-over-dx 12] [--tag TAG]

A flat film ``layers`` particles thick and 40 dx long (3D: a strip 32 dx by 24 dx) lies on a plate of contact angle
theta (benchmarks/validate_wetting's constants: sigma = 0.07 N/m, mu = 0.05 Pa s, no gravity, dx = R0 / r_over_dx
with R0 = 2 mm).  It relaxes for ``--relax`` ms (its square edges round off), then its velocities are zeroed and one
step of 1 us is taken: the impulse that step gives the right half (x > x_c) is the horizontal force F on it, the
pressure's and any wetting force's alone (viscosity acts on nothing at rest).  A film edge is pulled back by the
liquid's surface tension and pushed out by the solid's net wetting energy, F = -sigma (1 - cos theta) per unit edge
length (a dewetting film; -sigma at 90 deg, where the wall is a mirror and the film is half of a free sheet of twice
its thickness, whose edge carries 2 sigma).  The same probe on a free sheet of 2 x ``layers`` particles (no wall)
is printed beside it as the 90 deg check of the Laplace-pressure sheet itself.

This is the wetting model's lever on every thin film -- an impact's lamella, a spreading drop's foot: where the
ratio F / Young exceeds 1 the model dewets films that should spread, below 1 it lets them spread.

Prints a table; writes benchmarks/results/film_edge_force_<tag>.json and a plot.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks import validate_sheet_retraction as vsr
from benchmarks import validate_wetting as vw
from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_results
from benchmarks.contact_line_force import FIXED, rest_impulse

HALF_LENGTH = 20  # [dx]: the film's half-length along x (3D: 16)
HALF_WIDTH_3D = 12  # [dx]: the 3D strip's half-width along z


def young_force(theta_deg: float) -> float:
    """Young's retraction force per unit edge length of a film on a theta plate, sigma (1 - cos theta) [N/m]."""
    return vw.SIGMA * (1.0 - math.cos(math.radians(theta_deg)))


def film_spec(layers: int, theta: float, dim: int, r_over_dx: float, wetting: str, extra=()):
    """The scene: validate_wetting's plate and constants with a box film ``layers`` particles thick on it."""
    from dropsph_warp.scene_parser import parse_scene_text

    dx = vw.R0 / r_over_dx
    path = vw.SCENES / ("sessile_2d.toml" if dim == 2 else "droplet_on_plate.toml")
    head, rest = path.read_text().split("[[fluid]]", 1)
    solids = rest[rest.index("[[solid]]") :]
    if dim == 2:
        lower, upper = f"[{-HALF_LENGTH * dx}, 0.0]", f"[{HALF_LENGTH * dx}, {layers * dx}]"
    else:
        lx, lz = 16 * dx, HALF_WIDTH_3D * dx
        lower, upper = f"[{-lx}, 0.0, {-lz}]", f"[{lx}, {layers * dx}, {lz}]"
    text = f'{head}[[fluid]]\nname = "film"\nshape = "box"\nlower = {lower}\nupper = {upper}\n\n{solids}'
    # theta0 = 20 deg: the scene's domain for a flat start (no clipped sphere below the plate)
    overrides = [*vw.scene_overrides(theta, 20.0, dim, r_over_dx, wetting), *FIXED, *extra]
    return parse_scene_text(text, f"{path.name} (film of {layers} layers)", overrides)


def film_edge(
    layers: int,
    theta: float,
    dim: int = 2,
    r_over_dx: float = 12.0,
    relax_s: float = 2.0e-4,
    wetting="contact_angle",
    device: str = "cpu",
    extra=(),
) -> dict:
    """One film: relax, then the rest-step force on its right half per unit edge length against Young's."""
    from dropsph_warp import Simulation

    sim = Simulation(film_spec(layers, theta, dim, r_over_dx, wetting, extra), device, graph=False)
    dx = sim.spec.numerics.particle_spacing
    if relax_s > 0.0:
        sim.advance(relax_s)
    edge = 1.0 if dim == 2 else 2.0 * HALF_WIDTH_3D * dx  # the right half's edge length [m]
    force, total, _ = rest_impulse(sim)
    young = young_force(theta)
    return {
        "dimension": dim,
        "theta": float(theta),
        "layers": int(layers),
        "particles": sim.fluid_count,
        "force_per_edge": force / edge,
        "force_total_per_edge": total / edge,
        "young": -young,
        "ratio": (force / edge) / -young,
    }


def free_sheet(layers: int, r_over_dx: float = 12.0, relax_s: float = 2.0e-4, device: str = "cpu", extra=()) -> dict:
    """The same probe on a free 2D sheet ``layers`` particles thick (no wall): against -2 sigma."""
    from dropsph_warp import Simulation

    dx = vw.R0 / r_over_dx
    overrides = [
        # long enough that the sheet's domain (+-0.3 of its half-length across) holds its thickness
        *vsr.sheet_overrides(2, layers * dx, dx, max(2 * HALF_LENGTH, 8 * layers) * dx),
        f"physics.surface_tension={vw.SIGMA}",
        f"physics.viscosity={vw.VISCOSITY}",
        *FIXED,
        *extra,
    ]
    sim = Simulation.from_scene(vsr.SCENES / "square_relaxation_2d.toml", device=device, overrides=overrides)
    if relax_s > 0.0:
        sim.advance(relax_s)
    force, total, _ = rest_impulse(sim)
    return {
        "layers": int(layers),
        "force_per_edge": force,
        "force_total_per_edge": total,
        "young": -2.0 * vw.SIGMA,
        "ratio": force / (-2.0 * vw.SIGMA),
    }


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    thetas = sorted({r["theta"] for r in result["rows"]})
    fine = np.linspace(min(thetas), max(thetas), 100)
    ax.plot(fine, [1e3 * young_force(t) for t in fine], "k--", label="Young: sigma (1 - cos theta)")
    for layers in sorted({r["layers"] for r in result["rows"]}):
        mine = sorted((r for r in result["rows"] if r["layers"] == layers), key=lambda r: r["theta"])
        ax.plot([r["theta"] for r in mine], [-1e3 * r["force_per_edge"] for r in mine], "o-", label=f"{layers} layers")
    ax.set_xlabel("theta [deg]")
    ax.set_ylabel("retraction force per edge [mN/m]")
    ax.set_title(f"{result['dimension']}D film edge, dx = R0/{result['r_over_dx']:g}, {result['wetting']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--dim", type=int, default=2, choices=[2, 3])
    ap.add_argument("--layers", type=int, nargs="+", default=[2, 3, 4, 6])
    ap.add_argument("--theta", type=float, nargs="+", default=[30.0, 60.0, 90.0, 120.0, 150.0])
    ap.add_argument("--relax", type=float, default=0.2, help="ms of relaxation before the probe")
    ap.add_argument("--r-over-dx", type=float, default=12.0, help="R0 / dx, R0 = 2 mm (dx = 0.167 mm at 12)")
    ap.add_argument("--wetting", default="contact_angle", choices=["contact_angle", "contact_force"])
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    ap.add_argument("--set", dest="extra", nargs="*", default=[], help="further scene overrides (key=value)")
    args = ap.parse_args(argv)
    for theta in args.theta:
        if not 0.0 < theta < 180.0:
            ap.error(f"--theta: {theta:g} deg is outside (0, 180)")
    for layers in args.layers:
        if layers < 2:
            ap.error(f"--layers: {layers} is below 2 (a box film needs edges of at least 2 dx)")
    if args.relax < 0.0:
        ap.error(f"--relax: {args.relax:g} ms is negative")
    device = init_device(args.device)
    t0 = time.perf_counter()
    relax_s = 1e-3 * args.relax
    rows = [
        film_edge(n, theta, args.dim, args.r_over_dx, relax_s, args.wetting, device, args.extra)
        for theta in args.theta
        for n in args.layers
    ]
    sheets = (
        [free_sheet(2 * n, args.r_over_dx, relax_s, device, args.extra) for n in args.layers] if args.dim == 2 else []
    )
    result = {
        "dimension": args.dim,
        "r_over_dx": args.r_over_dx,
        "relax_ms": args.relax,
        "wetting": args.wetting,
        "overrides": list(args.extra),
        "device": device_name(device),
        "rows": rows,
        "free_sheets": sheets,
        "wall_s": time.perf_counter() - t0,
    }
    table = [
        {
            "theta": r["theta"],
            "layers": r["layers"],
            "F_mN_per_m": 1e3 * r["force_per_edge"],
            "young_mN_per_m": 1e3 * r["young"],
            "ratio": r["ratio"],
            "F_total_mN_per_m": 1e3 * r["force_total_per_edge"],
        }
        for r in rows
    ]
    print(markdown_table(table, list(table[0])))
    for s in sheets:
        print(
            f"free sheet, {s['layers']} layers: F {1e3 * s['force_per_edge']:.2f} mN/m, -2 sigma "
            f"{1e3 * s['young']:.1f}, ratio {s['ratio']:.3f}"
        )
    tag = args.tag or ("cuda" if "cuda" in device else "cpu")
    out = write_results(RESULTS, "film_edge_force", tag, result, plot)
    print(f"wrote {out} ({result['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
