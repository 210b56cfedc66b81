"""A cell grid with ``wp.HashGrid``'s layout and query order, built by kernel launches only
(:mod:`dropsph_warp.kernels.cell_grid`): the neighbour build of a CUDA frame loop, whose conditional body may
not hold ``HashGrid.build``'s host -> device descriptor copy."""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import cell_grid as ck
from .reductions import make_scan


class CellGrid:
    """Points binned into ``dims`` cells of width ``cell_width`` [m] (set by :meth:`build`)."""

    kernel_names = ("bin_points", "array_scan", "scatter_points", "order_cell_points")

    def __init__(self, dim_x: int, dim_y: int, dim_z: int, device: str):
        self.device = device
        self.dims = wp.vec3i(dim_x, dim_y, dim_z)
        cells = dim_x * dim_y * dim_z
        self.cell_count = wp.zeros(cells, dtype=wp.int32, device=device)
        self.cell_start = wp.zeros(cells, dtype=wp.int32, device=device)
        self.cell_cursor = wp.zeros(cells, dtype=wp.int32, device=device)
        self.point_slot = wp.zeros(0, dtype=wp.int32, device=device)
        self.cell_points = wp.zeros(0, dtype=wp.int32, device=device)
        self.cell_scattered = wp.zeros(0, dtype=wp.int32, device=device)  # scatter_points' order (atomic)
        self.cell_width_inv = 0.0
        self._scan = make_scan(device)
        self._scan.reserve(cells)

    def reserve(self, point_count: int) -> None:
        """Size the per-point arrays (outside a capture)."""
        if self.point_slot.shape[0] < point_count:
            self.point_slot = wp.zeros(point_count, dtype=wp.int32, device=self.device)
            self.cell_points = wp.zeros(point_count, dtype=wp.int32, device=self.device)
            self.cell_scattered = wp.zeros(point_count, dtype=wp.int32, device=self.device)

    def build(self, points: wp.array, cell_width: float) -> None:
        """Bin ``points`` into cells of ``cell_width`` [m]: the HashGrid order (by slot, then by index)."""
        n = points.shape[0]
        self.reserve(n)
        self.cell_width_inv = float(np.float32(1.0) / np.float32(cell_width))  # Warp's float32 1 / width
        self.cell_count.zero_()
        self.cell_cursor.zero_()
        d = self.device
        wp.launch(
            ck.bin_points,
            dim=n,
            inputs=[points, self.cell_width_inv, self.dims],
            outputs=[self.point_slot, self.cell_count],
            device=d,
        )
        self._scan.exclusive(self.cell_count, self.cell_start)
        wp.launch(
            ck.scatter_points,
            dim=n,
            inputs=[self.point_slot, self.cell_start],
            outputs=[self.cell_cursor, self.cell_scattered],
            device=d,
        )
        wp.launch(
            ck.order_cell_points,
            dim=n,
            inputs=[self.point_slot, self.cell_start, self.cell_count, self.cell_scattered],
            outputs=[self.cell_points],
            device=d,
        )

    def query_args(self) -> list:
        """The grid's arguments of the ``*_cells`` neighbour kernels, after the radius."""
        return [self.cell_width_inv, self.dims, self.cell_start, self.cell_count, self.cell_points]
