"""A uniform cell grid with ``wp.HashGrid``'s layout and query order, built from kernels only.

Why: ``wp.HashGrid.build`` ends by copying the grid's descriptor host -> device from pageable host memory,
which CUDA forbids inside a conditional graph body (it refuses the frame's ``capture_while`` loop at
instantiation); this grid is built by launches alone (a memset, two kernels, an allocation-free scan), so
a frame loop can hold it.

The layout is Warp's (warp/native/hashgrid.h, the same in Warp 1.19 and 1.20): a point's cell coordinate is
floor(x / cell_width) per axis (with cell_width_inv = 1 / cell_width in float32), wrapped into a table of
dim_x * dim_y * dim_z slots (non-negative modulo, slot = cz * dim_x * dim_y + cy * dim_x + cx); points are
ordered by slot, then by index (Warp's stable radix sort of (slot, index) pairs); a query of radius r
visits the cells from floor((x - r) / w) to floor((x + r) / w) per axis (at most dim cells), x fastest, then
y, then z, each cell's points in order.  So a neighbour row built from this grid is the HashGrid row,
entry for entry (tests/test_cell_grid.py).

Build: cell_count = 0 -> ``bin_points`` (slot of each point, atomic count per slot) -> exclusive scan of the
counts (cell_start) -> ``scatter_points`` (atomic cursor per slot: an arbitrary order within a slot) ->
``sort_cells`` (each slot's indices sorted ascending by one thread: insertion sort, slots hold a few dozen).
"""

import warp as wp

from .neighbors import append_entry, is_neighbor

wp.set_module_options({"enable_backward": False})


@wp.func
def cell_slot(cx: int, cy: int, cz: int, dims: wp.vec3i):
    x = cx % dims[0]
    y = cy % dims[1]
    z = cz % dims[2]
    if x < 0:
        x += dims[0]
    if y < 0:
        y += dims[1]
    if z < 0:
        z += dims[2]
    return z * (dims[0] * dims[1]) + y * dims[0] + x


@wp.func
def cell_coord(v: float):
    return int(wp.floor(v))


@wp.func
def query_end(start: int, end: int, dim: int):
    # a query visits each slot of an axis at most once
    if end - start >= dim:
        return start + dim - 1
    return end


@wp.func
def query_start(p: wp.vec3, radius: float, cell_width_inv: float):
    """First cell of a query of ``radius`` around ``p``, per axis."""
    return wp.vec3i(
        cell_coord((p[0] - radius) * cell_width_inv),
        cell_coord((p[1] - radius) * cell_width_inv),
        cell_coord((p[2] - radius) * cell_width_inv),
    )


@wp.func
def query_stop(p: wp.vec3, radius: float, cell_width_inv: float, dims: wp.vec3i, lo: wp.vec3i):
    """Last cell of that query, per axis (inclusive; at most dim cells from the first)."""
    return wp.vec3i(
        query_end(lo[0], cell_coord((p[0] + radius) * cell_width_inv), dims[0]),
        query_end(lo[1], cell_coord((p[1] + radius) * cell_width_inv), dims[1]),
        query_end(lo[2], cell_coord((p[2] + radius) * cell_width_inv), dims[2]),
    )


@wp.kernel
def bin_points(
    particle_x: wp.array(dtype=wp.vec3),
    cell_width_inv: float,
    dims: wp.vec3i,
    # outputs
    point_slot: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    p = particle_x[i]
    s = cell_slot(
        cell_coord(p[0] * cell_width_inv), cell_coord(p[1] * cell_width_inv), cell_coord(p[2] * cell_width_inv), dims
    )
    point_slot[i] = s
    wp.atomic_add(cell_count, s, 1)


@wp.kernel
def scatter_points(
    point_slot: wp.array(dtype=wp.int32),
    cell_start: wp.array(dtype=wp.int32),
    # outputs
    cell_cursor: wp.array(dtype=wp.int32),
    cell_points: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    s = point_slot[i]
    k = wp.atomic_add(cell_cursor, s, 1)
    cell_points[cell_start[s] + k] = i


@wp.kernel
def sort_cells(
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    # outputs
    cell_points: wp.array(dtype=wp.int32),
):
    s = wp.tid()
    first = cell_start[s]
    n = cell_count[s]
    for a in range(first + 1, first + n):
        v = cell_points[a]
        b = a - 1
        while b >= first:
            if cell_points[b] <= v:
                break
            cell_points[b + 1] = cell_points[b]
            b -= 1
        cell_points[b + 1] = v


@wp.kernel
def count_neighbors_cells(
    particle_x: wp.array(dtype=wp.vec3),
    radius: float,
    cell_width_inv: float,
    dims: wp.vec3i,
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    cell_points: wp.array(dtype=wp.int32),
    # outputs
    neighbor_count: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    xi = particle_x[i]
    r2 = radius * radius
    lo = query_start(xi, radius, cell_width_inv)
    hi = query_stop(xi, radius, cell_width_inv, dims, lo)
    n = int(0)
    for cz in range(lo[2], hi[2] + 1):
        for cy in range(lo[1], hi[1] + 1):
            for cx in range(lo[0], hi[0] + 1):
                s = cell_slot(cx, cy, cz, dims)
                first = cell_start[s]
                for k in range(first, first + cell_count[s]):
                    j = cell_points[k]
                    if is_neighbor(i, j, xi, particle_x[j], r2):
                        n += 1
    neighbor_count[i] = n


@wp.kernel
def fill_neighbors_cells(
    particle_x: wp.array(dtype=wp.vec3),
    radius: float,
    cell_width_inv: float,
    dims: wp.vec3i,
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    cell_points: wp.array(dtype=wp.int32),
    neighbor_start: wp.array(dtype=wp.int32),
    stride: int,
    capacity: int,
    # outputs
    neighbor_index: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
):
    # the rows of fill_neighbors (kernels/neighbors.py: the same test and append), from this grid
    i = wp.tid()
    xi = particle_x[i]
    r2 = radius * radius
    lo = query_start(xi, radius, cell_width_inv)
    hi = query_stop(xi, radius, cell_width_inv, dims, lo)
    k = neighbor_start[i]
    for cz in range(lo[2], hi[2] + 1):
        for cy in range(lo[1], hi[1] + 1):
            for cx in range(lo[0], hi[0] + 1):
                s = cell_slot(cx, cy, cz, dims)
                first = cell_start[s]
                for m in range(first, first + cell_count[s]):
                    j = cell_points[m]
                    if is_neighbor(i, j, xi, particle_x[j], r2):
                        k = append_entry(neighbor_index, k, stride, capacity, j)
    if k - stride >= capacity:
        neighbor_count[i] = 0  # a row that does not fit is emptied: later passes never read past the list
