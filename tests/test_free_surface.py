"""Free-surface detection (wisph.projection stage 2): the density test, and the particle-count test of Tanaka &
Masunaga (2010) that catches a droplet squeezed above rho0.

A 3 x 3 droplet squeezed to 0.6 d0 spacing has a summation density near 1.9 rho0 at its centre, so the density
test alone (rho < beta rho0) calls its centre particle interior: the droplet has a PPE row that is not P = 0
yet touches no P = 0 row, and the PPE is singular on it. Each of its particles has 8 neighbours where a lattice
particle has 24 (2D, 3h cutoff), so with ``free_surface_count = 0.8`` (at least 20 needed) all nine are
free-surface particles. The lattice counts are checked against the nodes inside the cutoff.
"""

import itertools

import numpy as np
import pytest
import warp as wp

from wisph.kernels import Kernel, lattice_mass, lattice_neighbours
from wisph.neighbours import NeighbourList
from wisph.operators import Operators
from wisph.particles import FLUID
from wisph.projection import _density_and_surface


@pytest.mark.parametrize("dim, cutoff, expected", [(2, 2, 8), (2, 3, 24), (3, 2, 26), (3, 3, 92)])
def test_lattice_neighbours(dim, cutoff, expected):
    assert lattice_neighbours(Kernel(dim, 0.1, cutoff), 0.1) == expected


def flags(count_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    d0, rho0, beta = 0.1, 1000.0, 0.97
    kernel = Kernel(2, d0, 3)
    x = np.array(list(itertools.product([-1.0, 0.0, 1.0], repeat=2))) * 0.6 * d0
    x3 = np.zeros((len(x), 3), np.float32)
    x3[:, :2] = x
    n = len(x3)
    positions = wp.array(x3, dtype=wp.vec3, device="cpu")
    neighbours = NeighbourList(n, kernel, d0, x3.min(0) - d0, x3.max(0) + d0, "cpu")
    neighbours.build(positions)
    mass = lattice_mass(kernel, d0, rho0)
    operators = Operators(neighbours, mass, rho0)
    count_min = int(np.ceil(count_fraction * lattice_neighbours(kernel, d0)))
    rho = wp.zeros(n, dtype=wp.float32, device="cpu")
    surface = wp.zeros(n, dtype=wp.int32, device="cpu")
    wp.launch(_density_and_surface, dim=n,
              inputs=[neighbours.pairs, wp.full(n, FLUID, dtype=wp.int32, device="cpu"),
                      wp.full(n, rho0, dtype=wp.float32, device="cpu"), mass, operators.w0, rho0, beta, count_min,
                      rho, surface], device="cpu")
    return rho.numpy() / rho0, surface.numpy()


def test_density_test_misses_a_squeezed_droplet():
    rho, surface = flags(0.0)
    centre = 4
    assert rho[centre] > 1.5 and surface[centre] == 0


def test_count_test_catches_a_squeezed_droplet():
    _, surface = flags(0.8)
    assert surface.tolist() == [1] * 9
