"""Checkpoints: everything a :class:`~dropsph_warp.simulation.Simulation` needs to continue exactly, in one .npz.

Written atomically after every completed frame beside the USD cache (``out/drop.usdc`` ->
``out/drop.checkpoint.npz``), so a run killed at any moment leaves the checkpoint of its last completed
frame. Contents: the fluid particles' state (positions [m], velocities [m/s], density [kg/m^3], pressure
[Pa], free-surface flags, stable ids), the solver's lagged arrays
(:meth:`~dropsph_warp.solver.Solver.persistent_arrays`), time [s], frame, steps, removed counters, the step
guard's dt controller state, the metrics frames so far and a fingerprint of the scene. Restoring it into a
Simulation of the same scene continues bit for bit on the CPU.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .errors import InputError

FORMAT = 1


def checkpoint_path_for(usd_path: Path) -> Path:
    """``out/drop.usdc`` -> ``out/drop.checkpoint.npz``."""
    usd_path = Path(usd_path)
    return usd_path.with_name(usd_path.stem + ".checkpoint.npz")


def scene_fingerprint(spec) -> str:
    """Hash of everything in the scene that changes the simulation: dimension, domain, physics, numerics,
    bodies and the frame rate (not the frame count, the output path or what the cache holds)."""
    sim_part = (spec.dimension, spec.domain, spec.physics, spec.numerics, spec.fluids, spec.solids, spec.output.fps)
    return hashlib.sha256(repr(sim_part).encode()).hexdigest()[:16]


def save_checkpoint(sim, path: Path, metrics_frames: list | None = None) -> Path:
    """Write ``sim``'s state to ``path`` atomically (temporary file + rename)."""
    from .io.atomic import atomic_open

    st = sim.state_dict()
    arrays = {k: v for k, v in st.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in st.items() if not isinstance(v, np.ndarray)}
    meta["format"] = FORMAT
    meta["fingerprint"] = scene_fingerprint(sim.spec)
    meta["metrics_frames"] = metrics_frames or []
    arrays["meta_json"] = np.frombuffer(json.dumps(meta, allow_nan=True).encode(), dtype=np.uint8)
    with atomic_open(path, "wb", suffix=".npz") as fh:
        np.savez(fh, **arrays)
    return Path(path)


def load_checkpoint(path: Path, spec) -> dict:
    """Read a checkpoint written for ``spec``; an InputError when it is missing, unreadable or for another scene."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from (it is written after every completed frame)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(bytes(data.pop("meta_json")).decode())
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a readable dropsph checkpoint ({exc})") from None
    if meta.get("format") != FORMAT:
        raise InputError(f"{path}: checkpoint format {meta.get('format')!r}, this version reads {FORMAT}")
    if meta["fingerprint"] != scene_fingerprint(spec):
        raise InputError(
            f"{path}: the checkpoint was written for a different scene (fingerprint {meta['fingerprint']}, "
            f"this scene {scene_fingerprint(spec)}); only output.frames may change between a run and its resume"
        )
    return {**meta, **data}


def step_info_dict(info) -> dict | None:
    return None if info is None else asdict(info)
