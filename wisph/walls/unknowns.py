"""Walls as PPE unknowns: the treatment of the paper (and of Shao & Lo 2003): see :mod:`wisph.walls`.

``contact`` says which wall particles beside the fluid carry pressure:

- ``"push"``: every one, however little fluid is beside it, and none that would pull: after the solve, a wall row
  whose pressure came out negative is made P = 0 and the PPE solved again once (a wall can stop water but cannot
  hold it to itself; the fluid there separates). With every wall row an unknown, water rising off a floor under
  upward gravity was held at -1.8 to -3.7 kPa; with the release the floor reads 0 and the water falls away as a
  free body would.
- ``"density"`` (the default): as the free-surface detection leaves them: a wall particle whose summation density
  is under 0.97 of its full-tank value is dry and carries P = 0. That pins the wall pressure to zero beside any
  sheet thinner than the kernel's reach and under the tip of an arriving flow, which then meets the wall with no
  pressure to stop it (the wall clamp took 25-75 % of the arriving momentum in ``marin_2d``'s first impact, and
  P1 rose Δt* = 0.19 late at d0 = 0.02 m).

Where it fails: the wall pressure is a harmonic continuation, not a physical law, so at a convex corner or behind
a thin obstacle it depends on how many wall rows the kernel reaches. With ``"push"`` the walls within a kernel's
reach above a waterline carry the continuation of the surface particles' pressure, about rho g 2.5 d0 (a still
tank's side-wall force +3.8 % at d0 = 0.02 m; kleefsman_3d's box-face P3 +80 % at 0.04 m); a wall row released in
a step is an unknown again in the next (no memory); and the second solve, with the preconditioner built again,
costs a step up to twice the PPE's work where walls pull (in a splashing flow, most steps: kleefsman_3d at 0.04 m
took 15.3 PPE iterations a step against 7.6).

Much of the waterline's excess comes back through the surface pressure: a free-surface particle beside the wall
takes P = offset |grad P| (stage 6), and the wall rows above the waterline continue it; with
``free_surface.offset = 0`` push reads the side wall 0.9 points above the density rule instead of 3.4
(hydrostatic_2d, 0.3 s), though both then read 3-4 % low. Leaving the walls out of that gradient (the renormalised
gradient over fluid neighbours only) does not lower it: +2.5 % against +2.3 % over 0.1-0.3 s (the density rule +0.6
%); the wall rows one and two above the waterline carry 2-3 cm of head where the density rule has 0. Carrying
pressure only on dry walls within 1.5 h (2 h) of a fluid particle that is not on the free surface halves the excess
(side-wall force +0.6 % against +1.6 %, hydrostatic_2d, 0.3 s) but loses the impact: marin_2d's P1 onset at d0 =
0.02 m comes at t* = 2.86 (2.73), later than with the density rule, since the tip of the arriving flow is free
surface through and through.
"""

import warp as wp

from ..particles import FLUID
from ..registry import Parameter
from . import TREATMENTS, WallFields, WallTreatment

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _wet(kind: wp.array(dtype=wp.int32), free_surface: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if kind[i] != FLUID:
        free_surface[i] = 0


@wp.kernel
def _release(kind: wp.array(dtype=wp.int32), p: wp.array(dtype=wp.float64), free_surface: wp.array(dtype=wp.int32),
             released: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if kind[i] != FLUID and free_surface[i] == 0 and p[i] < wp.float64(0.0):
        free_surface[i] = 1
        p[i] = wp.float64(0.0)
        wp.atomic_add(released, 0, 1)


@TREATMENTS.register
class Unknowns(WallTreatment):
    name = "unknowns"
    summary = "wall particles beside the fluid are PPE unknowns (divergence source, u_wall = 0)"
    reference = "Shao & Lo, Adv. Water Resour. 26 (2003) 787; Asai et al., J. Appl. Math. (2012) 139583"
    parameters = (
        Parameter("contact", "str", "density", "which wall particles beside the fluid carry pressure: push (all, "
                  "and none that would pull: those are solved again as P = 0) or density (those whose summation "
                  "density reaches 0.97 of the full-tank value)", choices=("push", "density")),
    )
    unknowns = True

    def mark(self, fields: WallFields) -> None:
        if self.contact == "push":
            wp.launch(_wet, dim=fields.n, inputs=[fields.kind, fields.free_surface], device=fields.device)

    def release(self, fields: WallFields) -> int:
        if self.contact != "push":
            return 0
        released = getattr(self, "_released", None)
        if released is None or released.device != wp.get_device(fields.device):
            released = self._released = wp.zeros(1, dtype=wp.int32, device=fields.device)
        released.zero_()
        wp.launch(_release, dim=fields.n, inputs=[fields.kind, fields.p, fields.free_surface, released],
                  device=fields.device)
        return int(released.numpy()[0])
