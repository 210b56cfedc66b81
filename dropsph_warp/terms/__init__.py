"""Non-pressure force terms. Each is built only when the scene needs it (see :func:`active_terms`)."""

from .base import StepContext, Term, accumulate_accelerations
from .surface_tension import SurfaceTensionAkinci2013, SurfaceTensionLaplacePressure
from .viscosity import ViscosityMorris1997
from .wetting import AdhesionAkinci2013, ContactAngleWallImages, ContactForceBreinlinger2013

TERM_TYPES: tuple[type[Term], ...] = (
    ViscosityMorris1997,
    SurfaceTensionAkinci2013,
    SurfaceTensionLaplacePressure,
    ContactForceBreinlinger2013,
    ContactAngleWallImages,
    AdhesionAkinci2013,
)


def active_terms(spec) -> list[type[Term]]:
    """The term classes a scene switches on, in the order they are applied."""
    return [t for t in TERM_TYPES if t.enabled(spec)]


__all__ = [
    "StepContext",
    "accumulate_accelerations",
    "Term",
    "TERM_TYPES",
    "active_terms",
    "ViscosityMorris1997",
    "SurfaceTensionAkinci2013",
    "SurfaceTensionLaplacePressure",
    "ContactForceBreinlinger2013",
    "AdhesionAkinci2013",
    "ContactAngleWallImages",
]
