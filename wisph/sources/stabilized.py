"""Stabilised ISPH source term (Asai et al. 2012), Eq. (27):

    b_i = (rho0/dt) <div u*_i> + alpha (rho0 - rho^n_i)/dt^2,   alpha in [0, 1].

alpha = 0 is exactly the divergence-free form (17); the density term, which relaxes the summation density
back to rho0 over many steps, acts on fluid rows only (wall rows take the divergence term, as in (17)).

Its target is rho0 everywhere, also within the cutoff of a free-surface particle, where the kernel's truncation
leaves the summation density short (0.7 % one row under a still surface at a 3h cutoff): relaxed by alpha, the
term packs that row slightly, a -0.1 to -0.3 % change in sum m/rho in the first second, then steady. With the
target of :mod:`wisph.sources.density_invariant` there (``rho_target``, rho^n: no density term within the
cutoff of the surface) the still tank at d0 = 0.01 m drifted more (-0.21 % against -0.15 % over 4 s at
alpha = 0.005, CPU), the near-surface rows then losing volume as (17) does, and marin_2d's P1 rose later (onset
t* = 2.69 against 2.60 at d0 = 0.01 m).
"""

import warp as wp

from ..particles import FLUID
from . import Parameter, SourceFields, SourceTerm, register

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _stabilized(div_u_star: wp.array(dtype=wp.float32), rho: wp.array(dtype=wp.float32), kind: wp.array(dtype=wp.int32),
                rho0: float, dt: float, alpha: float, b: wp.array(dtype=wp.float64)):
    i = wp.tid()
    value = wp.float64(rho0 / dt) * wp.float64(div_u_star[i])
    if kind[i] == FLUID:
        value += wp.float64(alpha) * (wp.float64(rho0) - wp.float64(rho[i])) / wp.float64(dt * dt)
    b[i] = value


@register
class Stabilized(SourceTerm):
    name = "stabilized"
    summary = "divergence-free plus relaxed density error (Asai et al. 2012): both, weighted by alpha"
    equation = "(27)"
    parameters = (
        Parameter("alpha", "float", 0.005, "relaxation of the density error; 0 is divergence_free (paper: "
                  "0.005 at dt = 1e-3 s, 0.0013 at dt = 5e-4 s, d0 = 0.01 m)", low=0.0, high=1.0,
                  scales="dt^2"),
    )
    needs = frozenset({"div_u_star", "rho"})

    def source(self, fields: SourceFields, b: wp.array) -> None:
        wp.launch(_stabilized, dim=fields.n,
                  inputs=[fields.div_u_star, fields.rho, fields.kind, fields.rho0, fields.dt, self.alpha, b],
                  device=fields.device)
