"""The per-particle fields a PPE source term may read (its ``needs``), each declared once in one registry.

A field is a :class:`Field`: its name, meaning, unit, Warp dtype and a compute function ``compute(context)``
that fills ``context.out`` (one value per particle, on the device) from a :class:`FieldContext`. The
projection step (:class:`wisph.projection.ProjectionStep`) computes exactly the fields its strategy needs,
after the predictor (stage 3: ``particles.u_star`` holds u*) and before the source term (stage 4), and hands
them to the strategy by name (:class:`wisph.sources.SourceFields`). A field without a compute function is a
particle field the step keeps current itself (rho^n, stage 2), given to every strategy. Each field is a
particle array (:meth:`wisph.particles.Particles.add`), reordered with the others.

Built in: ``rho``, ``div_u_star``, ``rho_star`` and ``rho_target`` (the density (22) restores: rho0, or rho^n
where a free surface within the cutoff truncates the summation density). A plugin adds one with
:func:`register_field`, before a strategy that needs it is registered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import warp as wp

from .kernels import Kernel, KernelParams, kernel_w
from .neighbours import NeighbourList, Pairs
from .operators import divergence_kernel
from .particles import FLUID, Particles


@dataclass
class FieldContext:
    """What a field's compute function reads: the particles (``u_star`` holds the predicted velocity u*), the
    neighbour list of x^n (``neighbours.pairs``), the kernel, the particle mass (kg), rho0 (kg/m^3), the step's
    dt (s), ``out`` (the field's array, to fill) and ``scratch``, a dict the field keeps from step to step for
    its own buffers."""

    particles: Particles
    neighbours: NeighbourList
    kernel: Kernel
    mass: float
    rho0: float
    dt: float
    out: wp.array
    scratch: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Field:
    """One field a strategy may need: ``name`` (an identifier), ``meaning``, ``unit``, its Warp ``dtype`` and
    ``compute(context)`` (None: the step keeps the particle field of that name current itself)."""

    name: str
    meaning: str
    unit: str
    dtype: Any
    compute: Callable[[FieldContext], None] | None = None


FIELDS: dict[str, Field] = {}


def register_field(name: str, meaning: str, unit: str, dtype, compute: Callable[[FieldContext], None]) -> Field:
    """Declare a field that strategies may list in ``needs``; ``compute(context)`` fills ``context.out``."""
    if not name.isidentifier():
        raise TypeError(f"field name {name!r} must be an identifier")
    if name in FIELDS:
        raise TypeError(f"field {name!r} is already registered")
    FIELDS[name] = Field(name, meaning, unit, dtype, compute)
    return FIELDS[name]


def unknown_fields(names) -> str | None:
    """None if every name is a registered field, else a line naming the unknown ones and the available."""
    unknown = set(names) - set(FIELDS)
    if not unknown:
        return None
    return f"unknown fields {sorted(unknown)}; available: {sorted(FIELDS)}"


@wp.kernel
def _intermediate_positions(x: wp.array(dtype=wp.vec3), u_star: wp.array(dtype=wp.vec3), dt: float,
                            x_star: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x_star[i] = x[i] + dt * u_star[i]


@wp.kernel
def _density_on_grid(grid: wp.uint64, x: wp.array(dtype=wp.vec3), kind: wp.array(dtype=wp.int32), k: KernelParams,
                     mass: float, rho0: float, rho: wp.array(dtype=wp.float32)):
    i = wp.tid()
    if kind[i] != FLUID:
        rho[i] = rho0
        return
    xi = x[i]
    s = float(0.0)
    for j in wp.hash_grid_query(grid, xi, k.radius):
        s += kernel_w(wp.length(xi - x[j]), k)
    rho[i] = mass * s


@wp.kernel
def _density_target(pairs: Pairs, kind: wp.array(dtype=wp.int32), free_surface: wp.array(dtype=wp.int32),
                    rho: wp.array(dtype=wp.float32), rho0: float, target: wp.array(dtype=wp.float32)):
    i = wp.tid()
    target[i] = rho0
    if kind[i] != FLUID:
        return
    if free_surface[i] == 1:
        target[i] = rho[i]
        return
    n = pairs.count.shape[0]
    for c in range(pairs.count[i]):
        j = pairs.index[c * n + i]
        if free_surface[j] == 1 and kind[j] == FLUID:
            target[i] = rho[i]
            return


def _launch(context: FieldContext, kernel, inputs) -> None:
    wp.launch(kernel, dim=context.particles.n, inputs=inputs, device=context.particles.device)


def _div_u_star(context: FieldContext) -> None:
    P = context.particles
    _launch(context, divergence_kernel, [context.neighbours.pairs, P.x, P.rho, P.u_star, context.mass, context.out])


def _rho_star(context: FieldContext) -> None:
    """A second neighbour search, on the intermediate positions x* (its grid and x* kept in ``scratch``)."""
    P, scratch = context.particles, context.scratch
    if not scratch:
        scratch["x_star"] = wp.zeros(P.n, dtype=wp.vec3, device=P.device)
        scratch["grid"] = wp.HashGrid(*context.neighbours.grid_dims, device=P.device)
        scratch["grid"].reserve(P.n)
    _launch(context, _intermediate_positions, [P.x, P.u_star, context.dt, scratch["x_star"]])
    scratch["grid"].build(scratch["x_star"], context.kernel.radius)
    _launch(context, _density_on_grid, [scratch["grid"].id, scratch["x_star"], P.kind, context.kernel.params(),
                                        context.mass, context.rho0, context.out])


def _rho_target(context: FieldContext) -> None:
    P = context.particles
    _launch(context, _density_target, [context.neighbours.pairs, P.kind, P.free_surface, P.rho, context.rho0,
                                       context.out])


FIELDS["rho"] = Field("rho", "rho^n, summation density (21) at the start of the step; walls carry rho0", "kg/m^3",
                      wp.float32)
register_field("div_u_star", "<div u*>, divergence (12) of the predicted velocity", "1/s", wp.float32, _div_u_star)
register_field("rho_target", "the density the density-invariance condition (22) restores: rho0 where the support "
               "is full, rho^n within the cutoff of a free-surface particle (there the surface truncates the "
               "summation density, which then measures no compression)", "kg/m^3", wp.float32, _rho_target)
register_field("rho_star", "rho*, summation density (21) at the intermediate positions x* = x^n + dt u*", "kg/m^3",
               wp.float32, _rho_star)
