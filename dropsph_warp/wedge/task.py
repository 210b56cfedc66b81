"""What a wedge worker does with one variant: a normal run through the runner, then a done marker.

:func:`run_variant` never raises for a failing variant: any exception becomes ``status = "failed"`` with
its one-line message, so one bad variant cannot stop the others.  Its result (a JSON-ready dict) names
the worker, the process, the Warp device and, on CUDA, the GPU's name and PCI bus id, and holds the
start and end times (epoch seconds), so that a multi-GPU run shows which GPU ran what, and when.

The done marker ``<variant folder>/done.json`` is written atomically, last, and holds the hash of the
variant's resolved scene: :func:`is_done` trusts it only while the hash matches and the cache and
metrics files it names still exist.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..io.atomic import atomic_open

__all__ = ["DONE_VERSION", "current_worker_device", "is_done", "read_done", "run_variant", "set_worker_device"]

DONE_VERSION = 1

# Set once per process by the local pool's initializer (a Dask worker is looked up by address instead).
_WORKER: dict[str, str | None] = {"device": None, "label": None}


def set_worker_device(device: str | None, label: str | None = None) -> None:
    """Pin this worker process to ``device`` (``"cuda:k"`` or ``"cpu"``); used as a pool initializer."""
    _WORKER["device"] = device
    _WORKER["label"] = label


def current_worker_device(device_map: Mapping[str, str] | None = None) -> tuple[str | None, str]:
    """(device, worker label) of the calling worker: the local pool's pin, else its Dask address in ``device_map``."""
    if _WORKER["device"] is not None or _WORKER["label"] is not None:
        return _WORKER["device"], _WORKER["label"] or f"pid {os.getpid()}"
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None, f"pid {os.getpid()}"
    return (device_map or {}).get(worker.address), worker.address


def read_done(folder: str | Path) -> dict | None:
    """The done marker of a variant folder, or None if there is none (or it is unreadable)."""
    try:
        return json.loads((Path(folder) / "done.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_done(folder: str | Path, scene_hash: str) -> dict | None:
    """The done marker if the variant finished with this very scene and its outputs are still there."""
    done = read_done(folder)
    if not done or done.get("version") != DONE_VERSION or done.get("scene_hash") != scene_hash:
        return None
    result = done.get("result") or {}
    for key in ("usd_path", "metrics_path"):
        if not result.get(key) or not Path(result[key]).is_file():
            return None
    return done


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or "(no message)"
    return f"{type(exc).__name__}: {text}"


def _device_facts(device: str) -> dict[str, Any]:
    import warp as wp

    dev = wp.get_device(device)
    facts: dict[str, Any] = {"device": dev.alias, "device_name": str(dev.name)}
    if dev.is_cuda:
        facts["pci_bus_id"] = str(getattr(dev, "pci_bus_id", "") or "")
        facts["cuda_visible_devices"] = os.environ.get("CUDA_VISIBLE_DEVICES")
    return facts


def run_variant(task: Mapping[str, Any], device_map: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Run one variant; ``task`` holds ``name``, ``spec`` (a SceneSpec), ``scene_hash``, ``values``, ``folder``
    and optionally ``device`` (used when the worker has no device of its own).  Returns the result dict."""
    device, worker = current_worker_device(device_map)
    device = device or task.get("device")
    folder = Path(task["folder"])
    result: dict[str, Any] = {
        "name": task["name"],
        "values": dict(task["values"]),
        "status": "failed",
        "error": None,
        "worker": worker,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "device": device,
        "folder": str(folder),
    }
    t0 = time.perf_counter()
    result["started"] = time.time()  # epoch seconds: lines the variants of one wedge up on a timeline
    try:
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = 30
        from ..io.usd_checks import validate_cache
        from ..runner import run_scene

        done = folder / "done.json"
        if done.exists():
            done.unlink()  # a stale marker (another scene) must not survive a failed re-run
        folder.mkdir(parents=True, exist_ok=True)
        # the default device too, so that nothing of this variant lands on another worker's GPU (cuda:0)
        with wp.ScopedDevice(device) if device else contextlib.nullcontext():
            run = run_scene(task["spec"], device=device, progress=False)
        result.update(_device_facts(run.device))
        result.update(
            status="ok",
            usd_path=str(run.usd_path),
            metrics_path=str(run.metrics_path),
            frames=run.frames,
            steps=run.steps,
            simulated_time=run.simulated_time,
            run_wall_time=run.wall_time,
            ppe_iterations_mean=run.ppe_iterations_mean,
            removed_particles=run.removed_particles,
            # frames 1 ms apart do not resolve an impact: the velocity-vs-motion check would be noise here
            usd_problems=validate_cache(run.usd_path, velocity_rtol=None),
        )
    except Exception as exc:  # noqa: BLE001 - a failing variant is reported, never raised
        result["error"] = _one_line(exc)
    result["wall_time"] = time.perf_counter() - t0
    result["finished"] = time.time()
    if result["status"] == "ok":
        marker = {"version": DONE_VERSION, "scene_hash": task["scene_hash"], "result": result}
        with atomic_open(folder / "done.json") as fh:
            json.dump(marker, fh, indent=1)
    return result
