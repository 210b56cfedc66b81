"""Memory estimate of a scene, checked against the device's free memory before anything is allocated.

The estimate counts the buffers the model, the two states, the solver, the neighbour list, the active
terms, the PPE solver and the step guard allocate per fluid particle and per wall particle (a test
compares it with the bytes of the arrays a small simulation actually holds), plus the host copies made
while the particles are sampled. A scene whose estimate exceeds ``USABLE_FRACTION`` of the free memory is
refused with an :class:`~dropsph_warp.errors.InputError` (``dropsph run`` exit status 2) instead of
failing in an allocation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .sampling import _plane_frame

USABLE_FRACTION = 0.8
NEIGHBOR_HEADROOM = 1.25  # the neighbour list keeps 25% spare capacity (neighbors.py)
GiB = 1024.0**3


@dataclass(frozen=True)
class MemoryEstimate:
    """Estimated particle counts and bytes of a scene (device buffers, host copies while building)."""

    fluid_particles: float
    wall_particles: float
    device_bytes_per_fluid: float
    device_bytes_per_wall: float
    host_bytes: float
    fixed_bytes: float

    @property
    def device_bytes(self) -> float:
        return (
            self.fluid_particles * self.device_bytes_per_fluid
            + self.wall_particles * self.device_bytes_per_wall
            + self.fixed_bytes
        )


def neighbors_per_particle(spec) -> float:
    """Lattice neighbours within the support radius h, pi (h/dx)^2 in 2D, 4/3 pi (h/dx)^3 in 3D [-]."""
    q = spec.numerics.support_ratio
    return math.pi * q * q if spec.dimension == 2 else 4.0 / 3.0 * math.pi * q**3


def _fluid_device_bytes(spec, cpu: bool = True) -> float:
    vec3, f32, i32, mat33 = 12, 4, 4, 36
    state = vec3 + vec3 + f32 + f32 + i32  # x, v, density, pressure, free surface
    solver = f32 + vec3 + mat33 + vec3 + vec3 + f32 + f32 + vec3  # div r, colour grad, L, a, u*, b, diag, grad p
    neighbours = 2 * i32 + NEIGHBOR_HEADROOM * neighbors_per_particle(spec) * i32  # start, count, index
    ppe = 4 * f32 if spec.numerics.pressure_solver == "cg" else 3 * f32
    # a_ij per neighbour-list entry (Solver.cache_ppe_coefficients, on by default; the GPU's sliced rows also pad
    # each slice to its longest row: ~2-5 % more entries, inside the headroom)
    ppe += NEIGHBOR_HEADROOM * neighbors_per_particle(spec) * f32
    guard = vec3 if spec.numerics.step_retries > 0 else 0  # saved lagged gradient
    terms = 0
    phys = spec.physics
    if phys.surface_tension > 0.0:
        if phys.surface_tension_model == "laplace_pressure":
            terms += vec3 + 2 * f32 + (vec3 if spec.numerics.curvature_estimator == "wide_normal" else 0)
        else:
            terms += vec3
        if phys.wetting == "contact_force" and spec.solids:
            terms += i32 + vec3 + f32 + vec3
    grid = 2 * i32  # hash grid point ids and cells
    return 2 * state + solver + neighbours + ppe + guard + terms + grid


def _wall_device_bytes() -> float:
    # x in both states, normal, depth, solid index, hash grid entries
    return 2 * 12 + 12 + 4 + 4 + 2 * 4


def estimate_wall_particles(spec) -> float:
    """Wall particles the solids will get (an upper bound for planes: the clipping margin is included; mesh
    solids: their surface area / dx^2 per layer)."""
    dx = spec.numerics.particle_spacing
    h = spec.support_radius
    d = spec.dimension
    layers = math.ceil(h / dx)
    lo = [spec.domain.lower[a] - h for a in range(d)]
    hi = [spec.domain.upper[a] + h for a in range(d)]
    total = 0.0
    for s in spec.solids:
        if s.shape == "plane":
            # the tangential lattice spans the padded domain's projection on each tangent (sampling.py)
            nrm = np.asarray(s.normal, dtype=np.float64)
            tangents = [t for t in _plane_frame(nrm / np.linalg.norm(nrm), d) if t is not None]
            per_layer = 1.0
            for t in tangents:
                per_layer *= sum(abs(t[a]) * (hi[a] - lo[a]) for a in range(d)) / dx + 2.0
            total += per_layer * layers
        elif s.shape == "mesh":
            from .mesh_solids import estimate_mesh_wall_particles

            total += estimate_mesh_wall_particles(s, dx, layers)
        else:
            counts = [max(round((s.upper[a] - s.lower[a]) / dx), 1) for a in range(d)]
            inner = [max(c - 2 * layers, 0) for c in counts]
            total += math.prod(counts) - math.prod(inner)
    return total


@dataclass(frozen=True)
class HeldArray:
    """One Warp array a simulation holds: where it hangs (attribute path), its bytes, dtype name and shape."""

    path: str
    nbytes: int
    dtype: str
    shape: tuple


def held_arrays(sim) -> list[HeldArray]:
    """Every ``wp.array`` reachable from ``sim`` through dropsph_warp objects, lists and dicts, each counted once
    (by address), largest first: the simulation's own device buffers. ``wp.HashGrid``'s internal buffers are not
    arrays and are not in the list (about 16 B per particle plus 8 B per grid cell)."""
    from collections import deque

    import warp as wp

    found: dict[int, HeldArray] = {}
    visited: set[int] = set()
    stack = deque([(sim, "sim")])  # breadth first: each array is named by its shortest path
    while stack:
        obj, path = stack.popleft()
        if isinstance(obj, wp.array):
            if obj.ptr and obj.ptr not in found:
                size = obj.size * wp.types.type_size_in_bytes(obj.dtype)
                name = getattr(obj.dtype, "__name__", str(obj.dtype))
                found[obj.ptr] = HeldArray(path, size, name, tuple(obj.shape))
            continue
        if id(obj) in visited:
            continue
        visited.add(id(obj))
        if isinstance(obj, dict):
            stack.extend((v, f"{path}[{k!r}]") for k, v in obj.items())
        elif isinstance(obj, (list, tuple)):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(obj))
        elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("dropsph_warp"):
            stack.extend((v, f"{path}.{k}") for k, v in vars(obj).items())
    return sorted(found.values(), key=lambda a: (-a.nbytes, a.path))


def estimate_memory(spec, device=None) -> MemoryEstimate:
    """The bytes a run of ``spec`` needs on ``device`` (a Warp device; None: the CPU) (see the module
    docstring)."""
    from .scene_parser import estimate_fluid_particles

    n = estimate_fluid_particles(spec)
    m = estimate_wall_particles(spec)
    # host: float64 fluid x, v and int64 ids, float64 wall positions, normals, depths and the float32 staging
    host = n * (24 + 24 + 8 + 24 + 12) + m * (24 + 24 + 8 + 4 + 24 + 12)
    grid_cells = (128**3 if spec.dimension == 3 else 512 * 512) * 2 * 4
    cpu = device is None or not device.is_cuda
    return MemoryEstimate(n, m, _fluid_device_bytes(spec, cpu), _wall_device_bytes(), host, grid_cells)


def available_memory(device) -> tuple[float, str]:
    """(free bytes, where the number comes from) for a Warp device: the CUDA free memory, or the host's
    MemAvailable (/proc/meminfo; Warp's own CPU query needs psutil)."""
    if device.is_cuda:
        return float(device.free_memory), f"free memory of {device.alias}"
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0, "MemAvailable in /proc/meminfo"
    except OSError:
        pass
    return math.inf, "unknown (no /proc/meminfo)"


def _size(b: float) -> str:
    return f"{b / GiB:.3g} GiB" if b >= 0.1 * GiB else f"{b / 1024.0**2:.3g} MiB"


def check_memory(spec, device) -> MemoryEstimate:
    """Raise an InputError when ``spec`` needs more than USABLE_FRACTION of ``device``'s free memory."""
    est = estimate_memory(spec, device)
    free, source = available_memory(device)
    need = est.device_bytes + (est.host_bytes if device.is_cpu else 0.0)
    if device.is_cuda:
        host_free, host_source = available_memory_host()
        if est.host_bytes > USABLE_FRACTION * host_free:
            _refuse(spec, est, est.host_bytes, host_free, host_source, "host")
    if need > USABLE_FRACTION * free:
        _refuse(spec, est, need, free, source, str(device.alias))
    return est


def available_memory_host() -> tuple[float, str]:
    class _Cpu:
        is_cuda = False

    return available_memory(_Cpu())


def _refuse(spec, est: MemoryEstimate, need: float, free: float, source: str, where: str) -> None:
    name = spec.source if spec.source is not None else spec.name
    walls = est.wall_particles * est.device_bytes_per_wall > est.fluid_particles * est.device_bytes_per_fluid
    hint = (
        "a smaller [domain] (plane solids span all of it) or a larger particle_spacing"
        if walls
        else "a larger particle_spacing or smaller fluid bodies"
    )
    raise InputError(
        f"{name}: numerics.particle_spacing = {spec.numerics.particle_spacing:g}: the scene has about "
        f"{est.fluid_particles:.3g} fluid and {est.wall_particles:.3g} wall particles, an estimated "
        f"{_size(need)} on {where} (about {est.device_bytes_per_fluid:.0f} bytes per fluid particle, "
        f"{est.device_bytes_per_wall:.0f} per wall particle), but only {_size(free)} is free ({source}; at most "
        f"{USABLE_FRACTION:.0%} is used); use {hint}"
    )
