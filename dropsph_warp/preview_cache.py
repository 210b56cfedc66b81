"""``dropsph preview CACHE.usd``: headless PNG frames (and an MP4) of a USD cache's particles and surface mesh.

Reads any cache this package writes (single file or value-clip shot; PointInstancer or Points; with or
without ``/Sim/Surface``) through usd-core and draws each frame with matplotlib's Agg canvas (no display):
an orthographic view from ``azimuth`` / ``elevation`` (degrees, about the stage's up axis; 2D caches are
seen face-on), particles depth-sorted and coloured by a primvar, the mesh as Lambert-shaded triangles
depth-sorted by the painter's algorithm, wall particles grey. The view box is fixed over the frames so a
sequence plays steadily. With ``imageio-ffmpeg`` installed (``pip install dropsph-warp[video]``) the frames
are also encoded as an H.264 MP4. Every file is written atomically.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .io.atomic import atomic_open

__all__ = ["render_cache", "read_preview_frames", "have_video"]


def have_video() -> bool:
    """Whether MP4 encoding is available (the ``imageio-ffmpeg`` package)."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def read_preview_frames(path, frames=None) -> dict:
    """Frames of the cache at ``path`` as numpy data: ``{"fps", "dimension", "up", "solids", "frames": [...]}``;
    each frame: ``frame``, ``time`` [s], ``positions``, ``primvars`` {name: array}, ``mesh`` (dict or None).
    ``frames``: the frame numbers to read (default all)."""
    from pxr import Usd, UsdGeom

    from .io.usd_checks import _find_instancer, open_cache_stage, read_frames, read_mesh

    stage = open_cache_stage(path)
    tcps = stage.GetTimeCodesPerSecond()
    up = str(UsdGeom.GetStageUpAxis(stage))
    solids = None
    prim = stage.GetPrimAtPath("/Sim/Solids")
    if prim and prim.IsA(UsdGeom.Points):
        solids = np.array(UsdGeom.Points(prim).GetPointsAttr().Get(Usd.TimeCode.Default()) or [], np.float32)
    particles = _find_instancer(stage)
    surface = stage.GetPrimAtPath("/Sim/Surface")
    has_mesh = bool(surface) and surface.IsA(UsdGeom.Mesh)
    width = particles.GetWidthsAttr().Get() if isinstance(particles, UsdGeom.Points) else None
    radius = 0.5 * float(width[0]) if width else None
    if radius is None:
        targets = particles.GetPrototypesRel().GetTargets()
        sphere = UsdGeom.Sphere(stage.GetPrimAtPath(targets[0])) if targets else None
        radius = float(sphere.GetRadiusAttr().Get()) if sphere else None
    wanted = None if frames is None else {int(f) for f in frames}
    out = []
    for f in read_frames(path):
        if wanted is not None and f["frame"] not in wanted:
            continue
        mesh = read_mesh(path, f["frame"]) if has_mesh else None
        out.append(
            {
                "frame": f["frame"],
                "time": float(f["frame"]) / tcps,
                "positions": f["positions"],
                "primvars": f["primvars"],
                "velocities": f["velocities"],
                "mesh": mesh,
            }
        )
    meta = dict(stage.GetRootLayer().customLayerData).get("dropsph", {})
    dimension = int(meta.get("dimension", 0)) or (
        2 if all(np.allclose(f["positions"][:, 2], 0.0) for f in out if len(f["positions"])) else 3
    )
    return {"fps": tcps, "dimension": dimension, "up": up, "solids": solids, "radius": radius, "frames": out}


def _camera(azimuth: float, elevation: float, up: str, dimension: int):
    """Right, up and towards-viewer unit vectors of an orthographic camera."""
    if dimension == 2:
        return np.eye(3)[0], np.eye(3)[1], np.eye(3)[2]
    a, e = math.radians(azimuth), math.radians(elevation)
    # Y-up frame: the viewer sits at azimuth a around +Y (a = 0: on +z looking at -z), e above the horizon
    f = np.array([math.sin(a) * math.cos(e), math.sin(e), math.cos(a) * math.cos(e)])
    r = np.array([math.cos(a), 0.0, -math.sin(a)])
    u = np.cross(f, r)
    if up == "Z":  # the same picture for a Z-up stage: world (x, y, z) -> Y-up (x, z, -y)
        m = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        f, r, u = m @ f, m @ r, m @ u
    return r, u, f


def _colour_values(frame: dict, key: str | None):
    if key is None:
        return None
    if key == "speed" and "speed" not in frame["primvars"] and frame["velocities"] is not None:
        return np.linalg.norm(frame["velocities"], axis=1)
    v = frame["primvars"].get(key)
    return None if v is None else np.asarray(v, np.float64).reshape(-1)


def _pick_colour(frames: list[dict], colour: str) -> str | None:
    if colour != "auto":
        return colour
    for key in ("speed", "pressure", "density"):
        if any(_colour_values(f, key) is not None for f in frames):
            return key
    return None


def render_cache(
    path,
    out_dir=None,
    *,
    frames=None,
    every: int = 1,
    show: str = "auto",
    colour: str = "auto",
    azimuth: float = 30.0,
    elevation: float = 25.0,
    size: int = 480,
    mp4: bool | str | os.PathLike = "auto",
    video_fps: float | None = None,
) -> dict:
    """Render frames of the cache at ``path`` to ``out_dir/<stem>.<frame>.png`` (default: ``<stem>_preview``
    beside the cache) and, with imageio-ffmpeg, ``out_dir/<stem>.mp4``.

    frames: frame numbers (default all, thinned to every ``every``-th); show: ``"particles"``, ``"mesh"``,
    ``"both"`` (side by side) or ``"auto"`` (both when the cache has a mesh); colour: a primvar name,
    ``"speed"`` (also from velocities), ``"none"`` or ``"auto"``; size: panel height [px]; mp4: ``"auto"``
    (when imageio-ffmpeg is installed), True (required), False, or a path. Returns ``{"pngs": [...],
    "mp4": path or None}``.
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    path = Path(path)
    data = read_preview_frames(path, frames)
    seq = data["frames"][:: max(1, int(every))]
    if not seq:
        raise ValueError(f"{path}: no frames to preview (asked for {frames})")
    has_mesh = any(f["mesh"] is not None and len(f["mesh"]["faces"]) for f in seq)
    if show == "auto":
        show = "both" if has_mesh else "particles"
    if show not in ("particles", "mesh", "both"):
        raise ValueError(f"show must be particles, mesh, both or auto, got {show!r}")
    if show in ("mesh", "both") and not has_mesh:
        raise ValueError(f"{path}: the cache has no surface mesh /Sim/Surface (write it with output.mesh = true)")
    key = None if colour == "none" else _pick_colour(seq, colour)
    r, u, f = _camera(azimuth, elevation, data["up"], data["dimension"])
    proj = np.stack([r, u])

    # a view box fixed over the sequence: the liquid (particles and mesh) with a margin
    pts = [fr["positions"] for fr in seq if len(fr["positions"])]
    pts += [fr["mesh"]["points"] for fr in seq if fr["mesh"] is not None and len(fr["mesh"]["points"])]
    allp = np.concatenate(pts) if pts else np.zeros((1, 3))
    s2 = allp @ proj.T
    lo, hi = s2.min(axis=0), s2.max(axis=0)
    pad = 0.12 * float(max(hi - lo)) + 1e-9
    lo, hi = lo - pad, hi + pad
    span = hi - lo
    aspect = float(span[1] / span[0]) if span[0] > 0 else 1.0
    aspect = min(max(aspect, 0.5), 1.5)
    radius = data["radius"] or 0.01 * float(max(span))
    vals = [v for fr in seq if (v := _colour_values(fr, key)) is not None and v.size]
    vmin, vmax = (float(np.min(np.concatenate(vals))), float(np.max(np.concatenate(vals)))) if vals else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1.0
    cmap = colormaps["viridis"]
    solids = data["solids"]
    if solids is not None and len(solids):
        # only the wall particles near the liquid, so the plate does not fill the frame
        box_lo, box_hi = allp.min(axis=0) - 6 * radius, allp.max(axis=0) + 6 * radius
        near = np.all((solids >= box_lo) & (solids <= box_hi), axis=1)
        solids = solids[near]

    panels = ["particles", "mesh"] if show == "both" else [show]
    dpi = 100
    height_px = 2 * int(size) // 2
    width_px = 2 * int(round(height_px / aspect * len(panels) / 2)) + (80 if key and "particles" in panels else 0)
    width_px += width_px % 2
    out_dir = Path(out_dir) if out_dir is not None else path.with_name(f"{path.stem}_preview")
    out_dir.mkdir(parents=True, exist_ok=True)
    light = -0.35 * r + 0.55 * u + 0.75 * f
    light /= np.linalg.norm(light)
    pngs, images = [], []
    want_video = have_video() if mp4 == "auto" else bool(mp4)
    for fr in seq:
        fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
        canvas = FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.01, right=0.97, bottom=0.02, top=0.88, wspace=0.04)
        fig.suptitle(f"{path.stem}   frame {fr['frame']}   t = {1e3 * fr['time']:.2f} ms", fontsize=10)
        for k, panel in enumerate(panels):
            ax = fig.add_subplot(1, len(panels), k + 1)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal", adjustable="box")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_facecolor("0.97")
            px_per_m = (height_px * 0.8) / float(span[1])
            if solids is not None and len(solids):
                order = np.argsort(solids @ f)
                q = solids[order] @ proj.T
                ax.scatter(q[:, 0], q[:, 1], s=(2 * radius * px_per_m * 72 / dpi) ** 2, c="0.7", linewidths=0)
            if panel == "particles":
                x = fr["positions"]
                order = np.argsort(x @ f)
                q = x[order] @ proj.T
                c = _colour_values(fr, key)
                kw = {"c": "tab:blue"} if c is None else {"c": c[order], "cmap": cmap, "vmin": vmin, "vmax": vmax}
                sc = ax.scatter(q[:, 0], q[:, 1], s=(2 * radius * px_per_m * 72 / dpi) ** 2, linewidths=0, **kw)
                ax.set_title(f"particles (N = {len(x)})" + (f", colour: {key}" if c is not None else ""), fontsize=8)
                if c is not None:
                    fig.colorbar(sc, ax=ax, shrink=0.75, pad=0.02).ax.tick_params(labelsize=7)
            else:
                m = fr["mesh"]
                tri = m["points"][m["faces"]]
                if len(tri):
                    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                    fn /= np.linalg.norm(fn, axis=1, keepdims=True) + 1e-30
                    order = np.argsort(tri.mean(axis=1) @ f)
                    shade = 0.35 + 0.65 * np.clip(fn[order] @ light, 0.0, 1.0)
                    rgb = np.array([0.25, 0.55, 0.9])[None, :] * shade[:, None] + 0.1 * shade[:, None] ** 8
                    colours = np.clip(rgb, 0.0, 1.0)
                    polys = tri[order] @ proj.T
                    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=0.2))
                ax.set_title(f"surface mesh ({len(m['faces'])} triangles)", fontsize=8)
        png = out_dir / f"{path.stem}.{int(fr['frame']):05d}.png"
        canvas.draw()
        with atomic_open(png, "wb", suffix=".png") as fh:
            fig.savefig(fh, format="png", dpi=dpi)
        pngs.append(png)
        if want_video:
            images.append(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
    video = None
    if want_video and images:
        video = _write_mp4(
            images,
            Path(mp4) if isinstance(mp4, (str, os.PathLike)) and mp4 != "auto" else out_dir / f"{path.stem}.mp4",
            video_fps or min(30.0, data["fps"]),
        )
    return {"pngs": pngs, "mp4": video}


def _write_mp4(images: list[np.ndarray], target: Path, fps: float) -> Path:
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ImportError("MP4 output needs imageio-ffmpeg: pip install dropsph-warp[video]") from exc
    h, w = images[0].shape[:2]
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
    try:
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (w, h), fps=float(fps), codec="libx264", pix_fmt_out="yuv420p", macro_block_size=2
        )
        writer.send(None)
        for im in images:
            writer.send(np.ascontiguousarray(im[:h, :w]))
        writer.close()
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target
