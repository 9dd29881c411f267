"""The equation of state, eq. (7), for every particle (:func:`backends.sph.equations.tait_pressure`)."""

from __future__ import annotations

from numba import prange

from backends.sph import cpu as eq

from .compile import hot


@hot
def pressure(rho, rho0, c0, gamma, p_back, out):
    """out = B [(rho / rho0)^gamma - 1] + p_b, B = c0^2 rho0 / gamma."""
    b = eq.tait_coefficient(c0, rho0, gamma)
    for i in prange(rho.size):
        out[i] = eq.tait_pressure(rho[i], rho0, b, gamma, p_back)
