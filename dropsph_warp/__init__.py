"""dropsph-warp: incompressible SPH droplets on solid surfaces, on NVIDIA Warp, cached as USD.

Public API (imported lazily so ``dropsph check`` starts without loading Warp):
:class:`SceneSpec`, :class:`Simulation`, :class:`Solver`, :class:`StepInfo`, :class:`SimulationError`.
"""

__version__ = "0.1.0"
__all__ = ["SceneSpec", "Simulation", "SimulationError", "Solver", "StepInfo"]


def __getattr__(name):
    if name == "SceneSpec":
        from .spec import SceneSpec

        return SceneSpec
    if name == "Simulation":
        from .simulation import Simulation

        return Simulation
    if name in ("Solver", "StepInfo", "SimulationError"):
        from . import solver

        return getattr(solver, name)
    raise AttributeError(f"module 'dropsph_warp' has no attribute {name!r}")
