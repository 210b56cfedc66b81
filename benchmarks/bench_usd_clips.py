"""Memory and file size of long USD caches: single file vs value clips (``output.layout``).

Writes a synthetic cache of ``--frames`` frames of ``--particles`` particles (a cloud falling under gravity,
with the three default primvars, like ``dropsph run`` writes) once per layout, each in a fresh subprocess so
that peak RSS (``ru_maxrss``) belongs to that layout alone. Records the resident memory every ``--every``
frames, the peak, the write time, the file sizes, and checks the result with ``validate_cache`` and that the
last frame reads back exactly.

    python -m benchmarks.bench_usd_clips                 # 1000 frames x 2000 particles, both layouts
    python -m benchmarks.bench_usd_clips --frames 100    # quick
    python -m benchmarks.bench_usd_clips --particles 20000 --tag cpu-20k

Results: ``benchmarks/results/usd_clips_<tag>.json`` and ``.png`` (RSS over frames). No Warp needed.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import RESULTS, markdown_table, write_json


def _rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _frame(n: int, frame: int, fps: float):
    rng = np.random.default_rng(7)
    x0 = rng.uniform(-0.002, 0.002, size=(n, 3)) + np.array([0.0, 0.004, 0.0])
    v0 = rng.normal(scale=0.2, size=(n, 3))
    g = np.array([0.0, -9.81, 0.0])
    t = frame / fps
    x = (x0 + v0 * t + 0.5 * g * t * t).astype(np.float32)
    v = (v0 + g * t).astype(np.float32)
    return x, v, np.arange(n, dtype=np.int64)


def child(layout: str, path: str, frames: int, n: int, every: int, stitch: str) -> dict:
    """Write one cache in this process; return the RSS trace, timings and sizes."""
    from dropsph_warp.io.usd_cache import UsdCacheWriter
    from dropsph_warp.io.usd_checks import read_frames, validate_cache
    from dropsph_warp.io.usd_clips import UsdClipCacheWriter, clip_paths

    fps = 1000.0
    cls = UsdClipCacheWriter if layout == "clips" else UsdCacheWriter
    kwargs = {"stitch": stitch} if layout == "clips" else {}
    trace = [(0, _rss_mib())]
    rng = np.random.default_rng(3)
    t0 = time.perf_counter()
    frame_times = []
    with cls(path, fps, 1.25e-4, **kwargs) as w:
        for f in range(frames):
            x, v, ids = _frame(n, f, fps)
            tf = time.perf_counter()
            w.add_frame(
                f,
                x,
                v,
                ids,
                density=rng.normal(1000.0, 5.0, n).astype(np.float32),
                pressure=rng.normal(50.0, 10.0, n).astype(np.float32),
                free_surface=(rng.random(n) < 0.3).astype(np.int32),
            )
            frame_times.append(time.perf_counter() - tf)
            if (f + 1) % every == 0:
                trace.append((f + 1, _rss_mib()))
    write_s = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    p = Path(path)
    if layout == "clips":
        files = clip_paths(p)
        sizes = {
            "shot_bytes": p.stat().st_size,
            "total_bytes": sum(f.stat().st_size for f in p.parent.rglob("*") if f.is_file()),
            "frame_file_bytes_mean": float(np.mean([f.stat().st_size for f in files["clips"].iterdir()])),
        }
    else:
        sizes = {"shot_bytes": p.stat().st_size, "total_bytes": p.stat().st_size}
    t1 = time.perf_counter()
    problems = validate_cache(p, velocity_rtol=None)
    validate_s = time.perf_counter() - t1
    last = read_frames(p)[-1]
    x, _, _ = _frame(n, frames - 1, fps)
    return {
        "layout": layout,
        "stitch": stitch if layout == "clips" else None,
        "frames": frames,
        "particles": n,
        "peak_rss_mib": peak,
        "rss_trace_mib": trace,
        "write_s": write_s,
        "ms_per_frame_first_100": 1e3 * float(np.mean(frame_times[:100])),
        "ms_per_frame_last_100": 1e3 * float(np.mean(frame_times[-100:])),
        "validate_s": validate_s,
        "problems": problems[:5],
        "last_frame_exact": bool(np.array_equal(last["positions"], x)),
        **sizes,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--tag", default="cpu")
    ap.add_argument("--stitch", choices=("auto", "list"), default="auto", help="clip stitching (list: O(frames))")
    ap.add_argument("--child", nargs=2, metavar=("LAYOUT", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1], args.frames, args.particles, args.every, args.stitch)))
        return {}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for layout in ("single", "clips"):
            path = Path(tmp) / layout / "cache.usdc"
            cmd = [sys.executable, "-m", "benchmarks.bench_usd_clips", "--frames", str(args.frames)]
            cmd += ["--particles", str(args.particles), "--every", str(args.every), "--stitch", args.stitch]
            cmd += ["--child", layout, str(path)]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=Path(__file__).parents[1])
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    for r in rows:
        r["total_mib"] = r["total_bytes"] / 2**20
        r["shot_kib"] = r["shot_bytes"] / 2**10
        r["rss_growth_mib"] = r["rss_trace_mib"][-1][1] - r["rss_trace_mib"][1][1]
    cols = [
        "layout",
        "stitch",
        "frames",
        "particles",
        "peak_rss_mib",
        "rss_growth_mib",
        "write_s",
        "ms_per_frame_first_100",
    ]
    cols += ["ms_per_frame_last_100", "shot_kib", "total_mib", "validate_s", "last_frame_exact"]
    print(markdown_table(rows, cols))
    data = {"machine": platform.processor() or platform.machine(), "cpu": _cpu_name(), "rows": rows}
    stem = RESULTS / f"usd_clips_{args.tag}"
    write_json(stem.with_suffix(".json"), data)
    _plot(rows, stem.with_suffix(".png"))
    return data


def _cpu_name() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _plot(rows, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from dropsph_warp.io.atomic import atomic_open

    fig = Figure(figsize=(6.0, 3.6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for r in rows:
        f, m = np.array(r["rss_trace_mib"]).T
        ax.plot(f, m, marker=".", label=f"{r['layout']} (peak {r['peak_rss_mib']:.0f} MiB)")
    ax.set_xlabel("frames written")
    ax.set_ylabel("resident memory [MiB]")
    ax.set_title(f"USD cache writer memory, {rows[0]['particles']} particles/frame", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_open(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png")


if __name__ == "__main__":
    main()
