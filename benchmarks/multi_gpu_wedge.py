"""A wedge spread over every GPU of a host (Dask LocalCluster, one worker per GPU) against the same wedge on one GPU.

    python -m benchmarks.multi_gpu_wedge [--device cuda|cpu] [--variants N] [--frames N] [--tag NAME]

With ``--device cuda`` (default when CUDA is available) the wedge is the default scene
(``droplet_on_plate.toml``, 3D) at ``--variants`` impact speeds from 0.5 to 2 m/s (default 2 x the GPU
count, at least 4).  It runs twice through ``run_wedge(..., "dask")``:

1. ``multi``: a LocalCluster with one single-threaded worker per visible GPU, each pinned to its GPU;
2. ``one-gpu``: the same variants (fresh folders) on a LocalCluster of ``--single-workers`` (default 1)
   worker(s) started with ``CUDA_VISIBLE_DEVICES`` = the first GPU only.

Before both, one frame of the scene is run in this process so the CUDA kernels are compiled into the
kernel cache (the workers then only load them).  While each wedge runs, ``nvidia-smi`` is sampled every
0.5 s (utilisation and memory per GPU).  Logged per variant: Dask worker, Warp device id, GPU PCI bus
id, start and end.  Printed: the per-variant log, a per-GPU table (variants, busy seconds, peak
utilisation) and the comparison (wall time end to end, including the cluster start; the span from the
first variant's start to the last one's end; speed-up and efficiency per GPU; the mean time of each
worker's first variant, which includes the worker's start, against that of the later ones).  Written:
``benchmarks/results/multi_gpu_wedge_<tag>.json`` and ``.png`` (a timeline of the variants per device
for both runs).  The caches go to ``--work`` (default: a temporary folder, removed unless ``--keep``).

On a 1-GPU machine both runs use the one GPU (degenerate: speed-up ~1).  ``--device cpu`` runs the tiny
2D scene (``wedge_impact_2d.toml``) on ``--cpu-workers`` (default 2) CPU workers against one: the
script's own test mode, runnable anywhere.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchmarks.common import RESULTS, device_name, markdown_table, source_commit, write_json

REPO = Path(__file__).resolve().parents[1]
SMI_QUERY = "index,pci.bus_id,utilization.gpu,memory.used"


class SmiSampler:
    """Samples ``nvidia-smi`` in a thread: {"t": epoch s, "gpus": [{index, pci_bus_id, util, mem_mib}, ...]}."""

    def __init__(self, period: float = 0.5) -> None:
        self.period = period
        self.samples: list[dict] = []
        self.available = shutil.which("nvidia-smi") is not None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _query(self) -> list[dict] | None:
        try:
            out = subprocess.run(
                ["nvidia-smi", f"--query-gpu={SMI_QUERY}", "--format=csv,noheader,nounits"],
                capture_output=True,
                text=True,
                timeout=10,
                check=True,
            ).stdout
        except (OSError, subprocess.SubprocessError):
            return None
        gpus = []
        for line in out.strip().splitlines():
            idx, bus, util, mem = (c.strip() for c in line.split(","))
            gpus.append({"index": int(idx), "pci_bus_id": bus, "util": float(util), "mem_mib": float(mem)})
        return gpus

    def _run(self) -> None:
        while not self._stop.is_set():
            gpus = self._query()
            if gpus is not None:
                self.samples.append({"t": time.time(), "gpus": gpus})
            self._stop.wait(self.period)

    def __enter__(self) -> SmiSampler:
        if self.available:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self.available:
            self._thread.join(timeout=15)


def _bus_key(bus: str | None) -> str:
    """nvidia-smi writes '00000000:41:00.0', Warp '0000:41:00.0', '41:00.0' or (measured on an H100 machine)
    '00000000:00:06' without the function: compare bus and device, the function dropped."""
    return ":".join((bus or "").lower().split(".")[0].split(":")[-2:])


def _plan(scene: Path, n: int, frames: int | None, dim: int, work: Path, label: str):
    from dropsph_warp.wedge import plan_wedge

    speeds = [0.5 + 1.5 * i / max(n - 1, 1) for i in range(n)]
    vec = ",".join(f"[0.0,{-u:.4f}" + (",0.0]" if dim == 3 else "]") for u in speeds)
    overrides = [f"output.frames={frames}"] if frames else []
    return plan_wedge(scene, [f"fluid.0.velocity={vec}"], work / label, overrides)


@contextlib.contextmanager
def _visible(only_first_gpu: bool):
    """Start the cluster's workers with CUDA_VISIBLE_DEVICES = the first GPU only (they inherit it)."""
    if not only_first_gpu:
        yield
        return
    old = os.environ.get("CUDA_VISIBLE_DEVICES")
    os.environ["CUDA_VISIBLE_DEVICES"] = (old or "0").split(",")[0]
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("CUDA_VISIBLE_DEVICES", None)
        else:
            os.environ["CUDA_VISIBLE_DEVICES"] = old


def _run(
    variants, work: Path, label: str, device: str, workers: int | None, sampler_on: bool, only_first_gpu: bool = False
) -> dict:
    from dropsph_warp.wedge import run_wedge

    out = work / label
    if out.exists():
        shutil.rmtree(out)  # a benchmark run never skips finished variants
    logs: list[str] = []
    t0 = time.time()
    with SmiSampler() if sampler_on else _Null() as smi, _visible(only_first_gpu):
        result = run_wedge(variants, out, "dask", workers=workers, device=device, log=logs.append)
    wall = time.time() - t0
    for line in logs:
        print(f"  [{label}] {line}")
    rows = []
    for r in result.results:
        rows.append(
            {
                k: r.get(k)
                for k in (
                    "name",
                    "status",
                    "error",
                    "worker",
                    "device",
                    "device_name",
                    "pci_bus_id",
                    "pid",
                    "started",
                    "finished",
                    "wall_time",
                    "steps",
                )
            }
        )
    ok = [r for r in rows if r["status"] == "ok"]
    span = max(r["finished"] for r in ok) - min(r["started"] for r in ok) if ok else float("nan")
    # a worker's first variant also pays its start (Python, Warp, kernel loading, CUDA context)
    first, later = [], []
    for w in {r["worker"] for r in ok}:
        mine = sorted((r for r in ok if r["worker"] == w), key=lambda r: r["started"])
        first.append(mine[0]["wall_time"])
        later += [r["wall_time"] for r in mine[1:]]
    return {
        "label": label,
        "workers": len(result.assignment) - sum(a.startswith("note") for a in result.assignment),
        "assignment": result.assignment,
        "variants": rows,
        "failed": [r["name"] for r in rows if r["status"] != "ok"],
        "wall_s": wall,
        "span_s": span,
        "variant_time_sum_s": sum(r["wall_time"] or 0.0 for r in ok),
        "first_variant_mean_s": sum(first) / len(first) if first else None,
        "later_variant_mean_s": sum(later) / len(later) if later else None,
        "smi": getattr(smi, "samples", []),
        "stage_problems": result.stage_problems,
    }


class _Null:
    samples: list = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None


def _per_device(run: dict) -> list[dict]:
    per: dict[str, dict] = {}
    for r in run["variants"]:
        if r["status"] != "ok":
            continue
        key = f"{r['device']} [{r['pci_bus_id']}]" if r.get("pci_bus_id") else f"{r['device']} ({r['worker']})"
        d = per.setdefault(key, {"device": key, "variants": 0, "busy_s": 0.0, "bus": r.get("pci_bus_id")})
        d["variants"] += 1
        d["busy_s"] += r["wall_time"]
    for d in per.values():
        utils = [
            g["util"]
            for s in run["smi"]
            for g in s["gpus"]
            if d["bus"] and _bus_key(g["pci_bus_id"]) == _bus_key(d["bus"])
        ]
        d["smi_peak_util_pct"] = max(utils) if utils else None
        d["smi_busy_samples"] = f"{sum(u > 0 for u in utils)}/{len(utils)}" if utils else None
        d.pop("bus")
    return sorted(per.values(), key=lambda d: d["device"])


def _plot(path: Path, runs: list[dict], title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from dropsph_warp.io.atomic import atomic_open

    fig = Figure(figsize=(10, 2.0 + 0.9 * sum(len(_per_device(r)) for r in runs)), layout="constrained")
    FigureCanvasAgg(fig)
    t0 = min((v["started"] for r in runs for v in r["variants"] if v.get("started")), default=0.0)
    axes = fig.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs, strict=True):
        rows = [d["device"] for d in _per_device(run)]
        start = min((v["started"] for v in run["variants"] if v.get("started")), default=t0)
        for v in run["variants"]:
            if v["status"] != "ok":
                continue
            key = f"{v['device']} [{v['pci_bus_id']}]" if v.get("pci_bus_id") else f"{v['device']} ({v['worker']})"
            y = rows.index(key)
            ax.barh(y, v["finished"] - v["started"], left=v["started"] - start, height=0.6, edgecolor="k")
            ax.text(v["started"] - start + 0.05, y, v["name"].split("_")[0], va="center", fontsize=7)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_xlabel("seconds since the run's first variant started")
        ax.set_title(
            f"{run['label']}: {run['workers']} worker(s), span {run['span_s']:.1f} s, end to end {run['wall_s']:.1f} s",
            fontsize=9,
        )
    fig.suptitle(title, fontsize=10)
    with atomic_open(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png", dpi=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", choices=("cuda", "cpu"), default=None, help="default: cuda when available")
    ap.add_argument("--variants", type=int, default=None, help="default: max(4, 2 x GPU count)")
    ap.add_argument("--frames", type=int, default=None, help="frames per variant (default: the scene's)")
    ap.add_argument("--scene", type=Path, default=None, help="default: droplet_on_plate (cuda), wedge_impact_2d (cpu)")
    ap.add_argument("--single-workers", type=int, default=1, help="workers sharing cuda:0 in the one-GPU run")
    ap.add_argument("--cpu-workers", type=int, default=2, help="workers of the CPU mode's 'multi' run")
    ap.add_argument("--work", type=Path, default=None, help="folder for the variants' caches (default: temporary)")
    ap.add_argument("--keep", action="store_true", help="keep --work")
    ap.add_argument("--tag", default=None, help="result file tag (default: cpu or <N>gpu)")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    wp.init()
    from dropsph_warp.wedge.gpu_assignment import visible_cuda_devices

    gpus = visible_cuda_devices()
    device = args.device or ("cuda" if gpus else "cpu")
    if device == "cuda" and not gpus:
        print("multi_gpu_wedge: --device cuda but no CUDA device is visible", file=sys.stderr)
        return 2
    n_gpu = len(gpus) if device == "cuda" else 0
    n_var = args.variants or max(4, 2 * max(n_gpu, 1))
    scene = args.scene or REPO / "scenes" / ("droplet_on_plate.toml" if device == "cuda" else "wedge_impact_2d.toml")
    from dropsph_warp.spec import SceneSpec

    dim = SceneSpec.from_toml(scene).dimension
    tag = args.tag or (f"{n_gpu}gpu" if device == "cuda" else "cpu")
    work = args.work or Path(tempfile.mkdtemp(prefix="dropsph_multi_gpu_wedge_"))
    print(
        f"multi_gpu_wedge: {n_var} variants of {scene.name} on {device}"
        + (f" ({n_gpu} GPU(s): {', '.join(f'{g.alias} {g.name} [{g.physical}]' for g in gpus)})" if n_gpu else "")
    )

    # compile once here so that every worker only loads the kernels from the cache
    from dropsph_warp.runner import run_scene

    first = _plan(scene, 1, 1, dim, work, "warmup")[0]
    t0 = time.perf_counter()
    run_scene(first.spec, device="cuda:0" if device == "cuda" else "cpu", progress=False)
    warmup = time.perf_counter() - t0
    print(f"warm-up (compile + 1 frame in this process): {warmup:.1f} s")

    multi_vars = _plan(scene, n_var, args.frames, dim, work, "multi")
    single_vars = _plan(scene, n_var, args.frames, dim, work, "one-gpu")
    multi_workers = None if device == "cuda" else args.cpu_workers  # None: one worker per visible GPU
    runs = [
        _run(multi_vars, work, "multi", device, multi_workers, device == "cuda"),
        _run(
            single_vars,
            work,
            "one-gpu" if device == "cuda" else "one-worker",
            device,
            args.single_workers,
            device == "cuda",
            only_first_gpu=device == "cuda",
        ),
    ]
    base = runs[1]
    summary = []
    for r in runs:
        summary.append(
            {
                "run": r["label"],
                "workers": r["workers"],
                "variants": len(r["variants"]),
                "failed": len(r["failed"]),
                "end_to_end_s": r["wall_s"],
                "span_s": r["span_s"],
                "sum_variant_s": r["variant_time_sum_s"],
                "speedup_span": base["span_s"] / r["span_s"],
                "speedup_end_to_end": base["wall_s"] / r["wall_s"],
                "first_variant_mean_s": r["first_variant_mean_s"],
                "later_variant_mean_s": r["later_variant_mean_s"],
            }
        )
    n_dev = max(n_gpu, 1) if device == "cuda" else args.cpu_workers
    summary[0]["efficiency_span"] = summary[0]["speedup_span"] / n_dev
    print("\nper variant:")
    for r in runs:
        print(
            markdown_table(
                [
                    {**v, "start_s": v["started"] - min(x["started"] for x in r["variants"]), "run": r["label"]}
                    for v in r["variants"]
                ],
                ["run", "name", "status", "worker", "device", "pci_bus_id", "start_s", "wall_time", "steps", "error"],
            )
        )
    print("\nper device:")
    for r in runs:
        print(f"{r['label']}:")
        print(markdown_table(_per_device(r), ["device", "variants", "busy_s", "smi_peak_util_pct", "smi_busy_samples"]))
    print("\ncomparison:")
    print(
        markdown_table(
            summary,
            [
                "run",
                "workers",
                "variants",
                "failed",
                "end_to_end_s",
                "span_s",
                "sum_variant_s",
                "speedup_span",
                "speedup_end_to_end",
                "efficiency_span",
                "first_variant_mean_s",
                "later_variant_mean_s",
            ],
        )
    )
    card = device_name("cuda:0" if device == "cuda" else "cpu")
    commit = source_commit()
    data = {
        "script": "benchmarks/multi_gpu_wedge.py",
        "commit": commit,
        "device": device,
        "card": card,
        "gpus": [{"alias": g.alias, "physical": g.physical, "name": g.name} for g in gpus] if n_gpu else [],
        "scene": scene.name,
        "variants": n_var,
        "warmup_s": warmup,
        "summary": summary,
        "per_device": {r["label"]: _per_device(r) for r in runs},
        "runs": runs,
    }
    jpath = write_json(RESULTS / f"multi_gpu_wedge_{tag}.json", data)
    ppath = RESULTS / f"multi_gpu_wedge_{tag}.png"
    _plot(ppath, runs, f"wedge of {n_var} x {scene.stem} on {card} ({commit})")
    print(f"\nwrote {jpath} and {ppath}")
    if not args.keep and args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    failed = sum(len(r["failed"]) for r in runs)
    return 1 if failed or any(r["stage_problems"] for r in runs) else 0


if __name__ == "__main__":
    sys.exit(main())
