"""Shared fixtures of the test suite.

``lattice_poisson`` predicts lattice sums of a radial kernel on a square lattice by
the Poisson summation formula, so tests can compare the discrete sums of the
backend with an independent computation instead of a tuned tolerance:

    sum_j dp^2 g(x_j - x0) = sum_k g^(k) e^{-i k . x0},   k = (2 pi / dp) (m, n),

with g^(kappa) = 2 pi int_0^{2h} W(r) J0(kappa r) r dr (the Hankel transform of a
radial W; g^(0) = 1 for a normalised kernel). The non-zero k are the aliasing
error of the lattice. For the moment matrix A = -sum_j V_j F_ij dr dr^T (the
inverse of B) the transformed function is -x d/dx W, whose transform at k is
W^(kappa) + (k_x^2 / kappa) W^'(kappa); averaged over the x <-> z symmetric
lattice shells this is W^(kappa) + kappa W^'(kappa) / 2, with
W^'(kappa) = -2 pi int W(r) J1(kappa r) r^2 dr.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import j0, j1

from backends.sph.cpu import kernel_w
from backends.sph.ids import CUBIC


class LatticePoisson:
    #: reciprocal shells up to |m|, |n| <= M_MAX are summed. The terms decay like
    #: kappa^-5 (Wendland C2) / kappa^-4 (cubic) times the number of lattice points
    #: on a shell (~ kappa), so the neglected tail is O(M^-3): measured 6e-6 at M = 10
    #: and 8e-7 at M = 20 for the Wendland kernel sum at h/dp = 1.2247.
    M_MAX = 12
    #: bound on that truncation error used by the tests (about 3x the tail at M = 12)
    TRUNCATION = 2e-5

    @staticmethod
    def _quad(fun, kernel, h):
        # the cubic spline is piecewise: split the integral at its knot r = h
        pts = [h] if kernel == CUBIC else None
        val, _ = integrate.quad(fun, 0.0, 2.0 * h, points=pts, limit=400,
                                epsabs=1e-15, epsrel=1e-12)
        return val

    def ft(self, kernel, h, kappa):
        return 2.0 * math.pi * self._quad(lambda r: kernel_w(kernel, r, h) * j0(kappa * r) * r,
                                          kernel, h)

    def dft(self, kernel, h, kappa):
        return -2.0 * math.pi * self._quad(
            lambda r: kernel_w(kernel, r, h) * j1(kappa * r) * r * r, kernel, h)

    def _shells(self, dp):
        m = np.arange(-self.M_MAX, self.M_MAX + 1)
        kx, kz = np.meshgrid(m, m, indexing="ij")
        kx, kz = kx.ravel(), kz.ravel()
        keep = (kx != 0) | (kz != 0)
        return kx[keep] * 2 * math.pi / dp, kz[keep] * 2 * math.pi / dp

    def kernel_sum(self, kernel, h, dp, offset=(0.0, 0.0)):
        """Predicted sum_j dp^2 W(|x_j - x0|) over the infinite lattice dp Z^2."""
        kx, kz = self._shells(dp)
        kappa = np.hypot(kx, kz)
        total = 1.0
        cache = {}
        for a, b, k in zip(kx, kz, kappa):
            key = round(k * dp / (2 * math.pi), 9)
            if key not in cache:
                cache[key] = self.ft(kernel, h, k)
            total += cache[key] * math.cos(a * offset[0] + b * offset[1])
        return total

    def moment(self, kernel, h, dp):
        """Predicted diagonal c of A = -sum_j dp^2 F(r_j) x_j x_j^T = c I."""
        kx, kz = self._shells(dp)
        kappa = np.hypot(kx, kz)
        total = 1.0
        cache = {}
        for k in kappa:
            key = round(k * dp / (2 * math.pi), 9)
            if key not in cache:
                cache[key] = self.ft(kernel, h, k) + 0.5 * k * self.dft(kernel, h, k)
            total += cache[key]
        return total


@pytest.fixture(scope="session")
def lattice_poisson() -> LatticePoisson:
    return LatticePoisson()
