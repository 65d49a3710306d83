"""The kinematic wall condition (wisph.boundaries.Container): fluid that crosses a wall face is put back on it
with its velocity into the wall removed; fluid on the right side is not touched.

Cases in a 2D tank [0, 1] x [0, 1] with a box obstacle [0.4, 0.6] x [0, 0.2], and a 3D tank with a lid:
a particle below the floor moving down; one past the right wall moving right; one inside the obstacle just
under its top face; one above an open tank's top (left alone: no lid); one in the open, which must not move.
"""

import numpy as np
import warp as wp

from wisph.boundaries import container, keep_out_of_walls
from wisph.particles import FLUID, WALL
from wisph.scenes import load_scene


def guarded(dimension, x, u, kind, lid=False, obstacles=()):
    tank = container(dimension, [0.0] * dimension, [1.0] * dimension, lid, obstacles, "cpu")
    x = wp.array(np.asarray(x, np.float32), dtype=wp.vec3, device="cpu")
    u = wp.array(np.asarray(u, np.float32), dtype=wp.vec3, device="cpu")
    kind = wp.array(np.asarray(kind, np.int32), dtype=wp.int32, device="cpu")
    wp.launch(keep_out_of_walls, dim=len(kind), inputs=[tank, kind, x, u], device="cpu")
    return x.numpy(), u.numpy()


def test_fluid_is_put_back_on_the_face_it_crossed():
    x0 = [[0.3, -0.01, 0], [1.02, 0.5, 0], [0.45, 0.19, 0], [0.8, 1.3, 0], [0.3, 0.5, 0], [0.5, 0.1, 0]]
    u0 = [[1.0, -2.0, 0], [3.0, 0.5, 0], [0.2, -1.0, 0], [0.0, 2.0, 0], [0.7, -0.7, 0], [0.0, -1.0, 0]]
    kind = [FLUID] * 5 + [WALL]
    x, u = guarded(2, x0, u0, kind, obstacles=[((0.4, 0.0), (0.6, 0.2))])
    np.testing.assert_allclose(x[0], [0.3, 0.0, 0]), np.testing.assert_allclose(u[0], [1.0, 0.0, 0])
    np.testing.assert_allclose(x[1], [1.0, 0.5, 0]), np.testing.assert_allclose(u[1], [0.0, 0.5, 0])
    np.testing.assert_allclose(x[2], [0.45, 0.2, 0], rtol=1e-6), np.testing.assert_allclose(u[2], [0.2, 0.0, 0])
    np.testing.assert_allclose(x[3], x0[3]), np.testing.assert_allclose(u[3], u0[3])  # open top: free
    np.testing.assert_allclose(x[4], x0[4]), np.testing.assert_allclose(u[4], u0[4])  # in the open
    np.testing.assert_allclose(x[5], x0[5]), np.testing.assert_allclose(u[5], u0[5])  # walls never move


def test_lid_and_outward_motion():
    x0 = [[0.5, 0.5, 1.05], [0.5, -0.02, 0.5]]
    u0 = [[0.0, 0.0, 1.0], [0.0, 0.5, 0.0]]  # the second is already moving back in: keep its speed
    x, u = guarded(3, x0, u0, [FLUID, FLUID], lid=True)
    np.testing.assert_allclose(x[0], [0.5, 0.5, 1.0]), np.testing.assert_allclose(u[0], [0, 0, 0])
    np.testing.assert_allclose(x[1], [0.5, 0.0, 0.5]), np.testing.assert_allclose(u[1], [0, 0.5, 0])


def test_scene_obstacle_is_the_snapped_box():
    layout = load_scene("kleefsman_3d").layout()
    (lo, hi), = layout.obstacles
    np.testing.assert_allclose(lo, [0.66, 0.30, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [0.82, 0.70, 0.16], atol=1e-9)
