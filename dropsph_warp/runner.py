"""Run a scene to its end: frames with a progress bar, a USD cache, and per-frame metrics JSON."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .spec import SceneSpec


@dataclass
class RunResult:
    """Summary of a finished run: outputs, frames, steps, simulated time [s], wall time [s]."""

    usd_path: Path
    metrics_path: Path
    frames: int
    steps: int
    simulated_time: float
    wall_time: float
    ppe_iterations_mean: float
    removed_particles: int
    device: str
    step_retries: int = 0
    initial_overlap_removed: int = 0
    resumed_from_frame: int | None = None
    steps_before_resume: int = 0
    # how the frames ran: "host" (host-driven steps), or with numerics.frame_graph "loop" (one device graph a
    # frame), "step" (a graph a step: no conditional graph nodes, the CPU device) or "eager" (no graph could be made)
    frame_mode: str = "host"

    @property
    def steps_per_second(self) -> float:
        """Steps per wall-clock second of this run (a resumed run counts only the steps it took)."""
        steps = self.steps - self.steps_before_resume
        return steps / self.wall_time if self.wall_time > 0 else float("nan")


def metrics_path_for(usd_path: Path) -> Path:
    """``out/drop.usdc`` -> ``out/drop.metrics.json``."""
    return usd_path.with_name(usd_path.stem + ".metrics.json")


def _first_plane(spec: SceneSpec):
    for solid in spec.solids:
        if solid.shape == "plane":
            return solid.point, solid.normal
    return None, None


def scene_metadata(spec: SceneSpec, device: str) -> dict:
    """Scene parameters stored in the USD layer's customLayerData."""
    return {
        "dropsph": {
            "scene": spec.name,
            "source": str(spec.source) if spec.source else "",
            "dimension": spec.dimension,
            "device": device,
            "physics": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(spec.physics).items()},
            "numerics": {k: v for k, v in asdict(spec.numerics).items() if v is not None},
        }
    }


def run_scene(
    spec: SceneSpec, device: str | None = None, progress: bool = True, out: str | None = None, resume: bool = False
) -> RunResult:
    """Simulate ``spec.output.frames`` frames and write the USD cache and the metrics JSON.

    If the simulation stops (:class:`~dropsph_warp.frame_graph.SimulationError`), the cache and the metrics of
    the frames completed so far are written before the error propagates. With ``output.layout = "clips"``
    a checkpoint (:mod:`dropsph_warp.checkpoint`) is written atomically after every frame, and ``resume``
    continues a killed or stopped run from it (the frames already on disk are kept).
    """
    from .cache_output import FrameOutput, open_cache_writer
    from .checkpoint import checkpoint_path_for, load_checkpoint, save_checkpoint
    from .errors import InputError
    from .frame_graph import SimulationError
    from .io.usd_colliders import write_colliders
    from .metrics import MetricsRecorder
    from .simulation import Simulation

    usd_path = Path(out or spec.output.path)
    checkpoints = spec.output.layout == "clips"
    ckpt_path = checkpoint_path_for(usd_path)
    if resume and not checkpoints:
        raise InputError(
            f'--resume: output.layout = "{spec.output.layout}" keeps its single USD file in memory until the run '
            'ends, so a killed run leaves nothing to continue; run with output.layout = "clips" (one file per '
            "frame and a checkpoint after each) to be able to resume"
        )
    ckpt = load_checkpoint(ckpt_path, spec) if resume else None  # refuse early: before building anything
    if ckpt is not None and int(ckpt["frame"]) > spec.output.frames:
        raise InputError(
            f"{ckpt_path}: the checkpoint is at frame {int(ckpt['frame'])}, beyond output.frames = "
            f"{spec.output.frames}; ask for more frames (--frames N) to continue"
        )
    sim = Simulation(spec, device)
    wall_point, wall_normal = _first_plane(spec)
    recorder = MetricsRecorder(
        particle_mass=sim.model.params.mass,
        dx=spec.numerics.particle_spacing,
        dimension=spec.dimension,
        support_radius=spec.support_radius,
        sigma=spec.physics.surface_tension,
        wall_point=wall_point,
        wall_normal=wall_normal,
        metadata={"scene": spec.name, "device": sim.device, "fps": spec.output.fps},
    )
    if ckpt is not None:
        sim.load_state_dict(ckpt)
        # the checkpoint's own frame is written again below (same data; the clip writer replaces it)
        recorder.frames = list(ckpt["metrics_frames"][: sim.frame])
    start_frame, start_steps = sim.frame, sim.steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.output.frames, initial=start_frame, unit="frame", desc=spec.name, dynamic_ncols=True)
    t0 = time.perf_counter()
    frame_output = FrameOutput(spec, sim.model.params.volume, device=sim.device)

    def completed_frame() -> None:
        _write_frame(sim, writer, recorder, frame_output)
        if checkpoints:  # after the frame's file: a checkpoint never runs ahead of the cache
            save_checkpoint(sim, ckpt_path, recorder.frames)

    with open_cache_writer(
        spec,
        usd_path,
        scene_metadata=scene_metadata(spec, sim.device),
        solid_positions=sim.solid_positions() if sim.model.boundary_count else None,
        resume=ckpt is not None,
        static_writers=(lambda stage: write_colliders(stage, spec),),  # the solids as meshes: a complete shot
    ) as writer:
        completed_frame()
        for _ in range(spec.output.frames - start_frame):
            try:
                steps = sim.advance_frame()
            except SimulationError:
                # keep what was computed: the cache and metrics hold every completed frame
                writer.close()
                recorder.write_json(metrics_path_for(usd_path))
                if bar is not None:
                    bar.close()
                raise
            completed_frame()
            if bar is not None:
                info = sim.last_step
                bar.set_postfix_str(
                    f"t={sim.time * 1e3:.2f} ms steps={sim.steps} (+{steps}) dt={info.dt:.2e} s "
                    f"ppe={info.ppe_iterations}"
                )
                bar.update(1)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    metrics_path = recorder.write_json(metrics_path_for(usd_path))
    return RunResult(
        usd_path=usd_path,
        metrics_path=Path(metrics_path),
        frames=spec.output.frames,
        steps=sim.steps,
        simulated_time=sim.time,
        wall_time=wall,
        ppe_iterations_mean=sim.ppe_iterations_total / max(sim.steps, 1),
        removed_particles=sim.removed_count,
        device=sim.device,
        step_retries=sim.guard.counters.retries if sim.guard is not None else 0,
        initial_overlap_removed=sim.initial_overlap_removed,
        resumed_from_frame=start_frame if ckpt is not None else None,
        steps_before_resume=start_steps,
        frame_mode=(getattr(sim.solver, "graph_mode", None) or "host") if sim.graph else "host",
    )


def _write_frame(sim, writer, recorder, frame_output) -> None:
    x, v = frame_output.write(writer, sim)
    d = recorder.record(sim.time, x, v, sim.free_surface())
    # what the guards did so far (cumulative): particles that left the domain, dropped overlaps, step retries
    d["removed_particles"] = sim.removed_count
    d["initial_overlap_removed"] = sim.initial_overlap_removed
    d["step_guard"] = sim.guard.state_dict() if sim.guard is not None else None
