"""Contact angle by wall images: the liquid mirrored in the local wall plane (Brackbill et al. 1992 wall
adhesion, written as images instead of a prescribed wall normal).

- ``find_wall_planes``: each fluid particle's local wall plane {x : x.n_w = c}, from its nearest first-layer
  wall particle (n_w = 0 where no wall particle is within the support), and cos(theta_eq) of that solid.  The
  plane is the wall surface raised by ``lift`` (``numerics.wall_image_lift``, 0 by default): the liquid's lowest
  row rests a little above the half spacing from the wall where the images of an ideal lattice continue it, and a
  mirror in the wall surface then leaves a gap between the row and its image that the curvature reads as a
  pinch at the contact line.
- ``add_wall_image_normals``: the colour-field normal n_i = -h sum_j V grad W gets the images j' of the
  liquid neighbours (and of i) reflected in that plane.  The wall becomes a symmetry plane instead of a
  free surface: the particles under a drop are no longer surface particles, and the surface of a drop
  meeting the wall at 90 deg continues into its image without a corner (a neutral wall).
- ``mirrored_surface_curvature``: kappa = div n_hat of the surface layer near a wall, with the images of
  the surface layer included.  An image normal is the reflected normal turned by 2 theta_eq - 180 deg in the
  plane of n_w and the normal's wall-tangent direction t (psi, the angle from n_w towards t, maps
  180 - theta_eq to theta_eq): a surface meeting the wall at theta_eq continues smoothly into its image, one
  meeting it at another angle has a kink there whose curvature - and so Laplace pressure - pushes the
  contact line towards theta_eq through the pressure solve.
"""

import warp as wp

from .params import SphParams
from .sph_kernels import cubic_grad

wp.set_module_options({"enable_backward": False})


@wp.func
def nearest_wall_slot(
    i: int,
    lane: int,
    lanes: int,
    particle_x: wp.array(dtype=wp.vec3),
    wall_depth: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
):
    """(distance [m], list slot) of the nearest first-layer wall particle (depth < dx) among entries lane,
    lane + lanes, ... of i's row, the first such slot on a tie; (1e30, -1) if none."""
    xi = particle_x[i]
    best = int(-1)
    best_d = float(1.0e30)
    ns = params.neighbor_stride
    end = neighbor_start[i] + neighbor_count[i] * ns
    k = neighbor_start[i] + lane * ns
    while k < end:
        j = neighbor_index[k]
        if j >= params.fluid_count:
            if wall_depth[j - params.fluid_count] < params.spacing:
                d = wp.length(xi - particle_x[j])
                if d < best_d:
                    best_d = d
                    best = k
        k += lanes * ns
    return best_d, best


@wp.func
def nearest_wall_particle(
    i: int,
    particle_x: wp.array(dtype=wp.vec3),
    wall_depth: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
):
    """Boundary index of the nearest first-layer wall particle (depth < dx) among i's neighbours, -1 if none."""
    d, k = nearest_wall_slot(i, 0, 1, particle_x, wall_depth, neighbor_start, neighbor_count, neighbor_index, params)
    if k < 0:
        return -1
    return neighbor_index[k] - params.fluid_count


@wp.kernel
def find_wall_planes(
    particle_x: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    wall_depth: wp.array(dtype=float),
    wall_solid: wp.array(dtype=wp.int32),
    solid_cos: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    lift: float,
    # outputs
    plane_normal: wp.array(dtype=wp.vec3),
    plane_offset: wp.array(dtype=float),
    plane_cos: wp.array(dtype=float),
):
    i = wp.tid()
    best = nearest_wall_particle(i, particle_x, wall_depth, neighbor_start, neighbor_count, neighbor_index, params)
    if best < 0:
        plane_normal[i] = wp.vec3(0.0)
        plane_offset[i] = 0.0
        plane_cos[i] = 0.0
        return
    nw = wall_normal[best]
    plane_normal[i] = nw
    plane_offset[i] = wp.dot(particle_x[best + params.fluid_count], nw) + wall_depth[best] + lift
    plane_cos[i] = solid_cos[wall_solid[best]]


@wp.func
def reflect_point(x: wp.vec3, nw: wp.vec3, c: float):
    return x - 2.0 * (wp.dot(x, nw) - c) * nw


@wp.kernel
def add_wall_image_normals(
    particle_x: wp.array(dtype=wp.vec3),
    particle_density: wp.array(dtype=float),
    plane_normal: wp.array(dtype=wp.vec3),
    plane_offset: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    # outputs
    particle_normal: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    nw = plane_normal[i]
    if wp.length(nw) < 0.5:
        return
    c = plane_offset[i]
    xi = particle_x[i]
    n = wp.vec3(0.0)
    start = neighbor_start[i]
    ns = params.neighbor_stride
    for k in range(start - ns, start + neighbor_count[i] * ns, ns):
        j = i
        if k >= start:
            j = neighbor_index[k]
        if j < params.fluid_count:
            rij = xi - reflect_point(particle_x[j], nw, c)
            r = wp.length(rij)
            n -= (params.mass / particle_density[j]) * cubic_grad(rij, r, params.support, params.kernel_norm)
    particle_normal[i] = particle_normal[i] + params.support * n


@wp.func
def image_normal(nhat: wp.vec3, nw: wp.vec3, cos_eq: float):
    """The reflected unit normal turned by 2 theta_eq - 180 deg towards n_w in the (n_w, t) plane."""
    m = nhat - 2.0 * wp.dot(nhat, nw) * nw
    t = nhat - wp.dot(nhat, nw) * nw
    tl = wp.length(t)
    if tl < 0.05:  # normal along the wall normal: no contact-line direction, plain mirror
        return m
    t = t / tl
    sin_eq = wp.sqrt(wp.max(1.0 - cos_eq * cos_eq, 0.0))
    c_phi = 1.0 - 2.0 * cos_eq * cos_eq  # cos(2 theta - 180) = -cos(2 theta)
    s_phi = -2.0 * sin_eq * cos_eq  # sin(2 theta - 180) = -sin(2 theta)
    a = wp.dot(m, nw)
    b = wp.dot(m, t)
    rest = m - a * nw - b * t
    return rest + (a * c_phi - b * s_phi) * nw + (a * s_phi + b * c_phi) * t


@wp.kernel
def mirrored_surface_curvature(
    particle_x: wp.array(dtype=wp.vec3),
    particle_normal: wp.array(dtype=wp.vec3),
    particle_free_surface: wp.array(dtype=wp.int32),
    plane_normal: wp.array(dtype=wp.vec3),
    plane_offset: wp.array(dtype=float),
    plane_cos: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    normal_threshold: float,
    sigma: float,
    # outputs
    surface_pressure: wp.array(dtype=float),
):
    # kernels/curvature.compute_surface_curvature for particles near a wall, images included; the
    # others keep the value that kernel wrote
    i = wp.tid()
    nw = plane_normal[i]
    if wp.length(nw) < 0.5:
        return
    p_laplace = float(0.0)
    ni = particle_normal[i]
    li = wp.length(ni)
    if particle_free_surface[i] != 0 and li > normal_threshold:
        c = plane_offset[i]
        cos_eq = plane_cos[i]
        nhat_i = ni / li
        xi = particle_x[i]
        div_n = float(0.0)
        div_x = float(0.0)
        start = neighbor_start[i]
        ns = params.neighbor_stride
        for k in range(start - ns, start + neighbor_count[i] * ns, ns):
            j = i
            if k >= start:
                j = neighbor_index[k]
            if j < params.fluid_count:
                nj = particle_normal[j]
                lj = wp.length(nj)
                if lj > normal_threshold:
                    nhat_j = nj / lj
                    xj = particle_x[j]
                    if j != i:
                        rij = xi - xj
                        gw = params.volume * cubic_grad(rij, wp.length(rij), params.support, params.kernel_norm)
                        div_n += wp.dot(nhat_j - nhat_i, gw)
                        div_x -= wp.dot(rij, gw)
                    rij = xi - reflect_point(xj, nw, c)
                    gw = params.volume * cubic_grad(rij, wp.length(rij), params.support, params.kernel_norm)
                    div_n += wp.dot(image_normal(nhat_j, nw, cos_eq) - nhat_i, gw)
                    div_x -= wp.dot(rij, gw)
        if div_x > 0.1:
            p_laplace = sigma * float(params.dimension - 1) * div_n / div_x
    surface_pressure[i] = p_laplace
