"""Which device each wedge worker uses: one GPU per worker where GPUs exist, the CPU otherwise.

Every worker reports the CUDA devices it can see (:func:`visible_cuda_devices`: Warp's alias such as
``"cuda:1"`` plus a physical identity, the PCI bus id or UUID).  :func:`assign_devices` then gives each
worker one physical GPU of its host, least-loaded first, so that

- workers that all see every GPU of a host (a plain ``LocalCluster``, ``CUDA_VISIBLE_DEVICES`` unset)
  get ``cuda:0``, ``cuda:1``, ... in turn;
- workers that each see a rotated ``CUDA_VISIBLE_DEVICES`` (dask-cuda's convention: worker k sees
  ``k, k+1, ..., k-1``) get their own first device, whatever Warp calls it;
- more workers than GPUs share them round-robin (the plan says so: :func:`describe_assignment`);
- a worker that sees no GPU runs on ``"cpu"``.

Everything here except :func:`visible_cuda_devices` is pure Python, so the assignment is tested with
simulated device lists on machines without a GPU.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = ["GpuInfo", "WorkerInfo", "assign_devices", "describe_assignment", "local_workers", "visible_cuda_devices"]


@dataclass(frozen=True)
class GpuInfo:
    """One CUDA device as a worker sees it: Warp's ``alias`` (``"cuda:k"``) and a host-wide ``physical`` id."""

    alias: str
    physical: str
    name: str = ""


@dataclass(frozen=True)
class WorkerInfo:
    """A worker (``key``: its address or local index), the ``host`` it runs on and the GPUs it sees."""

    key: str
    host: str
    gpus: tuple[GpuInfo, ...] = ()


def visible_cuda_devices() -> list[GpuInfo]:
    """The CUDA devices this process can use (honours ``CUDA_VISIBLE_DEVICES``); [] without CUDA.

    Initialises Warp quietly.  The physical id is the PCI bus id (unique per host), else the UUID, else
    the alias.
    """
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = 30
    wp.init()
    if not wp.is_cuda_available():
        return []
    out = []
    for dev in wp.get_cuda_devices():
        physical = str(getattr(dev, "pci_bus_id", "") or getattr(dev, "uuid", "") or dev.alias)
        out.append(GpuInfo(alias=dev.alias, physical=physical, name=str(dev.name)))
    return out


def assign_devices(workers: Sequence[WorkerInfo]) -> dict[str, str]:
    """Map each worker's key to the device it should run on (``"cuda:k"`` in its own numbering, or ``"cpu"``).

    Workers are taken in order of (host, key).  Each gets, among the GPUs it sees, the one of its host
    with the fewest workers so far; ties go to the first in the worker's own list (its
    ``CUDA_VISIBLE_DEVICES`` order), so every GPU of a host is used before any is shared.
    """
    load: dict[tuple[str, str], int] = {}
    out: dict[str, str] = {}
    for w in sorted(workers, key=lambda w: (w.host, w.key)):
        if not w.gpus:
            out[w.key] = "cpu"
            continue
        best = min(w.gpus, key=lambda g: load.get((w.host, g.physical), 0))  # min keeps the first of ties
        load[(w.host, best.physical)] = load.get((w.host, best.physical), 0) + 1
        out[w.key] = best.alias
    return out


def local_workers(gpus: Sequence[GpuInfo], n_workers: int | None, n_variants: int, cpu_count: int) -> list[str]:
    """Devices of the workers of a local pool: one worker per GPU, or ``n_workers`` shared round-robin.

    Without GPUs: ``n_workers`` (default ``cpu_count``) CPU workers; never more workers than variants
    (at least one).
    """
    if n_workers is not None and n_workers < 1:
        raise ValueError(f"n_workers must be >= 1, got {n_workers}")
    n = n_workers if n_workers is not None else (len(gpus) if gpus else max(cpu_count, 1))
    n = max(1, min(n, n_variants))
    infos = [WorkerInfo(key=f"{i:04d}", host="localhost", gpus=tuple(gpus)) for i in range(n)]
    mapping = assign_devices(infos)
    return [mapping[w.key] for w in infos]


def describe_assignment(workers: Sequence[WorkerInfo], mapping: Mapping[str, str]) -> list[str]:
    """Lines such as ``"tcp://10.0.0.2:4000 (node1) -> cuda:1 [0000:41:00.0]"``, plus a note per shared GPU."""
    lines = []
    users: dict[tuple[str, str], list[str]] = {}
    for w in sorted(workers, key=lambda w: (w.host, w.key)):
        dev = mapping.get(w.key, "cpu")
        gpu = next((g for g in w.gpus if g.alias == dev), None)
        phys = f" [{gpu.physical}]" if gpu is not None and gpu.physical != dev else ""
        lines.append(f"{w.key} ({w.host}) -> {dev}{phys}")
        if gpu is not None:
            users.setdefault((w.host, gpu.physical), []).append(w.key)
    for (host, phys), keys in sorted(users.items()):
        if len(keys) > 1:
            lines.append(f"note: {len(keys)} workers share GPU {phys} on {host} (more workers than GPUs)")
    return lines
