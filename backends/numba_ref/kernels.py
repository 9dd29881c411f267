"""Smoothing kernels in 2-D, q = r / h, support radius 2h.

Each kernel gives W(r, h) and F(r, h) = (1/r) dW/dr, so that the kernel gradient
is grad_i W_ij = F * (r_i - r_j) (DualSPHysics's "fac * dr" form).

* Wendland C2 (Wendland 1995; DualSPHysics default, REFERENCES.md):
  W = a_D (1 - q/2)^4 (2q + 1), a_D = 7 / (4 pi h^2);
  dW/dr = -5 q (a_D / h) (1 - q/2)^3, hence F = -5 (a_D / h^2) (1 - q/2)^3.
* Cubic B-spline (Monaghan and Lattanzio 1985), sigma = 10 / (7 pi h^2):
  W = sigma (1 - 3/2 q^2 + 3/4 q^3) for q < 1, sigma (2 - q)^3 / 4 for 1 <= q < 2.
"""

from __future__ import annotations

import math

from numba import njit

WENDLAND, CUBIC = 0, 1
KERNEL_IDS = {"wendland": WENDLAND, "cubic": CUBIC}
SUPPORT = 2.0  # support radius in units of h, both kernels


@njit(cache=True, inline="always")
def kernel_w(kernel: int, r: float, h: float) -> float:
    q = r / h
    if q >= 2.0:
        return 0.0
    if kernel == WENDLAND:
        a = 7.0 / (4.0 * math.pi * h * h)
        t = 1.0 - 0.5 * q
        return a * t * t * t * t * (2.0 * q + 1.0)
    s = 10.0 / (7.0 * math.pi * h * h)
    if q < 1.0:
        return s * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    t = 2.0 - q
    return 0.25 * s * t * t * t


@njit(cache=True, inline="always")
def kernel_f(kernel: int, r: float, h: float) -> float:
    """(1/r) dW/dr; finite as r -> 0 for both kernels (-5 a_D/h^2 and -3 sigma/h^2)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    if kernel == WENDLAND:
        a = 7.0 / (4.0 * math.pi * h * h)
        t = 1.0 - 0.5 * q
        return -5.0 * a / (h * h) * t * t * t
    s = 10.0 / (7.0 * math.pi * h * h)
    if q < 1.0:
        return s * (-3.0 + 2.25 * q) / (h * h)
    t = 2.0 - q
    return -0.75 * s * t * t / (h * h * q)
