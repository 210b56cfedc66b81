"""Surface tension of Akinci, Akinci & Teschner 2013 (ACM TOG 32(6)): cohesion + curvature.

  n_i = -h sum_j (m_j / rho_j) grad_i W_ij                       (outward, fluid neighbours only)
  a_i = -gamma sum_j K_ij [ m_j C~(r_ij) r_ij / |r_ij|  +  w (n_i - n_j) ],   K_ij = 2 rho0 / (rho_i + rho_j)

with C~ = C, Akinci's cohesion kernel, and w the weight of the curvature term (1 = Akinci 2013).
Pairwise cohesion has a bulk virial: an incompressible solver answers it with a uniform internal
pressure P_int inside the liquid (the van der Waals a n^2 term) on top of the Laplace pressure, so the
mechanical pressure of the liquid is p - P_vir (see dropsph_warp.surface_tension_scale).

with gamma = K sigma: K is computed at start-up (dropsph_warp.surface_tension_scale) so that sigma is
the physical surface tension [N/m].  Wall particles take part in cohesion with a per-solid weight
s_w (the pairwise wetting condition cos(theta) = 2 s_w - 1, i.e. s_w = (1 + cos theta_eq) / 2) when the
scene's wetting model asks for it; s_w = 0 makes a solid invisible to cohesion.

Cohesion kernel C (support h), 3D: 32 / (pi h^9) * { (h-r)^3 r^3 for h/2 < r <= h;
2 (h-r)^3 r^3 - h^6/64 for 0 < r <= h/2 }.  2D: the same shape with 12.8339 / h^8, chosen so that the
planar integral of C equals the volume integral of the 3D kernel (0.23512).
"""

import warp as wp

from .lanes import row_ops
from .params import SphParams, row_kernel_pair
from .sph_kernels import cubic_grad, cubic_w

wp.set_module_options({"enable_backward": False})

COHESION_NORM_2D = 12.83392970131775


@wp.func
def cohesion_c(r: float, h: float, norm: float):
    if r > h or r <= 0.0:
        return 0.0
    t = (h - r) * (h - r) * (h - r) * r * r * r
    if r > 0.5 * h:
        return norm * t
    h3 = h * h * h
    return norm * (2.0 * t - h3 * h3 / 64.0)


@wp.struct
class CohesionParams:
    gamma: float  # K sigma
    cohesion_norm: float  # normalisation of C for h and the dimension
    curvature_weight: float  # w: weight of the curvature term (1 = Akinci 2013)
    repulsion: float  # lambda: weight of the repulsive core W(r, h_r) that zeroes the lattice virial
    repulsion_support: float  # h_r [m]
    repulsion_norm: float  # cubic-spline normalisation for h_r


@wp.func
def cohesion_pair(r: float, h: float, cp: CohesionParams):
    return cohesion_c(r, h, cp.cohesion_norm) - cp.repulsion * cubic_w(r, cp.repulsion_support, cp.repulsion_norm)


def _compute_normals(rows: bool):
    row_wp = wp if rows else None  # see row_kernel_pair: the row form's tid only
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def compute_normals(
        particle_x: wp.array(dtype=wp.vec3),
        particle_density: wp.array(dtype=float),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        # outputs
        particle_normal: wp.array(dtype=wp.vec3),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        xi = particle_x[i]
        n = wp.vec3(0.0)
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                rij = xi - particle_x[j]
                r = wp.length(rij)
                n -= (params.mass / particle_density[j]) * cubic_grad(rij, r, params.support, params.kernel_norm)
            k += stride * params.neighbor_stride
        if wp.static(rows):
            n = wp.static(lane_ops.sum)(n)
        if lane == 0:
            particle_normal[i] = params.support * n

    return compute_normals


# row kernel (a block of lanes per particle: the GPU's small scenes) and its thread twin compute_normals_plain
compute_normals, compute_normals_plain = row_kernel_pair(_compute_normals, "compute_normals")


@wp.kernel
def eval_surface_tension_akinci(
    particle_x: wp.array(dtype=wp.vec3),
    particle_density: wp.array(dtype=float),
    particle_normal: wp.array(dtype=wp.vec3),
    wall_solid: wp.array(dtype=wp.int32),
    solid_cohesion_weight: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    cp: CohesionParams,
    # outputs
    particle_acc: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    xi = particle_x[i]
    rho_i = particle_density[i]
    ni = particle_normal[i]
    rho0 = params.rest_density
    h = params.support
    acc = wp.vec3(0.0)
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        rij = xi - particle_x[j]
        r = wp.length(rij)
        if r > 1.0e-9 * h:
            dir = rij / r
            if j < params.fluid_count:
                k_ij = 2.0 * rho0 / (rho_i + particle_density[j])
                acc -= k_ij * (
                    params.mass * cohesion_pair(r, h, cp) * dir + cp.curvature_weight * (ni - particle_normal[j])
                )
            else:
                s_w = solid_cohesion_weight[wall_solid[j - params.fluid_count]]
                if s_w > 0.0:
                    k_iw = 2.0 * rho0 / (rho_i + rho0)
                    acc -= s_w * k_iw * params.mass * cohesion_pair(r, h, cp) * dir
    particle_acc[i] = particle_acc[i] + cp.gamma * acc


def _smooth_surface_pressure(rows: bool):
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def smooth_surface_pressure(
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        surface_pressure_in: wp.array(dtype=float),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        # outputs
        surface_pressure_out: wp.array(dtype=float),
    ):
        # Kernel average over the surface layer: a lattice surface is a staircase whose per-particle curvature
        # is zero on facets and large at steps; the Laplace pressure needs the curvature of the smooth surface.
        if wp.static(rows):
            i, lane = row_wp.tid()
            stride = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            stride = int(1)
        if particle_free_surface[i] == 0:
            if lane == 0:
                surface_pressure_out[i] = 0.0
            return
        xi = particle_x[i]
        num = float(0.0)
        den = float(0.0)
        if lane == 0:
            w0 = cubic_w(0.0, params.support, params.kernel_norm)
            num = w0 * surface_pressure_in[i]
            den = w0
        start = neighbor_start[i]
        k = start + lane * params.neighbor_stride
        end = start + neighbor_count[i] * params.neighbor_stride
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                if particle_free_surface[j] != 0:
                    w = cubic_w(wp.length(xi - particle_x[j]), params.support, params.kernel_norm)
                    num += w * surface_pressure_in[j]
                    den += w
            k += stride * params.neighbor_stride
        if wp.static(rows):
            num = wp.static(lane_ops.sum)(num)
            den = wp.static(lane_ops.sum)(den)
        if lane == 0:
            surface_pressure_out[i] = num / den

    return smooth_surface_pressure


smooth_surface_pressure, smooth_surface_pressure_plain = row_kernel_pair(
    _smooth_surface_pressure, "smooth_surface_pressure"
)
