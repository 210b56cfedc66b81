"""Weakly compressible SPH (WCSPH): Tait equation of state, continuity density with a delta-SPH term, and
the symmetric pressure force, in one neighbour pass (the baseline scheme of ``numerics.scheme = "wcsph"``).

Equation of state (Tait, gamma = 7; Monaghan 1994, Batchelor 1967):

    p = B ((rho / rho0)^7 - 1),   B = rho0 c0^2 / 7         [Pa]

Continuity density with the delta-SPH diffusion term (Molteni & Colagrossi 2009; the hydrostatic part
of the density difference taken out as in Fourtakas et al. 2019, so a resting column has no spurious
flux at its free surface):

    d rho_i / dt = rho_i sum_j V_j (u_i - u_j) . grad W_ij  -  delta (h/2) c0 sum_j 2 V_j psi_ji F_ij
    psi_ji = (rho_j - rho_i) - rho0 g . (x_j - x_i) / c0^2,    F_ij = r_ij . grad W_ij / (r^2 + eta^2) <= 0

(h/2 is the smoothing length of a kernel with support radius h.)  Wall particles have u_w = 0 (no-slip)
in the continuity sum and psi = 0 (their density is the mirrored fluid density).

Pressure force, the conservative symmetric form for continuity density:

    a_i^p = -(1 / rho_i) sum_j V_j (p_i + p_j - 2 s_i) grad W_ij,   V_j = m / rho_j

A wall neighbour w carries the mirrored pressure p_w = p_i + rho_i g . (x_w - x_i) (the hydrostatic
extrapolation of Adami et al. 2012 for one fluid neighbour, static walls) and V_w = m / rho0.
s_i is the surface-tension gauge: the Laplace pressure sigma kappa of the free-surface particles
(kernel-averaged over i's free-surface neighbours, 0 where i has none).  The symmetric form drives the
pressure of the outermost particles to p = 0 through its p_i sum_j V_j grad W_ij part (non-zero only
in a truncated support); measuring pressure from s_i moves that free-surface condition to p = sigma
kappa, the same boundary condition the ISPH solver imposes in its PPE.  In a full support the sum of
V_j grad W_ij vanishes and the gauge has no effect.
"""

import warp as wp

from .params import SphParams
from .sph_kernels import cubic_grad, cubic_w, laplacian_factor
from .step import DT

wp.set_module_options({"enable_backward": False})

TAIT_GAMMA = 7.0


@wp.struct
class WcsphParams:
    sound_speed: float  # c0 [m/s]
    eos_b: float  # B = rho0 c0^2 / gamma [Pa]
    delta: float  # delta-SPH coefficient [-] (0 switches the diffusion term off)
    alpha: float  # artificial viscosity coefficient [-] (0 switches it off)
    has_surface_pressure: int  # 1: s_i from the Laplace-pressure term's surface values


@wp.func
def tait_pressure(rho: float, rho0: float, b: float):
    """p = B ((rho / rho0)^7 - 1) [Pa]."""
    r = rho / rho0
    r2 = r * r
    return b * (r2 * r2 * r2 * r - 1.0)


@wp.kernel
def eval_wcsph_rates(
    particle_x: wp.array(dtype=wp.vec3),
    particle_v: wp.array(dtype=wp.vec3),
    particle_density: wp.array(dtype=float),
    particle_acc: wp.array(dtype=wp.vec3),
    particle_free_surface: wp.array(dtype=wp.int32),
    surface_pressure: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    wc: WcsphParams,
    # outputs
    particle_acc_total: wp.array(dtype=wp.vec3),
    particle_density_rate: wp.array(dtype=float),
    particle_pressure: wp.array(dtype=float),
):
    i = wp.tid()
    xi = particle_x[i]
    vi = particle_v[i]
    rho_i = particle_density[i]
    rho0 = params.rest_density
    h = params.support
    norm = params.kernel_norm
    m = params.mass
    g = params.gravity
    c0 = wc.sound_speed
    p_i = tait_pressure(rho_i, rho0, wc.eos_b)
    force = wp.vec3(0.0)  # sum_j V_j (p_i + p_j) grad W_ij
    grad_c = wp.vec3(0.0)  # sum_j V_j grad W_ij (truncated-support part of the symmetric form)
    div = float(0.0)  # sum_j V_j (u_i - u_j) . grad W_ij
    diffusion = float(0.0)  # sum_j 2 V_j psi_ji F_ij
    art_visc = wp.vec3(0.0)  # sum_j V_j pi_ij grad W_ij
    s_num = float(0.0)
    s_den = float(0.0)
    if wc.has_surface_pressure != 0:
        if particle_free_surface[i] != 0:
            w0 = cubic_w(0.0, h, norm)
            s_num = w0 * surface_pressure[i]
            s_den = w0
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        xj = particle_x[j]
        rij = xi - xj
        r = wp.length(rij)
        gw = cubic_grad(rij, r, h, norm)
        if j < params.fluid_count:
            rho_j = particle_density[j]
            vol_j = m / rho_j
            p_j = tait_pressure(rho_j, rho0, wc.eos_b)
            force += vol_j * (p_i + p_j) * gw
            grad_c += vol_j * gw
            vij = vi - particle_v[j]
            div += vol_j * wp.dot(vij, gw)
            art_visc += vol_j * wp.dot(vij, rij) / (r * r + params.eta2) * gw
            psi = (rho_j - rho_i) - rho0 * wp.dot(g, xj - xi) / (c0 * c0)
            diffusion += 2.0 * vol_j * psi * laplacian_factor(rij, r, h, norm, params.eta2)
            if wc.has_surface_pressure != 0:
                if particle_free_surface[j] != 0:
                    w = cubic_w(r, h, norm)
                    s_num += w * surface_pressure[j]
                    s_den += w
        else:
            vol_w = params.volume
            p_w = p_i + rho_i * wp.dot(g, xj - xi)
            force += vol_w * (p_i + p_w) * gw
            grad_c += vol_w * gw
            div += vol_w * wp.dot(vi, gw)
            art_visc += vol_w * wp.dot(vi, rij) / (r * r + params.eta2) * gw
    s_i = float(0.0)
    if s_den > 0.0:
        s_i = s_num / s_den
    a_p = -(force - 2.0 * s_i * grad_c) / rho_i
    a_visc = wc.alpha * 0.5 * h * c0 * (rho0 / rho_i) * art_visc
    particle_acc_total[i] = particle_acc[i] + a_p + a_visc
    particle_density_rate[i] = rho_i * div - wc.delta * 0.5 * h * c0 * diffusion
    particle_pressure[i] = p_i


@wp.kernel
def integrate_wcsph_state(
    particle_v: wp.array(dtype=wp.vec3),
    particle_acc_total: wp.array(dtype=wp.vec3),
    particle_density: wp.array(dtype=float),
    particle_density_rate: wp.array(dtype=float),
    scalars: wp.array(dtype=wp.float64),
    # outputs
    particle_v_out: wp.array(dtype=wp.vec3),
    particle_density_out: wp.array(dtype=float),
):
    # Symplectic Euler: the velocity kick first; positions then move with the new velocity.
    i = wp.tid()
    dt = float(scalars[DT])
    particle_v_out[i] = particle_v[i] + dt * particle_acc_total[i]
    particle_density_out[i] = particle_density[i] + dt * particle_density_rate[i]


@wp.kernel
def compute_tait_pressure(
    particle_density: wp.array(dtype=float),
    params: SphParams,
    wc: WcsphParams,
    # outputs
    particle_pressure: wp.array(dtype=float),
):
    i = wp.tid()
    particle_pressure[i] = tait_pressure(particle_density[i], params.rest_density, wc.eos_b)
