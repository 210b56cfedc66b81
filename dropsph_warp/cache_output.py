"""What a run writes into its USD cache, chosen by the scene's ``[output]`` keys.

:func:`open_cache_writer` picks the writer for ``output.layout`` (one file, or value clips) and
``output.geometry``; :class:`FrameOutput` computes each frame's requested primvars (``output.primvars``),
the wall particles' wetness and, with ``output.mesh``, the liquid surface, and hands them to the writer.
Values that the scene does not ask for are never computed.

Primvars (vertex interpolation, one value per particle):

- ``density`` [kg/m^3], ``pressure`` [Pa], ``free_surface`` (int 0/1): the solver's fields;
- ``speed`` [m/s]: ``|v|``;
- ``droplet_id`` (int): the connected component at link length 1.5 dx
  (:func:`dropsph_warp.metrics.connected_components`), 0 = the largest droplet of that frame (ids are
  ranks by size per frame, not tracked over time);
- ``wetness`` (float, on ``/Sim/Solids``): the liquid's share of each wall particle's kernel support,
  ``w_i = sum_{j in fluid} V W(|x_i - x_j|, h)`` with the lattice particle volume V (a full support of
  liquid would read 1; the first wall row under resting liquid sees the liquid rows above its own one and
  reads 0.22 at h = 2.5 dx, the second row less, a dry wall particle 0). It is the instantaneous share,
  not a time-integrated contact flag: threshold it (e.g. > 0.05) for a wet/dry mask.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .io.usd_cache import UsdCacheWriter
from .kernels.sph_kernels import cubic_w_host
from .spec import SceneSpec

__all__ = ["open_cache_writer", "FrameOutput", "wall_wetness", "PARTICLE_PRIMVARS", "SOLID_PRIMVARS"]

SOLID_PRIMVARS = ("wetness",)
PARTICLE_PRIMVARS = ("density", "pressure", "speed", "free_surface", "droplet_id")


def wall_wetness(solid_positions, fluid_positions, support: float, volume: float, dimension: int) -> np.ndarray:
    """Liquid fraction of each wall particle's support, ``sum_j V W(|x_i - x_j|, h)`` over fluid j [-].

    solid_positions (M, 3), fluid_positions (N, 3) [m]; support h [m]; volume V [m^d]. Returns (M,) float32.
    """
    s = np.asarray(solid_positions, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(fluid_positions, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(s), dtype=np.float64)
    if len(s) == 0 or len(f) == 0:
        return out.astype(np.float32)
    tree = cKDTree(f)
    # only wall particles near the liquid's bounding box can be wet
    near = np.flatnonzero(np.all((s > f.min(0) - support) & (s < f.max(0) + support), axis=1))
    if near.size:
        dist = tree.sparse_distance_matrix(cKDTree(s[near]), support, output_type="coo_matrix")
        w = cubic_w_host(dist.data, support, dimension) * volume
        np.add.at(out, near[dist.col], w)
    return out.astype(np.float32)


def open_cache_writer(
    spec: SceneSpec,
    path,
    *,
    solid_positions=None,
    scene_metadata=None,
    resume: bool = False,
    static_writers=(),
) -> UsdCacheWriter:
    """The cache writer that ``spec.output`` asks for (layout, geometry, primvars, mesh) at ``path``."""
    out = spec.output
    solid_names = tuple(n for n in out.primvars if n in SOLID_PRIMVARS) if solid_positions is not None else ()
    kwargs = dict(
        scene_metadata=scene_metadata,
        solid_positions=solid_positions,
        solid_radius=spec.particle_radius if solid_positions is not None else None,
        primvars=tuple(n for n in out.primvars if n in PARTICLE_PRIMVARS),
        geometry=out.geometry,
        solid_primvars=solid_names,
        mesh=out.mesh,
        static_writers=static_writers,
    )
    if out.layout == "clips":
        from .io.usd_clips import UsdClipCacheWriter

        return UsdClipCacheWriter(path, out.fps, spec.particle_radius, resume=resume, **kwargs)
    return UsdCacheWriter(path, out.fps, spec.particle_radius, **kwargs)


class FrameOutput:
    """Computes the per-frame values a scene's cache holds and writes them (see the module docstring)."""

    def __init__(self, spec: SceneSpec, volume: float, device: str = "cpu"):
        self.spec = spec
        self.volume = float(volume)
        self.names = tuple(spec.output.primvars)
        self._mesher = None
        if spec.output.mesh:
            from .surface_mesh import SurfaceMesher

            o = spec.output
            self._mesher = SurfaceMesher(
                spec.numerics.particle_spacing,
                cell=o.mesh_cell,
                radius=o.mesh_radius,
                smoothing=o.mesh_smoothing,
                iso=o.mesh_iso,
                device=device,
            )

    def primvars(self, x: np.ndarray, v: np.ndarray, density, pressure, free_surface) -> dict[str, np.ndarray]:
        """The fluid particles' primvars the scene asked for (callables are evaluated only when asked)."""
        out: dict[str, np.ndarray] = {}
        for name in self.names:
            if name == "density":
                out[name] = density()
            elif name == "pressure":
                out[name] = pressure()
            elif name == "free_surface":
                out[name] = free_surface().astype(np.int32)
            elif name == "speed":
                out[name] = np.linalg.norm(v, axis=1).astype(np.float32)
            elif name == "droplet_id":
                from .metrics import connected_components

                labels, _ = connected_components(x, 1.5 * self.spec.numerics.particle_spacing)
                out[name] = labels.astype(np.int32)
        return out

    def write(self, writer: UsdCacheWriter, sim) -> tuple[np.ndarray, np.ndarray]:
        """Author the current frame of ``sim`` (a :class:`~dropsph_warp.simulation.Simulation`) on ``writer``;
        returns the positions and velocities it read."""
        x, v = sim.positions(), sim.velocities()
        primvars = self.primvars(x, v, sim.density, sim.pressure, sim.free_surface)
        solid_values = None
        if "wetness" in self.names and sim.model.boundary_count:
            solid_values = {
                "wetness": wall_wetness(
                    sim.solid_positions(), x, self.spec.support_radius, self.volume, self.spec.dimension
                )
            }
        mesh = self._mesher.mesh(x) if self._mesher is not None else None
        writer.add_frame(sim.frame, x, v, sim.ids(), mesh=mesh, solid_values=solid_values, **primvars)
        return x, v
