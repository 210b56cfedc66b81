"""Executors for wedges, all behind the ``concurrent.futures.Executor`` interface.

- :func:`local_executor`: a ``ProcessPoolExecutor`` with the *spawn* start method (each worker is a fresh
  interpreter, so Warp and CUDA initialise cleanly in it, never inherited half-set-up through fork); one
  worker per visible CUDA device, each pinned to its device by the pool initializer.
- :func:`dask_executor`: Dask distributed (``pip install dropsph-warp[dask]``), either a cluster already
  running (``scheduler="tcp://host:8786"``) or a ``distributed.LocalCluster`` started here with one
  single-threaded worker per visible GPU.  Each worker reports the GPUs it sees, and
  :func:`~dropsph_warp.wedge.gpu_assignment.assign_devices` gives each one its GPU; tasks look their
  worker's device up by worker address.  ``Client.get_executor()`` is the concurrent.futures face.

Both yield an :class:`ExecutorHandle` whose :meth:`~ExecutorHandle.submit` runs
:func:`~dropsph_warp.wedge.task.run_variant`.  Any other ``concurrent.futures.Executor`` (a thread pool
for tests, for example) can be wrapped with :func:`wrap_executor`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import socket
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError
from .gpu_assignment import (
    GpuInfo,
    WorkerInfo,
    assign_devices,
    describe_assignment,
    local_workers,
    visible_cuda_devices,
)
from .task import run_variant, set_worker_device

__all__ = ["ExecutorHandle", "dask_executor", "local_executor", "wrap_executor"]

DASK_HINT = "pip install 'dropsph-warp[dask]' (or: pip install 'dask[distributed]')"


@dataclass
class ExecutorHandle:
    """A running executor with the plan of which worker uses which device."""

    executor: cf.Executor
    kind: str
    workers: list[WorkerInfo] = field(default_factory=list)
    device_map: dict[str, str] | None = None  # Dask worker address -> device (None: the workers know theirs)
    address: str | None = None  # the Dask scheduler's address

    def submit(self, task: Mapping[str, Any]) -> cf.Future:
        return self.executor.submit(run_variant, dict(task), self.device_map)

    def assignment(self) -> list[str]:
        """Human-readable worker -> device lines (see :func:`describe_assignment`)."""
        if self.device_map is not None:
            return describe_assignment(self.workers, self.device_map)
        return describe_assignment(self.workers, {w.key: w.gpus[0].alias if w.gpus else "cpu" for w in self.workers})


def _gpus(device: str | None) -> list[GpuInfo]:
    """The GPUs to spread the wedge over: none with ``device="cpu"``, else every visible one."""
    if device == "cpu":
        return []
    gpus = visible_cuda_devices()
    if device is not None and device.startswith("cuda") and not gpus:
        raise InputError(f"--device {device}: no CUDA device is available here (use --device cpu)")
    return gpus


def _init_local(queue) -> None:  # runs in each new pool process
    device, label = queue.get(timeout=60)
    set_worker_device(device, label)


@contextlib.contextmanager
def local_executor(n_variants: int, workers: int | None = None, device: str | None = None) -> Iterator[ExecutorHandle]:
    """A spawn-context process pool: one worker per visible GPU (``workers`` overrides), else per CPU core."""
    gpus = _gpus(device)
    devices = local_workers(gpus, workers, n_variants, os.cpu_count() or 1)
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    for i, dev in enumerate(devices):
        queue.put((dev, f"local-{i}"))  # each new worker takes one (device, label) pair
    by_alias = {g.alias: g for g in gpus}
    infos = [
        WorkerInfo(f"local-{i}", socket.gethostname(), (by_alias[d],) if d in by_alias else ())
        for i, d in enumerate(devices)
    ]
    pool = cf.ProcessPoolExecutor(max_workers=len(devices), mp_context=ctx, initializer=_init_local, initargs=(queue,))
    try:
        yield ExecutorHandle(pool, "local", infos)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _worker_report(with_gpus: bool) -> dict[str, Any]:  # runs on each Dask worker
    gpus = visible_cuda_devices() if with_gpus else []
    return {"host": socket.gethostname(), "gpus": [(g.alias, g.physical, g.name) for g in gpus]}


@contextlib.contextmanager
def dask_executor(
    n_variants: int,
    scheduler: str | None = None,
    workers: int | None = None,
    device: str | None = None,
    processes: bool = True,
) -> Iterator[ExecutorHandle]:
    """Dask distributed: connect to ``scheduler``, or start a ``LocalCluster`` (one worker per GPU here).

    ``processes=False`` keeps the local workers as threads of this process (fast to start, for tests);
    the default gives each worker its own process.
    """
    try:
        import distributed
    except ImportError:
        raise InputError(f"--executor dask needs Dask distributed, which is not installed: {DASK_HINT}") from None
    import logging

    cluster = None
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            msg = " ".join(str(exc).split())
            raise InputError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there: {msg}") from None
        with_gpus = device != "cpu"
    else:
        gpus = _gpus(device)
        n = len(local_workers(gpus, workers, n_variants, os.cpu_count() or 1))
        cluster = distributed.LocalCluster(
            n_workers=n,
            threads_per_worker=1,  # one variant at a time per worker (and per GPU)
            processes=processes,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        )
        client = distributed.Client(cluster)
        with_gpus = bool(gpus)
    try:
        reports = client.run(_worker_report, with_gpus)
        if not reports:
            raise InputError(f"--scheduler {scheduler}: the Dask cluster has no workers")
        infos = [
            WorkerInfo(addr, r["host"], tuple(GpuInfo(*g) for g in r["gpus"])) for addr, r in sorted(reports.items())
        ]
        device_map = assign_devices(infos)
        if device == "cuda" and all(d == "cpu" for d in device_map.values()):
            raise InputError("--device cuda: no worker of the Dask cluster sees a CUDA device (use --device cpu)")
        executor = client.get_executor(pure=False)
        yield ExecutorHandle(executor, "dask", infos, device_map, address=client.scheduler.address)
        executor.shutdown(wait=True)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


@contextlib.contextmanager
def wrap_executor(executor: cf.Executor, kind: str = "custom") -> Iterator[ExecutorHandle]:
    """Use any ``concurrent.futures.Executor`` (the caller owns and shuts it down)."""
    yield ExecutorHandle(executor, kind, [WorkerInfo(kind, socket.gethostname())])
