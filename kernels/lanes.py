"""How the lanes of a row kernel combine their parts: a block's tile reduction, or the shuffles of one warp.

A row kernel (kernels/params.py) gives each particle ROW_LANES lanes that stride through its neighbour row and
then add (or take the max or min of) their parts.  It comes in two row forms built from one source:

- ``TILES``: ``wp.launch_tiled`` with a block of ROW_LANES threads per particle; the lanes combine through
  ``wp.tile_sum`` / ``tile_max`` / ``tile_min`` / ``tile_scan_exclusive``.  A block of 32 threads leaves an SM
  half empty (it holds at most 32 blocks), and every tile reduction passes through shared memory.
- ``WARPS``: a plain 2D launch ``dim = (particles, ROW_LANES)`` in blocks of WARP_ROWS_BLOCK threads, so a
  particle's lanes are one hardware warp and a block holds several particles; the lanes combine with warp
  shuffles (``__shfl_down_sync``) in the same tree as Warp's own single-warp ``tile_sum`` (offsets 16, 8, 4, 2,
  1, lane 0's sum given to every lane), so a lane sum is the TILES form's own, bit for bit.  (Whole steps: bit for bit
  on an H100 in two of the three GPU test scenes; in the contact-force scene a few coordinates differ by one float32
  ulp after two frames, all from ``compute_ppe_system``, whose compiled arithmetic around the sums differs between the
  forms: benchmarks/row_form_diff.py on an H200, session 28.)  CUDA only:
  its kernels live in a Warp module of their own (``<module>_warps``) that the CPU never builds.

:func:`row_ops` returns a row form's operations, which a kernel calls through ``wp.static(ops.sum)(x)`` inside
its ``if wp.static(rows):`` branches, so one source serves these two forms and the thread-per-particle one
(``THREADS``, one lane, where those branches are not built).  ``ROW_FORM_NAMES``: the forms by the names the
benchmarks' command lines take.
"""

from types import SimpleNamespace

import warp as wp

wp.set_module_options({"enable_backward": False})

THREADS, TILES, WARPS = 0, 1, 2  # row forms: a thread per particle, a tile block per particle, a warp per particle
ROW_FORM_NAMES = {"threads": THREADS, "tiles": TILES, "warps": WARPS}
WARP_ROWS_BLOCK = 256  # threads per block of the WARPS form: 8 particles a block, 2048 threads an SM in 8 blocks

# the value types the row kernels combine: float, int, vec3, mat33 and the contact line's 5-sum (kernels/wetting.py)
vec5 = wp.types.vector(length=5, dtype=float)

# Shuffle tree over the 32 lanes of a warp, per 32-bit word of the value (a scalar, vector or matrix is its
# words in order), then lane 0's result to every lane: Warp's warp_reduce does the same adds for a single-warp
# tile_sum (sum = f(sum, shfl_down(sum, offset)) for offset 16 .. 1), so the WARPS and TILES forms' lane sums agree
# bit for bit.  The host (CPU) branch only lets the module parse there; the WARPS form never runs on the CPU.
_SHUFFLE_REDUCE = """
#if defined(__CUDA_ARCH__)
    auto s = x;
    WORD* w = reinterpret_cast<WORD*>(&s);
    constexpr int words = sizeof(s) / sizeof(WORD);
    for (int offset = 16; offset > 0; offset >>= 1)
        for (int q = 0; q < words; ++q)
            w[q] = OP(w[q], __shfl_down_sync(0xffffffffu, w[q], offset));
    for (int q = 0; q < words; ++q)
        w[q] = __shfl_sync(0xffffffffu, w[q], 0);
    return s;
#else
    return x;
#endif
"""


def _reduce_snippet(word: str, op: str) -> str:
    return _SHUFFLE_REDUCE.replace("WORD", word).replace("OP", op)


@wp.func_native(_reduce_snippet("float", "wp::add"))
def _warp_sum_float(x: float) -> float: ...


@wp.func_native(_reduce_snippet("int", "wp::add"))
def _warp_sum_int(x: int) -> int: ...


@wp.func_native(_reduce_snippet("float", "wp::add"))
def _warp_sum_vec3(x: wp.vec3) -> wp.vec3: ...


@wp.func_native(_reduce_snippet("float", "wp::add"))
def _warp_sum_mat33(x: wp.mat33) -> wp.mat33: ...


@wp.func_native(_reduce_snippet("float", "wp::add"))
def _warp_sum_vec5(x: vec5) -> vec5: ...


@wp.func_native(_reduce_snippet("float", "wp::max"))
def _warp_max_float(x: float) -> float: ...


@wp.func_native(_reduce_snippet("int", "wp::max"))
def _warp_max_int(x: int) -> int: ...


@wp.func_native(_reduce_snippet("float", "wp::min"))
def _warp_min_float(x: float) -> float: ...


@wp.func_native(_reduce_snippet("int", "wp::min"))
def _warp_min_int(x: int) -> int: ...


# Exclusive prefix sum of an int over the warp's lanes (Hillis-Steele with __shfl_up_sync): exact, as any order is.
@wp.func_native(
    """
#if defined(__CUDA_ARCH__)
    int s = x;
    for (int offset = 1; offset < 32; offset <<= 1) {
        int v = __shfl_up_sync(0xffffffffu, s, offset);
        if (lane >= offset)
            s += v;
    }
    return s - x;
#else
    return 0;
#endif
"""
)
def _warp_scan_exclusive_int(x: int, lane: int) -> int: ...


# -- the WARPS form's operations (overloaded on the value's type) -------------------------------------------
@wp.func
def warp_lanes() -> int:
    return 32


@wp.func
def warp_sum(x: float):
    return _warp_sum_float(x)


@wp.func
def warp_sum(x: int):
    return _warp_sum_int(x)


@wp.func
def warp_sum(x: wp.vec3):
    return _warp_sum_vec3(x)


@wp.func
def warp_sum(x: wp.mat33):
    return _warp_sum_mat33(x)


@wp.func
def warp_sum(x: vec5):
    return _warp_sum_vec5(x)


@wp.func
def warp_max(x: float):
    return _warp_max_float(x)


@wp.func
def warp_max(x: int):
    return _warp_max_int(x)


@wp.func
def warp_min(x: float):
    return _warp_min_float(x)


@wp.func
def warp_min(x: int):
    return _warp_min_int(x)


@wp.func
def warp_scan_exclusive(x: int, lane: int):
    return _warp_scan_exclusive_int(x, lane)


# -- the TILES form's operations ----------------------------------------------------------------------------
@wp.func
def tile_lanes() -> int:
    return wp.block_dim()


@wp.func
def tile_lane_sum(x: float):
    return wp.tile_extract(wp.tile_sum(wp.tile(x)), 0)


@wp.func
def tile_lane_sum(x: int):
    return wp.tile_extract(wp.tile_sum(wp.tile(x)), 0)


@wp.func
def tile_lane_sum(x: wp.vec3):
    return wp.tile_extract(wp.tile_sum(wp.tile(x, preserve_type=True)), 0)


@wp.func
def tile_lane_sum(x: wp.mat33):
    return wp.tile_extract(wp.tile_sum(wp.tile(x, preserve_type=True)), 0)


@wp.func
def tile_lane_sum(x: vec5):
    return wp.tile_extract(wp.tile_sum(wp.tile(x, preserve_type=True)), 0)


@wp.func
def tile_lane_max(x: float):
    return wp.tile_extract(wp.tile_max(wp.tile(x)), 0)


@wp.func
def tile_lane_max(x: int):
    return wp.tile_extract(wp.tile_max(wp.tile(x)), 0)


@wp.func
def tile_lane_min(x: float):
    return wp.tile_extract(wp.tile_min(wp.tile(x)), 0)


@wp.func
def tile_lane_min(x: int):
    return wp.tile_extract(wp.tile_min(wp.tile(x)), 0)


@wp.func
def tile_lane_scan_exclusive(x: int, lane: int):
    return wp.tile_extract(wp.tile_scan_exclusive(wp.tile(x)), lane)


_OPS = {
    TILES: SimpleNamespace(
        lanes=tile_lanes, sum=tile_lane_sum, max=tile_lane_max, min=tile_lane_min, scan=tile_lane_scan_exclusive
    ),
    WARPS: SimpleNamespace(lanes=warp_lanes, sum=warp_sum, max=warp_max, min=warp_min, scan=warp_scan_exclusive),
}


def row_ops(form: int) -> SimpleNamespace | None:
    """The lane operations of row form ``form``: for TILES and WARPS ``lanes()`` (the lanes per particle),
    ``sum(x)`` / ``max(x)`` / ``min(x)`` over them (every lane gets the result), ``scan(x, lane)`` (the int sum
    of the lanes before ``lane``); None for THREADS, whose kernels take one lane and never reach these calls (they
    sit in ``if wp.static(rows):`` branches, which Warp does not build for the thread form)."""
    return _OPS.get(int(form))
