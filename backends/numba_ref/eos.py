"""Tait equation of state, the paper's eq. (7): p = B [(rho/rho0)^gamma - 1] + p_b,
B = c0^2 rho0 / gamma (Monaghan 1994; DualSPHysics). p_b is an optional constant
background pressure."""

from __future__ import annotations

import numpy as np
from numba import prange

from .compile import hot


@hot
def pressure(rho: np.ndarray, rho0: float, c0: float, gamma: float, p_back: float,
             out: np.ndarray) -> None:
    b = c0 * c0 * rho0 / gamma
    for i in prange(rho.size):
        out[i] = b * ((rho[i] / rho0) ** gamma - 1.0) + p_back


def density_from_pressure(p, rho0: float, c0: float, gamma: float, p_back: float = 0.0):
    """Inverse of eq. (7): rho = rho0 (1 + (p - p_b)/B)^(1/gamma)."""
    b = c0 * c0 * rho0 / gamma
    return rho0 * (1.0 + (np.asarray(p, dtype=float) - p_back) / b) ** (1.0 / gamma)
