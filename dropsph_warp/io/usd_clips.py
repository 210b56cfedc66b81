"""Long caches: one USD file per frame, stitched into a small shot file with value clips.

Files written for ``path = out/drop.usdc`` by :class:`UsdClipCacheWriter`::

    out/drop.usdc                   the shot: stage metadata, sublayers below, clips on /Sim (what users open)
    out/drop.static.usdc            what never changes: /Sim/Solids points, prototypes, static_writers' prims
    out/drop.topology.usdc          UsdUtils' stitched union of the frames' prims and attributes
    out/drop.manifest.usdc          the clip manifest (which attributes the clips carry)
    out/drop.clips/drop.00000042.usdc  one frame: startTimeCode = endTimeCode = 42, a complete stage of its own

Why: a single-file cache is built in memory and grows with every frame; here each frame is authored on a
fresh stage, exported and dropped, so the writer's memory stays flat over thousands of frames (measured in
``benchmarks/bench_usd_clips.py``). Readers load clip files lazily.

Crash safety: after every completed frame the frame file is exported to a temporary name, fsynced and
renamed into place, then the shot is re-stitched (``UsdUtils`` stitching) and renamed into place after the
topology and manifest. A run killed at any instant therefore leaves every completed frame as a valid file
and a shot file that opens in usd-core and covers the frames completed before the last stitch (topology
and manifest only ever grow, so a new topology under an old shot is harmless). Consecutive frames are
stitched as template clips (the shot names the frame files by a ``#`` pattern and a frame range), so
re-stitching costs the same at every frame. ``resume=True`` keeps the frame files of an earlier run and
lets a restarted run continue: frames from the first one added again are replaced.
"""

from __future__ import annotations

import os
import pathlib
import re

from pxr import Sdf, Usd, UsdGeom, UsdUtils

from .usd_cache import SIM_PATH, UsdCacheWriter, _export_atomic

__all__ = ["UsdClipCacheWriter", "clip_paths"]

_DIGITS = 8  # frame numbers in file names (output.frames <= 10 000 000), '#' padding of the template path


def clip_paths(path) -> dict[str, pathlib.Path]:
    """The files of the clip cache whose shot file is ``path``: shot, static, topology, manifest, clips (dir)."""
    p = pathlib.Path(path)
    stem, ext = p.stem, p.suffix
    return {
        "shot": p,
        "static": p.with_name(f"{stem}.static{ext}"),
        "topology": p.with_name(UsdUtils.GenerateClipTopologyName(p.name)),
        "manifest": p.with_name(UsdUtils.GenerateClipManifestName(p.name)),
        "clips": p.with_name(f"{stem}.clips"),
    }


class UsdClipCacheWriter(UsdCacheWriter):
    """A :class:`~dropsph_warp.io.usd_cache.UsdCacheWriter` that writes one file per frame (value clips).

    Same arguments and ``add_frame`` as the single-file writer, plus ``resume`` and ``stitch`` (``"auto"``:
    template clips whenever the frames are consecutive; ``"list"``: always ``UsdUtils.StitchClips`` over every
    file, whose cost grows with the frame count, kept for comparison). Frame files are always
    binary crate files (``.usdc``, whatever the shot's extension); the shot, static, topology and manifest
    layers take the extension of ``path``. Unlike the single-file writer, frames are on disk as soon as
    :meth:`add_frame` returns: an exception inside ``with`` (or :meth:`discard`) keeps the completed frames
    and their shot, which is the point of this layout.
    """

    layout = "clips"

    def __init__(self, path, fps, particle_radius, *, resume: bool = False, stitch: str = "auto", **kwargs):
        if stitch not in ("auto", "list"):
            raise ValueError(f"stitch must be 'auto' (template clips for consecutive frames) or 'list', got {stitch!r}")
        self._stitch_mode = stitch
        self._resume = bool(resume)
        self._topology = None  # (topology, manifest) layers once stitched for consecutive frames
        super().__init__(path, fps, particle_radius, **kwargs)

    # ------------------------------------------------------------------ files
    def _frame_file(self, frame: int) -> pathlib.Path:
        return self._files["clips"] / f"{self._path.stem}.{frame:0{_DIGITS}d}.usdc"

    def _existing_frames(self) -> dict[int, pathlib.Path]:
        pattern = re.compile(rf"^{re.escape(self._path.stem)}\.(-?\d+)\.usdc$")
        found = {}
        if self._files["clips"].is_dir():
            for f in self._files["clips"].iterdir():
                m = pattern.match(f.name)
                if m:
                    found[int(m.group(1))] = f
        return dict(sorted(found.items()))

    def _open(self) -> None:
        self._files = clip_paths(self._path)
        self._files["clips"].mkdir(parents=True, exist_ok=True)
        self._on_disk = self._existing_frames()
        if not self._resume:
            # frames of an earlier, longer run would otherwise be mistaken for this run's
            for f in self._on_disk.values():
                f.unlink(missing_ok=True)
            self._on_disk = {}
        self._layer, self._stage = self._new_stage(self._path.stem + ".static", self._ext)
        self._define_particles(self._stage)
        self.write_static_geometry(self._stage)
        _export_atomic(self._layer, self._files["static"])
        self._stage = None
        self._layer = None

    @property
    def stage(self) -> Usd.Stage:
        """The composed shot stage as it is on disk now (opened afresh)."""
        self._check_open()
        return Usd.Stage.Open(str(self._path))

    @property
    def frame_files(self) -> list[pathlib.Path]:
        """The frame files the shot stitches, in frame order."""
        return list(self._on_disk.values())

    # ------------------------------------------------------------------ per frame
    def _write(self, frame: int, data: dict) -> None:
        if self._on_disk and not self._frames:
            # resuming: frames from this one on are replaced by the new run
            for f in [k for k in self._on_disk if k >= frame]:
                self._on_disk.pop(f).unlink(missing_ok=True)
        layer, stage = self._new_stage(f"{self._path.stem}.{frame}", ".usdc")
        self._define_particles(stage)
        self._author(stage, Usd.TimeCode(frame), data)
        stage.SetStartTimeCode(frame)
        stage.SetEndTimeCode(frame)
        target = self._frame_file(frame)
        _export_atomic(layer, target)
        del stage, layer
        self._on_disk[frame] = target
        self._stitch()

    def _stitch(self) -> None:
        """Re-stitch the shot from the frame files on disk, atomically (see the module docstring).

        Consecutive frames (every run) use ``UsdUtils.StitchClipsTemplate``: the topology and manifest are
        stitched once (``StitchClipsTopology`` / ``StitchClipsManifest``; every frame has the same prims and
        attributes) and each frame then only rewrites the small shot with the new end frame, so a frame costs
        the same at frame 10 and at frame 10 000. Other frame sets fall back to ``UsdUtils.StitchClips`` over
        the explicit list of files (whose cost grows with the number of frames).
        """
        frames = list(self._on_disk)
        files = [str(f) for f in self._on_disk.values()]
        d = self._path.parent
        # UsdUtils saves the layers it stitches, so they are real files: temporary ones beside the target
        tmp = {"shot": d / f".{self._path.stem}.stitch-{os.getpid()}-{frames[-1]}{self._ext}"}
        tmp["topology"] = d / UsdUtils.GenerateClipTopologyName(tmp["shot"].name)
        tmp["manifest"] = d / UsdUtils.GenerateClipManifestName(tmp["shot"].name)
        try:
            for f in tmp.values():
                f.unlink(missing_ok=True)
            shot = Sdf.Layer.CreateNew(str(tmp["shot"]))
            if self._stitch_mode == "auto" and frames == list(range(frames[0], frames[-1] + 1)):
                if self._topology is None:
                    topo = Sdf.Layer.CreateNew(str(tmp["topology"]))
                    manifest = Sdf.Layer.CreateNew(str(tmp["manifest"]))
                    ends = sorted({files[0], files[-1]})
                    ok = UsdUtils.StitchClipsTopology(topo, ends)
                    ok = ok and UsdUtils.StitchClipsManifest(manifest, topo, ends, SIM_PATH)
                    if not ok:
                        raise OSError(f"UsdUtils could not stitch the clip topology of {str(self._path)!r}")
                    _export_atomic(topo, self._files["topology"])
                    _export_atomic(manifest, self._files["manifest"])
                    del topo, manifest
                    self._topology = tuple(self._reopen(self._files[k]) for k in ("topology", "manifest"))
                topo, manifest = self._topology
                template = f"./{self._files['clips'].name}/{self._path.stem}.{'#' * _DIGITS}.usdc"
                ok = UsdUtils.StitchClipsTemplate(shot, topo, manifest, SIM_PATH, template, frames[0], frames[-1], 1.0)
                if not ok:
                    raise OSError(f"UsdUtils.StitchClipsTemplate failed for {str(self._path)!r}")
            else:
                self._topology = None  # recomputed once the frames are consecutive again
                if not UsdUtils.StitchClips(shot, files, SIM_PATH):
                    raise OSError(f"UsdUtils.StitchClips failed for {str(self._path)!r}")
                for key in ("topology", "manifest"):
                    layer = Sdf.Layer.FindOrOpen(str(tmp[key]))
                    _export_atomic(layer, self._files[key])
                    del layer
            self._finish_shot(shot, frames)
            del shot
        finally:
            for f in tmp.values():
                f.unlink(missing_ok=True)

    @staticmethod
    def _reopen(path: pathlib.Path) -> Sdf.Layer:
        # Sdf shares open layers by path: re-read the file in case an older handle of it is still alive
        layer = Sdf.Layer.FindOrOpen(str(path))
        layer.Reload(force=True)
        return layer

    def _finish_shot(self, shot: Sdf.Layer, frames: list[int]) -> None:
        """Point the stitched shot at the final file names, add the static layer and the stage metadata, and
        export it atomically onto the shot path."""
        shot.subLayerPaths.clear()
        shot.subLayerPaths.append(f"./{self._files['static'].name}")
        shot.subLayerPaths.append(f"./{self._files['topology'].name}")
        sim = shot.GetPrimAtPath(SIM_PATH)
        clips = dict(sim.GetInfo("clips"))
        for name, clip_set in clips.items():
            clip_set = dict(clip_set)
            clip_set["manifestAssetPath"] = Sdf.AssetPath(f"./{self._files['manifest'].name}")
            clips[name] = clip_set
        sim.SetInfo("clips", clips)
        shot.defaultPrim = SIM_PATH.name
        shot.timeCodesPerSecond = self.fps
        shot.framesPerSecond = self.fps
        shot.startTimeCode = frames[0]
        shot.endTimeCode = frames[-1]
        # layer metadata set directly: opening the shot as a stage would resolve every clip (cost ~ frames)
        shot.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.y if self._up_axis == "Y" else UsdGeom.Tokens.z)
        shot.pseudoRoot.SetInfo(UsdGeom.Tokens.metersPerUnit, UsdGeom.LinearUnits.meters)
        if self._custom is not None:
            shot.customLayerData = self._custom
        shot.documentation = "dropsph-warp ISPH particle cache: value-clip shot (one .usdc per frame)"
        _export_atomic(shot, self._path)

    def close(self) -> pathlib.Path:
        """Every frame is already on disk and stitched; check that there is one and mark the writer closed."""
        if self._closed:
            return self._path
        self._topology = None
        if not self._on_disk:
            self._release()
            raise ValueError(f"no frames were added; not writing {str(self._path)!r}")
        self._release()
        return self._path

    def discard(self) -> None:
        """Stop writing; unlike the single-file writer the completed frames and their shot stay on disk."""
        self._topology = None
        super().discard()
