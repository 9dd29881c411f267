"""Point measurements: velocity and free-surface elevation at fixed probes.

* Velocity (Shepard-normalised kernel interpolation of the fluid particles):
  u(r) = sum_j V_j u_j W(r - r_j) / sum_j V_j W(r - r_j), V_j = m_j / rho_j.
  It reproduces a constant field exactly on any particle set; a linear field it
  reproduces exactly only where the first moment sum_j V_j (r_j - r) W vanishes (a
  probe at a symmetric point of a regular lattice), otherwise with an error of order
  |first moment| |grad u| ~ O(h) near boundaries and O(h^2)-small on a full regular
  lattice. Where the Shepard sum sum_j V_j W is below 0.5 (the probe is outside the
  fluid or on its very edge) u and w are NaN and the flag is set: never a silent zero.
  (DualSPHysics's MeasureTool uses the same normalisation and the same 0.5 limit but
  reports 0 there.)
* Free-surface elevation: along the vertical through the probe the kernel sum
  sigma(z) = sum_j V_j W((x, z) - r_j) of the fluid is ~1 inside the fluid and falls
  to 1/2 at a flat free surface (half the support is filled). The scan starts
  ``z_start`` above the bed (clear of the bed's own deficit), marches up in steps of
  a quarter particle spacing to the first sigma < 0.5, and refines that crossing by
  bisection; eta = z* - still_level. Where sigma(z_start) < 0.5 already, or no
  crossing is found below ``z_top``, eta is NaN and the flag is set.
"""

from __future__ import annotations

import math

import numpy as np

from backends.sph import cpu as eq
from backends.sph.ids import FLUID

from .compile import cached

SHEPARD_LIMIT = 0.5


@cached()
def probe_velocity(px, pz, x, z, u, w, mass, rho, kind, kernel, h, out_u, out_w, out_sum):
    """Shepard-interpolated u, w at each probe (NaN where the sum is below 0.5)."""
    r2max = 4.0 * h * h
    for k in range(px.size):
        s = 0.0
        su = 0.0
        sw = 0.0
        for j in range(x.size):
            if kind[j] != FLUID:
                continue
            dx = px[k] - x[j]
            dz = pz[k] - z[j]
            r2 = dx * dx + dz * dz
            if r2 >= r2max:
                continue
            wv = mass[j] / rho[j] * eq.kernel_w(kernel, math.sqrt(r2), h)
            s += wv
            su += wv * u[j]
            sw += wv * w[j]
        out_sum[k] = s
        if s >= SHEPARD_LIMIT:
            out_u[k] = su / s
            out_w[k] = sw / s
        else:
            out_u[k] = np.nan
            out_w[k] = np.nan


@cached()
def _sigma(xp, zq, xs, zs, vs, kernel, h):
    s = 0.0
    for j in range(xs.size):
        r = math.sqrt((xp - xs[j]) ** 2 + (zq - zs[j]) ** 2)
        s += vs[j] * eq.kernel_w(kernel, r, h)
    return s


@cached()
def probe_eta(ex, x, z, mass, rho, kind, kernel, h, z_start, z_top, step, still_level, out):
    """Free-surface elevation above ``still_level`` at each x in ``ex`` (NaN if none)."""
    for k in range(ex.size):
        xp = ex[k]
        # the fluid particles within a kernel support of the vertical line
        m = 0
        for j in range(x.size):
            if kind[j] == FLUID and abs(x[j] - xp) < 2.0 * h:
                m += 1
        xs = np.empty(m)
        zs = np.empty(m)
        vs = np.empty(m)
        m = 0
        for j in range(x.size):
            if kind[j] == FLUID and abs(x[j] - xp) < 2.0 * h:
                xs[m] = x[j]
                zs[m] = z[j]
                vs[m] = mass[j] / rho[j]
                m += 1
        out[k] = np.nan
        lo = z_start
        if _sigma(xp, lo, xs, zs, vs, kernel, h) < SHEPARD_LIMIT:
            continue
        hi = lo + step
        while hi <= z_top:
            if _sigma(xp, hi, xs, zs, vs, kernel, h) < SHEPARD_LIMIT:
                break
            lo = hi
            hi = lo + step
        if hi > z_top:
            continue
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _sigma(xp, mid, xs, zs, vs, kernel, h) < SHEPARD_LIMIT:
                hi = mid
            else:
                lo = mid
        out[k] = 0.5 * (lo + hi) - still_level
