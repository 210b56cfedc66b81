"""Run a planned wedge: skip the finished variants, run the others on an executor, then write
``wedges.usda`` (validated), ``wedge_summary.json`` / ``.md`` and ``wedge_summary.png`` in the output folder.
"""

from __future__ import annotations

import concurrent.futures as cf
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .variants import Variant

__all__ = ["WedgeResult", "run_wedge"]


@dataclass
class WedgeResult:
    """What a wedge run produced; ``results`` follow the variants' order (one dict per variant)."""

    out_dir: Path
    variants: list[Variant]
    results: list[dict[str, Any]]
    executor: str
    assignment: list[str] = field(default_factory=list)
    stage_path: Path | None = None
    stage_problems: list[str] = field(default_factory=list)
    summary_json: Path | None = None
    summary_md: Path | None = None
    plot: Path | None = None
    wall_time: float = 0.0

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.results if r["status"] != "ok"]

    @property
    def ran(self) -> list[dict[str, Any]]:
        return [r for r in self.results if not r.get("skipped")]


def _failed(variant: Variant, message: str) -> dict[str, Any]:
    return {
        "name": variant.name,
        "values": dict(variant.values),
        "status": "failed",
        "error": message,
        "worker": None,
        "device": None,
        "folder": str(variant.folder),
        "wall_time": None,
    }


def _open(executor, n: int, scheduler, workers, device, processes):
    from .executors import dask_executor, local_executor, wrap_executor

    if isinstance(executor, cf.Executor):
        return wrap_executor(executor)
    if executor == "local":
        return local_executor(n, workers=workers, device=device)
    if executor == "dask":
        return dask_executor(n, scheduler=scheduler, workers=workers, device=device, processes=processes)
    raise ValueError(f"unknown executor {executor!r}: use 'local', 'dask' or a concurrent.futures.Executor")


def run_wedge(
    variants: Sequence[Variant],
    out_dir: str | Path,
    executor: str | cf.Executor = "local",
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    device: str | None = None,
    processes: bool = True,
    log: Callable[[str], None] | None = None,
    title: str | None = None,
) -> WedgeResult:
    """Run every variant not already done (see :func:`~dropsph_warp.wedge.task.is_done`) and write the outputs.

    ``executor``: ``"local"`` (spawn process pool), ``"dask"`` (``scheduler`` address, or a LocalCluster
    started here; ``processes=False`` makes its workers threads) or any ``concurrent.futures.Executor``
    (its tasks run on ``device``).  ``workers``: worker count (default: one per visible GPU, else per CPU
    core, at most one per variant).  ``device="cpu"`` keeps every variant on the CPU.
    """
    from .stage import WedgeEntry, validate_wedge_stage, write_wedge_stage
    from .summary import summarise_variant, write_plot, write_summary
    from .task import is_done

    say = log or (lambda _msg: None)
    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    todo = []
    for v in variants:
        done = is_done(v.folder, v.scene_hash)
        if done is not None:
            results[v.name] = {**done["result"], "skipped": True}
        else:
            todo.append(v)
    if len(todo) < len(variants):
        say(f"{len(variants) - len(todo)} of {len(variants)} variants already done (same scene): skipped")
    kind = executor if isinstance(executor, str) else type(executor).__name__
    assignment: list[str] = []
    if todo:
        with _open(executor, len(todo), scheduler, workers, device, processes) as handle:
            kind = handle.kind + (f" at {handle.address}" if handle.address else "")
            assignment = handle.assignment()
            say(f"running {len(todo)} variants on {kind} with {len(handle.workers)} worker(s):")
            for line in assignment:
                say(f"  {line}")
            futures = {handle.submit(_task(v, device)): v for v in todo}
            for k, fut in enumerate(cf.as_completed(futures), 1):
                v = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died: report, keep going
                    res = _failed(v, f"{type(exc).__name__}: {' '.join(str(exc).split())}")
                results[v.name] = res
                where = f" on {res.get('device') or '?'} ({res.get('worker') or '?'})"
                wall = f", {res['wall_time']:.1f} s" if res.get("wall_time") is not None else ""
                say(
                    f"[{k}/{len(todo)}] {v.name}: {res['status']}{where}{wall}"
                    + (f": {res['error']}" if res.get("error") else "")
                )
    ordered = [results[v.name] for v in variants]
    result = WedgeResult(out, list(variants), ordered, kind, assignment)
    finished = [(v, r) for v, r in zip(variants, ordered, strict=True) if r["status"] == "ok"]
    if finished:
        entries = [WedgeEntry(v.name, Path(r["usd_path"]), v.values) for v, r in finished]
        result.stage_path = write_wedge_stage(out / "wedges.usda", entries)
        result.stage_problems = validate_wedge_stage(result.stage_path, {e.name: e.cache for e in entries})
    keys = list(variants[0].values) if variants else []
    rows = [summarise_variant(v.spec, r, v.parsed) for v, r in zip(variants, ordered, strict=True)]
    result.wall_time = time.perf_counter() - t0
    name = title or (variants[0].spec.name if variants else "wedge")
    extra = {
        "scene": variants[0].spec.name if variants else None,
        "source": str(variants[0].spec.source) if variants and variants[0].spec.source else None,
        "executor": kind,
        "host": socket.gethostname(),
        "assignment": assignment,
        "wall_time": result.wall_time,
        "stage": str(result.stage_path) if result.stage_path else None,
        "stage_problems": result.stage_problems,
    }
    result.summary_json, result.summary_md = write_summary(out, rows, keys, extra, title=f"wedge of {name}")
    result.plot = write_plot(out / "wedge_summary.png", rows, keys, title=f"wedge of {name}")
    return result


def _task(v: Variant, device: str | None) -> dict[str, Any]:
    return {
        "name": v.name,
        "spec": v.spec,
        "scene_hash": v.scene_hash,
        "values": dict(v.values),
        "folder": str(v.folder),
        "device": device,
    }
