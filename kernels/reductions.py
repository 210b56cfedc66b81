"""Allocation-free exclusive scan (int32) and dot product (float32) for CUDA graph bodies.

``wp.utils.array_scan`` and ``wp.utils.array_inner`` take CUB's temporary storage from the allocator at
every call; a conditional graph body (``wp.capture_while``: the frame loop, the PPE loop) may not hold an
allocation node, so a frame that built its neighbour list or checked a residual inside the loop could not
be captured on the GPU.  These use caller-owned buffers instead.  Both are two passes of tiles of
``REDUCE_TILE`` elements in a fixed order, so the results do not depend on timing (deterministic).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

REDUCE_TILE = 1024  # elements per tile (block)
REDUCE_BLOCK = 256  # threads per block


@wp.kernel
def scan_tiles(
    values: wp.array(dtype=wp.int32),
    # outputs
    scanned: wp.array(dtype=wp.int32),
    tile_totals: wp.array(dtype=wp.int32),
):
    # the exclusive scan inside each tile, and each tile's total (elements past the end read as zero)
    b = wp.tid()
    t = wp.tile_load(values, shape=REDUCE_TILE, offset=b * REDUCE_TILE)
    wp.tile_store(scanned, wp.tile_scan_exclusive(t), offset=b * REDUCE_TILE)
    wp.tile_store(tile_totals, wp.tile_sum(t), offset=b)


@wp.kernel
def scan_tile_totals(
    tile_totals: wp.array(dtype=wp.int32),
    tile_count: int,
    # outputs
    tile_offsets: wp.array(dtype=wp.int32),
):
    # one block: the exclusive scan of the tile totals, REDUCE_TILE at a time with a running carry
    carry = int(0)
    for c in range(0, tile_count, REDUCE_TILE):
        t = wp.tile_load(tile_totals, shape=REDUCE_TILE, offset=c)
        shifted = wp.tile_scan_exclusive(t) + wp.tile_full(REDUCE_TILE, carry, dtype=wp.int32)
        wp.tile_store(tile_offsets, shifted, offset=c)
        carry += wp.tile_extract(wp.tile_sum(t), 0)


@wp.kernel
def add_tile_offsets(
    scanned: wp.array(dtype=wp.int32),
    tile_offsets: wp.array(dtype=wp.int32),
    # outputs
    out: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    out[i] = scanned[i] + tile_offsets[i / REDUCE_TILE]


@wp.kernel
def dot_tiles(
    a: wp.array(dtype=float),
    b: wp.array(dtype=float),
    # outputs
    tile_sums: wp.array(dtype=float),
):
    k = wp.tid()
    ta = wp.tile_load(a, shape=REDUCE_TILE, offset=k * REDUCE_TILE)
    tb = wp.tile_load(b, shape=REDUCE_TILE, offset=k * REDUCE_TILE)
    wp.tile_store(tile_sums, wp.tile_sum(wp.tile_map(wp.mul, ta, tb)), offset=k)


@wp.func
def sum_tile_sums(tile_sums: wp.array(dtype=float), tile_count: int):
    """The first ``tile_count`` tile sums added REDUCE_TILE at a time, in order (one block; every lane gets the
    total). Pass a view of exactly ``tile_count`` sums: a load past the view's end reads zeros."""
    total = float(0.0)
    for c in range(0, tile_count, REDUCE_TILE):
        total += wp.tile_extract(wp.tile_sum(wp.tile_load(tile_sums, shape=REDUCE_TILE, offset=c)), 0)
    return total


@wp.kernel
def sum_tiles(
    tile_sums: wp.array(dtype=float),
    tile_count: int,
    # outputs
    out: wp.array(dtype=float),
):
    # one block: the tile sums added in order
    wp.tile_store(out, wp.tile_full(1, sum_tile_sums(tile_sums, tile_count), dtype=float))
