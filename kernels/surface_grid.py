"""Liquid-fraction grid for the surface mesh: splat particles onto grid nodes, smooth, vertex normals.

The field is phi(x) = sum_j V_s W(|x - x_j|, h_s) (a Shepard-type kernel sum with the splat kernel's own
lattice volume V_s, so phi = 1 inside the liquid and 0 outside); its iso-surface phi = 1/2 lies, for a flat
lattice surface, exactly halfway between the last particle row and the first empty one, i.e. on the
liquid's volume boundary. Nodes gather from a hash grid (no atomics: deterministic on every device).
"""

import warp as wp

from .sph_kernels import cubic_w

wp.set_module_options({"enable_backward": False})


@wp.kernel
def compute_liquid_fraction(
    grid: wp.uint64,
    particle_x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    cell: float,
    support: float,
    norm: float,
    volume: float,
    # outputs
    field: wp.array3d(dtype=float),
):
    i, j, k = wp.tid()
    x = origin + cell * wp.vec3(float(i), float(j), float(k))
    phi = float(0.0)
    query = wp.hash_grid_query(grid, x, support)
    p = int(0)
    while wp.hash_grid_query_next(query, p):
        r = wp.length(x - particle_x[p])
        if r < support:
            phi += volume * cubic_w(r, support, norm)
    field[i, j, k] = phi


@wp.kernel
def apply_grid_smoothing(
    field_in: wp.array3d(dtype=float),
    # outputs
    field_out: wp.array3d(dtype=float),
):
    # one pass of the separable binomial filter (1, 2, 1)/4 along each axis (weights 1/64 ... 8/64);
    # nodes outside the grid count as 0 (the grid has an empty margin)
    i, j, k = wp.tid()
    nx = field_in.shape[0]
    ny = field_in.shape[1]
    nz = field_in.shape[2]
    s = float(0.0)
    for a in range(-1, 2):
        for b in range(-1, 2):
            for c in range(-1, 2):
                ii = i + a
                jj = j + b
                kk = k + c
                if ii >= 0 and ii < nx and jj >= 0 and jj < ny and kk >= 0 and kk < nz:
                    w = float((2 - wp.abs(a)) * (2 - wp.abs(b)) * (2 - wp.abs(c))) / 64.0
                    s += w * field_in[ii, jj, kk]
    field_out[i, j, k] = s


@wp.func
def _node_gradient(field: wp.array3d(dtype=float), i: int, j: int, k: int):
    # central differences (one-sided at the grid faces), in units of 1/cell
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    i0 = wp.max(i - 1, 0)
    i1 = wp.min(i + 1, nx - 1)
    j0 = wp.max(j - 1, 0)
    j1 = wp.min(j + 1, ny - 1)
    k0 = wp.max(k - 1, 0)
    k1 = wp.min(k + 1, nz - 1)
    return wp.vec3(
        (field[i1, j, k] - field[i0, j, k]) / float(i1 - i0),
        (field[i, j1, k] - field[i, j0, k]) / float(j1 - j0),
        (field[i, j, k1] - field[i, j, k0]) / float(k1 - k0),
    )


@wp.kernel
def compute_vertex_normals(
    field: wp.array3d(dtype=float),
    vertex_x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    cell: float,
    # outputs
    vertex_n: wp.array(dtype=wp.vec3),
):
    # outward unit normal -grad(phi)/|grad(phi)|, grad trilinearly interpolated from the node gradients
    v = wp.tid()
    g = (vertex_x[v] - origin) / cell
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    i = wp.clamp(int(wp.floor(g[0])), 0, nx - 2)
    j = wp.clamp(int(wp.floor(g[1])), 0, ny - 2)
    k = wp.clamp(int(wp.floor(g[2])), 0, nz - 2)
    fx = wp.clamp(g[0] - float(i), 0.0, 1.0)
    fy = wp.clamp(g[1] - float(j), 0.0, 1.0)
    fz = wp.clamp(g[2] - float(k), 0.0, 1.0)
    grad = wp.vec3(0.0, 0.0, 0.0)
    for a in range(2):
        for b in range(2):
            for c in range(2):
                wa = wp.where(a == 1, fx, 1.0 - fx)
                wb = wp.where(b == 1, fy, 1.0 - fy)
                wc = wp.where(c == 1, fz, 1.0 - fz)
                grad += wa * wb * wc * _node_gradient(field, i + a, j + b, k + c)
    length = wp.length(grad)
    if length > 0.0:
        vertex_n[v] = -grad / length
    else:
        vertex_n[v] = wp.vec3(0.0, 1.0, 0.0)
