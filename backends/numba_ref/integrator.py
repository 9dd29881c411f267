"""Symplectic position-Verlet time integration (DualSPHysics; Monaghan 2005) and the
variable time step (REFERENCES.md).

Predictor (half step):  rho^{n+1/2} = rho^n + dt/2 D^n,  v^{n+1/2} = v^n + dt/2 a^n,
                        r^{n+1/2} = r^n + dt/2 v^n.
Corrector:              v^{n+1} = v^n + dt a^{n+1/2},  r^{n+1} = r^n + dt (v^n + v^{n+1})/2,
                        rho^{n+1} = rho^n (2 - eps)/(2 + eps),
                        eps = -(D^{n+1/2} / rho^{n+1/2}) dt.
Time step:              dt = CFL min( sqrt(h / max|a|), h / (c0 + max_ij |h v_ij.r_ij/(r^2+eta^2)|) ),
                        and, with laminar viscosity, at most 0.125 h^2 / nu.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from .compile import hot


@hot(serial=True)
def predictor(dt, x0, z0, u0, w0, rho0_, ax, az, drho, moves, x, z, u, w, rho):
    half = 0.5 * dt
    for i in prange(x0.size):
        rho[i] = rho0_[i] + half * drho[i]
        if moves[i]:
            u[i] = u0[i] + half * ax[i]
            w[i] = w0[i] + half * az[i]
            x[i] = x0[i] + half * u0[i]
            z[i] = z0[i] + half * w0[i]


@hot(serial=True)
def corrector(dt, x0, z0, u0, w0, rho_n, rho_half, ax, az, drho, moves, x, z, u, w, rho):
    for i in prange(x0.size):
        eps = -drho[i] / rho_half[i] * dt
        rho[i] = rho_n[i] * (2.0 - eps) / (2.0 + eps)
        if moves[i]:
            un = u0[i] + dt * ax[i]
            wn = w0[i] + dt * az[i]
            x[i] = x0[i] + dt * 0.5 * (u0[i] + un)
            z[i] = z0[i] + dt * 0.5 * (w0[i] + wn)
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


def time_step(cfl: float, h: float, c0: float, a_max: float, mu_max: float, nu: float,
              laminar: bool) -> float:
    dt_force = math.sqrt(h / a_max) if a_max > 0.0 else math.inf
    dt_cv = h / (c0 + mu_max)
    dt = cfl * min(dt_force, dt_cv)
    if laminar and nu > 0.0:
        dt = min(dt, 0.125 * h * h / nu)
    return dt


@hot
def shift(dt, h, coef, u, w, cgx, cgz, moves, carry, dudx, dudz, dwdx, dwdz, x, z):
    """Fickian particle shifting (Lind et al. 2012; DualSPHysics form):
    dr_i = A h |v_i| dt grad C_i, A = ``coef`` (negative). With ``carry`` the
    velocity is moved with the particle: v_i += (dr_i . grad) v_i."""
    for i in prange(x.size):
        if moves[i]:
            speed = math.sqrt(u[i] * u[i] + w[i] * w[i])
            s = coef * h * speed * dt
            ddx = s * cgx[i]
            ddz = s * cgz[i]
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
