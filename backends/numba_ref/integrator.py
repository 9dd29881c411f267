"""Symplectic position-Verlet time integration (DualSPHysics; Monaghan 2005), Fickian
shifting and the periodic wrap; the formulas are :mod:`backends.sph.equations`
(``docs/equations.md``), the time step :func:`backends.sph.equations.time_step`."""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from backends.sph import cpu as eq
from backends.sph import ids

from .compile import hot


@hot(streaming=True)
def predictor(dt, x0, z0, u0, w0, rho0_, ax, az, drho, moves, x, z, u, w, rho):
    """The half step into (x, z, u, w, rho), every entry written: a particle that does
    not move keeps its position and velocity (the caller then prescribes the piston's)."""
    half = 0.5 * dt
    for i in prange(x0.size):
        rho[i] = eq.half_step(rho0_[i], drho[i], half)
        if moves[i]:
            u[i] = eq.half_step(u0[i], ax[i], half)
            w[i] = eq.half_step(w0[i], az[i], half)
            x[i] = eq.half_step(x0[i], u0[i], half)
            z[i] = eq.half_step(z0[i], w0[i], half)
        else:
            u[i] = u0[i]
            w[i] = w0[i]
            x[i] = x0[i]
            z[i] = z0[i]


@hot(streaming=True)
def corrector(dt, x0, z0, u0, w0, rho_n, rho_half, ax, az, drho, moves, x, z, u, w, rho):
    """The full step into (x, z, u, w, rho), every entry written (as :func:`predictor`)."""
    for i in prange(x0.size):
        rho[i] = eq.corrector_density(rho_n[i], drho[i], rho_half[i], dt)
        if moves[i]:
            un = u0[i] + dt * ax[i]
            wn = w0[i] + dt * az[i]
            x[i] = eq.corrector_position(x0[i], u0[i], un, dt)
            z[i] = eq.corrector_position(z0[i], w0[i], wn, dt)
            u[i] = un
            w[i] = wn
        else:
            u[i] = u0[i]
            w[i] = w0[i]
            x[i] = x0[i]
            z[i] = z0[i]


@hot(streaming=True)
def max_acceleration(ax, az, moves):
    """max |a_i| over the moving particles (0 if none); a maximum reduction, the same
    number in any order (the parallel flavour splits it over the threads)."""
    a2 = 0.0
    for i in prange(ax.size):
        if moves[i]:
            a2 = max(a2, ax[i] * ax[i] + az[i] * az[i])
    return math.sqrt(a2)


@hot
def shift_displacements(dt, h, coef, u, w, cgx, cgz, moves, ddx, ddz):
    """Fickian particle shifting (Lind et al. 2012; DualSPHysics form), the shifts
    dr_i = A h |v_i| dt grad C_i, A = ``coef`` (negative), 0 for a particle that does not
    move; :func:`apply_shift` moves the particles by them (after :func:`shift_density`,
    where the density follows them)."""
    for i in prange(ddx.size):
        if moves[i]:
            ddx[i], ddz[i] = eq.shift_displacement(coef, h, u[i], w[i], dt, cgx[i], cgz[i])
        else:
            ddx[i] = 0.0
            ddz[i] = 0.0


@hot
def shift_density(nbr, dxs, dzs, count, fk, volume, include, kind, ddx, ddz, rho):
    """The density change the shift's own volume change gives a fluid particle, eq. (8)
    with the shifts in place of v dt: rho_i += rho_i sum_j V_j (dr_i - dr_j) . grad_i W_ij
    over the included neighbours (rho_i falls where the shifts spread the particles and
    rises where they pack them, as the continuity equation does for the motion)."""
    for i in prange(count.size):
        if kind[i] != ids.FLUID:
            continue
        s = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if include[j] == 0:
                continue
            s += volume[j] * ((ddx[i] - ddx[j]) * dxs[i, k]
                              + (ddz[i] - ddz[j]) * dzs[i, k]) * fk[i, k]
        rho[i] += rho[i] * s


@hot
def apply_shift(ddx, ddz, moves, carry, u, w, dudx, dudz, dwdx, dwdz, x, z):
    """Move each particle by its shift (:func:`shift_displacements`); with ``carry`` its
    velocity moves with it: v_i += (dr_i . grad) v_i."""
    for i in prange(x.size):
        if moves[i]:
            x[i] += ddx[i]
            z[i] += ddz[i]
            if carry:
                u[i] += ddx[i] * dudx[i] + ddz[i] * dudz[i]
                w[i] += ddx[i] * dwdx[i] + ddz[i] * dwdz[i]


@hot(serial=True)
def wrap(x, lo, length):
    """Periodic wrap into [lo, lo + length); only particles outside pay the modulo.

    The particles outside are counted first and the modulo loop runs only if there are
    any: a loop that holds numba's float modulo runs at ~6 ns per particle even where no
    particle takes that branch, against ~0.15 ns for the comparison alone (measured at
    4,096 particles: 25 us against 0.6 us per call, four calls a step)."""
    hi = lo + length
    outside = 0
    for i in range(x.size):
        if x[i] < lo or x[i] >= hi:
            outside += 1
    if outside == 0:
        return
    for i in prange(x.size):
        if x[i] < lo or x[i] >= hi:
            x[i] = lo + (x[i] - lo) % length
