"""Symplectic position-Verlet time integration (DualSPHysics; Monaghan 2005), Fickian
shifting and the periodic wrap; the formulas are :mod:`backends.sph.equations`
(``docs/equations.md``), the time step :func:`backends.sph.equations.time_step`."""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from backends.sph import cpu as eq

from .compile import hot


@hot(serial=True)
def predictor(dt, x0, z0, u0, w0, rho0_, ax, az, drho, moves, x, z, u, w, rho):
    half = 0.5 * dt
    for i in prange(x0.size):
        rho[i] = eq.half_step(rho0_[i], drho[i], half)
        if moves[i]:
            u[i] = eq.half_step(u0[i], ax[i], half)
            w[i] = eq.half_step(w0[i], az[i], half)
            x[i] = eq.half_step(x0[i], u0[i], half)
            z[i] = eq.half_step(z0[i], w0[i], half)


@hot(serial=True)
def corrector(dt, x0, z0, u0, w0, rho_n, rho_half, ax, az, drho, moves, x, z, u, w, rho):
    for i in prange(x0.size):
        rho[i] = eq.corrector_density(rho_n[i], drho[i], rho_half[i], dt)
        if moves[i]:
            un = u0[i] + dt * ax[i]
            wn = w0[i] + dt * az[i]
            x[i] = eq.corrector_position(x0[i], u0[i], un, dt)
            z[i] = eq.corrector_position(z0[i], w0[i], wn, dt)
            u[i] = un
            w[i] = wn


@hot(serial=True)
def max_acceleration(ax, az, moves):
    """max |a_i| over the moving particles (0 if none)."""
    a2 = np.zeros(ax.size)
    for i in prange(ax.size):
        if moves[i]:
            a2[i] = ax[i] * ax[i] + az[i] * az[i]
    return math.sqrt(np.max(a2)) if ax.size > 0 else 0.0


@hot
def shift(dt, h, coef, u, w, cgx, cgz, moves, carry, dudx, dudz, dwdx, dwdz, x, z):
    """Fickian particle shifting (Lind et al. 2012; DualSPHysics form):
    dr_i = A h |v_i| dt grad C_i, A = ``coef`` (negative). With ``carry`` the
    velocity is moved with the particle: v_i += (dr_i . grad) v_i."""
    for i in prange(x.size):
        if moves[i]:
            ddx, ddz = eq.shift_displacement(coef, h, u[i], w[i], dt, cgx[i], cgz[i])
            x[i] += ddx
            z[i] += ddz
            if carry:
                u[i] += ddx * dudx[i] + ddz * dudz[i]
                w[i] += ddx * dwdx[i] + ddz * dwdz[i]


@hot(serial=True)
def wrap(x, lo, length):
    """Periodic wrap into [lo, lo + length); only particles outside pay the modulo."""
    hi = lo + length
    for i in prange(x.size):
        if x[i] < lo or x[i] >= hi:
            x[i] = lo + (x[i] - lo) % length
