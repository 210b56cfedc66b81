"""Command-line interface: ``dropsph check | run | plan | wedge | preview | bench``.

Input problems (bad scene files, bad ``--set``, missing files) are printed as one line,
``dropsph: error: <message>``, on stderr with exit status 2 and no traceback; argparse usage errors also
exit with 2.  Nothing heavy is imported at module level: ``check`` never imports Warp, and ``run`` /
``plan`` import their modules only after the scene has been validated.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:
    from .spec import SceneSpec

PROG = "dropsph"
DEFAULT_SCENE = "droplet_on_plate.toml"

EXIT_OK = 0
EXIT_RUNTIME = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130


def _device(text: str) -> str:
    if re.fullmatch(r"cpu|cuda(:\d+)?", text):
        return text
    raise argparse.ArgumentTypeError(f"invalid device {text!r}: use cpu, cuda or cuda:N")


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid count {text!r}: must be a whole number >= 1") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"invalid count {text!r}: must be a whole number >= 1")
    return n


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="ISPH simulation of liquid droplets hitting solid surfaces, on NVIDIA Warp.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add_set(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="override a scene value, e.g. --set numerics.particle_spacing=4e-4 or --set fluid.0.radius=0.004 "
            "(VALUE is read as TOML; repeatable)",
        )

    p_check = sub.add_parser("check", help="validate a scene file and print a summary")
    p_check.add_argument("scene", metavar="SCENE.toml", help="scene file")
    add_set(p_check)

    p_run = sub.add_parser("run", help="simulate a scene and write a USD cache")
    p_run.add_argument(
        "scene",
        metavar="SCENE.toml",
        nargs="?",
        default=None,
        help=f"scene file (default: the built-in {DEFAULT_SCENE})",
    )
    p_run.add_argument("--device", type=_device, default=None, help="Warp device: cpu, cuda or cuda:N")
    p_run.add_argument("--out", metavar="PATH", default=None, help="output USD file (overrides output.path)")
    p_run.add_argument("--frames", type=_positive_int, default=None, help="number of frames (overrides output)")
    add_set(p_run)
    p_run.add_argument("--quiet", action="store_true", help="no progress output")
    p_run.add_argument(
        "--resume",
        action="store_true",
        help='continue from the checkpoint beside the cache (written after every frame with output.layout = "clips")',
    )

    p_plan = sub.add_parser("plan", help="describe what a run of the scene would do")
    p_plan.add_argument("scene", metavar="SCENE.toml", help="scene file")
    add_set(p_plan)
    p_plan.add_argument(
        "--profile",
        type=_positive_int,
        default=None,
        metavar="STEPS",
        help="also run STEPS host-driven steps (after one warm-up step) and print each stage's and kernel's ms a step",
    )
    p_plan.add_argument("--device", type=_device, default=None, help="Warp device of --profile: cpu, cuda or cuda:N")
    p_plan.add_argument("--json", metavar="PATH", default=None, help="write the --profile result as JSON to PATH")

    p_preview = sub.add_parser(
        "preview",
        help="render PNG frames (and an MP4 with imageio-ffmpeg) of a USD cache, headless",
        description="Renders every frame of a cache written by dropsph run (single file or value-clip shot): "
        "particles coloured by a primvar and, when the cache has /Sim/Surface, the surface mesh beside them.",
    )
    p_preview.add_argument("cache", metavar="CACHE.usd", help="USD cache or clip shot file")
    p_preview.add_argument("--out", metavar="DIR", default=None, help="output folder (default: <stem>_preview)")
    p_preview.add_argument("--every", type=_positive_int, default=1, help="render every N-th frame")
    p_preview.add_argument(
        "--frames", metavar="F1,F2,...", default=None, help="comma-separated frame numbers to render"
    )
    p_preview.add_argument("--show", choices=("auto", "particles", "mesh", "both"), default="auto")
    p_preview.add_argument("--color", default="auto", help="primvar for the particle colour, 'speed', or 'none'")
    p_preview.add_argument("--size", type=_positive_int, default=480, help="panel height in pixels")
    p_preview.add_argument("--azimuth", type=float, default=30.0, help="view azimuth about the up axis [deg]")
    p_preview.add_argument("--elevation", type=float, default=25.0, help="view elevation [deg]")
    p_preview.add_argument("--no-mp4", dest="mp4", action="store_false", help="PNG frames only")

    p_bench = sub.add_parser(
        "bench",
        help="speed-accuracy frontier of the validation cases, ISPH and WCSPH (needs a source checkout)",
        description="Runs benchmarks/frontier: every validation case over resolution, PPE solver and tolerance, "
        "support ratio, CFL number and the WCSPH baseline; writes frontier_<tag>.json/.md/_<case>.png.",
    )
    bench_mode = p_bench.add_mutually_exclusive_group()
    bench_mode.add_argument("--quick", action="store_true", help="small CPU sizes (minutes)")
    bench_mode.add_argument("--smoke", action="store_true", help="one coarse run per case (the CI smoke test)")
    p_bench.add_argument("--device", type=_device, default="cpu", help="Warp device: cpu, cuda or cuda:N")
    p_bench.add_argument("--cases", nargs="*", default=None, metavar="CASE", help="subset of the cases")
    p_bench.add_argument("--budget", type=float, default=None, help="wall-time budget [s]; later runs are skipped")
    p_bench.add_argument("--out", metavar="DIR", default=None, help="output folder (default benchmarks/results)")
    p_bench.add_argument("--tag", default=None, help="file tag (default <device>-<mode>)")
    p_bench.add_argument("--no-plots", action="store_true", help="no PNGs")

    p_wedge = sub.add_parser(
        "wedge",
        help="run the cross product of --vary values, each variant a normal run in its own folder",
        description="Each variant is a normal run (USD cache, metrics JSON) in OUT/<variant>/; finished variants "
        "are skipped on a re-run; OUT/wedges.usda switches between them with a USD variant set; "
        "OUT/wedge_summary.{md,json,png} compare their metrics.",
    )
    p_wedge.add_argument("scene", metavar="SCENE.toml", help="scene file")
    p_wedge.add_argument(
        "--vary",
        dest="varies",
        action="append",
        required=True,
        metavar="KEY=V1,V2,...",
        help="values of one scene key (the keys of --set; values are TOML, comma-separated), e.g. --vary "
        '"fluid.0.velocity=[0.0,-0.5],[0.0,-1.0]"; repeatable: the wedge is the cross product',
    )
    p_wedge.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="local: a process pool on this machine (default); dask: Dask distributed",
    )
    p_wedge.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="address of a running Dask scheduler (tcp://host:8786); without it --executor dask "
        "starts a LocalCluster here",
    )
    p_wedge.add_argument("--out", metavar="DIR", default=None, help="output folder (default: out/<scene name>_wedge)")
    p_wedge.add_argument(
        "--workers",
        type=_worker_count,
        default=None,
        help="number of workers (default: one per visible GPU, else one per CPU core)",
    )
    p_wedge.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default=None,
        help="cpu: every variant on the CPU; cuda: require GPUs (default: GPUs when available)",
    )
    p_wedge.add_argument("--frames", type=_positive_int, default=None, help="number of frames (overrides output)")
    add_set(p_wedge)
    p_wedge.add_argument("--quiet", action="store_true", help="print only the summary table")
    return parser


def _worker_count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"invalid worker count {text!r}: must be a whole number >= 1")
    return n


def _default_scene_text() -> tuple[str, str, Path | None]:
    """Text, display name and path (if it is a plain file) of the built-in default scene."""
    from importlib import resources

    try:
        res = resources.files("dropsph_warp.scenes") / DEFAULT_SCENE
        if res.is_file():
            path = res if isinstance(res, Path) else None
            return res.read_text(encoding="utf-8"), f"{DEFAULT_SCENE} (built-in)", path
    except (ModuleNotFoundError, FileNotFoundError, NotADirectoryError):
        pass
    # Source checkout that is not installed: scenes/ sits next to the package directory.
    path = Path(__file__).resolve().parent.parent / "scenes" / DEFAULT_SCENE
    if path.is_file():
        return path.read_text(encoding="utf-8"), str(path), path
    raise InputError(
        f"the built-in default scene {DEFAULT_SCENE} is not installed; give a scene file: dropsph run SCENE.toml"
    )


def _load(scene: str | None, overrides: list) -> SceneSpec:
    from .scene_parser import parse_scene, parse_scene_text

    if scene is None:
        text, name, path = _default_scene_text()
        return parse_scene_text(text, name, overrides, source=path)
    return parse_scene(scene, overrides)


def _summary(spec: SceneSpec) -> str:
    from .scene_parser import estimate_fluid_particles

    d = spec.dimension
    g = "{:.6g}".format

    def vec(v) -> str:
        return "(" + ", ".join(g(c) for c in v[:d]) + ")"

    n = spec.numerics
    count = estimate_fluid_particles(spec)
    where = f" ({spec.source})" if spec.source is not None else ""
    lines = [f"scene:    {spec.name}, {d}D{where}"]
    if spec.description:
        lines.append(f"          {' '.join(spec.description.split())}")
    lines.append(f"domain:   {vec(spec.domain.lower)} .. {vec(spec.domain.upper)} m")
    lines.append(
        f"fluid:    {len(spec.fluids)} bod{'y' if len(spec.fluids) == 1 else 'ies'}, about {round(count):,} particles "
        f"at dx = {g(n.particle_spacing)} m (h = {g(spec.support_radius)} m)"
    )
    for f in spec.fluids:
        shape = (
            f"sphere r = {g(f.radius)} m at {vec(f.center)}"
            if f.shape == "sphere"
            else f"box {vec(f.lower)} .. {vec(f.upper)}"
        )
        moving = f", velocity {vec(f.velocity)} m/s" if any(f.velocity) else ""
        lines.append(f"  - {f.name}: {shape}{moving}")
    lines.append(f"solids:   {len(spec.solids) or 'none'}")
    for s in spec.solids:
        shape = (
            f"plane through {vec(s.point)}, normal {vec(s.normal)}"
            if s.shape == "plane"
            else f"box {vec(s.lower)} .. {vec(s.upper)}"
        )
        if s.shape == "mesh":
            shape = f"mesh {s.file}{f' prim {s.prim}' if s.prim else ''}, translate {vec(s.translate)} m, "
            shape += f"rotate {vec(s.rotate)} deg, scale {g(s.scale)}"
        lines.append(f"  - {s.name}: {shape}, contact angle {g(s.contact_angle)} deg, adhesion {g(s.adhesion)}")
    p = spec.physics
    lines.append(
        f"physics:  rho = {g(p.density)} kg/m^3, mu = {g(p.viscosity)} Pa s, g = {vec(p.gravity)} m/s^2, "
        f"sigma = {g(p.surface_tension)} N/m, wetting {p.wetting}"
    )
    lines.append(
        f"solver:   {n.pressure_solver} (tolerance {g(n.pressure_tolerance)}, at most {n.pressure_max_iterations} "
        f"iterations), dt in [{g(n.dt_min)}, {g(n.dt_max)}] s"
    )
    o = spec.output
    lines.append(f"output:   {o.frames} frames at {g(o.fps)} fps ({g(o.frames / o.fps)} s) -> {o.path}")
    what = f"{o.layout} file" if o.layout == "single" else "one file per frame (value clips)"
    lines.append(
        f"          {what}, {o.geometry}, primvars {', '.join(o.primvars) or 'none'}"
        + (f", surface mesh (cell {g(o.mesh_cell)} dx, radius {g(o.mesh_radius)} dx)" if o.mesh else "")
    )
    return "\n".join(lines)


def _require_device(device: str | None) -> None:
    """Refuse ``--device cuda[:N]`` where Warp sees no CUDA device (InputError: exit status 2)."""
    import warp as wp

    if device and device.startswith("cuda") and not wp.is_cuda_available():
        raise InputError(f"--device {device}: no CUDA device is available here (use --device cpu)")


def _error(message: object) -> int:
    text = " ".join(str(message).splitlines()) or "unknown error"
    print(f"{PROG}: error: {text}", file=sys.stderr)
    return EXIT_INPUT


def _cmd_check(args: argparse.Namespace) -> int:
    spec = _load(args.scene, args.overrides)
    print(_summary(spec))
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    overrides: list = list(args.overrides)
    if args.out is not None:
        overrides.append(("output.path", args.out, "--out"))
    if args.frames is not None:
        overrides.append(("output.frames", args.frames, "--frames"))
    spec = _load(args.scene, overrides)  # everything is validated before the simulator is imported
    import warp as wp

    wp.config.log_level = 30  # warnings and errors only (no per-module load lines)
    try:
        from dropsph_warp.runner import run_scene
    except ModuleNotFoundError as exc:
        print(f"{PROG}: error: cannot load the simulator: {exc}", file=sys.stderr)
        return EXIT_RUNTIME
    _require_device(args.device)
    from dropsph_warp.frame_graph import SimulationError

    try:
        result = run_scene(spec, device=args.device, progress=not args.quiet, resume=args.resume)
    except SimulationError as exc:
        print(f"{PROG}: error: simulation stopped: {exc}", file=sys.stderr)
        return EXIT_RUNTIME
    print(
        f"{spec.name}: {result.frames} frames, {result.steps} steps, {result.simulated_time * 1e3:.2f} ms simulated "
        f"in {result.wall_time:.1f} s on {result.device}, {_FRAME_MODES[result.frame_mode]} "
        f"({result.steps_per_second:.1f} steps/s, "
        f"mean PPE iterations {result.ppe_iterations_mean:.1f}); {result.removed_particles} particles left the domain"
        f"{_guard_summary(result)}\n"
        f"  USD cache: {result.usd_path}\n  metrics:   {result.metrics_path}"
    )
    return EXIT_OK


_FRAME_MODES = {
    "host": "host-driven steps",
    "loop": "one device graph a frame",
    "step": "one device graph a step",
    "eager": "host-driven steps (no frame graph could be made)",
}


def _guard_summary(result) -> str:
    """What the guards did, appended to the run summary when they did anything."""
    parts = []
    if result.resumed_from_frame is not None:
        parts.append(f"resumed from frame {result.resumed_from_frame}")
    if result.initial_overlap_removed:
        parts.append(f"{result.initial_overlap_removed} overlapping particles dropped at the start")
    if result.step_retries:
        parts.append(f"{result.step_retries} step retries")
    return "".join(f"; {p}" for p in parts)


def _cmd_plan(args: argparse.Namespace) -> int:
    spec = _load(args.scene, args.overrides)
    try:
        from dropsph_warp.plan import describe_plan
    except ModuleNotFoundError as exc:
        print(f"{PROG}: error: cannot load the planner: {exc}", file=sys.stderr)
        return EXIT_RUNTIME
    if args.profile is None and (args.json or args.device):
        raise InputError("--json and --device go with --profile STEPS (the plan itself runs nothing)")
    print(describe_plan(spec))
    if args.profile is None:
        return EXIT_OK
    import warp as wp

    wp.config.log_level = 30
    _require_device(args.device)
    from dropsph_warp.frame_graph import SimulationError
    from dropsph_warp.profile import profile_steps
    from dropsph_warp.simulation import Simulation

    try:
        profile = profile_steps(Simulation(spec, args.device), args.profile)
    except SimulationError as exc:
        print(f"{PROG}: error: simulation stopped while profiling: {exc}", file=sys.stderr)
        return EXIT_RUNTIME
    print(profile.table())
    if args.json:
        import json

        from dropsph_warp.io.atomic import atomic_open

        with atomic_open(Path(args.json), "w") as f:
            json.dump(profile.to_dict(), f, indent=2)
        print(f"  profile JSON: {args.json}")
    return EXIT_OK


def _cmd_preview(args: argparse.Namespace) -> int:
    cache = Path(args.cache)
    if not cache.is_file():
        raise InputError(f"{cache}: no such cache file")
    frames = None
    if args.frames is not None:
        try:
            frames = [int(f) for f in args.frames.split(",") if f.strip()]
        except ValueError:
            raise InputError(f"--frames {args.frames}: must be comma-separated whole numbers") from None
    try:
        from .preview_cache import have_video, render_cache
    except ImportError as exc:  # pragma: no cover - matplotlib missing
        raise InputError(f"preview needs matplotlib: pip install dropsph-warp[viz] ({exc})") from None
    try:
        result = render_cache(
            cache,
            args.out,
            frames=frames,
            every=args.every,
            show=args.show,
            colour=args.color,
            size=args.size,
            azimuth=args.azimuth,
            elevation=args.elevation,
            mp4="auto" if args.mp4 else False,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    pngs = result["pngs"]
    print(f"{cache}: {len(pngs)} frames -> {pngs[0].parent}/ ({pngs[0].name} ... {pngs[-1].name})")
    if result["mp4"] is not None:
        print(f"  video: {result['mp4']}")
    elif args.mp4 and not have_video():
        print("  (no MP4: pip install dropsph-warp[video] for imageio-ffmpeg)")
    return EXIT_OK


def _cmd_wedge(args: argparse.Namespace) -> int:
    from .wedge.variants import plan_wedge

    if args.scheduler is not None and args.executor != "dask":
        raise InputError(f"--scheduler {args.scheduler}: only with --executor dask")
    overrides: list = list(args.overrides)
    if args.frames is not None:
        overrides.append(("output.frames", args.frames, "--frames"))
    base = _load(args.scene, overrides)
    out = Path(args.out) if args.out is not None else Path("out") / f"{base.name}_wedge"
    variants = plan_wedge(args.scene, args.varies, out, overrides)  # every variant validated before any runs
    from .wedge.run import run_wedge

    log = None if args.quiet else (lambda msg: print(msg, flush=True))
    if log:
        log(f"wedge of {base.name}: {len(variants)} variants -> {out}")
    result = run_wedge(
        variants, out, args.executor, scheduler=args.scheduler, workers=args.workers, device=args.device, log=log
    )
    print(result.summary_md.read_text(encoding="utf-8"), end="")
    print(f"\n  wedge stage: {result.stage_path or '(none: no variant finished)'}")
    print(f"  summary:     {result.summary_md}, {result.summary_json}" + (f", {result.plot}" if result.plot else ""))
    for problem in result.stage_problems:
        print(f"{PROG}: wedges.usda: {problem}", file=sys.stderr)
    failed = result.failed
    if failed:
        print(
            f"{PROG}: {len(failed)} of {len(variants)} variants failed: {', '.join(r['name'] for r in failed)}",
            file=sys.stderr,
        )
    return EXIT_RUNTIME if failed or result.stage_problems else EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    root = Path(__file__).resolve().parent.parent
    if not (root / "benchmarks" / "frontier" / "sweep.py").is_file():
        raise InputError(f"dropsph bench needs a source checkout: no benchmarks/frontier under {root}")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from benchmarks.frontier.cases import CASES
    from benchmarks.frontier.sweep import run_sweep

    unknown = [c for c in args.cases or [] if c not in CASES]
    if unknown:
        raise InputError(f"--cases {' '.join(unknown)}: unknown case; allowed: {', '.join(CASES)}")

    _require_device(args.device)
    mode = "quick" if args.quick else "smoke" if args.smoke else "full"
    result = run_sweep(mode, args.device, args.cases, args.budget, args.out, args.tag, plots=not args.no_plots)
    return EXIT_OK if any(r.get("status") == "ok" for r in result["runs"]) else EXIT_RUNTIME


_COMMANDS = {
    "check": _cmd_check,
    "run": _cmd_run,
    "plan": _cmd_plan,
    "wedge": _cmd_wedge,
    "preview": _cmd_preview,
    "bench": _cmd_bench,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 runtime problem, 2 bad input or usage, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # exits with 2 on usage errors
    try:
        return _COMMANDS[args.command](args)
    except (InputError, FileNotFoundError) as exc:
        if isinstance(exc, FileNotFoundError) and exc.filename is not None:
            return _error(f"{exc.filename}: {exc.strerror or 'file not found'}")
        return _error(exc)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of our output went away (`dropsph plan x.toml | head`): not a failure
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
