"""Fluid particles sorted into cell order (``numerics.reorder_particles``): spatial neighbours become memory
neighbours, so the per-particle neighbour loops read nearby entries instead of scattering over the arrays as a
splash mixes the particles up.

The key is the Morton (Z-order) index of the particle's support-sized cell (``kernels/reorder.py``); a stable
radix sort on the device gives the permutation; every per-fluid-particle array that lives from one step to the
next (both states and the solver's lagged fields) is gathered through it in place, so CUDA graphs captured
before stay valid; the stable ids follow on the host.  Results change only by summation order (float32).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import reorder as rk

_GATHER = {wp.vec3: rk.gather_vec3, wp.float32: rk.gather_float, wp.int32: rk.gather_int}


class CellReorder:
    """Sorts the fluid particles of ``model`` into Morton order of cells of edge ``model.spec.support_radius``."""

    def __init__(self, model):
        self.model = model
        self.keys = None
        self.values = None
        self.scratch: dict = {}

    def _buffers(self, n: int) -> None:
        d = self.model.device
        if self.keys is None or self.keys.shape[0] < 2 * n:
            self.keys = wp.zeros(2 * n, dtype=wp.int32, device=d)
            self.values = wp.zeros(2 * n, dtype=wp.int32, device=d)
            self.scratch = {}
        for dtype in _GATHER:
            if dtype not in self.scratch or self.scratch[dtype].shape[0] != n:
                self.scratch[dtype] = wp.zeros(n, dtype=dtype, device=d)

    def order(self, particle_x: wp.array) -> wp.array:
        """The permutation (device int32, [fluid_count]): new position k holds old particle order[k]."""
        m = self.model
        n = m.fluid_count
        self._buffers(n)
        h = m.spec.support_radius
        origin = wp.vec3(*(float(v) - 2.0 * h for v in (*m.spec.domain.lower, 0.0)[:3]))
        wp.launch(rk.compute_cell_keys, n, [particle_x, origin, 1.0 / h], [self.keys, self.values], device=m.device)
        wp.utils.radix_sort_pairs(self.keys, self.values, n)
        return self.values[:n]

    def gather(self, array: wp.array, order: wp.array) -> None:
        """array[:n] = array[order] in place (vec3, float32 or int32 arrays of at least fluid_count entries)."""
        n = self.model.fluid_count
        head = array[:n]
        tmp = self.scratch[array.dtype]
        wp.launch(_GATHER[array.dtype], n, [head, order], [tmp], device=self.model.device)
        wp.copy(head, tmp)

    def apply(self, states, lagged: dict) -> np.ndarray | None:
        """Reorder ``states`` (each State's fluid entries) and the ``lagged`` arrays of length fluid_count; returns
        the permutation on the host (for the ids), or None with fewer than two particles."""
        m = self.model
        if m.fluid_count < 2:
            return None
        order = self.order(states[0].particle_x)
        for s in states:
            for a in (s.particle_x, s.particle_v, s.particle_density, s.particle_pressure, s.particle_free_surface):
                self.gather(a, order)
        for a in lagged.values():
            if a is not None and a.shape[0] == m.fluid_count and a.dtype in _GATHER:
                self.gather(a, order)
        return order.numpy().copy()
