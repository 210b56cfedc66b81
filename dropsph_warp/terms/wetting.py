"""Wetting: Breinlinger et al. 2013 contact force at the triple line, with Brackbill wall-adhesion normals; the
contact angle by wall images of the colour field; Akinci et al. 2013 adhesion to solids."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..kernels import wall_images as wik
from ..kernels import wetting as wk
from ..surface_tension_scale import adhesion_norm, surface_tension_scale
from .base import StepContext, Term


def solid_cosines(spec) -> np.ndarray:
    """cos(theta_eq) of each solid (per-solid contact angle), at least one entry."""
    return np.asarray([math.cos(math.radians(s.contact_angle)) for s in spec.solids] or [0.0], dtype=np.float32)


class ContactForceBreinlinger2013(Term):
    """F = sigma (cos theta_eq - cos theta_dyn) per unit line length at contact-line particles, along the wall
    tangent out of the drop; their normals are set to the theta_eq one. On with physics.wetting =
    "contact_force", sigma > 0 and at least one solid."""

    name = "contact_force_breinlinger2013"
    citation = "Breinlinger, Polfer, Hashibon & Kraft 2013, J. Comput. Phys. 243:14 (seed eq. 6); Brackbill 1992"
    kernel_names = (
        "find_contact_line",
        "apply_contact_angle_normals",
        "eval_contact_force_breinlinger",
        "spread_contact_force",
    )

    @classmethod
    def enabled(cls, spec) -> bool:
        return spec.physics.wetting == "contact_force" and spec.physics.surface_tension > 0.0 and bool(spec.solids)

    def __init__(self, model):
        super().__init__(model)
        self.cosines = wp.array(solid_cosines(model.spec), dtype=float, device=model.device)
        self.contact_wall = None

    def _ensure(self, n: int) -> None:
        if self.contact_wall is None or self.contact_wall.shape[0] != n:
            d = self.model.device
            self.contact_wall = wp.zeros(n, dtype=wp.int32, device=d)
            self.contact_tangent = wp.zeros(n, dtype=wp.vec3, device=d)
            self.contact_cos = wp.zeros(n, dtype=float, device=d)
            self.contact_force = wp.zeros(n, dtype=wp.vec3, device=d)

    def prepare(self, ctx: StepContext) -> None:
        m = self.model
        n = m.fluid_count
        self._ensure(n)
        nb = ctx.neighbors
        lists = [nb.start, nb.count, nb.index]
        normals = ctx.buffers["normal"]
        ctx.launch(
            wk.find_contact_line,
            n,
            [ctx.state.particle_x, normals, m.wall_normal, m.wall_depth, *lists, m.params],
            [self.contact_wall, self.contact_tangent, ctx.buffers["free_surface"]],
        )
        # the theta_eq normal on the contact line, in the wide normals too where the curvature reads those
        for field in (normals, ctx.buffers.get("wide_normal")):
            if field is not None:
                ctx.launch(
                    wk.apply_contact_angle_normals,
                    n,
                    [self.contact_wall, self.contact_tangent, m.wall_normal, m.wall_solid, self.cosines],
                    [field],
                )

    def apply(self, ctx: StepContext) -> None:
        m = self.model
        nb = ctx.neighbors
        ctx.launch(
            wk.eval_contact_force_breinlinger,
            m.fluid_count,
            [
                ctx.state.particle_x,
                ctx.buffers["free_surface"],
                self.contact_wall,
                self.contact_tangent,
                m.wall_normal,
                m.wall_depth,
                m.wall_solid,
                self.cosines,
                nb.start,
                nb.count,
                nb.index,
                m.params,
                m.spec.physics.surface_tension,
            ],
            [self.contact_force, self.contact_cos],
        )
        ctx.launch(
            wk.spread_contact_force,
            m.fluid_count,
            [ctx.state.particle_x, self.contact_wall, self.contact_force, nb.start, nb.count, nb.index, m.params],
            [ctx.particle_acc],
        )


def solid_adhesions(spec) -> np.ndarray:
    """Akinci adhesion beta of each solid [-], at least one entry."""
    return np.asarray([s.adhesion for s in spec.solids] or [0.0], dtype=np.float32)


class AdhesionAkinci2013(Term):
    """a_i = -K_coh sigma sum_k beta_k Psi_k A(r_ik) r_hat_ik over wall particles k (Akinci 2013 adhesion), with A
    normalised like the cohesion kernel and K_coh the lattice K of cohesion alone, so beta = 1 pulls the liquid
    to the wall like its own cohesion. On where sigma > 0 and some solid has adhesion > 0; works with either
    surface-tension model and beside any wetting model."""

    name = "adhesion_akinci2013"
    citation = "Akinci, Akinci & Teschner 2013, ACM TOG 32(6):182, eq. 7 (adhesion kernel A)"
    kernel_names = ("eval_adhesion_akinci",)

    @classmethod
    def enabled(cls, spec) -> bool:
        return spec.physics.surface_tension > 0.0 and any(s.adhesion > 0.0 for s in spec.solids)

    def __init__(self, model):
        super().__init__(model)
        spec = model.spec
        dx, h, dim = spec.numerics.particle_spacing, spec.support_radius, spec.dimension
        scale = surface_tension_scale(dx, h, dim, spec.physics.density, 0.0, spec.numerics.zero_virial_cohesion)
        self.gamma = scale.K * spec.physics.surface_tension
        self.adhesion_norm = adhesion_norm(h, dim)
        self.adhesions = wp.array(solid_adhesions(spec), dtype=float, device=model.device)

    def apply(self, ctx: StepContext) -> None:
        m = self.model
        nb = ctx.neighbors
        ctx.launch(
            wk.eval_adhesion_akinci,
            m.fluid_count,
            [
                ctx.state.particle_x,
                m.wall_solid,
                self.adhesions,
                nb.start,
                nb.count,
                nb.index,
                m.params,
                self.gamma,
                self.adhesion_norm,
            ],
            [ctx.particle_acc],
        )


class ContactAngleWallImages(Term):
    """Contact angle as a boundary condition of the curvature: the liquid's colour-field normals and
    curvature near a solid include the liquid's images in the local wall plane, the image normals turned
    so that a surface meeting the wall at the solid's theta_eq continues smoothly (kernels/wall_images.py).
    No body force: the angle acts through the Laplace-pressure Dirichlet values of the PPE. On with
    physics.wetting = "contact_angle", sigma > 0, surface_tension_model = "laplace_pressure" and a solid."""

    name = "contact_angle_wall_images"
    citation = "Brackbill, Kothe & Zemach 1992 wall adhesion, as wall images of the colour field"
    kernel_names = ("find_wall_planes", "add_wall_image_normals", "mirrored_surface_curvature")

    @classmethod
    def enabled(cls, spec) -> bool:
        p = spec.physics
        return (
            p.wetting == "contact_angle"
            and p.surface_tension > 0.0
            and p.surface_tension_model == "laplace_pressure"
            and bool(spec.solids)
        )

    def __init__(self, model):
        super().__init__(model)
        self.cosines = wp.array(solid_cosines(model.spec), dtype=float, device=model.device)
        num = model.spec.numerics
        self.lift = float(num.wall_image_lift * num.particle_spacing)  # mirror plane above the wall surface [m]
        self.plane_normal = None

    @classmethod
    def plan_note(cls, spec) -> str:
        lift = spec.numerics.wall_image_lift
        return cls.citation + (f", mirror plane {lift:g} dx above the wall surface" if lift > 0.0 else "")

    def prepare(self, ctx: StepContext) -> None:
        """Wall planes, then the image part of the normals the surface-tension term computed."""
        m = self.model
        n = m.fluid_count
        if self.plane_normal is None or self.plane_normal.shape[0] != n:
            self.plane_normal = wp.zeros(n, dtype=wp.vec3, device=m.device)
            self.plane_offset = wp.zeros(n, dtype=float, device=m.device)
            self.plane_cos = wp.zeros(n, dtype=float, device=m.device)
        nb = ctx.neighbors
        lists = [nb.start, nb.count, nb.index]
        planes = [self.plane_normal, self.plane_offset, self.plane_cos]
        ctx.launch(
            wik.find_wall_planes,
            n,
            [
                ctx.state.particle_x,
                m.wall_normal,
                m.wall_depth,
                m.wall_solid,
                self.cosines,
                *lists,
                m.params,
                self.lift,
            ],
            planes,
        )
        ctx.launch(
            wik.add_wall_image_normals,
            n,
            [ctx.state.particle_x, ctx.buffers["density"], self.plane_normal, self.plane_offset, *lists, m.params],
            [ctx.buffers["normal"]],
        )
        ctx.buffers["wall_planes"] = planes

    def apply(self, ctx: StepContext) -> None:
        """Nothing: SurfaceTensionLaplacePressure.apply launches mirrored_surface_curvature with the planes."""
