"""What a force term is: a scene switch, the kernels it launches, and apply() adding to a_i."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import warp as wp

from ..kernels import integrate as ik


@dataclass
class StepContext:
    """What a term may read during one step (device arrays of the current state)."""

    model: Any
    state: Any
    neighbors: Any
    particle_acc: wp.array  # accumulated non-pressure acceleration [m/s^2], shape [fluid_count]
    launch: Any  # callable(kernel, dim, inputs, outputs): records the launch for the step plan
    buffers: dict


class Term:
    """A non-pressure force. Subclasses name themselves after the method and paper."""

    name: ClassVar[str] = ""
    citation: ClassVar[str] = ""
    kernel_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, model):
        self.model = model

    @classmethod
    def enabled(cls, spec) -> bool:
        raise NotImplementedError

    @classmethod
    def kernels_for(cls, spec) -> tuple[str, ...]:
        """The kernels this term launches in ``spec``'s step (``kernel_names`` unless an option drops some)."""
        return cls.kernel_names

    @classmethod
    def plan_note(cls, spec) -> str:
        """The step plan's comment for this term in ``spec`` (its citation unless an option adds to it)."""
        return cls.citation

    def prepare(self, ctx: StepContext) -> None:
        """Passes that must run before any term applies (e.g. surface normals)."""

    def apply(self, ctx: StepContext) -> None:
        raise NotImplementedError

    def dt_limit(self) -> float:
        """Largest stable time step this term allows [s] (inf if none)."""
        return float("inf")


def accumulate_accelerations(launch, model, state, neighbors, acc, terms, buffers, has_gravity: bool) -> StepContext:
    """Non-pressure accelerations of one step into ``acc`` [m/s^2]: gravity (or zero), then every term's
    prepare() and, after all of them, every term's apply() (a wetting term rewrites the normals that the
    surface tension's apply() reads). Shared by the ISPH and WCSPH solvers; returns the step's context."""
    n = model.fluid_count
    if has_gravity:
        launch(ik.apply_gravity, n, [model.params], [acc])
    else:
        launch(ik.clear_vec3, n, [], [acc])
    ctx = StepContext(model, state, neighbors, acc, launch, buffers)
    for term in terms:
        term.prepare(ctx)
    for term in terms:
        term.apply(ctx)
    return ctx
