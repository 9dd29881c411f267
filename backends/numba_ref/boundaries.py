"""Walls, piston, free surface and damping zone (the wavemaker's physics).

Every function is a compiled gather loop over one particle at a time (or a pointwise
update); none scatters into a neighbour.

* :func:`include_mask` -- the paper's Table 2, steps 5 and 6 (corrected scheme):
  bed particles left of the piston face, and piston particles above the free
  surface, leave every neighbourhood.
* :func:`surface_sums` -- the Shepard-type kernel sum omega_i sum_j W_ij (self term
  included) and the concentration gradient sum_j V_j grad_i W_ij over the included
  neighbours (free-surface detection, shifting).
* :func:`free_surface_flags` -- the four criteria of eq. (19), all four at once.
* :func:`wall_pressure` -- eq. (18) for wall and piston particles.
* :func:`clamp_density` -- DualSPHysics's dynamic boundary: rho >= rho0.
* :func:`damp` -- the damping zone, eqs. (20)-(21) in DualSPHysics's form.

Reading of eq. (18) (Fatehi and Manzari 2012). With omega_j = V_j = m_j / rho_j (the
paper's particle volume, as in eqs. (16), (17) and (19)), eq. (18) is the normal
component of the momentum equation at the wall, (1/rho) grad p . n = (g - a_wall) . n,
with (1/rho) grad p_i ~ sum_j V_j (p_j - p_i) / rho_j B_i grad_i W_ij solved for p_i:

    p_i = [ (sum_j V_j p_j / rho_j B_i grad_i W_ij) . n_i - (g - a_wall) . n_i ]
          / (sum_j V_j / rho_j B_i grad_i W_ij) . n_i .

The sums run over the (included) *fluid* neighbours j, and B_i is built from those
same fluid neighbours (the one-sided moment matrix of the wall particle). Then the
formula is exact for any linear pressure field with the gradient rho (g - a_wall)
(hydrostatic at rest), for any n_i with a non-zero denominator. Summing over all
neighbours instead is not usable: for a particle with a complete support
sum_j V_j grad_i W_ij ~ 0, so the denominator vanishes for every wall particle
within h of the fluid. n_i is the wall's geometric normal pointing into the fluid.
Guard: where det of the one-sided moment matrix is <= ``min_det`` (a deep wall layer
that sees only a thin cap of fluid) or the denominator, made dimensionless with
rho0 h, is <= ``den_min``, the pressure falls back to the kernel-weighted
extrapolation p_i = sum_j V_j W_ij [p_j + rho_j (g - a_wall) . (r_i - r_j)] /
sum_j V_j W_ij (Adami, Hu and Adams 2012), which is exact for a hydrostatic field
on any particle set. A wall particle without fluid neighbours gets p = 0 (it is
nobody's neighbour, so its value is never used).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from .compile import hot

FLUID_KIND, WALL_KIND, PISTON_KIND = 0, 1, 2
#: wall_pressure's per-particle outcome
WP_NONE, WP_EQ18, WP_EXTRAPOLATED, WP_NO_FLUID = 0, 1, 2, 3


@hot
def include_mask(nbr, dxs, dzs, count, x, z, kind, back, has_piston, tol, include):
    """Table 2, steps 5 and 6.

    Step 5: a WALL particle with x < ``back`` is a bed particle on the left of the
    piston, behind it (``back`` is the piston's back face, the x of its last particle
    layer less half a spacing, at the current time): excluded. Bed particles under the
    piston stay, so the corner between piston and bed stays closed.
    Step 6: a PISTON particle is above the free surface when no fluid neighbour j
    has z_j + ``tol`` >= z_i (tol = half a particle spacing: the continuum surface
    lies half a spacing above the top particle row): excluded. A piston particle
    without fluid neighbours is excluded too (it is nobody's neighbour).
    """
    n = count.size
    for i in prange(n):
        k_i = kind[i]
        if k_i == FLUID_KIND:
            include[i] = 1
        elif k_i == WALL_KIND:
            include[i] = 0 if (has_piston and x[i] < back) else 1
        else:
            wet = 0
            for k in range(count[i]):
                j = nbr[i, k]
                if kind[j] == FLUID_KIND and z[j] + tol >= z[i]:
                    wet = 1
                    break
            include[i] = wet


@hot
def surface_sums(nbr, count, wk, fk, dxs, dzs, volume, include, self_w, wsum, cgx, cgz):
    """wsum_i = omega_i (W_ii + sum_j W_ij), the left side of eq. (19)'s second criterion
    times omega_i = V_i, and grad C_i = sum_j V_j grad_i W_ij, over included j."""
    n = count.size
    for i in prange(n):
        s = self_w
        gx = 0.0
        gz = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            s += wk[i, k]
            gx += volume[j] * fk[i, k] * dxs[i, k]
            gz += volume[j] * fk[i, k] * dzs[i, k]
        wsum[i] = volume[i] * s
        cgx[i] = gx
        cgz[i] = gz


@hot
def free_surface_flags(kind, det_a, b_ok, bmat, wsum, cgx, cgz, h, t_det, t_sum, t_grad,
                       t_normb, fs):
    """Eq. (19), all four criteria at once, for fluid particles:

    det(A_i) <= t_det, with A_i = B_i^-1 the moment matrix of eq. (4) (det(B_i) itself
    is >= 1 near a free surface, so the printed det(B_i) <= 0.65 could never hold);
    omega_i sum_j W_ij < t_sum (self term included); h |sum_j V_j grad_i W_ij| > t_grad
    (made dimensionless with h); |B_i|_F > t_normb (Frobenius norm). Where B_i was not
    formed (det(A_i) <= min_det) |B_i|_F = |A_i|_F / det(A_i) >= sqrt(2 / min_det) is
    large, so the last criterion is taken as met.
    """
    for i in prange(kind.size):
        if kind[i] != FLUID_KIND:
            fs[i] = 0
            continue
        c1 = det_a[i] <= t_det
        c2 = wsum[i] < t_sum
        c3 = h * math.sqrt(cgx[i] * cgx[i] + cgz[i] * cgz[i]) > t_grad
        if b_ok[i]:
            nb = math.sqrt(bmat[i, 0, 0] ** 2 + bmat[i, 0, 1] ** 2 + bmat[i, 1, 0] ** 2
                           + bmat[i, 1, 1] ** 2)
            c4 = nb > t_normb
        else:
            c4 = True
        fs[i] = 1 if (c1 and c2 and c3 and c4) else 0


@hot
def wall_pressure(nbr, dxs, dzs, count, wk, fk, mass, rho, kind, include, nx_, nz_,
                  gx, gz, a_piston, h, rho0, min_det, den_min, p, mode):
    """Eq. (18) for every included wall and piston particle (see the module doc).

    Reads only fluid entries of ``p`` and writes only boundary entries, so it can
    update ``p`` in place. ``a_piston`` is the piston's horizontal acceleration.
    """
    n = count.size
    for i in prange(n):
        if kind[i] == FLUID_KIND:
            continue
        if not include[i]:
            p[i] = 0.0
            mode[i] = WP_NONE
            continue
        ex = gx - (a_piston if kind[i] == PISTON_KIND else 0.0)
        ez = gz
        a00 = 0.0
        a01 = 0.0
        a11 = 0.0
        sx = 0.0
        sz = 0.0
        tx = 0.0
        tz = 0.0
        ws = 0.0
        wp = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if kind[j] != FLUID_KIND or not include[j]:
                continue
            dx = dxs[i, k]
            dz = dzs[i, k]
            f = fk[i, k]
            vol = mass[j] / rho[j]
            a00 -= vol * f * dx * dx
            a01 -= vol * f * dx * dz
            a11 -= vol * f * dz * dz
            c = vol / rho[j] * f
            sx += c * p[j] * dx
            sz += c * p[j] * dz
            tx += c * dx
            tz += c * dz
            wv = vol * wk[i, k]
            ws += wv
            wp += wv * (p[j] + rho[j] * (ex * dx + ez * dz))
        if ws <= 0.0:
            p[i] = 0.0
            mode[i] = WP_NO_FLUID
            continue
        det = a00 * a11 - a01 * a01
        if det > min_det:
            inv = 1.0 / det
            b00 = a11 * inv
            b01 = -a01 * inv
            b11 = a00 * inv
            nx = nx_[i]
            nz = nz_[i]
            num = (b00 * sx + b01 * sz) * nx + (b01 * sx + b11 * sz) * nz - (ex * nx + ez * nz)
            den = (b00 * tx + b01 * tz) * nx + (b01 * tx + b11 * tz) * nz
            if den * rho0 * h > den_min:
                p[i] = num / den
                mode[i] = WP_EQ18
                continue
        p[i] = wp / ws
        mode[i] = WP_EXTRAPOLATED


@hot(serial=True)
def clamp_density(rho, kind, rho0):
    """Dynamic boundary particles never drop below rho0 (DualSPHysics: keeps the
    boundary from sucking fluid particles in)."""
    for i in prange(rho.size):
        if kind[i] != FLUID_KIND and rho[i] < rho0:
            rho[i] = rho0


@hot(serial=True)
def damp(dt, x, u, w, kind, x0, x1, lam):
    """v <- v max(0, 1 - dt lam s^2), s = clamp((x - x0)/(x1 - x0), 0, 1), fluid only."""
    span = x1 - x0
    for i in prange(x.size):
        if kind[i] != FLUID_KIND:
            continue
        s = (x[i] - x0) / span
        if s <= 0.0:
            continue
        if s > 1.0:
            s = 1.0
        f = 1.0 - dt * lam * s * s
        if f < 0.0:
            f = 0.0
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
    """The concentration gradient that drives shifting near a free surface.

    Free-surface particles are not shifted (0). A fluid particle with a free-surface
    neighbour keeps only the component of grad C_i tangential to the surface, whose
    normal is the direction of the summed grad C of those neighbours (Lind et al.
    2012: near the surface, shifting acts along it only). Others keep grad C_i.
    """
    for i in prange(count.size):
        if kind[i] != FLUID_KIND or fs[i]:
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
        nn = math.sqrt(nx * nx + nz * nz)
        if nn > 0.0:
            nx /= nn
            nz /= nn
            dot = cgx[i] * nx + cgz[i] * nz
            gx_out[i] = cgx[i] - dot * nx
            gz_out[i] = cgz[i] - dot * nz
        else:
            gx_out[i] = cgx[i]
            gz_out[i] = cgz[i]
