"""Scene specification: frozen, validated dataclasses with SI units and no Warp dependency.

A scene is read from TOML by :func:`dropsph_warp.scene_parser.parse_scene` (validation lives there)
and turned into device data by :func:`dropsph_warp.model.build_model`.  Vectors always have three
components here; 2D scenes give two in the file and get ``z = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

Vec3 = tuple[float, float, float]

#: File types a mesh solid may be read from (OBJ / PLY through trimesh, USD through pxr).
MESH_SUFFIXES = (".obj", ".ply", ".usd", ".usda", ".usdc")


@dataclass(frozen=True)
class DomainSpec:
    """Axis-aligned simulation box [m]. Fluid particles that leave it are removed and counted."""

    lower: Vec3
    upper: Vec3


@dataclass(frozen=True)
class FluidBodySpec:
    """One body of liquid, sampled on a regular lattice of the scene's particle spacing.

    shape: ``"sphere"`` (a circle in 2D: ``center``, ``radius``) or ``"box"`` (``lower``, ``upper``).
    velocity: initial velocity [m/s].
    """

    shape: str
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.0
    lower: Vec3 = (0.0, 0.0, 0.0)
    upper: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    name: str = ""


@dataclass(frozen=True)
class SolidSpec:
    """A static no-slip solid, represented by layers of boundary particles.

    shape: ``"plane"`` (``point`` on the surface and outward ``normal``; the solid fills the half-space
    behind it, clipped to the domain), ``"box"`` (``lower``, ``upper``) or ``"mesh"`` (a triangle mesh
    read from ``file``, an OBJ / PLY file or a USD stage with the Mesh ``prim``; placed by
    x = translate [m] + R(rotate [deg about x, then y, then z]) scale x_file; sampled by
    :mod:`dropsph_warp.mesh_solids`; an open mesh is a sheet ``thickness`` [m] deep behind its face
    normals, 0 = the full boundary layer depth; wall normals are smoothed across edges whose faces differ
    by at most ``crease_angle`` [deg], 0 = flat face normals). ``file`` is stored resolved (relative to
    the scene file).
    contact_angle: equilibrium contact angle theta_eq [deg] of the liquid on this solid (used by wetting).
    adhesion: Akinci 2013 adhesion coefficient beta [-]; 0 disables adhesion to this solid.
    """

    shape: str
    name: str = ""
    point: Vec3 = (0.0, 0.0, 0.0)
    normal: Vec3 = (0.0, 1.0, 0.0)
    lower: Vec3 = (0.0, 0.0, 0.0)
    upper: Vec3 = (0.0, 0.0, 0.0)
    contact_angle: float = 90.0
    adhesion: float = 0.0
    file: str = ""
    prim: str = ""
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    scale: float = 1.0
    thickness: float = 0.0
    crease_angle: float = 30.0


@dataclass(frozen=True)
class PhysicsSpec:
    """Physical constants.

    density: rest density rho0 [kg/m^3]; viscosity: dynamic viscosity mu [Pa s]; gravity [m/s^2];
    surface_tension: sigma [N/m] (0 switches surface tension off); wetting: ``"none"`` or
    ``"contact_force"`` (Breinlinger 2013 triple-line force using each solid's contact_angle);
    surface_tension_model: ``"akinci2013"`` (cohesion + curvature body forces scaled by K) or
    ``"laplace_pressure"`` (p = sigma kappa as the free-surface boundary value of the PPE).
    """

    density: float = 1000.0
    viscosity: float = 1.0e-3
    gravity: Vec3 = (0.0, -9.81, 0.0)
    surface_tension: float = 0.0
    wetting: str = "none"
    surface_tension_model: str = "laplace_pressure"


@dataclass(frozen=True)
class NumericsSpec:
    """Discretisation and solver settings.

    particle_spacing: lattice spacing dx [m]; support_ratio: kernel support radius h / dx [-].
    pressure_solver: ``"cg"`` or ``"jacobi"``; pressure_tolerance: relative residual [-];
    pressure_max_iterations: iteration cap per step; jacobi_relaxation: omega in (0, 1].
    cfl, viscous_number, force_number, capillary_number: the coefficients of the adaptive time step
    (see :meth:`dropsph_warp.solver.Solver.time_step_limit`); dt_max, dt_min [s]. density_relaxation: weight of the
    density-invariance source blended into the velocity-divergence PPE source [-].
    shifting: particle-shifting coefficient A of Lind et al. 2012 [-] (0 disables shifting).
    free_surface_threshold: position divergence below which a particle is free surface, as a
    fraction of the dimension [-]; None picks 0.8 in 2D and 0.87 in 3D (wall particles count as
    neighbours, so a liquid corner against a wall has div r ~ 0.75 d and must still be flagged).
    free_surface_scan_radius: radius of Marrone's umbrella scan in particle spacings [-] (1, the default; 1.5 is
    Marrone's smoothing length at h = 3 dx and no longer flags the interior of a lattice strained into rows ~2 dx
    apart; see :mod:`dropsph_warp.kernels.free_surface`).
    shifting_repulsion: coefficient C of Xu et al. 2009's close-pair shift C U dt rbar^2 sum_j x_ij / |x_ij|^3 added
    to the Fickian one [-] (0, the default, switches it off; see :mod:`dropsph_warp.kernels.shifting`).
    shifting_surface_band: particles with a free-surface neighbour closer than this many particle spacings lose
    the normal component of their shift [-]; None (the default) is the whole kernel support.  1.5 (the first row
    under the surface) together with ``free_surface_scan_radius = 1.5`` keeps a free 5:1 rectangle from bursting
    into jets (README "Free rectangles"; see :mod:`dropsph_warp.kernels.shifting`).
    shifting_surface_normal: the normal a shift within that band loses: ``"own"`` (the particle's own grad C, the
    default; the Fickian shift is -grad C, so nothing of it is left there) or ``"surface"`` (Lind et al. 2012: the
    kernel-weighted normal of the free-surface neighbours, so the shift along the surface remains).
    wall_image_lift: height of the wall-image mirror plane above the wall surface in particle spacings [-]
        (``physics.wetting = "contact_angle"``; 0, the default, mirrors in the wall surface).  The liquid's lowest
        row rests ~0.1 dx higher than the dx / 2 an ideal lattice would, and its images then leave a gap the
        curvature reads as a pinch; 0.1 together with ``shifting_surface_normal = "surface"`` settles the most
        sessile cases (README "Wetting"; :mod:`dropsph_warp.kernels.wall_images`).
    curvature_weight: weight w of Akinci's curvature term relative to cohesion (1 = as published) [-].
    curvature_estimator: the Laplace-pressure model's curvature, ``"wide_normal"`` (the renormalised divergence
    of a colour-field normal of support 2h, carried to the surface; see :mod:`dropsph_warp.kernels.curvature`)
    or ``"surface_layer"`` (the divergence of the support-h normals over the surface layer, before session 7).
    thin_sheet_faces: on a sheet one or two particles thick (free-surface particles with no interior fluid
    neighbour) keep the Laplace pressure at the sheet's edge only and set its faces' to zero, a flat face's
    (:mod:`dropsph_warp.kernels.thin_sheet`, the default); False leaves the estimator's value everywhere.
    free_surface_condition: how the PPE treats free-surface particles: ``"dirichlet"`` (their rows are p = 0 or
    sigma kappa, the default) or ``"ghost_fill"`` (Nair & Tomar 2014, the "improved free surface ISPH" of the seed's
    [RNM*19]: they keep their own incompressibility row and the missing part of their support is air at p = sigma
    kappa, held at the free surface dx / 2 out and extrapolated to the air's centroid; a sheet made only of surface
    particles then resists stretching, see :mod:`dropsph_warp.kernels.pressure`).
    wall_velocity: the no-slip walls' velocity in the viscous term: ``"rest"`` (wall particles at rest, the
    default) or ``"morris"`` (Morris et al. 1997: a wall particle at depth d_w seen from a fluid particle at
    height d_i carries -(d_w / d_i) u_i, the velocity difference capped at 1.5 u_i, so the velocity vanishes at
    the wall surface instead of half a support below it).
    frame_graph: advance each output frame as one device graph
    (:meth:`dropsph_warp.frame_graph.FrameGraphSolver.run_frame`: a CUDA graph on a GPU, no host round trip
    between steps; Warp's API capture on the CPU) in ``dropsph run`` and :func:`~dropsph_warp.runner.run_scene`,
    with either scheme and with the step guard (its retries decided on the device).  Results equal the
    host-driven steps bit for bit.
    step_retries: how often a rejected step (unconverged PPE, non-finite output, velocity jump) is retried
    from its input at half the dt (0 switches the step guard off; see :mod:`dropsph_warp.guards`).
    initial_overlap: ``"error"`` (fluid bodies overlapping solids or each other, and fluid particles closer
    than dx/2 to another particle at the start, are input errors) or ``"remove"`` (such bodies are allowed
    and the overlapping fluid particles are removed before the first step, and reported).
    reorder_particles: sort the fluid particles into cell (Morton) order at the end of every ``advance()`` /
    frame, for memory locality (:mod:`dropsph_warp.reorder`); results change by float32 summation order only.
    scheme: ``"isph"`` (projection, the default) or ``"wcsph"`` (weakly compressible baseline, see
    :mod:`dropsph_warp.wcsph_solver`); sound_speed_factor: WCSPH c0 / U_ref [-]; delta_sph: WCSPH
    delta-SPH density diffusion coefficient [-] (0 switches it off); artificial_viscosity: WCSPH alpha [-].
    """

    particle_spacing: float
    support_ratio: float = 3.0
    pressure_solver: str = "cg"
    pressure_tolerance: float = 1.0e-4
    pressure_max_iterations: int = 2000
    jacobi_relaxation: float = 0.8
    cfl: float = 0.25
    viscous_number: float = 0.125
    force_number: float = 0.25
    capillary_number: float = 0.25
    dt_max: float = 1.0e-3
    dt_min: float = 1.0e-8
    density_relaxation: float = 0.1
    shifting: float = 2.0
    free_surface_threshold: float | None = None
    free_surface_scan_radius: float = 1.0
    shifting_surface_band: float | None = None
    shifting_repulsion: float = 0.0
    shifting_surface_normal: str = "own"
    wall_image_lift: float = 0.0
    curvature_weight: float = 1.0
    curvature_estimator: str = "surface_layer"
    thin_sheet_faces: bool = True
    free_surface_condition: str = "dirichlet"
    wall_velocity: str = "rest"
    zero_virial_cohesion: bool = True
    step_retries: int = 4
    frame_graph: bool = False
    initial_overlap: str = "error"
    reorder_particles: bool = False
    scheme: str = "isph"
    sound_speed_factor: float = 10.0
    delta_sph: float = 0.1
    artificial_viscosity: float = 0.02


#: ``output.layout``: one USD file, or one file per frame stitched with value clips into a shot file.
OUTPUT_LAYOUTS = ("single", "clips")
#: ``output.geometry``: UsdGeomPointInstancer with a sphere prototype, or UsdGeomPoints.
OUTPUT_GEOMETRIES = ("instancer", "points")
#: ``output.primvars``: per-particle values written with vertex interpolation (``wetness`` goes on the wall
#: particles, /Sim/Solids; the others on the fluid particles).
OUTPUT_PRIMVARS = ("density", "pressure", "speed", "free_surface", "droplet_id", "wetness")


@dataclass(frozen=True)
class OutputSpec:
    """Output settings: frames per second [1/s], frame count (or end_time [s]), the USD path and what it holds.

    layout: ``"single"`` (one file, held in memory until the run ends) or ``"clips"`` (one file per frame,
    value clips; for long runs). geometry: ``"instancer"`` or ``"points"``. primvars: names from
    :data:`OUTPUT_PRIMVARS`. mesh: write the liquid surface ``/Sim/Surface`` (3D); mesh_cell: grid spacing /
    dx; mesh_radius: splat kernel support / dx; mesh_smoothing: grid smoothing passes; mesh_iso: iso level of
    the liquid fraction (see :mod:`dropsph_warp.surface_mesh`).
    """

    fps: float = 60.0
    frames: int = 60
    path: str = "out/simulation.usdc"
    layout: str = "single"
    geometry: str = "instancer"
    primvars: tuple[str, ...] = ("density", "pressure", "free_surface")
    mesh: bool = False
    mesh_cell: float = 0.5
    mesh_radius: float = 2.0
    mesh_smoothing: int = 1
    mesh_iso: float = 0.5


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene. ``source`` is the file it came from (for error messages), or ``None``."""

    name: str
    dimension: int
    domain: DomainSpec
    physics: PhysicsSpec
    numerics: NumericsSpec
    output: OutputSpec
    fluids: tuple[FluidBodySpec, ...]
    solids: tuple[SolidSpec, ...] = ()
    description: str = ""
    source: Path | None = field(default=None, compare=False)

    @classmethod
    def from_toml(cls, path: str | Path, overrides: dict[str, str] | list[str] | None = None) -> SceneSpec:
        """Read and validate a scene file; ``overrides`` are ``"section.key=value"`` strings (or a dict)."""
        from .scene_parser import parse_scene

        return parse_scene(path, overrides)

    @property
    def particle_radius(self) -> float:
        """Radius of the sphere a particle represents [m] (half the spacing)."""
        return 0.5 * self.numerics.particle_spacing

    @property
    def free_surface_divergence(self) -> float:
        """Position-divergence value below which a particle is on the free surface [-]."""
        frac = self.numerics.free_surface_threshold
        if frac is None:
            frac = 0.8 if self.dimension == 2 else 0.87
        return frac * self.dimension

    @property
    def free_surface_scan_distance(self) -> float:
        """Radius of the free-surface umbrella scan [m]."""
        return self.numerics.free_surface_scan_radius * self.numerics.particle_spacing

    @property
    def shifting_surface_distance(self) -> float:
        """Distance to a free-surface particle under which a shift loses its normal component [m] (by default
        twice the support: every neighbour)."""
        band = self.numerics.shifting_surface_band
        if band is None:
            return 2.0 * self.support_radius
        return band * self.numerics.particle_spacing

    @property
    def support_radius(self) -> float:
        """Kernel support radius h [m]."""
        return self.numerics.support_ratio * self.numerics.particle_spacing
