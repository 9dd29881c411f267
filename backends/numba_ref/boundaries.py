"""Walls, piston, free surface and damping zone (the wavemaker's physics).

Compiled gather loops over one particle at a time (or pointwise updates), none
scattering into a neighbour: Table 2 steps 5-6 (:func:`include_mask`), the sums and
the four criteria of eq. (19) (:func:`surface_sums`, :func:`free_surface_flags`),
eq. (18) (:func:`wall_pressure`), the dynamic boundary's density floor, the damping
zone of eqs. (20)-(21) and shifting along the free surface. The equations are
:mod:`backends.sph.equations`; their reading is in ``docs/equations.md``.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from backends.sph import cpu as eq
from backends.sph.ids import FLUID, WP_NONE

from .compile import hot


@hot
def include_mask(nbr, dxs, dzs, count, x, z, kind, back, has_piston, tol, include):
    """Table 2, steps 5 and 6: a WALL particle with x < ``back`` (the piston's back face,
    its last particle layer less half a spacing, at the current time) is excluded; a
    PISTON particle without a fluid neighbour j with z_j + ``tol`` >= z_i (tol = dp / 2)
    is excluded. Bed particles under the piston stay, so the corner stays closed."""
    for i in prange(count.size):
        include[i] = eq.included_table2(kind[i], x[i], z[i], back, has_piston, tol, nbr[i],
                                        count[i], kind, z)


@hot
def surface_sums(nbr, count, wk, fk, dxs, dzs, volume, include, self_w, wsum, cgx, cgz):
    """wsum_i = omega_i (W_ii + sum_j W_ij) and grad C_i = sum_j V_j grad_i W_ij over the
    included neighbours (eq. (19)'s second and third criteria, shifting)."""
    n = count.size
    for i in prange(n):
        s = self_w
        g = (0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            s += wk[i, k]
            g = eq.concentration_add(g, volume[j], fk[i, k], dxs[i, k], dzs[i, k])
        wsum[i] = volume[i] * s
        cgx[i], cgz[i] = g


@hot
def free_surface_flags(kind, det_a, b_ok, bmat, wsum, cgx, cgz, h, t_det, t_sum, t_grad,
                       t_normb, fs):
    """fs[i] = 1 for the fluid particles that meet eq. (19)'s four criteria."""
    for i in prange(kind.size):
        if kind[i] != FLUID:
            fs[i] = 0
            continue
        at_surface = eq.free_surface_eq19(det_a[i], wsum[i], cgx[i], cgz[i], b_ok[i],
                                          bmat[i, 0, 0], bmat[i, 0, 1], bmat[i, 1, 1], h,
                                          (t_det, t_sum, t_grad, t_normb))
        fs[i] = 1 if at_surface else 0


@hot
def wall_pressure(nbr, dxs, dzs, count, wk, fk, mass, rho, kind, include, normal_x,
                  normal_z, gx, gz, a_piston, h, rho0, min_det, den_min, p, mode):
    """Eq. (18) for every included wall and piston particle, over its included fluid
    neighbours; ``mode[i]`` says how p_i was found (``ids.WP_*``). Reads only fluid
    entries of ``p`` and writes only boundary entries, so it updates ``p`` in place.
    (normal_x, normal_z): the wall's normal into the fluid; ``a_piston``: the piston's
    horizontal acceleration."""
    n = count.size
    for i in prange(n):
        if kind[i] == FLUID:
            continue
        if not include[i]:
            p[i] = 0.0
            mode[i] = WP_NONE
            continue
        ex, ez = eq.wall_acceleration(kind[i], gx, gz, a_piston)
        a = (0.0, 0.0, 0.0)
        s = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            if kind[j] != FLUID or not include[j]:
                continue
            vol = mass[j] / rho[j]
            a = eq.moment_add(a, vol * fk[i, k], dxs[i, k], dzs[i, k])
            s = eq.wall_sums_add(s, vol, rho[j], p[j], fk[i, k], wk[i, k], dxs[i, k],
                                 dzs[i, k], ex, ez)
        p[i], mode[i] = eq.wall_pressure_eq18(a, s, normal_x[i], normal_z[i], ex, ez, rho0,
                                              h, min_det, den_min)


@hot(serial=True)
def clamp_density(rho, kind, rho0):
    """Dynamic boundary particles never drop below rho0 (DualSPHysics: keeps the
    boundary from sucking fluid particles in)."""
    for i in prange(rho.size):
        rho[i] = eq.density_floor(kind[i], rho[i], rho0)


@hot(serial=True)
def damp(dt, x, u, w, kind, x0, x1, lam):
    """The damping zone [x0, x1] (eqs. (20)-(21)): fluid velocities times
    max(0, 1 - dt lam s^2)."""
    span = x1 - x0
    for i in prange(x.size):
        if kind[i] != FLUID:
            continue
        f = eq.damping_factor(dt, x[i], x0, span, lam)
        u[i] *= f
        w[i] *= f


def outside(x, z, domain):
    """Index of the first particle outside the (non-periodic axes of the) domain, or -1."""
    bad = np.zeros(x.size, dtype=bool)
    if not domain.periodic_x:
        bad |= (x < domain.xmin) | (x > domain.xmax)
    if not domain.periodic_z:
        bad |= (z < domain.zmin) | (z > domain.zmax)
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else -1


@hot
def shifting_gradient(nbr, count, kind, fs, cgx, cgz, gx_out, gz_out):
    """The concentration gradient that drives shifting near a free surface: 0 at it;
    next to it only its part along the surface, whose normal is the direction of the
    summed grad C of the free-surface neighbours (Lind et al. 2012); else grad C_i."""
    for i in prange(count.size):
        if kind[i] != FLUID or fs[i]:
            gx_out[i] = 0.0
            gz_out[i] = 0.0
            continue
        nx = 0.0
        nz = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if fs[j]:
                nx += cgx[j]
                nz += cgz[j]
        gx_out[i], gz_out[i] = eq.tangential_part(cgx[i], cgz[i], nx, nz)
