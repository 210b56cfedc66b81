"""Headless PNG previews of simulation frames (matplotlib, Agg; optional ``viz`` extra).

matplotlib is imported inside :func:`render_preview` only, so the package works without it.  The figure
is drawn with ``matplotlib.figure.Figure`` on an Agg canvas: no pyplot, no display, and no change to
the global backend of an interactive session that imported pyplot already.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .io.atomic import atomic_open

__all__ = ["render_preview"]


def _import_matplotlib():
    try:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import EllipseCollection
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is installed in the test environment
        raise ImportError(
            "render_preview needs matplotlib: pip install dropsph-warp[viz]  (or: pip install matplotlib)"
        ) from exc
    return matplotlib, Figure, FigureCanvasAgg, EllipseCollection


def _colour_key(frames: list[dict[str, Any]]) -> str | None:
    for key in ("pressure", "speed"):
        if any(f.get(key) is not None for f in frames):
            return key
    return None


def _slab(p: np.ndarray, dimension: int, dx: float, zc: float | None) -> np.ndarray:
    """Mask of the particles drawn in the side view: all in 2D, |z - zc| < 2 dx in 3D."""
    if dimension == 2 or p.shape[0] == 0:
        return np.ones(p.shape[0], dtype=bool)
    if zc is None:
        zc = float(np.mean(p[:, 2]))
    return np.abs(p[:, 2] - zc) < 2.0 * dx


def render_preview(
    frames: list[dict[str, Any]],
    path: str | os.PathLike,
    *,
    dimension: int,
    dx: float,
    wall_point=None,
    wall_normal=None,
    title: str = "",
    scatter3d: bool = False,
    panel_size: float = 3.2,
    dpi: int = 110,
    cmap: str = "viridis",
) -> Path:
    """Draw a row of panels, one per frame, and write them to ``path`` as a PNG (atomically).

    frames: dicts with ``"time"`` [s], ``"positions"`` (N, 3) [m] of the fluid, optional
    ``"pressure"`` [Pa] or ``"speed"`` [m/s] (N,) for colour (one shared colour scale; pressure wins
    if both are given), optional ``"solid_positions"`` (M, 3) [m] drawn grey.
    2D: the x-y plane.  3D: a side view (x-y) of the slab |z - z_c| < 2 dx, z_c the fluid's mean z of
    that frame (solids cut with the same slab); ``scatter3d=True`` adds a second row of 3D scatters.
    Particles are drawn as discs of diameter dx in data units, equal aspect, one shared view box, the
    time in ms in each panel title.  A wall (``wall_point`` on its surface, ``wall_normal`` into the
    fluid) is drawn as a line in the x-y plane with the solid side shaded.
    """
    matplotlib, Figure, FigureCanvasAgg, EllipseCollection = _import_matplotlib()
    if not frames:
        raise ValueError("render_preview needs at least one frame")
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    path = Path(path)
    key = _colour_key(frames)

    # what is drawn per frame, and the shared view box / colour range
    views = []
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    cvals = []
    for f in frames:
        p = np.asarray(f["positions"], dtype=np.float64).reshape(-1, 3)
        zc = float(np.mean(p[:, 2])) if p.shape[0] else 0.0
        mf = _slab(p, dimension, dx, zc)
        c = f.get(key) if key else None
        c = None if c is None else np.asarray(c, dtype=np.float64).reshape(-1)
        sp = f.get("solid_positions")
        sp = np.zeros((0, 3)) if sp is None else np.asarray(sp, dtype=np.float64).reshape(-1, 3)
        ms = _slab(sp, dimension, dx, zc) if sp.shape[0] else np.zeros(0, dtype=bool)
        views.append((p, mf, c, sp, ms))
        if np.any(mf):
            lo = np.minimum(lo, p[mf, :2].min(axis=0))
            hi = np.maximum(hi, p[mf, :2].max(axis=0))
        if c is not None and c.shape[0] == p.shape[0] and np.any(mf):
            cvals.append(c[mf])
    if not np.all(np.isfinite(lo)):
        lo, hi = np.zeros(2), np.full(2, dx)
    margin = 0.08 * float(np.max(hi - lo)) + 2.0 * dx
    lo, hi = lo - margin, hi + margin
    vmin = vmax = None
    if cvals:
        allc = np.concatenate(cvals)
        allc = allc[np.isfinite(allc)]
        if allc.size:
            vmin, vmax = float(np.min(allc)), float(np.max(allc))
            if vmax <= vmin:
                vmax = vmin + 1.0

    nrow = 2 if (scatter3d and dimension == 3) else 1
    ncol = len(frames)
    aspect = min(max(float((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-300)), 0.4), 2.5)
    width = panel_size * ncol + (0.9 if vmin is not None else 0.0)
    fig = Figure(figsize=(width, panel_size * nrow * aspect + 0.7), dpi=dpi)
    FigureCanvasAgg(fig)
    if title:
        fig.suptitle(title)
    mappable = None
    side_axes = []
    cm = matplotlib.colormaps[cmap]

    wall = None
    if wall_point is not None and wall_normal is not None:
        wp = np.asarray(wall_point, dtype=np.float64).reshape(-1)[:2]
        wn = np.asarray(wall_normal, dtype=np.float64).reshape(-1)[:2]
        if np.linalg.norm(wn) > 0:
            wall = (wp, wn / np.linalg.norm(wn))

    for j, (f, (p, mf, c, sp, ms)) in enumerate(zip(frames, views, strict=True)):
        ax = fig.add_subplot(nrow, ncol, j + 1)
        side_axes.append(ax)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        t_ms = 1e3 * float(f.get("time", 0.0))
        label = f"t = {t_ms:.1f} ms" + ("" if dimension == 2 else "  (|z-z_c|<2dx)")
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
        if wall is not None:
            wp, wn = wall
            tvec = np.array([-wn[1], wn[0]])
            span = 4.0 * float(np.max(hi - lo))
            a, b = wp - span * tvec, wp + span * tvec
            far = -span * wn
            ax.fill(
                [a[0], b[0], b[0] + far[0], a[0] + far[0]],
                [a[1], b[1], b[1] + far[1], a[1] + far[1]],
                color="0.85",
                zorder=0,
            )
            ax.plot([a[0], b[0]], [a[1], b[1]], color="0.3", lw=1.2, zorder=1)
        if sp.shape[0] and np.any(ms):
            ax.add_collection(
                EllipseCollection(
                    dx,
                    dx,
                    0.0,
                    units="xy",
                    offsets=sp[ms, :2],
                    offset_transform=ax.transData,
                    facecolors="0.6",
                    edgecolors="none",
                    zorder=2,
                )
            )
        if np.any(mf):
            coll = EllipseCollection(
                dx,
                dx,
                0.0,
                units="xy",
                offsets=p[mf, :2],
                offset_transform=ax.transData,
                zorder=3,
                edgecolors="none",
            )
            if c is not None and c.shape[0] == p.shape[0] and vmin is not None:
                coll.set_array(c[mf])
                coll.set_cmap(cm)
                coll.set_clim(vmin, vmax)
                mappable = coll
            else:
                coll.set_facecolor("tab:blue")
            ax.add_collection(coll)
        ax.text(0.02, 0.02, f"N={p.shape[0]}", transform=ax.transAxes, fontsize=7, color="0.3")
        if nrow == 2:
            ax3 = fig.add_subplot(nrow, ncol, ncol + j + 1, projection="3d")
            step = max(1, p.shape[0] // 20000)
            q = p[::step]
            kw: dict[str, Any] = {"s": 1.0, "depthshade": False}
            if c is not None and c.shape[0] == p.shape[0] and vmin is not None:
                kw.update(c=c[::step], cmap=cm, vmin=vmin, vmax=vmax)
            # the x-z plane is the floor of the 3D view, y (up in the side view) is vertical
            ax3.scatter(q[:, 0], q[:, 2], q[:, 1], **kw)
            ax3.set_xlabel("x", fontsize=7)
            ax3.set_ylabel("z", fontsize=7)
            ax3.set_zlabel("y", fontsize=7)
            ax3.tick_params(labelsize=6)
            try:
                ax3.set_box_aspect((np.ptp(q[:, 0]) or 1.0, np.ptp(q[:, 2]) or 1.0, np.ptp(q[:, 1]) or 1.0))
            except (AttributeError, ValueError):
                pass
    if mappable is not None:
        cb = fig.colorbar(mappable, ax=side_axes, shrink=0.8, pad=0.02)
        cb.set_label({"pressure": "pressure [Pa]", "speed": "speed [m/s]"}[key], fontsize=8)
        cb.ax.tick_params(labelsize=7)

    with atomic_open(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    return path
