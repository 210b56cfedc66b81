"""dropsph-warp: incompressible SPH droplets on solid surfaces, on NVIDIA Warp, cached as USD.

The stable public API is :data:`__all__` (documented in the README's "Python API" section); names are
imported lazily, so ``import dropsph_warp`` and ``dropsph check`` start without loading Warp or USD.

- scenes: :class:`SceneSpec` (``SceneSpec.from_toml(path, overrides)``), errors :class:`InputError` /
  :class:`SceneError`;
- simulating: :class:`Simulation` (step / advance / numpy read-back), :func:`run_scene` -> :class:`RunResult`
  (what ``dropsph run`` does), :class:`Solver`, :class:`StepInfo`, :class:`SimulationError`;
- USD output: :class:`UsdCacheWriter` (single file), :class:`UsdClipCacheWriter` (value clips),
  :func:`open_cache_writer` (the writer a scene's ``[output]`` asks for), :class:`SurfaceMesher` /
  :class:`SurfaceMesh` (liquid surface);
- reading and checking caches: :func:`validate_cache`, :func:`read_frames`, :func:`read_mesh`,
  :func:`read_metadata`; previews: :func:`render_cache`.
"""

__version__ = "0.1.0"

# public name -> (module, attribute)
_EXPORTS = {
    "SceneSpec": (".spec", "SceneSpec"),
    "InputError": (".errors", "InputError"),
    "SceneError": (".scene_parser", "SceneError"),
    "Simulation": (".simulation", "Simulation"),
    "Solver": (".solver", "Solver"),
    "StepInfo": (".frame_graph", "StepInfo"),
    "SimulationError": (".frame_graph", "SimulationError"),
    "run_scene": (".runner", "run_scene"),
    "RunResult": (".runner", "RunResult"),
    "UsdCacheWriter": (".io.usd_cache", "UsdCacheWriter"),
    "UsdClipCacheWriter": (".io.usd_clips", "UsdClipCacheWriter"),
    "open_cache_writer": (".cache_output", "open_cache_writer"),
    "SurfaceMesher": (".surface_mesh", "SurfaceMesher"),
    "SurfaceMesh": (".surface_mesh", "SurfaceMesh"),
    "validate_cache": (".io.usd_checks", "validate_cache"),
    "read_frames": (".io.usd_checks", "read_frames"),
    "read_mesh": (".io.usd_checks", "read_mesh"),
    "read_metadata": (".io.usd_checks", "read_metadata"),
    "render_cache": (".preview_cache", "render_cache"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        module, attr = _EXPORTS[name]
        value = getattr(importlib.import_module(module, __name__), attr)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module 'dropsph_warp' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *__all__])
