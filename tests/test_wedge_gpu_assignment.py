"""One GPU per wedge worker: the assignment on simulated device lists (no GPU needed), and on a real GPU."""

from __future__ import annotations

import pytest

from dropsph_warp.wedge.gpu_assignment import (
    GpuInfo,
    WorkerInfo,
    assign_devices,
    describe_assignment,
    local_workers,
    visible_cuda_devices,
)


def gpus(*physical: int, host: str = "h") -> tuple[GpuInfo, ...]:
    """The devices a worker sees, in its CUDA_VISIBLE_DEVICES order: alias cuda:k for the k-th one."""
    return tuple(GpuInfo(f"cuda:{k}", f"{host}-bus{p}", "sim") for k, p in enumerate(physical))


def test_one_worker_per_gpu_all_visible():
    workers = [WorkerInfo(f"w{i}", "h", gpus(0, 1, 2, 3)) for i in range(4)]
    assert assign_devices(workers) == {"w0": "cuda:0", "w1": "cuda:1", "w2": "cuda:2", "w3": "cuda:3"}


def test_rotated_visible_devices_use_each_workers_own_gpu():
    # dask-cuda style: worker k sees "k, k+1, ..., k-1", so its own GPU is its cuda:0
    rot = [tuple((k + j) % 4 for j in range(4)) for k in range(4)]
    workers = [WorkerInfo(f"w{k}", "h", gpus(*rot[k])) for k in range(4)]
    mapping = assign_devices(workers)
    assert mapping == {f"w{k}": "cuda:0" for k in range(4)}
    assert not [line for line in describe_assignment(workers, mapping) if line.startswith("note")]


def test_single_visible_device_per_worker():
    workers = [WorkerInfo(f"w{k}", "h", gpus(k)) for k in range(3)]  # CUDA_VISIBLE_DEVICES=k each
    assert assign_devices(workers) == {"w0": "cuda:0", "w1": "cuda:0", "w2": "cuda:0"}


def test_more_workers_than_gpus_share_round_robin_and_say_so():
    workers = [WorkerInfo(f"w{i}", "h", gpus(0, 1)) for i in range(5)]
    mapping = assign_devices(workers)
    assert [mapping[f"w{i}"] for i in range(5)] == ["cuda:0", "cuda:1", "cuda:0", "cuda:1", "cuda:0"]
    notes = [line for line in describe_assignment(workers, mapping) if line.startswith("note")]
    assert notes == [
        "note: 3 workers share GPU h-bus0 on h (more workers than GPUs)",
        "note: 2 workers share GPU h-bus1 on h (more workers than GPUs)",
    ]


def test_hosts_are_counted_separately_and_cpu_workers_stay_on_cpu():
    workers = [
        WorkerInfo("b1", "nodeB", gpus(0, 1, host="B")),
        WorkerInfo("a0", "nodeA", gpus(0, 1, host="A")),
        WorkerInfo("b0", "nodeB", gpus(0, 1, host="B")),
        WorkerInfo("a1", "nodeA", gpus(0, 1, host="A")),
        WorkerInfo("c0", "nodeC"),
    ]
    assert assign_devices(workers) == {"a0": "cuda:0", "a1": "cuda:1", "b0": "cuda:0", "b1": "cuda:1", "c0": "cpu"}


def test_local_pool_sizes():
    two = gpus(0, 1)
    assert local_workers(two, None, n_variants=8, cpu_count=16) == ["cuda:0", "cuda:1"]  # one per GPU
    assert local_workers(two, 4, n_variants=8, cpu_count=16) == ["cuda:0", "cuda:1", "cuda:0", "cuda:1"]
    assert local_workers(two, None, n_variants=1, cpu_count=16) == ["cuda:0"]  # never more than variants
    assert local_workers((), None, n_variants=8, cpu_count=2) == ["cpu", "cpu"]  # one per core without GPUs
    assert local_workers((), 3, n_variants=8, cpu_count=2) == ["cpu"] * 3
    with pytest.raises(ValueError):
        local_workers((), 0, n_variants=8, cpu_count=2)


def test_visible_devices_on_this_machine():
    import warp as wp

    found = visible_cuda_devices()
    expected = [d.alias for d in wp.get_cuda_devices()] if wp.is_cuda_available() else []
    assert [g.alias for g in found] == expected
    assert len({g.physical for g in found}) == len(found)  # physical ids are distinct


@pytest.mark.cuda
def test_one_real_gpu_runs_each_variant_on_its_device(cuda_device, tmp_path):
    """With a GPU: the local pool gets one worker per visible GPU and each variant logs that device."""
    from conftest import SCENES

    from dropsph_warp.wedge import plan_wedge, run_wedge

    found = visible_cuda_devices()
    assert local_workers(found, None, 8, 16) == [g.alias for g in found]
    variants = plan_wedge(
        SCENES / "wedge_impact_2d.toml", ["physics.viscosity=1e-3,2e-3"], tmp_path, ["output.frames=2"]
    )
    result = run_wedge(variants, tmp_path, "local")
    assert not result.failed, result.failed
    assert {r["device"] for r in result.results} <= {g.alias for g in found}
    assert all(r["device"].startswith("cuda:") and r["pci_bus_id"] for r in result.results)
