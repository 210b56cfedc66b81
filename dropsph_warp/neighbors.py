"""Per-step neighbour list of the fluid particles (CSR) built from a wp.HashGrid."""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import neighbors as nk


class NeighborList:
    """Neighbours within ``radius`` [m] of each fluid particle, among all particles (fluid and wall).

    ``start[i]``, ``count[i]`` index into ``index``; rebuilt by :meth:`build` every step.
    """

    def __init__(self, radius: float, dimension: int, device: str, grid_dim: int | None = None):
        self.radius = radius
        self.device = device
        g = grid_dim or (128 if dimension == 3 else 512)
        self.grid = wp.HashGrid(g, g, g if dimension == 3 else 1, device=device)
        self.count = wp.zeros(0, dtype=wp.int32, device=device)
        self.start = wp.zeros(0, dtype=wp.int32, device=device)
        self.index = wp.zeros(0, dtype=wp.int32, device=device)
        self.total = 0

    def reserve(self, point_count: int, capacity: int) -> None:
        """Preallocate the grid for ``point_count`` points and the list for ``capacity`` entries (before a
        CUDA graph capture: a captured build may not allocate)."""
        self.grid.reserve(point_count)
        if self.index.shape[0] < capacity:
            self.index = wp.zeros(capacity, dtype=wp.int32, device=self.device)

    def build(self, particle_x: wp.array, fluid_count: int, check=None) -> None:
        """Rebuild the grid over all particles and the lists of the first ``fluid_count`` of them.

        check: None for the host path (reads the total back and grows the list as needed), or
        ``(needed, flags)`` device arrays for a host-sync-free build (graph capture): the list keeps its
        capacity, ``needed[0]`` gets the total and ``flags`` the overflow error, for the caller to grow it.
        """
        if self.count.shape[0] != fluid_count:
            self.count = wp.zeros(fluid_count, dtype=wp.int32, device=self.device)
            self.start = wp.zeros(fluid_count, dtype=wp.int32, device=self.device)
        self.grid.build(particle_x, self.radius)
        wp.launch(
            nk.count_neighbors,
            dim=fluid_count,
            inputs=[self.grid.id, particle_x, self.radius],
            outputs=[self.count],
            device=self.device,
        )
        wp.utils.array_scan(self.count, self.start, inclusive=False)
        if fluid_count == 0:
            self.total = 0
            return
        if check is None:
            last = wp.empty(2, dtype=wp.int32, device=self.device)
            wp.copy(last, self.start, dest_offset=0, src_offset=fluid_count - 1, count=1)
            wp.copy(last, self.count, dest_offset=1, src_offset=fluid_count - 1, count=1)
            tail = last.numpy()
            self.total = int(tail[0] + tail[1])
            if self.index.shape[0] < self.total:
                # 25% headroom so the list is not reallocated every step as a drop spreads.
                self.index = wp.zeros(int(self.total * 1.25) + 16, dtype=wp.int32, device=self.device)
        else:
            from .kernels import step as stk

            needed, flags = check
            wp.launch(
                stk.check_neighbor_capacity,
                dim=1,
                inputs=[self.start, self.count, fluid_count - 1, self.index.shape[0]],
                outputs=[needed, flags],
                device=self.device,
            )
        wp.launch(
            nk.fill_neighbors,
            dim=fluid_count,
            inputs=[self.grid.id, particle_x, self.radius, self.start, self.index.shape[0]],
            outputs=[self.index, self.count],
            device=self.device,
        )

    def as_sets(self) -> list[set[int]]:
        """The lists on the host as one set per fluid particle (for tests)."""
        start, count, index = self.start.numpy(), self.count.numpy(), self.index.numpy()
        return [set(index[s : s + c].tolist()) for s, c in zip(start, count, strict=True)]


def brute_force_neighbors(points: np.ndarray, query_count: int, radius: float) -> list[set[int]]:
    """All-pairs reference on the host: neighbours of the first ``query_count`` points, self excluded."""
    p = np.asarray(points, dtype=np.float32)
    out = []
    for i in range(query_count):
        d = p - p[i]
        close = np.nonzero(np.einsum("ij,ij->i", d, d) < np.float32(radius) ** 2)[0]
        out.append(set(close.tolist()) - {i})
    return out
