"""Model (static data on a device) and State (what changes every step), built from a SceneSpec."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .kernels.params import SphParams
from .kernels.sph_kernels import cubic_dw_host, cubic_norm, cubic_w_host
from .sampling import BoundarySamples, lattice_offsets, sample_fluid_body, sample_solids
from .spec import SceneSpec


def lattice_kernel_sum(spacing: float, support: float, dimension: int) -> float:
    """sum_j W(|x_i - x_j|) [1/m^d] over a full regular lattice, the particle itself included."""
    r = np.linalg.norm(lattice_offsets(support, spacing, dimension), axis=1)
    return float(cubic_w_host(r, support, dimension).sum())


def lattice_ppe_diagonal(spacing: float, support: float, dimension: int, volume: float, eta2: float) -> float:
    """K = sum_j a_ij [1/m^2] over a full regular lattice, a_ij = -2 V r dW/dr / (r^2 + eta^2) (the PPE pair
    coefficient of :func:`dropsph_warp.kernels.pressure.ppe_coefficient`, with the particle volume V [m^d] and
    eta^2 [m^2] of the kernels' SphParams): the diagonal of a bulk PPE row."""
    r = np.linalg.norm(lattice_offsets(support, spacing, dimension), axis=1)
    r = r[r > 1.0e-12 * support]
    return float(np.sum(-2.0 * volume * r * cubic_dw_host(r, support, dimension) / (r * r + eta2)))


@dataclass
class State:
    """Time-varying particle data on the device.

    particle_x: positions [m], shape [particle_count] vec3 (fluid first, then the static boundary
    particles); particle_v: fluid velocities [m/s], shape [fluid_count]; particle_density [kg/m^3],
    particle_pressure [Pa], particle_free_surface (0/1): shape [fluid_count].
    """

    particle_x: wp.array
    particle_v: wp.array
    particle_density: wp.array
    particle_pressure: wp.array
    particle_free_surface: wp.array


@dataclass
class Model:
    """Static data of a scene on one device. Build with :func:`build_model`."""

    spec: SceneSpec
    device: str
    params: SphParams
    fluid_count: int
    boundary: BoundarySamples
    wall_normal: wp.array  # [boundary_count] vec3, unit normal pointing into the fluid
    wall_depth: wp.array  # [boundary_count] float, distance behind the solid surface [m]
    wall_solid: wp.array  # [boundary_count] int32, index into spec.solids
    initial_fluid_x: np.ndarray  # (fluid_count, 3) [m]
    initial_fluid_v: np.ndarray  # (fluid_count, 3) [m/s]
    particle_ids: np.ndarray = field(default=None)  # (fluid_count,) int64, stable ids

    @property
    def boundary_count(self) -> int:
        return len(self.boundary.positions)

    @property
    def particle_count(self) -> int:
        return self.fluid_count + self.boundary_count

    @property
    def dimension(self) -> int:
        return self.spec.dimension

    def state(self) -> State:
        """A new State holding the initial conditions."""
        x = np.concatenate([self.initial_fluid_x, self.boundary.positions]).astype(np.float32)
        n = self.fluid_count
        return State(
            particle_x=wp.array(x, dtype=wp.vec3, device=self.device),
            particle_v=wp.array(self.initial_fluid_v.astype(np.float32), dtype=wp.vec3, device=self.device),
            particle_density=wp.full(n, self.params.rest_density, dtype=float, device=self.device),
            particle_pressure=wp.zeros(n, dtype=float, device=self.device),
            particle_free_surface=wp.zeros(n, dtype=wp.int32, device=self.device),
        )


def make_params(spec: SceneSpec, fluid_count: int) -> SphParams:
    """Pack the scene constants for the kernels (see :class:`dropsph_warp.kernels.params.SphParams`)."""
    dx = spec.numerics.particle_spacing
    h = spec.support_radius
    p = SphParams()
    p.fluid_count = fluid_count
    p.dimension = spec.dimension
    p.spacing = dx
    p.support = h
    p.kernel_norm = cubic_norm(h, spec.dimension)
    p.volume = 1.0 / lattice_kernel_sum(dx, h, spec.dimension)
    p.mass = spec.physics.density * p.volume
    p.rest_density = spec.physics.density
    p.viscosity = spec.physics.viscosity
    p.eta2 = (0.01 * h) ** 2
    p.gravity = wp.vec3(*spec.physics.gravity)
    p.neighbor_stride = 1  # the solver sets its list's layout before every step
    ghost = spec.numerics.free_surface_condition == "ghost_fill" and spec.numerics.scheme == "isph"
    p.ghost_fill = int(ghost)
    p.ghost_diag = lattice_ppe_diagonal(dx, h, spec.dimension, p.volume, p.eta2) if ghost else 0.0
    p.wall_velocity_cap = 1.5 if spec.numerics.wall_velocity == "morris" else 0.0
    return p


def build_model(spec: SceneSpec, device: str | None = None) -> Model:
    """Sample the scene's fluid bodies and solids and upload the static data to ``device``."""
    device = str(wp.get_device(device))
    dx = spec.numerics.particle_spacing
    xs, vs = [], []
    for body in spec.fluids:
        pts = sample_fluid_body(body, dx, spec.dimension)
        xs.append(pts)
        vs.append(np.tile(np.asarray(body.velocity, dtype=np.float64), (len(pts), 1)))
    fluid_x = np.concatenate(xs)
    fluid_v = np.concatenate(vs)
    boundary = sample_solids(spec.solids, spec.domain, dx, spec.support_radius, spec.dimension)
    n = len(fluid_x)
    return Model(
        spec=spec,
        device=device,
        params=make_params(spec, n),
        fluid_count=n,
        boundary=boundary,
        wall_normal=_vec3_array(boundary.normals, device),
        wall_depth=_float_array(boundary.depths, device),
        wall_solid=wp.array(
            np.append(boundary.solid_index, 0)[: max(len(boundary.solid_index), 1)], dtype=wp.int32, device=device
        ),
        initial_fluid_x=fluid_x,
        initial_fluid_v=fluid_v,
        particle_ids=np.arange(n, dtype=np.int64),
    )


def _vec3_array(values: np.ndarray, device: str) -> wp.array:
    if len(values) == 0:
        # Warp kernels need a valid array argument even when a scene has no solids.
        return wp.zeros(1, dtype=wp.vec3, device=device)
    return wp.array(values.astype(np.float32), dtype=wp.vec3, device=device)


def _float_array(values: np.ndarray, device: str) -> wp.array:
    if len(values) == 0:
        return wp.zeros(1, dtype=float, device=device)
    return wp.array(values.astype(np.float32), dtype=float, device=device)
