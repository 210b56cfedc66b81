"""Laplace pressure on sheets too thin for a curvature estimate.

A free-surface particle whose fluid neighbours are all free-surface particles belongs to a sheet one or two
particles thick (an impact lamella, the film a retracting sheet leaves behind).  Neither estimator sees such
a sheet's faces: its colour normals have no defined side, and the surface-layer divergence reads noise of
the size of the rim's curvature (~1/dx) on the faces as well, so the rim and the faces carry the same
pressure and nothing retracts the sheet.  ``zero_thin_sheet_faces`` keeps the pressure only where the
particle is at the sheet's edge and sets the faces' to that of a flat face, zero: a face particle's colour
gradient within the sheet's plane (the plane of the neighbours' kernel-weighted second moment, whose smallest
eigenvalue must be under PLANARITY of the next: a neck or a tip of a coarse drop is not a sheet) is near zero
by symmetry, an edge particle's is that of the lattice edge (``thin_sheet_edge_gradient``).  With the
wall-image contact angle (``physics.wetting = "contact_angle"``) particles within a support of a wall keep the
pressure that model gives them (a film on a wall is not a free sheet).  The edge keeps
its curvature pressure, so the pressure drops from the rim to the faces and the rim is pulled back into the
sheet (Taylor 1959, Culick 1960: 2 sigma per unit edge length).
"""

import numpy as np
import warp as wp

from .params import SphParams
from .sph_kernels import cubic_grad, cubic_w

wp.set_module_options({"enable_backward": False})

# smallest / next eigenvalue of the neighbours' second moment above this: not a sheet (a neck, a tip, a clump);
# a lattice sheet two particles thick reads 0.47 (2D, h = 3 dx) and 0.59 (3D, h = 2.5 dx)
PLANARITY = 0.65
EDGE_FRACTION = 0.4  # in-plane |grad c| above this fraction of a lattice edge's: the particle is on the rim


def thin_sheet_edge_gradient(spacing: float, support: float, dimension: int) -> float:
    """|grad c| [1/m] within the plane of a one-particle-thick lattice sheet at its straight edge,
    c = sum_j V W(r_ij, support) over the half-plane (3D) / half-line (2D) of the sheet (numpy, start-up)."""
    from .sph_kernels import cubic_dw_host

    n = int(np.ceil(support / spacing)) + 1
    k = np.arange(-n, n + 1)
    if dimension == 2:
        pts = np.stack([k[k < 0] * spacing, np.zeros(int((k < 0).sum()))], axis=1)
    else:
        gx, gz = np.meshgrid(k[k < 0], k, indexing="ij")
        pts = np.stack([gx.ravel() * spacing, gz.ravel() * spacing], axis=1)
    r = np.linalg.norm(pts, axis=1)
    keep = (r > 0) & (r < support)
    r, pts = r[keep], pts[keep]
    dw = cubic_dw_host(r, support, dimension)
    volume = spacing**dimension
    grad = (volume * dw[:, None] * (-pts) / r[:, None]).sum(axis=0)  # grad_i W(|x_i - x_j|), x_i at the origin
    return float(np.linalg.norm(grad))


@wp.kernel
def zero_thin_sheet_faces(
    particle_x: wp.array(dtype=wp.vec3),
    particle_free_surface: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    params: SphParams,
    edge_gradient: float,
    wall_plane_normal: wp.array(dtype=wp.vec3),
    has_wall_planes: int,
    # in/out
    surface_pressure: wp.array(dtype=float),
):
    i = wp.tid()
    if particle_free_surface[i] == 0:
        return
    if has_wall_planes != 0:
        if wp.length(wall_plane_normal[i]) > 0.5:
            return  # within a support of a wall: the wall-image contact angle owns this particle's pressure
    xi = particle_x[i]
    moment = wp.mat33(0.0)
    grad_c = wp.vec3(0.0)
    count = int(0)
    start = neighbor_start[i]
    for k in range(start, start + neighbor_count[i] * params.neighbor_stride, params.neighbor_stride):
        j = neighbor_index[k]
        if j < params.fluid_count:
            if particle_free_surface[j] == 0:
                return  # a neighbour inside the liquid: not a thin sheet, the estimators apply
            rij = xi - particle_x[j]
            r = wp.length(rij)
            moment += cubic_w(r, params.support, params.kernel_norm) * wp.outer(rij, rij)
            grad_c += params.volume * cubic_grad(rij, r, params.support, params.kernel_norm)
            count += 1
    if count < 2:
        return  # a lone particle or pair: no plane
    if params.dimension == 2:
        moment[2, 2] = 2.0 * (moment[0, 0] + moment[1, 1])  # above both in-plane eigenvalues: the normal is in xy
    q, d = wp.eig3(moment)
    smallest = int(0)
    if d[1] < d[smallest]:
        smallest = 1
    if d[2] < d[smallest]:
        smallest = 2
    # the next eigenvalue up: the sheet's in-plane spread (2D: the one below the pad)
    second = float(1.0e30)
    for a in range(3):
        if a != smallest:
            second = wp.min(second, d[a])
    if d[smallest] > PLANARITY * second:
        return  # not a sheet: a neck, a tip, a clump
    m = wp.vec3(q[0, smallest], q[1, smallest], q[2, smallest])
    in_plane = grad_c - wp.dot(grad_c, m) * m
    if wp.length(in_plane) < EDGE_FRACTION * edge_gradient:
        surface_pressure[i] = 0.0
