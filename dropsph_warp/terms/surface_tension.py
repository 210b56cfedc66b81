"""Surface tension: Akinci, Akinci & Teschner 2013 cohesion + curvature, scaled by K to physical sigma."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..cell_grid import CellGrid
from ..kernels import curvature as ck
from ..kernels import surface_tension as stk
from ..kernels import thin_sheet as tsk
from ..kernels import wall_images as wik
from ..kernels.sph_kernels import cubic_norm
from ..surface_tension_scale import REPULSION_SUPPORT_FRACTION, cohesion_norm, surface_tension_scale
from .base import StepContext, Term


def solid_cohesion_weights(spec) -> np.ndarray:
    """Per-solid weight s_w of wall particles in cohesion: (1 + cos theta_eq) / 2 with a wetting model
    (the pairwise Young condition cos theta = 2 s_w - 1), else 0 (solids do not attract the liquid)."""
    if spec.physics.wetting == "none":
        return np.zeros(max(len(spec.solids), 1), dtype=np.float32)
    w = [(1.0 + math.cos(math.radians(s.contact_angle))) / 2.0 for s in spec.solids]
    return np.asarray(w or [0.0], dtype=np.float32)


class SurfaceTensionLaplacePressure(Term):
    """Surface tension as the Laplace-pressure boundary condition of the PPE: p = sigma kappa on the free
    surface, kappa from the liquid's colour-field normals (``numerics.curvature_estimator``, see
    :mod:`dropsph_warp.kernels.curvature`), with the faces of sheets one or two particles thick set to a flat
    face's 0 (``numerics.thin_sheet_faces``, :mod:`dropsph_warp.kernels.thin_sheet`). On when sigma > 0 and
    physics.surface_tension_model = "laplace_pressure"."""

    name = "surface_tension_laplace_pressure"
    citation = "Laplace pressure jump p = sigma kappa as the free-surface Dirichlet value of the ISPH PPE"
    kernel_names = (
        "compute_normals",
        "compute_wide_normals",
        "compute_surface_curvature",
        "smooth_surface_pressure",
        "zero_thin_sheet_faces",
    )

    @classmethod
    def enabled(cls, spec) -> bool:
        return spec.physics.surface_tension > 0.0 and spec.physics.surface_tension_model == "laplace_pressure"

    @classmethod
    def kernels_for(cls, spec) -> tuple[str, ...]:
        skip = set()
        if spec.numerics.curvature_estimator != "wide_normal":
            skip.add("compute_wide_normals")
        if not spec.numerics.thin_sheet_faces:
            skip.add("zero_thin_sheet_faces")
        return tuple(k for k in cls.kernel_names if k not in skip)

    def __init__(self, model):
        super().__init__(model)
        spec = model.spec
        self.wide = spec.numerics.curvature_estimator == "wide_normal"
        self.wide_support = ck.WIDE_SUPPORT_RATIO * spec.support_radius
        self.wide_norm = cubic_norm(self.wide_support, spec.dimension)
        self.wide_min = ck.WIDE_MIN_FRACTION * ck.flat_surface_gradient(self.wide_support, spec.dimension)
        self.thin_sheets = spec.numerics.thin_sheet_faces
        self.edge_gradient = (
            tsk.thin_sheet_edge_gradient(spec.numerics.particle_spacing, spec.support_radius, spec.dimension)
            if self.thin_sheets
            else 0.0
        )
        self.normals = None
        self.wide_normals = None
        self.surface_pressure = None

    def prepare(self, ctx: StepContext) -> None:
        m = self.model
        n = m.fluid_count
        if self.normals is None or self.normals.shape[0] != n:
            self.normals = wp.zeros(n, dtype=wp.vec3, device=m.device)
            self.surface_pressure = wp.zeros(n, dtype=float, device=m.device)
            self.raw_pressure = wp.zeros(n, dtype=float, device=m.device)
            if self.wide:
                self.wide_normals = wp.zeros(n, dtype=wp.vec3, device=m.device)
        nb = ctx.neighbors
        lists = [nb.start, nb.count, nb.index]
        ctx.launch(
            stk.compute_normals,
            n,
            [ctx.state.particle_x, ctx.buffers["density"], *lists, m.params],
            [self.normals],
        )
        ctx.buffers["normal"] = self.normals
        ctx.buffers["surface_pressure"] = self.surface_pressure
        if self.wide:
            common = [ctx.state.particle_x, ctx.buffers["free_surface"], *lists, m.params, self.wide_support]
            if isinstance(nb.grid, CellGrid):
                kernel, inputs = ck.compute_wide_normals_cells, [*common, self.wide_norm, *nb.grid.query_args()]
            else:
                kernel, inputs = ck.compute_wide_normals, [nb.grid.id, *common, self.wide_norm]
            ctx.launch(kernel, n, inputs, [self.wide_normals])
            ctx.buffers["wide_normal"] = self.wide_normals

    def apply(self, ctx: StepContext) -> None:
        """No body force: the curvature (after any wetting term set contact-line normals) becomes the
        free-surface Dirichlet value of the pressure solve."""
        m = self.model
        n = m.fluid_count
        nb = ctx.neighbors
        lists = [nb.start, nb.count, nb.index]
        ctx.launch(
            ck.compute_surface_curvature,
            n,
            [
                ctx.state.particle_x,
                self.normals,
                self.wide_normals if self.wide else self.normals,  # not read without the wide normals
                ctx.buffers["free_surface"],
                *lists,
                m.params,
                0.5,
                m.spec.physics.surface_tension,
                int(self.wide),
                self.wide_min,
            ],
            [self.raw_pressure],
        )
        planes = ctx.buffers.get("wall_planes")  # set by ContactAngleWallImages.prepare
        if planes is not None:
            ctx.launch(
                wik.mirrored_surface_curvature,
                n,
                [
                    ctx.state.particle_x,
                    self.normals,
                    ctx.buffers["free_surface"],
                    *planes,
                    *lists,
                    m.params,
                    0.5,
                    m.spec.physics.surface_tension,
                ],
                [self.raw_pressure],
            )
        ctx.launch(
            stk.smooth_surface_pressure,
            n,
            [ctx.state.particle_x, ctx.buffers["free_surface"], self.raw_pressure, *lists, m.params],
            [self.surface_pressure],
        )
        if self.thin_sheets:
            ctx.launch(
                tsk.zero_thin_sheet_faces,
                n,
                [
                    ctx.state.particle_x,
                    ctx.buffers["free_surface"],
                    *lists,
                    m.params,
                    self.edge_gradient,
                    planes[0] if planes is not None else self.normals,  # not read without wall planes
                    int(planes is not None),
                ],
                [self.surface_pressure],
            )

    def dt_limit(self) -> float:
        return capillary_dt_limit(self.model.spec)


def capillary_dt_limit(spec) -> float:
    """Brackbill 1992 capillary limit, C_sigma sqrt(rho dx^3 / (2 pi sigma)) [s]."""
    dx = spec.numerics.particle_spacing
    sigma = spec.physics.surface_tension
    return spec.numerics.capillary_number * math.sqrt(spec.physics.density * dx**3 / (2.0 * math.pi * sigma))


class SurfaceTensionAkinci2013(Term):
    """a_i = -K sigma sum_j K_ij [m_j C(r) r_hat + w (n_i - n_j)]; on when sigma > 0. Adds the capillary dt limit."""

    name = "surface_tension_akinci2013"
    citation = "Akinci, Akinci & Teschner 2013, ACM TOG 32(6):182; K after Keshtkar & Aburumman (DropSPH) eq. 4"
    kernel_names = ("compute_normals", "eval_surface_tension_akinci")

    @classmethod
    def enabled(cls, spec) -> bool:
        return spec.physics.surface_tension > 0.0 and spec.physics.surface_tension_model == "akinci2013"

    def __init__(self, model):
        super().__init__(model)
        spec = model.spec
        dx, h, dim = spec.numerics.particle_spacing, spec.support_radius, spec.dimension
        w = spec.numerics.curvature_weight
        self.scale = surface_tension_scale(dx, h, dim, spec.physics.density, w, spec.numerics.zero_virial_cohesion)
        cp = stk.CohesionParams()
        cp.gamma = self.scale.K * spec.physics.surface_tension
        cp.cohesion_norm = cohesion_norm(h, dim)
        cp.curvature_weight = w
        cp.repulsion = self.scale.repulsion
        cp.repulsion_support = REPULSION_SUPPORT_FRACTION * h
        cp.repulsion_norm = cubic_norm(cp.repulsion_support, dim)
        self.cohesion_params = cp
        self.solid_weights = wp.array(solid_cohesion_weights(spec), dtype=float, device=model.device)
        self.normals = None

    def prepare(self, ctx: StepContext) -> None:
        n = self.model.fluid_count
        if self.normals is None or self.normals.shape[0] != n:
            self.normals = wp.zeros(n, dtype=wp.vec3, device=self.model.device)
        nb = ctx.neighbors
        ctx.launch(
            stk.compute_normals,
            n,
            [ctx.state.particle_x, ctx.buffers["density"], nb.start, nb.count, nb.index, self.model.params],
            [self.normals],
        )
        ctx.buffers["normal"] = self.normals

    def apply(self, ctx: StepContext) -> None:
        nb = ctx.neighbors
        m = self.model
        ctx.launch(
            stk.eval_surface_tension_akinci,
            m.fluid_count,
            [
                ctx.state.particle_x,
                ctx.buffers["density"],
                self.normals,
                m.wall_solid,
                self.solid_weights,
                nb.start,
                nb.count,
                nb.index,
                m.params,
                self.cohesion_params,
            ],
            [ctx.particle_acc],
        )

    def dt_limit(self) -> float:
        return capillary_dt_limit(self.model.spec)
