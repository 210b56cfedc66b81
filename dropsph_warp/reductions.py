"""Scan and dot product that a CUDA conditional graph body can hold (no allocation per call).

On the CPU device the engine keeps ``wp.utils.array_scan`` / ``array_inner`` (a plain loop there, and
Warp's CPU capture has no such restriction); on a GPU it uses these (kernels/reductions.py).
"""

from __future__ import annotations

import warp as wp

from .kernels import reductions as rk


def tile_count(n: int) -> int:
    """How many tiles of REDUCE_TILE elements hold ``n`` values."""
    return (n + rk.REDUCE_TILE - 1) // rk.REDUCE_TILE


class DeviceScan:
    """Exclusive prefix sum of an int32 array into another, with buffers kept between calls."""

    def __init__(self, device: str):
        self.device = device
        self.scanned = wp.zeros(0, dtype=wp.int32, device=device)
        self.tile_totals = wp.zeros(0, dtype=wp.int32, device=device)
        self.tile_offsets = wp.zeros(0, dtype=wp.int32, device=device)

    def reserve(self, n: int) -> None:
        """Size the buffers for ``n`` values (call outside a capture when ``n`` grows)."""
        if self.scanned.shape[0] < n:
            self.scanned = wp.zeros(n, dtype=wp.int32, device=self.device)
        tiles = tile_count(n)
        if self.tile_totals.shape[0] < tiles:
            self.tile_totals = wp.zeros(tiles, dtype=wp.int32, device=self.device)
            self.tile_offsets = wp.zeros(tiles, dtype=wp.int32, device=self.device)

    def exclusive(self, values: wp.array, out: wp.array) -> None:
        """out[i] = sum of values[:i] (int32, same length)."""
        n = values.shape[0]
        if n == 0:
            return
        self.reserve(n)
        tiles = tile_count(n)
        d = self.device
        wp.launch_tiled(
            rk.scan_tiles, dim=tiles, inputs=[values], outputs=[self.scanned, self.tile_totals],
            block_dim=rk.REDUCE_BLOCK, device=d,
        )  # fmt: skip
        # this call's tile totals only (a view; see DeviceDot.__call__)
        wp.launch_tiled(
            rk.scan_tile_totals, dim=1, inputs=[self.tile_totals[:tiles], tiles], outputs=[self.tile_offsets],
            block_dim=rk.REDUCE_BLOCK, device=d,
        )  # fmt: skip
        wp.launch(rk.add_tile_offsets, dim=n, inputs=[self.scanned, self.tile_offsets], outputs=[out], device=d)


class DeviceDot:
    """a . b of two float32 arrays into a one-element array, with the tile sums kept between calls."""

    def __init__(self, device: str):
        self.device = device
        self.tile_sums = wp.zeros(0, dtype=float, device=device)

    def reserve(self, n: int) -> None:
        """Size the buffer for arrays of ``n`` values (call outside a capture when ``n`` grows)."""
        if self.tile_sums.shape[0] < tile_count(n):
            self.tile_sums = wp.zeros(tile_count(n), dtype=float, device=self.device)

    def __call__(self, a: wp.array, b: wp.array, out: wp.array) -> None:
        n = a.shape[0]
        self.reserve(n)
        tiles = tile_count(n)
        d = self.device
        if n == 0:
            out.zero_()
            return
        wp.launch_tiled(
            rk.dot_tiles, dim=tiles, inputs=[a, b], outputs=[self.tile_sums], block_dim=rk.REDUCE_BLOCK, device=d
        )
        # the sum reads REDUCE_TILE tile sums at a time: give it only this call's (a view of ``tiles``, read as zero
        # past its end). The whole buffer holds a longer call's sums past ``tiles`` once n has shrunk (particles left
        # the domain), and until session 23 they were added in: every CG inner product after the frontier impact's
        # R/dx 32 run dropped from 135 to 134 tiles at 1.15 D0/U carried a stale term, its residual stalled at
        # 1.6e-4 and the step guard's retries held dt at a twelfth of its limit for the rest of the run
        wp.launch_tiled(
            rk.sum_tiles, dim=1, inputs=[self.tile_sums[:tiles], tiles], outputs=[out], block_dim=rk.REDUCE_BLOCK,
            device=d,
        )  # fmt: skip


class HostScan:
    """``wp.utils.array_scan`` behind :class:`DeviceScan`'s interface (the CPU device's scan)."""

    def reserve(self, n: int) -> None:
        """Nothing to size."""

    def exclusive(self, values: wp.array, out: wp.array) -> None:
        wp.utils.array_scan(values, out, inclusive=False)


def make_scan(device: str) -> DeviceScan | HostScan:
    """The exclusive scan for ``device``: ``.exclusive(values, out)``, ``.reserve(n)``."""
    if wp.get_device(device).is_cuda:
        return DeviceScan(device)
    return HostScan()


def make_dot(device: str):
    """The dot product for ``device``: ``f(a, b, out)`` writes a . b into the one-element ``out``."""
    if wp.get_device(device).is_cuda:
        return DeviceDot(device)
    return lambda a, b, out: wp.utils.array_inner(a, b, out=out)
