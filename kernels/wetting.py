"""Wetting at the triple line.

- Contact-line particles: fluid particles less than one spacing above the surface of a neighbouring
  first-layer boundary particle whose liquid normal has a tangential part |n_t| > 0.15 (the edge of
  the wetted patch: under the drop n points into the wall) (``find_contact_line``).  They are made
  free-surface (Dirichlet) particles: walls count in the position divergence, so a particle in the
  liquid wedge at the wall often misses the divergence test although it is on the free surface.
- Their outward normal is set to the equilibrium one, n = n_w cos(theta_eq) + t sin(theta_eq)
  (Brackbill et al. 1992 wall adhesion), so the curvature that the Laplace-pressure boundary condition
  sees meets the wall at theta_eq; t is the wall tangent pointing out of the liquid.
- The contact force of Breinlinger et al. 2013 (the seed's eq. 6), F = sigma (cos theta_eq - cos
  theta_dyn) per unit contact-line length along t, with theta_dyn from a least-squares line s(z) through
  the free-surface particles within three spacings of the wall near the contact-line particle, and one
  contact-line particle per spacing of line (force x dx in 3D, per unit depth in 2D).
- Akinci 2013 adhesion (optional, per solid beta): a_i = -gamma sum_k beta_k Psi_k A(r_ik) r_hat_ik, with
  gamma = K_coh sigma and A normalised like the cohesion kernel C (equal volume integrals), so beta = 1
  attracts the liquid to the wall as strongly as the liquid's own cohesion (``eval_adhesion_akinci``).
"""

import warp as wp

from .lanes import row_ops, vec5
from .params import SphParams, row_kernel_pair
from .sph_kernels import cubic_w
from .wall_images import nearest_wall_slot

wp.set_module_options({"enable_backward": False})


ROW_SLOT_NONE = 2147483647  # no slot: the identity of the row form's min over lanes


def _make_find_contact_line(rows: bool):
    # Row form: each lane finds the nearest first-layer wall particle of its share of the row, then the lanes
    # agree on the nearest (the first slot of the nearest on a tie: the thread form's pick)
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def find_contact_line(
        particle_x: wp.array(dtype=wp.vec3),
        particle_normal: wp.array(dtype=wp.vec3),
        wall_normal: wp.array(dtype=wp.vec3),
        wall_depth: wp.array(dtype=float),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        # outputs
        contact_wall: wp.array(dtype=wp.int32),
        contact_tangent: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
    ):
        # contact_wall[i] = boundary index of the nearest first-layer wall particle (-1: not on the contact line)
        if wp.static(rows):
            i, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            lanes = int(1)
        d, slot = nearest_wall_slot(
            i, lane, lanes, particle_x, wall_depth, neighbor_start, neighbor_count, neighbor_index, params
        )
        if wp.static(rows):
            nearest = wp.static(lane_ops.min)(d)
            mine = int(ROW_SLOT_NONE)
            if slot >= 0 and d == nearest:
                mine = slot
            slot = wp.static(lane_ops.min)(mine)
            if slot == ROW_SLOT_NONE:
                slot = -1
        if lane != 0:
            return
        contact_wall[i] = -1
        if slot < 0:
            return
        best = neighbor_index[slot] - params.fluid_count
        xi = particle_x[i]
        dx = params.spacing
        nw = wall_normal[best]
        height = wp.dot(xi - particle_x[best + params.fluid_count], nw) - wall_depth[best]
        if height > dx:
            return
        n = particle_normal[i]
        t = n - wp.dot(n, nw) * nw
        tl = wp.length(t)
        if tl < 0.15:
            return
        contact_wall[i] = best
        contact_tangent[i] = t / tl
        particle_free_surface[i] = 1

    return find_contact_line


find_contact_line, find_contact_line_plain = row_kernel_pair(_make_find_contact_line, "find_contact_line")


@wp.kernel
def apply_contact_angle_normals(
    contact_wall: wp.array(dtype=wp.int32),
    contact_tangent: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    wall_solid: wp.array(dtype=wp.int32),
    solid_cos: wp.array(dtype=float),
    # outputs
    particle_normal: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    w = contact_wall[i]
    if w < 0:
        return
    c = solid_cos[wall_solid[w]]
    s = wp.sqrt(wp.max(1.0 - c * c, 0.0))
    magnitude = wp.length(particle_normal[i])
    particle_normal[i] = magnitude * (c * wall_normal[w] + s * contact_tangent[i])


line_fit_sums = vec5  # (count, sum z, sum s, sum z^2, sum z s)


@wp.func
def _line_fit_sample(
    j: int,
    xi: wp.vec3,
    base: wp.vec3,
    nw: wp.vec3,
    t: wp.vec3,
    particle_x: wp.array(dtype=wp.vec3),
    particle_free_surface: wp.array(dtype=wp.int32),
    params: SphParams,
):
    """Particle j's part of the contact-line fit: a free-surface liquid particle within 3 dx of the wall and
    1.5 dx of the line's normal plane adds (1, z, s, z^2, z s), any other particle zeros."""
    dx = params.spacing
    if j < params.fluid_count:
        if particle_free_surface[j] != 0:
            d = particle_x[j] - xi
            z = wp.dot(particle_x[j] - base, nw)
            lateral = d - wp.dot(d, nw) * nw - wp.dot(d, t) * t
            if z < 3.0 * dx and wp.length(lateral) < 1.5 * dx:
                s = wp.dot(d, t)
                return line_fit_sums(1.0, z, s, z * z, z * s)
    return line_fit_sums(0.0)


def _make_eval_contact_force_breinlinger(rows: bool):
    # Row form: the lanes split the row for the fit's sums and the kernel sum (tile sums); lane 0 starts both
    # with particle i's own part, so the thread form sums in the list order with i first, as before
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def eval_contact_force_breinlinger(
        particle_x: wp.array(dtype=wp.vec3),
        particle_free_surface: wp.array(dtype=wp.int32),
        contact_wall: wp.array(dtype=wp.int32),
        contact_tangent: wp.array(dtype=wp.vec3),
        wall_normal: wp.array(dtype=wp.vec3),
        wall_depth: wp.array(dtype=float),
        wall_solid: wp.array(dtype=wp.int32),
        solid_cos: wp.array(dtype=float),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        sigma: float,
        # outputs
        contact_force: wp.array(dtype=wp.vec3),
        particle_contact_cos: wp.array(dtype=float),
    ):
        # contact_force[i]: the line force of contact-line particle i divided by the kernel mass sum of its
        # neighbourhood, so that spread_contact_force hands each neighbour j the share W_ij F_i / sum_k W_ik
        if wp.static(rows):
            i, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            lanes = int(1)
        w = contact_wall[i]
        if lane == 0:
            particle_contact_cos[i] = 2.0  # > 1 marks "not on the contact line"
            contact_force[i] = wp.vec3(0.0)
        if w < 0:
            return
        xi = particle_x[i]
        nw = wall_normal[w]
        t = contact_tangent[i]
        dx = params.spacing
        base = particle_x[w + params.fluid_count] + wall_depth[w] * nw  # a point on the wall surface
        # least-squares line s = a + b z through nearby free-surface particles (s along t, z above the wall)
        sums = line_fit_sums(0.0)
        if lane == 0:
            sums += _line_fit_sample(i, xi, base, nw, t, particle_x, particle_free_surface, params)
        ns = params.neighbor_stride
        end = neighbor_start[i] + neighbor_count[i] * ns
        k = neighbor_start[i] + lane * ns
        while k < end:
            sums += _line_fit_sample(neighbor_index[k], xi, base, nw, t, particle_x, particle_free_surface, params)
            k += lanes * ns
        if wp.static(rows):
            sums = wp.static(lane_ops.sum)(sums)
        sw = sums[0]
        if sw < 3.0:
            return
        var_z = sums[3] - sums[1] * sums[1] / sw
        if var_z < 0.25 * dx * dx:
            return
        b = (sums[4] - sums[1] * sums[2] / sw) / var_z
        cos_dyn = -b / wp.sqrt(1.0 + b * b)
        line = float(1.0)
        if params.dimension == 3:
            line = dx
        force = sigma * (solid_cos[wall_solid[w]] - cos_dyn) * line
        wsum = float(0.0)
        if lane == 0:
            wsum = cubic_w(0.0, params.support, params.kernel_norm)
        k = neighbor_start[i] + lane * ns
        while k < end:
            j = neighbor_index[k]
            if j < params.fluid_count:
                wsum += cubic_w(wp.length(xi - particle_x[j]), params.support, params.kernel_norm)
            k += lanes * ns
        if wp.static(rows):
            wsum = wp.static(lane_ops.sum)(wsum)
        if lane == 0:
            particle_contact_cos[i] = cos_dyn
            contact_force[i] = (force / wsum) * t

    return eval_contact_force_breinlinger


eval_contact_force_breinlinger, eval_contact_force_breinlinger_plain = row_kernel_pair(
    _make_eval_contact_force_breinlinger, "eval_contact_force_breinlinger"
)


def _make_spread_contact_force(rows: bool):
    # Row form: the lanes split j's row, lane 0 starts with j's own share (the thread form's order)
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def spread_contact_force(
        particle_x: wp.array(dtype=wp.vec3),
        contact_wall: wp.array(dtype=wp.int32),
        contact_force: wp.array(dtype=wp.vec3),
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        params: SphParams,
        # outputs
        particle_acc: wp.array(dtype=wp.vec3),
    ):
        # The line force acts on the liquid near the contact line, not on one particle: a single particle
        # pushed with sigma dx^(d-2) (a ~ sigma / (rho dx^2)) would leave the drop as a precursor film.
        if wp.static(rows):
            j, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            j = wp.tid()
            lane = int(0)
            lanes = int(1)
        xj = particle_x[j]
        f = wp.vec3(0.0)
        if lane == 0 and contact_wall[j] >= 0:
            f += cubic_w(0.0, params.support, params.kernel_norm) * contact_force[j]
        ns = params.neighbor_stride
        end = neighbor_start[j] + neighbor_count[j] * ns
        k = neighbor_start[j] + lane * ns
        while k < end:
            i = neighbor_index[k]
            if i < params.fluid_count:
                if contact_wall[i] >= 0:
                    f += cubic_w(wp.length(xj - particle_x[i]), params.support, params.kernel_norm) * contact_force[i]
            k += lanes * ns
        if wp.static(rows):
            f = wp.static(lane_ops.sum)(f)
        if lane == 0:
            particle_acc[j] = particle_acc[j] + f / params.mass

    return spread_contact_force


spread_contact_force, spread_contact_force_plain = row_kernel_pair(_make_spread_contact_force, "spread_contact_force")


@wp.func
def adhesion_a(r: float, h: float, norm: float):
    """Akinci et al. 2013 adhesion kernel A(r) = norm (-4 r^2 / h + 6 r - 2 h)^(1/4) on h/2 < r <= h, else 0."""
    if r > h or r <= 0.5 * h:
        return 0.0
    return norm * wp.pow(wp.max(-4.0 * r * r / h + 6.0 * r - 2.0 * h, 0.0), 0.25)


@wp.kernel
def eval_adhesion_akinci(
    particle_x: wp.array(dtype=wp.vec3),
    wall_solid: wp.array(dtype=wp.int32),
    solid_adhesion: wp.array(dtype=float),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    gamma: float,
    adhesion_norm: float,
    # outputs
    particle_acc: wp.array(dtype=wp.vec3),
):
    # a_i = -gamma sum_k beta_k Psi_k A(r_ik) r_hat_ik over wall particles k; Psi_k = rho0 dx^d = m on the
    # regular wall lattice (Akinci, Ihmsen et al. 2012 boundary volume)
    i = wp.tid()
    xi = particle_x[i]
    h = params.support
    acc = wp.vec3(0.0)
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        if j >= params.fluid_count:
            beta = solid_adhesion[wall_solid[j - params.fluid_count]]
            if beta > 0.0:
                rij = xi - particle_x[j]
                r = wp.length(rij)
                if r > 1.0e-9 * h:
                    acc -= (beta * params.mass * adhesion_a(r, h, adhesion_norm) / r) * rij
    particle_acc[i] = particle_acc[i] + gamma * acc
