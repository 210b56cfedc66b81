"""Cell-order reordering of the fluid particles: keys, and gathers of per-particle arrays by a permutation.

A key is the particle's cell (edge = the support radius) in a Morton (Z-order) curve of up to 10 bits per
axis, so neighbours in space are close in memory and the neighbour loops read nearby entries.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def spread_bits(v: int):
    """The low 10 bits of v, two zero bits between each (Morton interleave)."""
    x = v & 0x3FF
    x = (x | (x << 16)) & 0x30000FF
    x = (x | (x << 8)) & 0x300F00F
    x = (x | (x << 4)) & 0x30C30C3
    x = (x | (x << 2)) & 0x9249249
    return x


@wp.kernel
def compute_cell_keys(
    particle_x: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    inv_cell: float,
    # outputs
    keys: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    c = (particle_x[i] - origin) * inv_cell
    cx = wp.clamp(int(wp.floor(c[0])), 0, 1023)
    cy = wp.clamp(int(wp.floor(c[1])), 0, 1023)
    cz = wp.clamp(int(wp.floor(c[2])), 0, 1023)
    keys[i] = spread_bits(cx) | (spread_bits(cy) << 1) | (spread_bits(cz) << 2)
    values[i] = i


@wp.kernel
def gather_vec3(src: wp.array(dtype=wp.vec3), order: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    dst[i] = src[order[i]]


@wp.kernel
def gather_float(src: wp.array(dtype=float), order: wp.array(dtype=wp.int32), dst: wp.array(dtype=float)):
    i = wp.tid()
    dst[i] = src[order[i]]


@wp.kernel
def gather_int(src: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
    i = wp.tid()
    dst[i] = src[order[i]]
