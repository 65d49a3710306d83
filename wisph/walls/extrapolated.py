"""Wall pressure extrapolated from the fluid (Adami, Hu & Adams 2012), solved in turn with the fluid's each step.

Every wall particle w beside the fluid takes the Shepard-weighted pressure of its fluid neighbours f carried to
it along gravity (a fixed wall has no acceleration):

    P_w = sum_f W_wf (P_f + rho0 g . (x_w - x_f)) / sum_f W_wf,   at least 0,

which holds grad P . n = rho0 g . n across the wall face: the hydrostatic Neumann condition of a wall at rest.
In the PPE the walls are Dirichlet rows at those values. P_f is the pressure the PPE is solving for, so the
walls' values and the fluid's solution are solved in turn: the step solves with the walls at the previous
step's values, then ``sweeps`` times extrapolates from the new fluid pressure and solves again (each a
warm-started PCG, so the outer sweeps cost most of a solve each).

Where it fails: with a single sweep (the walls one step late) the fluid beside a wall rises above the wall's
pressure within the solve and is drawn in; the still tank at d0 = 0.01 m tore its bottom corners within 0.3 s.
Four sweeps hold a still tank (2 s at d0 = 0.01 m) and the MARIN impact (to t* = 4 at d0 = 0.02 m) with the
stabilised source term, at about five solves a step; with density_invariant the still tank at d0 = 0.01 m
blows up within 0.09 s (interior particles past 1.2 rho0), where the walls as unknowns hold it for 4 s. A
negative extrapolation (suction behind a wall's fluid) is cut to 0. A wall particle has no velocity of its own
here, so a moving wall would need its acceleration in the formula.
"""

import warp as wp

from ..kernels import KernelParams, kernel_w
from ..neighbours import Pairs
from ..particles import FLUID, WALL
from ..registry import Parameter
from . import TREATMENTS, WallFields, WallTreatment

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _extrapolate(pairs: Pairs, x: wp.array(dtype=wp.vec3), kind: wp.array(dtype=wp.int32),
                 p: wp.array(dtype=wp.float64), k: KernelParams, rho0: float, gravity: wp.vec3,
                 p_dirichlet: wp.array(dtype=wp.float64)):
    i = wp.tid()
    if kind[i] != WALL:
        return
    n = pairs.count.shape[0]
    weights = float(0.0)
    weighted = wp.float64(0.0)
    for c in range(pairs.count[i]):
        j = pairs.index[c * n + i]
        if kind[j] == FLUID:
            r = x[i] - x[j]
            w = kernel_w(wp.length(r), k)
            weights += w
            weighted += wp.float64(w) * (p[j] + wp.float64(rho0 * wp.dot(gravity, r)))
    value = wp.float64(0.0)
    if weights > 0.0:
        value = wp.max(weighted / wp.float64(weights), wp.float64(0.0))
    p_dirichlet[i] = value
    p[i] = value


@TREATMENTS.register
class Extrapolated(WallTreatment):
    name = "extrapolated"
    summary = "wall pressure extrapolated from the fluid with the hydrostatic gradient (Adami et al. 2012)"
    reference = "Adami, Hu & Adams, J. Comput. Phys. 231 (2012) 7057"
    parameters = (
        Parameter("sweeps", "int", 4, "extrapolate-and-solve sweeps after each step's first solve (one "
                  "lagged sweep tears a still tank's corners)", low=1, high=50),
    )
    unknowns = False

    def after_solve(self, fields: WallFields) -> None:
        wp.launch(_extrapolate, dim=fields.n, device=fields.device,
                  inputs=[fields.pairs, fields.x, fields.kind, fields.p, fields.kernel, fields.rho0, fields.gravity,
                          fields.p_dirichlet])
