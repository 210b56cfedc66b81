"""Where a step's time goes: each kernel's calls and milliseconds per step, grouped by the step plan's stages.

``dropsph plan SCENE.toml --profile N`` prints it under the plan; :func:`profile_steps` is the Python form.
The steps profiled are host-driven (``Simulation.step``); a frame graph (``numerics.frame_graph``) replays the
same kernels without the host's launch and read-back costs, so its steps are faster by about the
``host and launches`` line. Timing:

- CPU device: Warp runs a CPU kernel in the calling thread, so each ``wp.launch`` / ``wp.launch_tiled`` is
  timed around the call; what is not a kernel (Warp's native scans, host reads, Python) is the remainder.
- CUDA: the device's activity timer (``wp.timing_begin``), kernels and copies by their own start and end;
  the remainder is launch latency and host synchronisation.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import warp as wp

from .plan import step_plan

HOST = "host and launches"  # the stage of the wall time no kernel accounts for
_SUFFIXES = ("plain", "cached", "cells", "rows", "sliced")  # kernel-form variants of one planned kernel


@dataclass(frozen=True)
class KernelTime:
    """One kernel's share of a step: its plan stage, launches and milliseconds per step."""

    name: str
    stage: str
    calls_per_step: float
    ms_per_step: float


@dataclass
class StepProfile:
    """Per-kernel time of ``steps`` host-driven steps of a scene on ``device`` (``card``: the GPU or CPU model)."""

    scene: str
    device: str
    card: str
    fluid_particles: int
    steps: int
    wall_ms_per_step: float
    kernels: list[KernelTime] = field(default_factory=list)
    graph_ms_per_step: float | None = None  # the same scene advanced as one device graph per advance, if it asks
    graph_steps: int = 0

    @property
    def kernel_ms_per_step(self) -> float:
        return sum(k.ms_per_step for k in self.kernels)

    def stages(self) -> dict[str, float]:
        """Milliseconds per step of each stage (plan order as first timed), with the untimed remainder last."""
        out: dict[str, float] = {}
        for k in self.kernels:
            out[k.stage] = out.get(k.stage, 0.0) + k.ms_per_step
        out[HOST] = max(self.wall_ms_per_step - self.kernel_ms_per_step, 0.0)
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stages_ms_per_step"] = self.stages()
        return d

    def table(self) -> str:
        """The profile as text: stages, then kernels, each in ms per step and % of the wall time."""
        wall = max(self.wall_ms_per_step, 1e-12)
        lines = [
            f"profile of '{self.scene}' on {self.device} ({self.card}): {self.fluid_particles} fluid particles, "
            f"{self.steps} host-driven steps, {self.wall_ms_per_step:.3f} ms a step",
            f"  {'stage':34s} {'ms/step':>9s} {'%':>6s}",
        ]
        lines += [f"  {s:34s} {ms:9.3f} {100 * ms / wall:6.1f}" for s, ms in self.stages().items()]
        if self.graph_ms_per_step is not None:
            lines.append(
                f"  {'as a frame graph (production)':34s} {self.graph_ms_per_step:9.3f} "
                f"{100 * self.graph_ms_per_step / wall:6.1f}   ({self.graph_steps} steps through Simulation.advance)"
            )
        lines.append(f"  {'kernel':34s} {'ms/step':>9s} {'%':>6s} {'calls':>6s}  stage")
        for k in sorted(self.kernels, key=lambda k: -k.ms_per_step):
            lines.append(
                f"  {k.name:34s} {k.ms_per_step:9.3f} {100 * k.ms_per_step / wall:6.1f} "
                f"{k.calls_per_step:6.3g}  {k.stage}"
            )
        return "\n".join(lines)


def stage_of(kernel: str, stages: dict[str, str]) -> str:
    """The plan stage that launches ``kernel`` (``stages``: planned kernel -> stage), matching a kernel-form
    variant (``compute_geometry_plain``, ``solve_jacobi_sweep_cached``) to its planned name."""
    name = kernel
    while name:
        if name in stages:
            return stages[name]
        base, _, tail = name.rpartition("_")
        if not base or tail not in _SUFFIXES:
            break
        name = base
    return "other"


def cuda_kernel_name(name: str) -> str:
    """A CUDA activity record's kernel name without Warp's decoration (``_cuda_kernel_forward``, module hash)."""
    for cut in ("_cuda_kernel_forward", "_cuda_kernel"):
        name = name.split(cut)[0]
    for prefix in ("forward kernel ", "builtin kernel "):
        name = name.removeprefix(prefix)
    parts = name.rsplit("_", 1)
    if len(parts) == 2 and len(parts[1]) >= 7 and all(c in "0123456789abcdef" for c in parts[1]):
        name = parts[0]  # the module hash
    return name


@contextmanager
def _timed_cpu_launches(calls: dict[str, int], seconds: dict[str, float]):
    """Time every wp.launch / wp.launch_tiled in the block (CPU kernels run inside the call)."""
    originals = {"launch": wp.launch, "launch_tiled": wp.launch_tiled}
    depth = [0]  # launch_tiled may launch through launch: time the outer call only

    def wrap(fn):
        def timed(kernel, *args, **kwargs):
            if depth[0]:
                return fn(kernel, *args, **kwargs)
            depth[0] += 1
            t0 = time.perf_counter()
            try:
                return fn(kernel, *args, **kwargs)
            finally:
                depth[0] -= 1
                key = getattr(kernel, "key", str(kernel))
                seconds[key] = seconds.get(key, 0.0) + time.perf_counter() - t0
                calls[key] = calls.get(key, 0) + 1

        return timed

    wp.launch, wp.launch_tiled = wrap(originals["launch"]), wrap(originals["launch_tiled"])
    try:
        yield
    finally:
        wp.launch, wp.launch_tiled = originals["launch"], originals["launch_tiled"]


def profile_steps(sim, steps: int = 10, warmup: int = 1, graph: bool = True) -> StepProfile:
    """Time ``steps`` host-driven steps of ``sim`` per kernel, after ``warmup`` steps (compilation, buffers).

    With ``graph`` and a simulation that advances as a frame graph (``numerics.frame_graph``), then also time
    ``Simulation.advance`` over the simulated time the profiled steps took, once to capture and once timed: the
    production step time (``graph_ms_per_step``). Raises ValueError for steps < 1 or warmup < 0."""
    if steps < 1 or warmup < 0:
        raise ValueError(f"profile: steps must be >= 1 and warmup >= 0 (got steps={steps}, warmup={warmup})")
    device = wp.get_device(sim.device)
    for _ in range(warmup):
        sim.step()
    wp.synchronize_device(device)
    t_profiled = sim.time
    calls: dict[str, int] = {}
    seconds: dict[str, float] = {}
    if device.is_cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        wp.synchronize_device(device)
        wall = time.perf_counter() - t0
        for r in wp.timing_end():
            key = cuda_kernel_name(r.name)
            seconds[key] = seconds.get(key, 0.0) + r.elapsed * 1e-3  # elapsed is in ms
            calls[key] = calls.get(key, 0) + 1
    else:
        t0 = time.perf_counter()
        with _timed_cpu_launches(calls, seconds):
            for _ in range(steps):
                sim.step()
        wall = time.perf_counter() - t0
    graph_ms, graph_steps = None, 0
    if graph and sim.graph:
        span = sim.time - t_profiled  # the simulated time of the profiled steps
        sim.advance(span)  # the first advance captures the graph (and may start with a host step)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        graph_steps = sim.advance(span)
        wp.synchronize_device(device)
        graph_ms = 1e3 * (time.perf_counter() - t0) / max(graph_steps, 1)
    cpu = not device.is_cuda
    planned = {k: s.name for s in step_plan(sim.spec, sim.solver.neighbors.sliced, cpu) for k in s.kernels}
    kernels = [
        KernelTime(name, stage_of(name, planned), calls[name] / steps, 1e3 * seconds[name] / steps) for name in seconds
    ]
    return StepProfile(
        scene=sim.spec.name,
        device=str(device),
        card=device.name,
        fluid_particles=int(sim.fluid_count),
        steps=steps,
        wall_ms_per_step=1e3 * wall / steps,
        kernels=kernels,
        graph_ms_per_step=graph_ms,
        graph_steps=graph_steps,
    )
