"""Per-step neighbour list of the fluid particles built from a wp.HashGrid (compact or sliced rows)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .cell_grid import CellGrid
from .kernels import cell_grid as ck
from .kernels import neighbors as nk
from .reductions import make_scan


def neighbor_kernel_names(
    sliced: bool, serial: bool = False, cell_grid: bool = False, fixed_width: bool = False
) -> tuple[str, ...]:
    """The kernels a list build launches, in order, for the compact (False) or sliced (True) layout;
    ``serial``: the CPU device's one-pass compact build; ``cell_grid``: from a :class:`CellGrid`;
    ``fixed_width``: the one-pass fixed-width build (the GPU's)."""
    if serial and not sliced and not cell_grid:
        return ("build_neighbors_serial",)
    suffix = "_cells" if cell_grid else ""
    grid = CellGrid.kernel_names if cell_grid else ()
    if fixed_width:
        return (*grid, "fill_fixed_neighbors" + suffix, "finish_fixed_rows")
    count, fill = "count_neighbors" + suffix, "fill_neighbors" + suffix
    if sliced:
        return (*grid, count, "size_neighbor_slices", "array_scan", "start_neighbor_slices", fill)
    return (*grid, count, "array_scan", fill)


def grid_dim_for(spec) -> int:
    """Hash-grid cells per axis for a scene: enough cells of the support radius to cover the domain and the
    wall layers around it without two cells of the domain sharing a table slot, at most 128 (3D) / 512 (2D)
    (beyond that cells alias, which only adds candidates).  A smaller table is cleared faster every build
    (128^3 cells are 16 MB); the rows and their order do not depend on it."""
    h = spec.support_radius
    extent = max(u - lo for u, lo in zip(spec.domain.upper, spec.domain.lower, strict=True)) + 4.0 * h
    cap = 128 if spec.dimension == 3 else 512
    return max(3, min(int(np.ceil(extent / h)) + 1, cap))


INT32_MAX = 2**31 - 1


class NeighborList:
    """Neighbours within ``radius`` [m] of each fluid particle, among all particles (fluid and wall).

    Entry m of row i is ``index[start[i] + m * stride]`` for m < ``count[i]``; rebuilt by :meth:`build`
    every step.  ``sliced=False``: compact rows (CSR, stride 1); ``sliced=True``: rows interleaved in
    slices of ``NEIGHBOR_SLICE`` (stride 32, for the GPU's thread kernels; kernels/neighbors.py).  Both
    hold the same rows in the same order.  Kernels read the stride from ``SphParams.neighbor_stride``.
    On the CPU device compact rows are built in one pass (``serial``, None = on the CPU: the same rows and
    starts, half the grid queries).  ``fixed_width`` (where the build is not serial): each row at a place
    fixed by its index and the list's width (the longest row plus headroom), so one pass builds it with no
    count pass and no scan; the same rows in the same order.  ``grid_dim``: hash-grid cells per axis (default
    128 in 3D, 512 in 2D; any size of at least 3 gives the same rows in the same order, a small one a smaller
    table to clear every build).
    """

    def __init__(
        self,
        radius: float,
        dimension: int,
        device: str,
        grid_dim: int | None = None,
        sliced: bool = False,
        serial: bool | None = None,
        cell_grid: bool = False,
        fixed_width: bool = False,
    ):
        self.radius = radius
        self.fixed_width = fixed_width
        self.device = device
        self.sliced = sliced
        self.row_kernels = False  # the CellGrid build as row kernels (a block of lanes per particle; set by the solver)
        self._row_build = None  # None: not yet checked against the thread form; then whether it matched
        self._serial = wp.get_device(device).is_cpu if serial is None else serial
        self._total = wp.zeros(1, dtype=wp.int32, device=device)  # the serial build's entry count
        self._needed = wp.zeros(1, dtype=wp.int32, device=device)  # the fixed-width build's (host path)
        from .kernels import step as stk

        self._flags = wp.zeros(stk.FLAG_COUNT, dtype=wp.int32, device=device)  # finish_fixed_rows' (host path)
        self.slice_size = wp.zeros(0, dtype=wp.int32, device=device)
        self.slice_start = wp.zeros(0, dtype=wp.int32, device=device)
        g = grid_dim or (128 if dimension == 3 else 512)
        self.cell_grid = cell_grid
        dims = (g, g, g if dimension == 3 else 1)
        self.grid = CellGrid(*dims, device=device) if cell_grid else wp.HashGrid(*dims, device=device)
        self.count = wp.zeros(0, dtype=wp.int32, device=device)
        self.start = wp.zeros(0, dtype=wp.int32, device=device)
        self.index = wp.zeros(0, dtype=wp.int32, device=device)
        self.total = 0  # entries in use (the sliced layout's padding included)
        # wp.utils.array_scan on the CPU; on a GPU an allocation-free scan (a captured frame loop holds it)
        self._scan = make_scan(device)

    @property
    def serial(self) -> bool:
        """Whether :meth:`build` runs the one-pass compact build (default: on the CPU device; a launch of one
        thread, so never on a GPU)."""
        return self._serial and not self.sliced and not self.cell_grid

    @property
    def fixed(self) -> bool:
        """Whether :meth:`build` runs the one-pass fixed-width build."""
        return self.fixed_width and not self.serial

    def check_kernel_name(self) -> str | None:
        """The kernel that checks the list's capacity in a host-sync-free build (None: the build's own)."""
        if self.fixed:
            return None  # finish_fixed_rows, in kernel_names()
        return "check_neighbor_total" if self.serial else "check_neighbor_capacity"

    def padded_rows(self, fluid_count: int) -> int:
        """Rows of the fixed-width layout: ``fluid_count``, whole slices of NEIGHBOR_SLICE when sliced."""
        if not self.sliced:
            return fluid_count
        return (fluid_count + nk.NEIGHBOR_SLICE - 1) // nk.NEIGHBOR_SLICE * nk.NEIGHBOR_SLICE

    def width(self, fluid_count: int) -> int:
        """Slots a row has in the fixed-width layout for ``fluid_count`` rows (what the list's size allows)."""
        rows = self.padded_rows(fluid_count)
        return self.index.shape[0] // rows if rows > 0 else 0

    @property
    def stride(self) -> int:
        """Distance in ``index`` between consecutive entries of one row."""
        return nk.NEIGHBOR_SLICE if self.sliced else 1

    def slots_in_use(self) -> int:
        """Entries the latest build laid out, padding included (read from the device: also after a graph
        replay, which does not update ``total``)."""
        if self.fixed:
            count = self.count.numpy()
            return int(count.max(initial=0)) * self.padded_rows(count.shape[0])
        sizes, offsets = self._extents()
        if sizes.shape[0] == 0:
            return 0
        last = wp.empty(2, dtype=wp.int32, device=self.device)
        wp.copy(last, offsets, dest_offset=0, src_offset=sizes.shape[0] - 1, count=1)
        wp.copy(last, sizes, dest_offset=1, src_offset=sizes.shape[0] - 1, count=1)
        tail = last.numpy()
        return int(tail[0] + tail[1])

    def _extents(self) -> tuple[wp.array, wp.array]:
        """Entries per unit of the layout and their exclusive scan: per slice when sliced, else per row."""
        return (self.slice_size, self.slice_start) if self.sliced else (self.count, self.start)

    def kernel_names(self) -> list[str]:
        """What :meth:`build` launches, in order (the step plan's names)."""
        return list(neighbor_kernel_names(self.sliced, self.serial, self.cell_grid, self.fixed))

    def reserve(self, point_count: int, capacity: int) -> None:
        """Preallocate the grid for ``point_count`` points and the list for ``capacity`` entries (before a
        CUDA graph capture: a captured build may not allocate)."""
        self.grid.reserve(point_count)
        if self.index.shape[0] < capacity:
            self._allocate(capacity)

    def reserve_rows(self, fluid_count: int) -> None:
        """Size the per-row arrays (and the sliced layout's per-slice ones) for ``fluid_count`` rows; called
        by :meth:`build`, and before a graph capture (a captured frame loop may not allocate)."""
        if self.count.shape[0] != fluid_count:
            self.count = wp.zeros(fluid_count, dtype=wp.int32, device=self.device)
            self.start = wp.zeros(fluid_count, dtype=wp.int32, device=self.device)
        slices = (fluid_count + nk.NEIGHBOR_SLICE - 1) // nk.NEIGHBOR_SLICE
        if self.sliced and self.slice_size.shape[0] != slices:
            self.slice_size = wp.zeros(slices, dtype=wp.int32, device=self.device)
            self.slice_start = wp.zeros(slices, dtype=wp.int32, device=self.device)
        self._scan.reserve(fluid_count)

    def build(self, particle_x: wp.array, fluid_count: int, check=None) -> None:
        """Rebuild the grid over all particles and the lists of the first ``fluid_count`` of them.

        check: None for the host path (reads the total back and grows the list as needed), or
        ``(needed, flags)`` device arrays for a host-sync-free build (graph capture): the list keeps its
        capacity, ``needed[0]`` gets the total and ``flags`` the overflow error, for the caller to grow it.
        """
        self.reserve_rows(fluid_count)
        self.grid.build(particle_x, self.radius)
        if self.serial:
            self._build_serial(particle_x, fluid_count, check)
            return
        if self.fixed:
            self._build_fixed(particle_x, fluid_count, check)
            return
        if self.cell_grid:
            count_kernel, grid_args = ck.count_neighbors_cells, self.grid.query_args()
            inputs = [particle_x, self.radius, *grid_args]
        else:
            count_kernel, grid_args = nk.count_neighbors, None
            inputs = [self.grid.id, particle_x, self.radius]
        self._launch(count_kernel, fluid_count, inputs, [self.count])
        if self.sliced:
            self._slice_offsets(fluid_count)
        else:
            self._scan.exclusive(self.count, self.start)
        if fluid_count == 0:
            self.total = 0
            return
        if check is None:
            self.total = self.slots_in_use()
            self._fit(self.total)
        else:
            from .kernels import step as stk

            needed, flags = check
            sizes, offsets = self._extents()
            wp.launch(
                stk.check_neighbor_capacity,
                dim=1,
                inputs=[offsets, sizes, sizes.shape[0] - 1, self.index.shape[0]],
                outputs=[needed, flags],
                device=self.device,
            )
        self._fill(particle_x, fluid_count, self.index.shape[0], fixed=False)

    def _fill(self, particle_x: wp.array, fluid_count: int, size: int, fixed: bool) -> None:
        """The fill pass from this list's grid: rows at their scanned starts in a list of ``size`` slots, or
        (``fixed``) at fixed places ``size`` slots wide."""
        if self.cell_grid:
            kernel = ck.fill_fixed_neighbors_cells if fixed else ck.fill_neighbors_cells
            inputs = [particle_x, self.radius, *self.grid.query_args()]
        else:
            kernel = nk.fill_fixed_neighbors if fixed else nk.fill_neighbors
            inputs = [self.grid.id, particle_x, self.radius]
        self._launch(kernel, fluid_count, [*inputs, self.stride, size], [self.start, self.index, self.count])

    def _build_fixed(self, particle_x: wp.array, fluid_count: int, check) -> None:
        """The one-pass build (fill at fixed places, then finish_fixed_rows). Host path: read the width the
        rows needed back and, if the list was too narrow (the first build: it has no width yet), widen it and
        fill again. Graph path (``check`` = (needed, flags)): the rows that did not fit are emptied, needed[0]
        gets the slots the layout needs and flags the overflow error, for the caller to widen the list."""
        if fluid_count == 0:
            self.total = 0
            return
        rows = self.padded_rows(fluid_count)
        needed, flags = (self._needed, self._flags) if check is None else check
        for _attempt in range(2):
            width = self.width(fluid_count)
            self._fill(particle_x, fluid_count, width, fixed=True)
            needed.zero_()
            wp.launch(
                nk.finish_fixed_rows,
                dim=min(fluid_count, nk.FINISH_THREADS),
                inputs=[fluid_count, width, rows],
                outputs=[self.count, needed, flags],
                device=self.device,
            )
            if check is not None:
                return
            self.total = int(needed.numpy()[0])
            if not self._fit(self.total, rows=rows):
                return
        raise RuntimeError(f"neighbour list: {self.total} slots needed after widening to {self.index.shape[0]}")

    def _launch(self, kernel, n: int, inputs: list, outputs: list) -> None:
        """A list-building kernel: the CellGrid's in row form when ``row_kernels`` (they have one, and it has not
        failed :meth:`check_row_build`), else the thread form."""
        from .pressure_solvers import launch_rows

        launch_rows(kernel, n, inputs, outputs, self.device, self._rows_in_use())

    def _rows_in_use(self) -> int:
        # the row form (kernels/lanes.py) of the passes, or THREADS
        return self.row_kernels if self.cell_grid and self._row_build is not False else False

    def check_row_build(self, particle_x: wp.array, fluid_count: int) -> bool:
        """Build the lists once with the CellGrid's row kernels and once with its thread kernels (host path, outside
        any capture) and keep the row kernels only if the two agree entry for entry; a mismatch warns and falls back
        to the thread kernels for good. Returns whether the row kernels are in use; a no-op after the first call or
        without row kernels. (The row form's lanes exist only on a GPU: on the CPU a block is one lane.)"""
        if not (self.row_kernels and self.cell_grid) or self._row_build is not None:
            return self._rows_in_use()
        self._row_build = True
        self.build(particle_x, fluid_count)
        rows = [a.numpy().copy() for a in (self.start, self.count)] + [self.entries()]
        self._row_build = False
        self.build(particle_x, fluid_count)
        threads = [a.numpy() for a in (self.start, self.count)] + [self.entries()]
        self._row_build = all(np.array_equal(r, t) for r, t in zip(rows, threads, strict=True))
        if not self._row_build:
            import warnings

            warnings.warn(
                f"the CellGrid neighbour build's row kernels gave other lists than its thread kernels on "
                f"{self.device}; using the thread kernels",
                RuntimeWarning,
                stacklevel=2,
            )
        return self._row_build

    def _fit(self, total: int, rows: int | None = None) -> bool:
        """Grow the list to hold ``total`` entries, if it cannot; True if it grew (host path only). ``rows``: the
        fixed-width layout's rows (``total`` is then the longest row times them)."""
        if self.index.shape[0] >= total:
            return False
        if rows is not None:
            # rows 1/8 + 4 slots longer than the longest (a row gains a few neighbours a step at most)
            longest = total // rows
            self._allocate(rows * (longest + longest // 8 + 4))
            return True
        # 25% headroom so the list is not reallocated every step as a drop spreads.
        self._allocate(int(total * 1.25) + 16)
        return True

    def _allocate(self, slots: int) -> None:
        """A list of ``slots`` entries; the kernels address it with int32 slots (and the fixed-width check multiplies
        the longest row by the rows in int32), so at most 2^31 - 1 of them."""
        if slots > INT32_MAX:
            raise RuntimeError(
                f"neighbour list: {slots} slots needed, more than the int32 slot index allows ({INT32_MAX}); "
                f"{self.count.shape[0]} rows of the {'fixed-width' if self.fixed else 'compact'} layout"
            )
        self.index = wp.zeros(slots, dtype=wp.int32, device=self.device)

    def _build_serial(self, particle_x: wp.array, fluid_count: int, check) -> None:
        def run():
            wp.launch(
                nk.build_neighbors_serial,
                dim=1,
                inputs=[self.grid.id, particle_x, self.radius, fluid_count, self.index.shape[0]],
                outputs=[self.start, self.count, self.index, self._total if check is None else check[0]],
                device=self.device,
            )

        run()
        if check is None:
            self.total = int(self._total.numpy()[0])
            if self._fit(self.total):
                run()
        else:
            from .kernels import step as stk

            needed, flags = check
            capacity = self.index.shape[0]
            wp.launch(stk.check_neighbor_total, dim=1, inputs=[needed, capacity], outputs=[flags], device=self.device)

    def as_sets(self) -> list[set[int]]:
        """The lists on the host as one set per fluid particle (for tests)."""
        return [set(row.tolist()) for row in self.rows()]

    def entries(self) -> np.ndarray:
        """Every row's entries on the host, row after row (padding left out)."""
        start, count, index = self.start.numpy(), self.count.numpy(), self.index.numpy()
        if count.shape[0] == 0:
            return np.zeros(0, dtype=np.int32)
        m = np.arange(int(count.max(initial=0)))
        slots = start[:, None] + self.stride * m[None, :]
        return index[slots[m[None, :] < count[:, None]]]

    def rows(self) -> list[np.ndarray]:
        """The lists on the host as one array per fluid particle, in list order (for tests)."""
        start, count, index, s = self.start.numpy(), self.count.numpy(), self.index.numpy(), self.stride
        return [index[b : b + c * s : s] for b, c in zip(start, count, strict=True)]

    def _slice_offsets(self, fluid_count: int) -> None:
        """Sliced layout: per-slice sizes, their exclusive scan, and each row's start (on the device)."""
        slices = self.slice_size.shape[0]  # sized by reserve_rows
        if slices == 0:
            return
        wp.launch(
            nk.size_neighbor_slices,
            dim=slices,
            inputs=[self.count, fluid_count],
            outputs=[self.slice_size],
            device=self.device,
        )
        self._scan.exclusive(self.slice_size, self.slice_start)
        wp.launch(
            nk.start_neighbor_slices,
            dim=fluid_count,
            inputs=[self.slice_start],
            outputs=[self.start],
            device=self.device,
        )


def brute_force_neighbors(points: np.ndarray, query_count: int, radius: float) -> list[set[int]]:
    """All-pairs reference on the host: neighbours of the first ``query_count`` points, self excluded."""
    p = np.asarray(points, dtype=np.float32)
    out = []
    for i in range(query_count):
        d = p - p[i]
        close = np.nonzero(np.einsum("ij,ij->i", d, d) < np.float32(radius) ** 2)[0]
        out.append(set(close.tolist()) - {i})
    return out
