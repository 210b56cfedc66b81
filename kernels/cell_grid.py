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
``order_cell_points`` (each point placed at its rank by index within its slot: the slot's indices ascending).
"""

import warp as wp

from .lanes import row_ops
from .neighbors import append_entry, fill_row_bounds, is_neighbor
from .params import row_kernel_pair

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
def order_cell_points(
    point_slot: wp.array(dtype=wp.int32),
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    cell_scattered: wp.array(dtype=wp.int32),
    # outputs
    cell_points: wp.array(dtype=wp.int32),
):
    # point i's place in its slot's ascending order = how many of the slot's points have a smaller index:
    # a thread per point reading its slot's few dozen entries, not one thread sorting a slot (a chain of
    # n^2 dependent steps)
    i = wp.tid()
    s = point_slot[i]
    first = cell_start[s]
    rank = int(0)
    for m in range(first, first + cell_count[s]):
        if cell_scattered[m] < i:
            rank += 1
    cell_points[first + rank] = i


@wp.func
def _cell_of(q: int, lo: wp.vec3i, nx: int, nxy: int, dims: wp.vec3i):
    """Slot of the q-th cell of a query box from ``lo`` (x fastest, then y, then z: the query's order)."""
    return cell_slot(lo[0] + q % nx, lo[1] + (q % nxy) // nx, lo[2] + q // nxy, dims)


@wp.func
def _lane_cells(xi: wp.vec3, radius: float, cell_width_inv: float, dims: wp.vec3i, lo: wp.vec3i, lane: int, lanes: int):
    """(nx, nx * ny, q0, q1) of a query box from ``lo``: its x and xy cell counts and the lane's contiguous run
    [q0, q1) of its cells (all of them for one lane)."""
    hi = query_stop(xi, radius, cell_width_inv, dims, lo)
    nx = hi[0] - lo[0] + 1
    nxy = nx * (hi[1] - lo[1] + 1)
    cells = nxy * (hi[2] - lo[2] + 1)
    run = (cells + lanes - 1) // lanes
    q0 = wp.min(lane * run, cells)
    return wp.vec4i(nx, nxy, q0, wp.min(q0 + run, cells))


@wp.func
def _count_cells(
    i: int,
    xi: wp.vec3,
    r2: float,
    q0: int,
    q1: int,
    lo: wp.vec3i,
    nx: int,
    nxy: int,
    dims: wp.vec3i,
    particle_x: wp.array(dtype=wp.vec3),
    cell_start: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
    cell_points: wp.array(dtype=wp.int32),
):
    """Neighbours of i in the query cells [q0, q1)."""
    n = int(0)
    for q in range(q0, q1):
        s = _cell_of(q, lo, nx, nxy, dims)
        first = cell_start[s]
        for k in range(first, first + cell_count[s]):
            j = cell_points[k]
            if is_neighbor(i, j, xi, particle_x[j], r2):
                n += 1
    return n


def _count_neighbors_cells(rows: bool):
    # Row form (a block of lanes per particle, the GPU's small scenes): the query's cells (27 in 3D) cut into
    # contiguous runs, one per lane, the lanes' counts added by a tile sum
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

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
        if wp.static(rows):
            i, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            lanes = int(1)
        xi = particle_x[i]
        lo = query_start(xi, radius, cell_width_inv)
        box = _lane_cells(xi, radius, cell_width_inv, dims, lo, lane, lanes)
        nx, nxy, q0, q1 = box[0], box[1], box[2], box[3]
        n = _count_cells(
            i, xi, radius * radius, q0, q1, lo, nx, nxy, dims, particle_x, cell_start, cell_count, cell_points
        )
        if wp.static(rows):
            n = wp.static(lane_ops.sum)(n)
        if lane == 0:
            neighbor_count[i] = n

    return count_neighbors_cells


def _fill_neighbors_cells(rows: bool, fixed: bool):
    # Row form: the same runs of cells; each lane writes its entries after those of the lanes before it (a tile
    # scan of their counts), so the row is the thread form's entry for entry.  ``fixed``: fill_fixed_neighbors
    # from this grid (row i at fixed_row_start, ``size`` = the width, its length written here), else
    # fill_neighbors (row i at neighbor_start[i] from count -> scan, ``size`` = the list's capacity)
    row_wp = wp if rows else None
    lane_ops = row_ops(rows)  # the form's lane sums (kernels/lanes.py)

    def fill_neighbors_cells(
        particle_x: wp.array(dtype=wp.vec3),
        radius: float,
        cell_width_inv: float,
        dims: wp.vec3i,
        cell_start: wp.array(dtype=wp.int32),
        cell_count: wp.array(dtype=wp.int32),
        cell_points: wp.array(dtype=wp.int32),
        stride: int,
        size: int,
        # outputs (neighbor_start: an input where not fixed)
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
    ):
        if wp.static(rows):
            i, lane = row_wp.tid()
            lanes = wp.static(lane_ops.lanes)()
        else:
            i = wp.tid()
            lane = int(0)
            lanes = int(1)
        xi = particle_x[i]
        r2 = radius * radius
        lo = query_start(xi, radius, cell_width_inv)
        box = _lane_cells(xi, radius, cell_width_inv, dims, lo, lane, lanes)
        nx, nxy, q0, q1 = box[0], box[1], box[2], box[3]
        first, end = fill_row_bounds(i, wp.static(int(fixed)), size, stride, neighbor_start)
        k = first
        n = int(0)  # the row's length
        if wp.static(rows):
            mine = _count_cells(i, xi, r2, q0, q1, lo, nx, nxy, dims, particle_x, cell_start, cell_count, cell_points)
            k += wp.static(lane_ops.scan)(mine, lane) * stride
            if wp.static(fixed):
                n = wp.static(lane_ops.sum)(mine)
            else:
                n = neighbor_count[i]  # count_neighbors_cells'
        for q in range(q0, q1):
            s = _cell_of(q, lo, nx, nxy, dims)
            c0 = cell_start[s]
            for m in range(c0, c0 + cell_count[s]):
                j = cell_points[m]
                if is_neighbor(i, j, xi, particle_x[j], r2):
                    k = append_entry(neighbor_index, k, stride, end, j)
        if wp.static(not rows):
            n = (k - first) / stride
        if lane == 0:
            if wp.static(fixed):
                neighbor_start[i] = first
                neighbor_count[i] = n  # finish_fixed_rows empties it if it did not fit
            elif first + (n - 1) * stride >= end:
                neighbor_count[i] = 0  # a row that does not fit is emptied: later passes never read past the list

    return fill_neighbors_cells


# the rows of count_neighbors / fill_neighbors (kernels/neighbors.py: the same test and append), from this grid
count_neighbors_cells, count_neighbors_cells_plain = row_kernel_pair(_count_neighbors_cells, "count_neighbors_cells")
fill_neighbors_cells, fill_neighbors_cells_plain = row_kernel_pair(
    lambda rows: _fill_neighbors_cells(rows, False), "fill_neighbors_cells"
)
fill_fixed_neighbors_cells, fill_fixed_neighbors_cells_plain = row_kernel_pair(
    lambda rows: _fill_neighbors_cells(rows, True), "fill_fixed_neighbors_cells"
)
