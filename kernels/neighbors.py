"""Neighbour search: wp.HashGrid query into a per-step neighbour list.

count -> exclusive scan (wp.utils.array_scan) -> fill.  Lists hold every particle (fluid or wall)
within the support radius of a fluid particle, the particle itself excluded.  Two layouts of the same
rows, in the same order (so every sum over them is the same, bit for bit), each placed in one of two ways:

- compact (CSR, stride 1): row i is ``index[start[i] : start[i] + count[i]]``.  Best where one thread
  walks one row alone (the CPU) or a block of lanes walks it together (the GPU's row kernels).
- sliced (stride NEIGHBOR_SLICE): the rows of particles i = 32 c .. 32 c + 31 are interleaved, entry m of
  row i at ``start[i] + 32 m``, each slice as wide as its longest row.  A GPU warp of thread kernels then
  reads one contiguous 128-byte line per neighbour step instead of 32 lines ~300 bytes apart (each thread
  streaming its own row thrashes L1 at full occupancy).  The padding is the slice's spread of counts.
- fixed width (either stride): row i starts at a place fixed by i and the list's width W (``fixed_row_start``),
  so one pass builds it, ``fill_fixed_neighbors``: no count pass and no scan.  W is the longest row plus
  headroom (set on the host; ``finish_fixed_rows`` finds the longest row, empties any row that did not fit and
  flags the step, which the caller repeats with a wider list).  The same rows in the same order again; the
  slots past a row's end are padding.

On the CPU device (one thread runs a launch's threads in order anyway) the compact list is built in one
pass, ``build_neighbors_serial``: each row is queried once and appended at a running offset, the same rows
and starts as count -> exclusive scan -> fill with half the grid queries.

``brute_force_*`` is the all-pairs reference the tests compare against.
"""

import warp as wp

from .step import ERROR, ERROR_NEIGHBORS

wp.set_module_options({"enable_backward": False})

NEIGHBOR_SLICE = 32  # rows per slice of the sliced layout: one warp
FINISH_THREADS = 4096  # threads of finish_fixed_rows' grid-stride pass


@wp.func
def is_neighbor(i: int, j: int, xi: wp.vec3, xj: wp.vec3, r2: float):
    """Whether particle j (at xj) is in particle i's list: another particle strictly inside the support."""
    if j == i:
        return False
    d = xi - xj
    return wp.dot(d, d) < r2


@wp.func
def append_entry(neighbor_index: wp.array(dtype=wp.int32), k: int, stride: int, capacity: int, j: int):
    """Write entry j at slot k unless the list is full (entries past ``capacity`` are only counted); the
    row's next slot."""
    if k < capacity:
        neighbor_index[k] = j
    return k + stride


@wp.kernel
def count_neighbors(
    grid: wp.uint64,
    particle_x: wp.array(dtype=wp.vec3),
    radius: float,
    # outputs
    neighbor_count: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    xi = particle_x[i]
    n = int(0)
    query = wp.hash_grid_query(grid, xi, radius)
    j = int(0)
    r2 = radius * radius
    while wp.hash_grid_query_next(query, j):
        if is_neighbor(i, j, xi, particle_x[j], r2):
            n += 1
    neighbor_count[i] = n


@wp.func
def fixed_row_start(i: int, width: int, stride: int):
    """Row i's first slot in the fixed-width layout: rows of ``width`` slots one after another (stride 1), or
    slices of NEIGHBOR_SLICE rows ``width`` entries deep with their rows interleaved (stride NEIGHBOR_SLICE)."""
    if stride == 1:
        return i * width
    return (i / NEIGHBOR_SLICE) * (NEIGHBOR_SLICE * width) + i % NEIGHBOR_SLICE


@wp.func
def fill_row_bounds(i: int, fixed: int, size: int, stride: int, neighbor_start: wp.array(dtype=wp.int32)):
    """(first slot, end) of row i's fill: at its fixed place, ``size`` slots wide (``fixed`` != 0), or at its scanned
    start in a list of ``size`` slots."""
    if fixed != 0:
        first = fixed_row_start(i, size, stride)
        return first, first + size * stride
    return neighbor_start[i], size


def _make_fill_neighbors(fixed: bool):
    # ``fixed``: one pass, row i at its fixed place (``size`` = the width), at most ``size`` entries written and its
    # full length recorded (finish_fixed_rows empties the rows that did not fit and reports the width the list needs);
    # else row i at neighbor_start[i] from count -> scan (``size`` = the list's capacity): a row past it is dropped
    # and emptied (the graph path checks the total and grows the list)
    def fill_neighbors(
        grid: wp.uint64,
        particle_x: wp.array(dtype=wp.vec3),
        radius: float,
        stride: int,
        size: int,
        # outputs (neighbor_start: an input where not fixed)
        neighbor_start: wp.array(dtype=wp.int32),
        neighbor_index: wp.array(dtype=wp.int32),
        neighbor_count: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        xi = particle_x[i]
        first, end = fill_row_bounds(i, wp.static(int(fixed)), size, stride, neighbor_start)
        k = first
        query = wp.hash_grid_query(grid, xi, radius)
        j = int(0)
        r2 = radius * radius
        while wp.hash_grid_query_next(query, j):
            if is_neighbor(i, j, xi, particle_x[j], r2):
                k = append_entry(neighbor_index, k, stride, end, j)
        if wp.static(fixed):
            neighbor_start[i] = first
            neighbor_count[i] = (k - first) / stride
        elif k - stride >= end:
            neighbor_count[i] = 0  # a row that does not fit is emptied: later passes never read past the list

    return fill_neighbors


fill_neighbors = wp.kernel(_make_fill_neighbors(False), name="fill_neighbors")
fill_fixed_neighbors = wp.kernel(_make_fill_neighbors(True), name="fill_fixed_neighbors")


@wp.kernel
def finish_fixed_rows(
    row_count: int,
    width: int,
    padded_rows: int,
    # outputs
    neighbor_count: wp.array(dtype=wp.int32),
    needed: wp.array(dtype=wp.int32),
    flags: wp.array(dtype=wp.int32),
):
    # grid-stride over the rows (launched with FINISH_THREADS threads: a few atomics, not one a row): the
    # longest row gives the slots the layout needs (needed[0] = its length x padded_rows, zeroed before);
    # a row longer than ``width`` was cut short, so it is emptied and the step flagged (flags[ERROR], as
    # step.check_neighbor_capacity flags an overflowing two-pass list)
    t = wp.tid()
    longest = int(0)
    r = t
    while r < row_count:
        c = neighbor_count[r]
        longest = wp.max(longest, c)
        if c > width:
            neighbor_count[r] = 0
        r += FINISH_THREADS
    if longest > 0:
        # in int32: a product past 2^31 - 1 is reported as the largest that fits (the host then refuses the size)
        wp.atomic_max(needed, 0, wp.min(longest, 2147483647 / padded_rows) * padded_rows)
    if longest > width:
        flags[ERROR] = ERROR_NEIGHBORS


@wp.kernel
def build_neighbors_serial(
    grid: wp.uint64,
    particle_x: wp.array(dtype=wp.vec3),
    radius: float,
    row_count: int,
    capacity: int,
    # outputs
    neighbor_start: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
    neighbor_index: wp.array(dtype=wp.int32),
    total: wp.array(dtype=wp.int32),
):
    # launched with dim = 1 on the CPU device: rows in order, each appended at the running offset; a row
    # that does not fit is emptied as in fill_neighbors, and total[0] is what the list needed
    k = int(0)
    r2 = radius * radius
    for i in range(row_count):
        xi = particle_x[i]
        first = k
        query = wp.hash_grid_query(grid, xi, radius)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if is_neighbor(i, j, xi, particle_x[j], r2):
                k = append_entry(neighbor_index, k, 1, capacity, j)
        neighbor_start[i] = first
        neighbor_count[i] = k - first
        if k > capacity:
            neighbor_count[i] = 0
    total[0] = k


@wp.kernel
def size_neighbor_slices(
    neighbor_count: wp.array(dtype=wp.int32),
    row_count: int,
    # outputs
    slice_size: wp.array(dtype=wp.int32),
):
    # entries of slice c: NEIGHBOR_SLICE times its longest row
    c = wp.tid()
    first = c * NEIGHBOR_SLICE
    width = int(0)
    for r in range(first, wp.min(first + NEIGHBOR_SLICE, row_count)):
        width = wp.max(width, neighbor_count[r])
    slice_size[c] = width * NEIGHBOR_SLICE


@wp.kernel
def start_neighbor_slices(
    slice_start: wp.array(dtype=wp.int32),
    # outputs
    neighbor_start: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    neighbor_start[i] = slice_start[i / NEIGHBOR_SLICE] + i % NEIGHBOR_SLICE


@wp.kernel
def brute_force_count_neighbors(
    particle_x: wp.array(dtype=wp.vec3),
    point_count: int,
    radius: float,
    # outputs
    neighbor_count: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    xi = particle_x[i]
    n = int(0)
    r2 = radius * radius
    for j in range(point_count):
        if j != i:
            d = xi - particle_x[j]
            if wp.dot(d, d) < r2:
                n += 1
    neighbor_count[i] = n
