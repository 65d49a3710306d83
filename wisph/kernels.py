"""The smoothing kernel: the quintic spline of Eq. (5).

With q = r/h the spline is

    W = gamma [(3-q)^5 - 6(2-q)^5 + 15(1-q)^5]   q < 1
    W = gamma [(3-q)^5 - 6(2-q)^5]                1 <= q < 2
    W = gamma (3-q)^5                             2 <= q < 3,  0 beyond.

Normalisation. The paper prints gamma = 7/(478 pi h^2) in 2D (exact) and 3/(359 pi h^3) in 3D, whose
integral is 1.0028; the exact 3D constant 1/(120 pi h^3) is used here.

Cutoff. The support is 3h, but the paper sets W = 0 beyond r = 2h (section 2.1) to cut the neighbour count.
A plain truncation drops 1.0 % (2D) and 2.6 % (3D) of the kernel's mass and leaves a jump W(2h) at the cutoff,
which biases every gradient by the surface term W(2h)|B_2h| (about 6 % in 2D). With ``cutoff = 2`` wisph
therefore uses the truncated spline shifted by its value at the cutoff and renormalised,

    W_2h(q) = gamma_2h [P(q) - P(2)]  for q < 2,

which is continuous, vanishes at 2h and integrates to 1, so gradients and Laplacians keep their consistency.
The lost mass and jump of the paper's plain truncation are reported by :func:`truncation_loss`.
Particle masses are further calibrated so that the summation density (21) of a full-support particle of the
initial lattice equals rho0 exactly (:func:`lattice_mass`), so the density-invariant source terms do not push
on a lattice that is already at rest.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})

ALLOWED_CUTOFFS = (2, 3)


def _spline(q: np.ndarray | float) -> np.ndarray:
    """P(q), the bracket of Eq. (5) without gamma."""
    q = np.asarray(q, dtype=np.float64)
    return (
        np.clip(3.0 - q, 0.0, None) ** 5
        - 6.0 * np.clip(2.0 - q, 0.0, None) ** 5
        + 15.0 * np.clip(1.0 - q, 0.0, None) ** 5
    )


def _spline_derivative(q: np.ndarray | float) -> np.ndarray:
    """dP/dq."""
    q = np.asarray(q, dtype=np.float64)
    return (
        -5.0 * np.clip(3.0 - q, 0.0, None) ** 4
        + 30.0 * np.clip(2.0 - q, 0.0, None) ** 4
        - 75.0 * np.clip(1.0 - q, 0.0, None) ** 4
    )


def _ball_integral(f, q_max: float, dim: int) -> float:
    """Integral of the radial function f(q) over the ball of radius q_max in `dim` dimensions (h = 1).

    The spline is a polynomial of degree 5 on each unit interval, so 8-point Gauss-Legendre on each piece is
    exact (to round-off) for q^(dim-1) f(q)."""
    surface = 2.0 * math.pi if dim == 2 else 4.0 * math.pi
    nodes, weights = np.polynomial.legendre.leggauss(8)
    edges = [e for e in (0.0, 1.0, 2.0, 3.0) if e < q_max] + [q_max]
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        q = 0.5 * (b - a) * nodes + 0.5 * (a + b)
        total += 0.5 * (b - a) * float(np.sum(weights * q ** (dim - 1) * np.asarray([f(v) for v in q])))
    return surface * total


@functools.cache
def _normalisation(dim: int, cutoff: int) -> tuple[float, float]:
    """(gamma * h^dim, shift) so that gamma [P(q) - shift] integrates to 1 over q < cutoff."""
    shift = float(_spline(cutoff)) if cutoff < 3 else 0.0
    mass = _ball_integral(lambda q: float(_spline(q)) - shift, float(cutoff), dim)
    return 1.0 / mass, shift


def truncation_loss(dim: int) -> dict[str, float]:
    """What the paper's plain truncation at 2h (W = 0 beyond, no shift) does to the exact kernel.

    Returns the fraction of the kernel's mass lost and the relative bias of a lattice gradient
    (the surface term W(2h) |B_2h| less the lost mass).
    """
    gamma, _ = _normalisation(dim, 3)
    kept = gamma * _ball_integral(lambda q: float(_spline(q)), 2.0, dim)
    ball = math.pi * 4.0 if dim == 2 else 4.0 / 3.0 * math.pi * 8.0
    jump = gamma * float(_spline(2.0)) * ball
    return {"mass_lost": 1.0 - kept, "gradient_bias": 1.0 - (kept - jump)}


@wp.struct
class KernelParams:
    """Device copy of a :class:`Kernel`: h, the cutoff radius and the normalisation."""

    h: float
    inv_h: float
    radius: float
    sigma: float  # gamma, including the h^-dim factor
    shift: float  # P(cutoff) for the 2h cutoff, 0 for 3h


@dataclass(frozen=True)
class Kernel:
    """The quintic spline (5) for a given dimension, smoothing length h and cutoff (2 or 3, in units of h)."""

    dim: int
    h: float
    cutoff: int = 2

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3, got {self.dim}")
        if self.cutoff not in ALLOWED_CUTOFFS:
            raise ValueError(f"kernel cutoff must be one of {ALLOWED_CUTOFFS} (in units of h), got {self.cutoff}")

    @property
    def radius(self) -> float:
        """Support radius: cutoff * h."""
        return self.cutoff * self.h

    @property
    def gamma(self) -> float:
        return _normalisation(self.dim, self.cutoff)[0] / self.h**self.dim

    @property
    def shift(self) -> float:
        return _normalisation(self.dim, self.cutoff)[1]

    def w(self, r) -> np.ndarray:
        """W(r) on the host (float64)."""
        q = np.asarray(r, dtype=np.float64) / self.h
        return np.where(q < self.cutoff, self.gamma * (_spline(q) - self.shift), 0.0)

    def dwdr(self, r) -> np.ndarray:
        """dW/dr on the host (float64)."""
        q = np.asarray(r, dtype=np.float64) / self.h
        return np.where(q < self.cutoff, self.gamma / self.h * _spline_derivative(q), 0.0)

    def params(self) -> KernelParams:
        k = KernelParams()
        k.h = self.h
        k.inv_h = 1.0 / self.h
        k.radius = self.radius
        k.sigma = self.gamma
        k.shift = self.shift
        return k


def _lattice_distances(kernel: Kernel, d0: float) -> np.ndarray:
    """Distances from a node of the square (cubic) lattice of spacing d0 to every node within the cutoff and a
    little beyond (itself included, at 0)."""
    n = int(math.ceil(kernel.radius / d0)) + 1
    axis = np.arange(-n, n + 1) * d0
    return np.linalg.norm(np.array(list(itertools.product(axis, repeat=kernel.dim))), axis=1)


def lattice_mass(kernel: Kernel, d0: float, rho0: float) -> float:
    """Particle mass m such that the summation density (21) of a full-support particle of the initial
    square (cubic) lattice of spacing d0 equals rho0."""
    return rho0 / float(kernel.w(_lattice_distances(kernel, d0)).sum())


def lattice_neighbours(kernel: Kernel, d0: float) -> int:
    """Neighbours of a full-support particle of the lattice: nodes closer than the cutoff, itself left out
    (8 in 2D and 26 in 3D at a 2h cutoff with h = d0; 24 and 92 at 3h)."""
    r = _lattice_distances(kernel, d0)
    return int(((r > 0.0) & (r < kernel.radius)).sum())


@wp.func
def _spline_device(q: float) -> float:
    a = wp.max(3.0 - q, 0.0)
    b = wp.max(2.0 - q, 0.0)
    c = wp.max(1.0 - q, 0.0)
    a2 = a * a
    b2 = b * b
    c2 = c * c
    return a2 * a2 * a - 6.0 * b2 * b2 * b + 15.0 * c2 * c2 * c


@wp.func
def _spline_derivative_device(q: float) -> float:
    a = wp.max(3.0 - q, 0.0)
    b = wp.max(2.0 - q, 0.0)
    c = wp.max(1.0 - q, 0.0)
    a2 = a * a
    b2 = b * b
    c2 = c * c
    return -5.0 * a2 * a2 + 30.0 * b2 * b2 - 75.0 * c2 * c2


@wp.func
def kernel_w(r: float, k: KernelParams) -> float:
    """W(r), Eq. (5), zero at and beyond the cutoff."""
    if r >= k.radius:
        return 0.0
    return k.sigma * (_spline_device(r * k.inv_h) - k.shift)


@wp.func
def kernel_dwdr_over_r(r: float, k: KernelParams) -> float:
    """(dW/dr)/r, so that grad_i W_ij = (x_i - x_j) * kernel_dwdr_over_r(r_ij)."""
    if r >= k.radius or r <= 0.0:
        return 0.0
    return k.sigma * k.inv_h * _spline_derivative_device(r * k.inv_h) / r
