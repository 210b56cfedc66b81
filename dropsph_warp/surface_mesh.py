"""Liquid surface meshes: particles -> liquid-fraction grid (Warp kernels) -> marching cubes -> triangles.

Per frame (:meth:`SurfaceMesher.mesh`): a hash grid of the particles; every node of a grid of spacing
``cell * dx`` around them gathers phi = sum_j V_s W(|x - x_j|, radius * dx) (``kernels/surface_grid.py``);
``smoothing`` passes of a (1, 2, 1)/4 binomial filter; the iso-surface phi = ``iso`` by Warp's marching
cubes (``wp.geometry.IsoSurfaceMarchingCubes``, of which ``wp.MarchingCubes`` is the deprecated alias in
Warp 1.19; pure Warp kernels, so it runs on the CPU device as well as on CUDA); outward vertex normals
from the field gradient. The grid is aligned to multiples of the cell size, so a resting liquid gives the
same mesh every frame (no swimming), and has an empty margin, so the surface is always closed.

Units: positions [m]; dx [m]; the options are multiples of dx (cell, radius) or dimensionless (iso).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp
import warp.geometry  # noqa: F401 - wp.geometry is a subpackage, not imported by warp itself

from .kernels.sph_kernels import cubic_norm
from .kernels.surface_grid import apply_grid_smoothing, compute_liquid_fraction, compute_vertex_normals
from .model import lattice_kernel_sum

__all__ = ["SurfaceMesh", "SurfaceMesher", "mesh_volume", "mesh_area", "MAX_GRID_NODES"]

#: Largest grid (nodes) one frame may need; past it :meth:`SurfaceMesher.mesh` raises (use a coarser cell).
MAX_GRID_NODES = 256**3


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh: ``points`` (V, 3) float32 [m], ``faces`` (F, 3) int32 (counter-clockwise seen from
    outside, USD's rightHanded orientation), ``normals`` (V, 3) float32 outward unit vertex normals."""

    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray


def mesh_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume [m^3] of a closed, outward-oriented triangle mesh (divergence theorem)."""
    p = np.asarray(points, dtype=np.float64)[np.asarray(faces).reshape(-1, 3)]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def mesh_area(points: np.ndarray, faces: np.ndarray) -> float:
    """Surface area [m^2] of a triangle mesh."""
    p = np.asarray(points, dtype=np.float64)[np.asarray(faces).reshape(-1, 3)]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


class SurfaceMesher:
    """Builds the liquid surface of a particle set on one Warp device.

    dx: particle spacing [m]; cell: grid spacing / dx; radius: splat kernel support / dx (larger: smoother,
    rounder, thin sheets and small droplets merge or vanish); smoothing: binomial filter passes on the grid;
    iso: the iso level of the liquid fraction phi (0.5 puts a flat surface on the liquid's volume boundary).
    """

    def __init__(
        self,
        dx: float,
        *,
        cell: float = 0.5,
        radius: float = 2.0,
        smoothing: int = 1,
        iso: float = 0.5,
        device=None,
    ):
        if not (dx > 0 and cell > 0 and radius > 0 and 0 < iso < 1 and smoothing >= 0):
            raise ValueError(f"bad mesh options: dx={dx} cell={cell} radius={radius} iso={iso} smoothing={smoothing}")
        self.dx = float(dx)
        self.cell = float(cell) * self.dx
        self.support = float(radius) * self.dx
        self.smoothing = int(smoothing)
        self.iso = float(iso)
        self.device = wp.get_device(device)
        self.norm = cubic_norm(self.support, 3)
        # the splat kernel's own lattice volume: phi = 1 in the bulk of a dx lattice
        self.volume = 1.0 / lattice_kernel_sum(self.dx, self.support, 3)
        self._hash = wp.HashGrid(64, 64, 64, device=self.device)

    def grid(self, positions: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int]]:
        """Grid origin [m] (a multiple of the cell size) and node counts covering ``positions`` with margin."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        margin = self.support + (self.smoothing + 2) * self.cell
        lo = np.floor((p.min(axis=0) - margin) / self.cell) * self.cell
        hi = np.ceil((p.max(axis=0) + margin) / self.cell) * self.cell
        dims = tuple(int(round(d)) + 1 for d in (hi - lo) / self.cell)
        return lo, dims

    def field(self, positions: np.ndarray) -> tuple[wp.array, np.ndarray]:
        """The (smoothed) liquid-fraction grid on the device and its origin [m]."""
        p = np.ascontiguousarray(np.asarray(positions, dtype=np.float32).reshape(-1, 3))
        origin, dims = self.grid(p)
        if math.prod(dims) > MAX_GRID_NODES:
            raise ValueError(
                f"surface mesh grid of {dims[0]}x{dims[1]}x{dims[2]} nodes exceeds {MAX_GRID_NODES} "
                f"(liquid spans {np.ptp(p, axis=0)} m); raise output.mesh_cell (now {self.cell / self.dx:g} dx)"
            )
        x = wp.array(p, dtype=wp.vec3, device=self.device)
        self._hash.build(x, self.support)
        o = wp.vec3(*origin.astype(np.float32))
        phi = wp.zeros(dims, dtype=float, device=self.device)
        wp.launch(
            compute_liquid_fraction,
            dim=dims,
            inputs=[self._hash.id, x, o, self.cell, self.support, self.norm, self.volume],
            outputs=[phi],
            device=self.device,
        )
        if self.smoothing:
            tmp = wp.empty_like(phi)
            for _ in range(self.smoothing):
                wp.launch(apply_grid_smoothing, dim=dims, inputs=[phi], outputs=[tmp], device=self.device)
                phi, tmp = tmp, phi
        return phi, origin

    def mesh(self, positions) -> SurfaceMesh:
        """The closed surface phi = iso of ``positions`` (N, 3) [m]; an empty mesh for no particles."""
        p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
        if len(p) == 0:
            return SurfaceMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32))
        phi, origin = self.field(p)
        dims = phi.shape
        lower = wp.vec3(*origin.astype(np.float32))
        upper = wp.vec3(*(origin + self.cell * (np.array(dims) - 1)).astype(np.float32))
        verts, faces = wp.geometry.IsoSurfaceMarchingCubes.extract(phi, self.iso, lower=lower, upper=upper)
        normals = wp.empty(verts.shape[0], dtype=wp.vec3, device=self.device)
        if verts.shape[0]:
            wp.launch(
                compute_vertex_normals,
                dim=verts.shape[0],
                inputs=[phi, verts, lower, self.cell],
                outputs=[normals],
                device=self.device,
            )
        tri = faces.numpy().reshape(-1, 3).astype(np.int32)
        # Warp's triangles wind clockwise seen from the high-phi (liquid) side looking out, i.e. their
        # right-hand normal points into the liquid: flip them to USD's rightHanded outward convention
        tri = np.ascontiguousarray(tri[:, ::-1])
        return SurfaceMesh(verts.numpy().astype(np.float32), tri, normals.numpy().astype(np.float32))
