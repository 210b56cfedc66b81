"""Neighbour search: wp.HashGrid query into a compact per-step neighbour list (CSR).

count -> exclusive scan (wp.utils.array_scan) -> fill.  Lists hold every particle (fluid or wall)
within the support radius of a fluid particle, the particle itself excluded.  ``brute_force_*`` is
the all-pairs reference the tests compare against.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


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
        if j != i:
            d = xi - particle_x[j]
            if wp.dot(d, d) < r2:
                n += 1
    neighbor_count[i] = n


@wp.kernel
def fill_neighbors(
    grid: wp.uint64,
    particle_x: wp.array(dtype=wp.vec3),
    radius: float,
    neighbor_start: wp.array(dtype=wp.int32),
    capacity: int,
    # outputs
    neighbor_index: wp.array(dtype=wp.int32),
    neighbor_count: wp.array(dtype=wp.int32),
):
    # rows past ``capacity`` are dropped (the graph path checks the total and grows the list)
    i = wp.tid()
    xi = particle_x[i]
    k = neighbor_start[i]
    query = wp.hash_grid_query(grid, xi, radius)
    j = int(0)
    r2 = radius * radius
    while wp.hash_grid_query_next(query, j):
        if j != i:
            d = xi - particle_x[j]
            if wp.dot(d, d) < r2:
                if k < capacity:
                    neighbor_index[k] = j
                k += 1
    if k > capacity:
        neighbor_count[i] = 0  # a row that does not fit is emptied: later passes never read past the list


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
