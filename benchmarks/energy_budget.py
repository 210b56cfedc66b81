"""Energy budget of the ISPH step: where the kinetic energy of a run comes from and where it goes.

    python -m benchmarks.energy_budget [--device cuda:0] [--cases free:60 sessile:90:60 impact:50:500:12]
        [--samples 12] [--set KEY=VALUE ...]   (also rect:0.2[:0.2], a free 5:1 rectangle)

Each step changes the kinetic energy KE = sum 1/2 m |u|^2 in three stages (dropsph_warp/solver.py): the
prediction u* = u + dt a (viscosity, gravity and body forces: "forces"), the pressure correction
u = u* - dt grad p / rho0 ("pressure": with the Laplace-pressure model this is where surface tension and the wall-image
contact angle act) and the wall guard of the position update ("wall").  The script observes the solver's launches
(it wraps ``Solver._launch``; host-driven steps, no frame graph, no step retries, so that every observed step is a
committed one), sums the three stage works over the run and checks that KE(t) - KE(0) equals their sum.  The
pressure work of a conservative surface-tension model is bounded by the surface energy released: a run whose
pressure work exceeds it gains energy from the numerics.

Cases (2D free and sessile drops at R0/dx = 12 as in benchmarks/validate_wetting, R0 = 2 mm, sigma = 0.07 N/m,
mu = 0.05 Pa s; 3D impact as in benchmarks/validate_impact):
- ``free:A``: a free drop set oscillating by the strain u = A (x, -y) [1/s]; reference: its initial KE
  (``kinetic_energy_0``).
- ``rect:ASPECT[:MU]``: a free 2D rectangle of the R0 disk's area, height / width = ASPECT, viscosity MU [Pa s]
  (default 0.05), relaxing towards the disk; reference: the surface energy its perimeter releases on the way.
- ``sessile:THETA_EQ:THETA_0[:A]``: a drop started as the THETA_0 cap on a THETA_EQ plate (wall images), optionally
  strained by A; reference: the surface energy released from the THETA_0 cap to the THETA_EQ cap,
  sigma [L_lv - cos(theta_eq) L_sl] (the most the pressure can convert into motion).
- ``impact:WE:RE:R_OVER_DX``: reference: the drop's KE0 = pi rho U^2 D0^3 / 12, its surface energy sigma pi D0^2, and
  Pasandideh-Fard et al.'s (1996) viscous-dissipation estimate W = pi rho U^2 D0 D_max^2 / (3 sqrt(Re)) at their
  beta_max.
Energies are J per metre of depth in 2D and J in 3D.  Prints a table; writes benchmarks/results/energy_budget_<tag>.json
and a plot of the cumulative stage works.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks.common import RESULTS, device_name, init_device, markdown_table, save_png, write_json

STAGES = ("forces", "pressure", "wall")


class EnergyLedger:
    """Sums the kinetic-energy change of each stage of every step of ``sim`` (wraps its solver's launches)."""

    def __init__(self, sim):
        self.sim = sim
        self.half_mass = 0.5 * float(sim.model.params.mass)
        self.work = dict.fromkeys(STAGES, 0.0)
        self.steps = 0
        self._before = None
        solver = sim.solver
        inner = solver._launch

        def launch(kernel, dim, inputs, outputs=(), *args, **kwargs):
            name = getattr(kernel, "key", "")
            if "integrate_velocity" in name:
                self._before = self._energy(inputs[0], dim)
            result = inner(kernel, dim, inputs, outputs, *args, **kwargs)
            if "integrate_velocity" in name:
                self._stage("forces", self._energy(outputs[0], dim))
            elif "apply_pressure_correction" in name:
                self._stage("pressure", self._energy(outputs[0], dim))
            elif "integrate_positions" in name:
                self._stage("wall", self._energy(outputs[1], dim))
                self.steps += 1
            elif "advect_positions" in name:
                self.steps += 1
            return result

        solver._launch = launch

    def _energy(self, velocities, n: int) -> float:
        v = velocities.numpy()[:n].astype(np.float64)
        return self.half_mass * float((v * v).sum())

    def _stage(self, stage: str, after: float) -> None:
        self.work[stage] += after - self._before
        self._before = after

    def kinetic_energy(self) -> float:
        v = self.sim.velocities().astype(np.float64)
        return self.half_mass * float((v * v).sum())


def strain(sim, rate: float) -> None:
    """Set the n = 2 strain u = rate (x - x_c, -(y - y_c)) [1/s] about the centre of mass."""
    x = sim.positions()
    c = x.mean(axis=0)
    v = np.zeros_like(x)
    v[:, 0] = rate * (x[:, 0] - c[0])
    v[:, 1] = -rate * (x[:, 1] - c[1])
    sim.set_velocities(v)


def cap_surface_energy(theta_deg: float, theta_eq_deg: float, sigma: float, r0: float) -> float:
    """sigma [L_lv - cos(theta_eq) L_sl] of the 2D circular cap of angle theta holding the area of the r0 disk [J/m]."""
    from dropsph_warp.metrics import spherical_cap_reference

    base, _, radius = spherical_cap_reference(theta_deg, 2, r0)
    return sigma * (2.0 * radius * math.radians(theta_deg) - math.cos(math.radians(theta_eq_deg)) * 2.0 * base)


def box_surface_energy(half_width: float, height: float, theta_eq_deg: float, sigma: float) -> float:
    """The same for a 2D box start of half-width and height [m] on the plate [J/m]."""
    return sigma * (2.0 * height + 2.0 * half_width - math.cos(math.radians(theta_eq_deg)) * 2.0 * half_width)


def rect_surface_energy(width: float, height: float, sigma: float) -> float:
    """sigma times the perimeter of a free 2D rectangle [J/m]."""
    return sigma * 2.0 * (width + height)


def build_case(case: str, device: str, extra: list[str]):
    """(simulation, sample interval [s], reference dict) of one case string."""
    from benchmarks import validate_impact as vi
    from benchmarks import validate_wetting as vw
    from dropsph_warp import Simulation
    from dropsph_warp.scene_parser import parse_scene_text

    kind, *args = case.split(":")
    fixed = ["numerics.step_retries=0", "numerics.frame_graph=false", *extra]
    tau = vw.TAU_C
    if kind == "free":
        rate = float(args[0]) if args else 60.0
        dx = vw.R0 / 12.0
        text = (vw.SCENES / "laplace_2d.toml").read_text()
        overrides = [
            f"fluid.0.radius={vw.R0}",
            f"numerics.particle_spacing={dx}",
            f"physics.viscosity={vw.VISCOSITY}",
            f"domain.lower=[{-3 * vw.R0}, {-3 * vw.R0}]",
            f"domain.upper=[{3 * vw.R0}, {3 * vw.R0}]",
            *fixed,
        ]
        sim = Simulation(parse_scene_text(text, "laplace_2d.toml (free drop)", overrides), device, graph=False)
        strain(sim, rate)
        return sim, tau, {"unit": "J/m"}  # the reference is the row's kinetic_energy_0
    if kind == "rect":
        aspect = float(args[0]) if args else 0.2
        mu = float(args[1]) if len(args) > 1 else vw.VISCOSITY
        dx = vw.R0 / 12.0
        width = math.sqrt(math.pi * vw.R0**2 / aspect)  # the area of the R0 disk
        height = aspect * width
        overrides = [
            f"numerics.particle_spacing={dx}",
            f"physics.viscosity={mu}",
            f"physics.surface_tension={vw.SIGMA}",
            f"fluid.0.lower=[{-width / 2}, {-height / 2}]",
            f"fluid.0.upper=[{width / 2}, {height / 2}]",
            f"domain.lower=[{-6 * vw.R0}, {-6 * vw.R0}]",
            f"domain.upper=[{6 * vw.R0}, {6 * vw.R0}]",
            *fixed,
        ]
        sim = Simulation.from_scene(
            vw.SCENES / "square_relaxation_2d.toml", device=device, overrides=overrides, graph=False
        )
        released = rect_surface_energy(width, height, vw.SIGMA) - vw.SIGMA * 2.0 * math.pi * vw.R0
        return sim, 0.5 * tau, {"surface_energy_released": released, "aspect": aspect, "viscosity": mu, "unit": "J/m"}
    if kind == "sessile":
        theta_eq, theta0 = float(args[0]), float(args[1])
        rate = float(args[2]) if len(args) > 2 else 0.0
        dx = vw.R0 / 12.0
        start = vw.box_start_angle(theta0, 2, dx) if theta0 < vw.BOX_BELOW else theta0
        sim = Simulation(vw.sessile_spec(theta_eq, start, 2, 12.0, "contact_angle", fixed), device, graph=False)
        if rate:
            strain(sim, rate)
        if start < vw.BOX_BELOW:
            half, height = vw.box_size(start, 2)
            e0 = box_surface_energy(half, height, theta_eq, vw.SIGMA)
        else:
            e0 = cap_surface_energy(start, theta_eq, vw.SIGMA, vw.R0)
        released = e0 - cap_surface_energy(theta_eq, theta_eq, vw.SIGMA, vw.R0)
        return sim, tau, {"surface_energy_released": released, "theta_start": start, "unit": "J/m"}
    if kind == "impact":
        we, re, r_over_dx = (float(a) for a in args)
        overrides = [*vi.impact_overrides(we, re, r_over_dx), *fixed]
        sim = Simulation.from_scene(
            vi.SCENES / "droplet_on_plate.toml", device=device, overrides=overrides, graph=False
        )
        from dropsph_warp.metrics import beta_max_correlations

        d0, u, rho = vi.DIAMETER, vi.SPEED, vi.DENSITY
        beta_pf = beta_max_correlations(we, re, 90.0)["pasandideh_fard_1996"]
        ref = {
            "kinetic_energy_0": math.pi * rho * u**2 * d0**3 / 12.0,
            "surface_energy_0": sim.spec.physics.surface_tension * math.pi * d0**2,
            "viscous_work_pasandideh_fard": math.pi * rho * u**2 * d0 * (beta_pf * d0) ** 2 / (3.0 * math.sqrt(re)),
            "beta_pasandideh_fard": beta_pf,
            "unit": "J",
        }
        return sim, 0.5e-3, ref
    raise ValueError(
        f"--cases: {case!r} is not free:A, rect:ASPECT[:MU], sessile:THETA_EQ:THETA_0[:A] or impact:WE:RE:R_OVER_DX"
    )


def run_case(case: str, device: str, samples: int, duration: float | None, extra: list[str]) -> dict:
    """Run one case and return its budget history and reference energies."""
    sim, interval, reference = build_case(case, device, extra)
    if duration is not None:
        interval = duration / samples
    ledger = EnergyLedger(sim)
    ke0 = ledger.kinetic_energy()
    history = []
    error = None
    t0 = time.perf_counter()
    try:
        for _ in range(samples):
            sim.advance(interval)
            ke = ledger.kinetic_energy()
            history.append(
                {
                    "t_s": sim.time,
                    "kinetic_energy": ke,
                    **{f"work_{s}": ledger.work[s] for s in STAGES},
                    "closure": ke - ke0 - sum(ledger.work.values()),
                }
            )
    except Exception as exc:  # a blow-up is a result of the study
        error = str(exc).splitlines()[0][:200]
    last = history[-1] if history else {}
    peak_pressure = max((h["work_pressure"] for h in history), default=float("nan"))
    row = {
        "case": case,
        "particles": sim.fluid_count,
        "steps": ledger.steps,
        "wall_s": time.perf_counter() - t0,
        "kinetic_energy_0": ke0,
        "kinetic_energy_end": last.get("kinetic_energy", float("nan")),
        "work_forces": last.get("work_forces", float("nan")),
        "work_pressure": last.get("work_pressure", float("nan")),
        "work_pressure_peak": peak_pressure,
        "work_wall": last.get("work_wall", float("nan")),
        "closure": last.get("closure", float("nan")),
        "reference": reference,
        "error": error,
        "history": history,
    }
    released = reference.get("surface_energy_released")
    if released:
        row["pressure_work_over_released"] = peak_pressure / released
    return row


def plot(rows: list[dict], path) -> None:
    """Cumulative stage works and KE against time, one panel per case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 3.8), squeeze=False)
    for ax, r in zip(axes[0], rows, strict=True):
        t = [1e3 * h["t_s"] for h in r["history"]]
        ax.plot(t, [h["kinetic_energy"] for h in r["history"]], "k-", label="KE")
        for s, c in zip(STAGES, ("C0", "C3", "C2"), strict=True):
            ax.plot(t, [h[f"work_{s}"] for h in r["history"]], color=c, label=f"work {s}")
        released = r["reference"].get("surface_energy_released")
        if released:
            ax.axhline(released, color="C3", ls=":", label="surface energy released")
        ax.set_title(r["case"], fontsize=9)
        ax.set_xlabel("t [ms]")
        ax.set_ylabel(f"energy [{r['reference']['unit']}]")
        ax.legend(fontsize=6)
    fig.tight_layout()
    save_png(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--cases", nargs="+", default=["free:60", "sessile:90:60", "sessile:90:90:60"])
    ap.add_argument("--samples", type=int, default=12, help="budget samples per run")
    ap.add_argument("--duration", type=float, default=None, help="run length [s] (default: 12 tau_c; impact 6 ms)")
    ap.add_argument("--tag", default=None, help="results file suffix (default: the device kind)")
    ap.add_argument("--set", dest="extra", action="append", default=[], help="extra scene override KEY=VALUE")
    args = ap.parse_args(argv)
    import warp as wp

    device = init_device(args.device)
    rows = []
    for case in args.cases:
        row = run_case(case, device, args.samples, args.duration, args.extra)
        rows.append(row)
        ratio = row.get("pressure_work_over_released")
        print(
            f"{case}: KE {row['kinetic_energy_0']:.3e} -> {row['kinetic_energy_end']:.3e}, work forces "
            f"{row['work_forces']:.3e}, pressure {row['work_pressure']:.3e} (peak {row['work_pressure_peak']:.3e}"
            + (f" = {ratio:.2f} x the surface energy released" if ratio is not None else "")
            + f"), wall {row['work_wall']:.3e}, closure {row['closure']:.1e}"
            + f" ({row['steps']} steps, {row['wall_s']:.0f} s)"
            + (f" ERROR {row['error']}" if row["error"] else ""),
            flush=True,
        )
    cols = [
        "case",
        "particles",
        "steps",
        "kinetic_energy_0",
        "kinetic_energy_end",
        "work_forces",
        "work_pressure",
        "work_pressure_peak",
        "work_wall",
        "closure",
        "wall_s",
    ]
    print(markdown_table(rows, cols))
    tag = args.tag or ("cuda" if wp.get_device(device).is_cuda else "cpu")
    out = write_json(RESULTS / f"energy_budget_{tag}.json", {"device": device_name(device), "runs": rows})
    plot(rows, RESULTS / f"energy_budget_{tag}.png")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
