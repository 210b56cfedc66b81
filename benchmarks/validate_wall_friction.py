"""No-slip wall friction against Stokes' first problem: a liquid layer sliding to rest on a plate.

    python -m benchmarks.validate_wall_friction [--device cuda:0] [--dims 2 3] [--rows 3 4 8] [--tag cpu]

A layer of thickness e (``rows`` particle rows, wall surface at y = 0, free surface at y = e) starts at a
uniform speed U along the plate, no gravity, no surface tension.  The no-slip wall brakes it; with a
stress-free top the velocity is the series

    u(y, t) / U = sum_n 4 / ((2n+1) pi) sin(k_n y) exp(-nu k_n^2 t),   k_n = (2n+1) pi / (2e),

and the layer's mean speed u_mean / U = sum_n 8 / ((2n+1)^2 pi^2) exp(-nu k_n^2 t).  The layer is long (its
ends move U t, a few dx, during the run); only its middle third is measured, in 3D also only away from its
free sides.  The error metric is the momentum the wall has taken out, (1 - u_mean / U) against the series
(1 = exact; below 1 the wall holds too little), from the time the diffusion length sqrt(nu t) passes one
spacing (before that the boundary layer is thinner than a particle) to the end; and the largest deviation of
the row-mean velocity from u(y, t) at the end.  Both wall models are run: the wall particles at rest
(``numerics.wall_velocity = "rest"``) and Morris et al. 1997's artificial wall velocity (``"morris"``).

Prints a table; writes benchmarks/results/wall_friction_<tag>.json (and a PNG of the profiles with matplotlib).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks.common import RESULTS, device_name, markdown_table, write_json

DENSITY = 1000.0  # kg/m^3
VISCOSITY = 0.016  # Pa s (nu = 1.6e-5 m^2/s: the We 200 / Re 250 impact's liquid)
SPEED = 0.1  # m/s
SPACING = 1.0e-4  # m
LENGTH_DX = 150  # layer length along the plate [dx]; the domain leaves 50 dx beyond each end (U t_end = 25 dx)
WIDTH_DX = 24  # 3D: layer width across [dx]
SAMPLES = 8


def layer_scene_text(dimension: int, rows: int, wall_velocity: str, support_ratio: float) -> str:
    """The scene: a layer of ``rows`` rows on a plane plate, moving at SPEED along x."""
    dx = SPACING
    length, height, width = LENGTH_DX * dx, rows * dx, WIDTH_DX * dx
    z = (lambda v: "") if dimension == 2 else (lambda v: f", {v}")
    return f"""
[scene]
name = "sliding_layer"
description = "a {rows}-row liquid layer sliding to rest on a no-slip plate (Stokes' first problem)"
dimension = {dimension}
[domain]
lower = [{-0.5 * length - 50 * dx}, {-20 * dx}{z(-0.5 * width - 20 * dx)}]
upper = [{0.5 * length + 50 * dx}, {height + 20 * dx}{z(0.5 * width + 20 * dx)}]
[physics]
density = {DENSITY}
viscosity = {VISCOSITY}
gravity = [0.0, 0.0{z(0.0)}]
[numerics]
particle_spacing = {dx}
support_ratio = {support_ratio}
wall_velocity = "{wall_velocity}"
[output]
frames = 1
[[fluid]]
name = "layer"
shape = "box"
lower = [{-0.5 * length}, 0.0{z(-0.5 * width)}]
upper = [{0.5 * length}, {height}{z(0.5 * width)}]
velocity = [{SPEED}, 0.0{z(0.0)}]
[[solid]]
name = "plate"
shape = "plane"
point = [0.0, 0.0{z(0.0)}]
normal = [0.0, 1.0{z(0.0)}]
"""


def _modes(thickness: float, nu: float, t: float, count: int = 400):
    n = np.arange(count)
    k = (2 * n + 1) * math.pi / (2.0 * thickness)
    return n, k, np.exp(-nu * k * k * t)


def exact_mean(thickness: float, nu: float, t: float) -> float:
    """Mean speed u_mean / U of the layer at time t [s] (thickness [m], nu [m^2/s])."""
    n, _, decay = _modes(thickness, nu, t)
    return float(np.sum(8.0 / ((2 * n + 1) ** 2 * math.pi**2) * decay))


def exact_profile(y: np.ndarray, thickness: float, nu: float, t: float) -> np.ndarray:
    """u(y, t) / U at the heights y [m] above the wall surface."""
    n, k, decay = _modes(thickness, nu, t)
    return np.sum(4.0 / ((2 * n + 1) * math.pi) * np.sin(np.outer(y, k)) * decay, axis=1)


def measured_region(x: np.ndarray, dimension: int) -> np.ndarray:
    """The middle third of the layer along the plate (and, in 3D, more than 3 dx inside its sides)."""
    centre = np.median(x[:, 0])
    mine = np.abs(x[:, 0] - centre) < LENGTH_DX * SPACING / 6.0
    if dimension == 3:
        mine &= np.abs(x[:, 2]) < 0.5 * WIDTH_DX * SPACING - 3.0 * SPACING
    return mine


def slide(dimension: int, rows: int, wall_velocity: str, device: str | None, support_ratio: float) -> dict:
    """One layer: momentum lost against the series over time and the final profile."""
    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene_text

    spec = parse_scene_text(layer_scene_text(dimension, rows, wall_velocity, support_ratio), "sliding_layer", [])
    sim = Simulation(spec, device)
    nu = VISCOSITY / DENSITY
    thickness = rows * SPACING
    t_end = 0.6 * thickness**2 / nu + SPACING**2 / nu  # the lowest mode has decayed to ~1/4 of its start
    t_from = SPACING**2 / nu  # sqrt(nu t) = dx
    history = []
    t0 = time.perf_counter()
    for t_out in np.linspace(t_end / SAMPLES, t_end, SAMPLES):
        sim.advance(t_out - sim.time)
        x, v = sim.positions(), sim.velocities()
        mine = measured_region(x, dimension)
        mean = float(v[mine, 0].mean() / SPEED)
        exact = exact_mean(thickness, nu, sim.time)
        history.append(
            {"t_ms": sim.time * 1e3, "mean": mean, "exact_mean": exact, "loss_ratio": (1 - mean) / (1 - exact)}
        )
    wall = time.perf_counter() - t0
    rows_k = np.floor(x[mine, 1] / SPACING).astype(int)
    profile = []
    for k in range(rows):
        sel = rows_k == k
        if sel.any():
            y = float(x[mine, 1][sel].mean())
            profile.append(
                {
                    "y_dx": y / SPACING,
                    "u": float(v[mine, 0][sel].mean() / SPEED),
                    "exact": float(exact_profile(np.array([y]), thickness, nu, sim.time)[0]),
                }
            )
    late = [h["loss_ratio"] for h in history if h["t_ms"] * 1e-3 >= t_from]
    return {
        "dimension": dimension,
        "rows": rows,
        "wall_velocity": wall_velocity,
        "support_ratio": support_ratio,
        "particles": sim.fluid_count,
        "t_end_ms": sim.time * 1e3,
        "loss_ratio_min": float(min(late)),
        "loss_ratio_max": float(max(late)),
        "loss_ratio_end": history[-1]["loss_ratio"],
        "profile_error_max": float(max(abs(p["u"] - p["exact"]) for p in profile)),
        "steps": sim.steps,
        "wall_s": wall,
        "history": history,
        "profile": profile,
    }


def plot(rows: list[dict], path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    from dropsph_warp.io.atomic import atomic_open

    dims = sorted({r["dimension"] for r in rows})
    fig, axes = plt.subplots(1, len(dims), figsize=(5.5 * len(dims), 4.2), squeeze=False)
    for ax, dim in zip(axes[0], dims, strict=True):
        for r in (r for r in rows if r["dimension"] == dim):
            y = [p["y_dx"] / r["rows"] for p in r["profile"]]
            style = "-" if r["wall_velocity"] == "morris" else "--"
            (line,) = ax.plot(
                [p["u"] for p in r["profile"]], y, style + "o", ms=3, label=f"{r['rows']} rows, {r['wall_velocity']}"
            )
            ax.plot([p["exact"] for p in r["profile"]], y, ":", color=line.get_color())
        ax.set_xlabel("u / U at the end (dotted: series)")
        ax.set_ylabel("y / e")
        ax.set_title(f"{dim}D sliding layer")
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_open(path, "wb") as f:  # never a partial PNG
        fig.savefig(f, format="png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--rows", type=int, nargs="+", default=[3, 4, 8])
    ap.add_argument("--walls", nargs="+", default=["rest", "morris"], choices=["rest", "morris"])
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    runs = []
    for dim in args.dims:
        for rows in args.rows:
            for wall in args.walls:
                r = slide(dim, rows, wall, args.device, 3.0 if dim == 2 else 2.5)
                runs.append(r)
                print(
                    f"{dim}D {rows} rows {wall}: momentum lost / series "
                    f"{r['loss_ratio_min']:.3f}-{r['loss_ratio_max']:.3f} "
                    f"(end {r['loss_ratio_end']:.3f}), profile error {r['profile_error_max']:.3f} U "
                    f"({r['particles']} particles, {r['steps']} steps, {r['wall_s']:.1f} s)",
                    flush=True,
                )
    cols = [
        "dimension",
        "rows",
        "wall_velocity",
        "particles",
        "t_end_ms",
        "loss_ratio_min",
        "loss_ratio_max",
        "loss_ratio_end",
        "profile_error_max",
        "steps",
        "wall_s",
    ]
    print(markdown_table(runs, cols))
    tag = args.tag or ("cuda" if wp.get_device(args.device).is_cuda else "cpu")  # the default device may be CUDA
    out = write_json(RESULTS / f"wall_friction_{tag}.json", {"device": device_name(args.device), "runs": runs})
    plot(runs, out.with_suffix(".png"))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
