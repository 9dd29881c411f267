"""The equation of state, eq. (7), for every particle (:func:`backends.sph.equations.tait_pressure`)."""

from __future__ import annotations

from numba import prange

from backends.sph import cpu as eq

from .compile import hot


@hot
def pressure(rho, rho0, c0, gamma, p_back, out, whole=0):
    """out = B [(rho / rho0)^gamma - 1] + p_b, B = c0^2 rho0 / gamma. With ``whole`` = n
    > 0 (the fast-math loops, where gamma is the whole number n:
    :func:`whole_exponent`) the power is taken by multiplications
    (:func:`backends.sph.equations.tait_pressure_whole`), the same to round-off."""
    b = eq.tait_coefficient(c0, rho0, gamma)
    if whole > 0:
        for i in prange(rho.size):
            out[i] = eq.tait_pressure_whole(rho[i], rho0, b, whole, p_back)
    else:
        for i in prange(rho.size):
            out[i] = eq.tait_pressure(rho[i], rho0, b, gamma, p_back)


@hot(streaming=True)
def particle_volume(mass, rho, out):
    """out = V_i = m_i / rho_i, every particle's volume, into a buffer the caller keeps
    (a parallel loop here, where numpy's ``mass / rho`` ran on one thread and allocated
    a new array at every force evaluation)."""
    for i in prange(rho.size):
        out[i] = mass[i] / rho[i]


def whole_exponent(gamma: float, fast: bool) -> int:
    """The ``whole`` argument of :func:`pressure`: gamma as an integer where the loops
    are the fast-math ones and gamma is a whole number (the Tait exponent 7 of every
    case here), else 0 (the exact loops keep pow, bit for bit what they gave before).
    Measured in one process, 8,012 particles, fast-math loops: 117 us per call with
    pow, 19 us with the whole exponent."""
    return int(gamma) if fast and float(gamma).is_integer() and gamma >= 1.0 else 0
