"""The empty-side scan of Marrone et al. (2010): a particle is on the free surface when the region on its
outward side holds no neighbour.

1. lambda_i, the smallest eigenvalue of M_i = sum_j V0 (x_j - x_i) (x) grad_i W_ij with V0 = m / rho0 (the
   inverse of the renormalisation matrix, as :func:`wisph.operators.renormalisation`; the identity for a full
   support), over the neighbours that fill space (fluid, and walls that are not dry):
   lambda_i <= 0.2 is a free-surface particle (a lone particle or a filament), lambda_i > 0.75 an interior one;
2. in between, the outward normal n_i = -M_i^-1 grad C_i / |M_i^-1 grad C_i| with grad C_i = sum_j V0 grad_i W_ij,
   the point T = x_i + R n_i, and the umbrella: a neighbour j farther than sqrt(2) R from i that lies within R of
   T, or one nearer than sqrt(2) R that lies in the cone |n . (x_j - T)| + |x_j - T - (n . (x_j - T)) n| < R,
   makes i an interior particle. None there: i is on the free surface.

R is ``radius`` d0; Marrone et al. take R = h with h = 1.33 d0 for a kernel of support 2h. Neighbours are the
step's list, so a scan region that reaches past the kernel's cutoff (2 R > cutoff) sees only the part inside it.

Where it fails: the normal is that of the particle's support, so at a corner where the surface meets a wall or
in a splash of a few particles it may point askew and pass a neighbour by; and with R much under d0 the cone
misses the particle straight above, flagging the second row. In a thin, fast sheet particles pair up: marin_2d
at d0 = 0.01 m (push walls) stopped at t* = 2.37, a pair at the arriving front's toe at 1.51 rho0 with 390 Pa at
t = 0.17 s, the first of the faults; with every negative fluid pressure cut to 0 after the solve (no tension to
pull particles together) it stopped at the same impact, so the pairing is not tension.
"""

import warp as wp

from ..neighbours import Pairs
from ..particles import FLUID
from ..registry import Parameter
from . import METHODS, FreeSurfaceMethod, SurfaceFields, mark_dry_walls, present

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _umbrella_test(pairs: Pairs, x: wp.array(dtype=wp.vec3), kind: wp.array(dtype=wp.int32), volume: float,
                   radius: float, free_surface: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if kind[i] != FLUID:
        return
    n = pairs.count.shape[0]
    xi = x[i]
    m = wp.mat33(0.0)  # M_i and grad C_i over the neighbours that fill space
    grad_c = wp.vec3(0.0)
    for k in range(pairs.count[i]):
        slot = k * n + i
        j = pairs.index[slot]
        if present(kind, free_surface, j):
            xij = xi - x[j]
            weight = volume * pairs.dwdr_over_r[slot]
            m -= weight * wp.outer(xij, xij)
            grad_c += weight * xij
    if m[2, 2] == 0.0:  # 2D
        m[2, 2] = 1.0
    eigenvectors, eigenvalues = wp.eig3(m)
    smallest = wp.min(eigenvalues[0], wp.min(eigenvalues[1], eigenvalues[2]))
    if smallest <= 0.2 or smallest > 0.75:
        free_surface[i] = wp.where(smallest <= 0.2, 1, 0)
        return
    normal = -(wp.inverse(m) * grad_c)
    length = wp.length(normal)
    if length == 0.0:
        free_surface[i] = 0
        return
    normal = normal / length
    target = xi + radius * normal
    near = wp.sqrt(2.0) * radius
    covered = int(0)
    for k in range(pairs.count[i]):
        j = pairs.index[k * n + i]
        if present(kind, free_surface, j):
            to_target = x[j] - target
            if wp.length(x[j] - xi) >= near:
                if wp.length(to_target) < radius:
                    covered = 1
            else:
                along = wp.dot(normal, to_target)
                if wp.abs(along) + wp.length(to_target - along * normal) < radius:
                    covered = 1
    free_surface[i] = 1 - covered


@METHODS.register
class Geometric(FreeSurfaceMethod):
    name = "geometric"
    summary = "no neighbour in the umbrella on the particle's outward side (Marrone et al. 2010)"
    reference = "Marrone, Colagrossi, Le Touze & Graziani, J. Comput. Phys. 229 (2010) 3652"
    parameters = (
        Parameter("radius", "float", 1.33, "R / d0, the size of the scanned region on the outward side", low=0.5,
                  high=2.0),
    )

    def detect(self, fields: SurfaceFields, free_surface: wp.array) -> None:
        mark_dry_walls(fields, free_surface)
        wp.launch(_umbrella_test, dim=fields.n, device=fields.device,
                  inputs=[fields.pairs, fields.x, fields.kind, fields.mass / fields.rho0, self.radius * fields.d0,
                          free_surface])
