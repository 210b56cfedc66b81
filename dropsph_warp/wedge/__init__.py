"""Wedges: parameter sweeps of a scene, run as normal runs on a local process pool or on Dask.

``plan_wedge`` validates the cross product of ``--vary`` values (no Warp); ``run_wedge`` runs what is
not done yet and writes ``wedges.usda`` (a USD variant set over the variants' caches) and the summary.
"""

from .gpu_assignment import GpuInfo, WorkerInfo, assign_devices
from .run import WedgeResult, run_wedge
from .variants import Variant, VarySpec, parse_vary, plan_wedge, scene_hash

__all__ = [
    "GpuInfo",
    "Variant",
    "VarySpec",
    "WedgeResult",
    "WorkerInfo",
    "assign_devices",
    "parse_vary",
    "plan_wedge",
    "run_wedge",
    "scene_hash",
]
