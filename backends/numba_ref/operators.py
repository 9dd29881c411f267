"""Per-pair kernel values, the renormalisation matrix B_i of eq. (4) and the operators
built on it (corrected gradient, kernel sums, consistent-Laplacian weights).

Each is a gather loop over the neighbour table; the per-pair and per-particle
equations are :mod:`backends.sph.equations` (``docs/equations.md``).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from backends.sph import cpu as eq

from .compile import hot, specialiser


@hot
def kernel_table(kernel, h, nbr, dxs, dzs, count, wk, fk):
    """W_ij and F_ij = (1/r) dW/dr of every pair, once per force evaluation."""
    n = count.size
    for i in prange(n):
        for k in range(count[i]):
            r = np.sqrt(dxs[i, k] ** 2 + dzs[i, k] ** 2)
            wk[i, k] = eq.kernel_w(kernel, r, h)
            fk[i, k] = eq.kernel_f(kernel, r, h)


@hot
def renormalisation(nbr, dxs, dzs, count, fk, volume, include, min_det, bmat, det_a, ok):
    """bmat[i] = B_i (eq. (4)) over the neighbours j with ``include[j]`` (Table 2, steps
    5-6); det_a[i] = det A_i; ok[i] = 1 where B_i was formed, 0 where det A_i <= min_det
    and the identity stands in (the particle keeps the standard operators)."""
    n = count.size
    for i in prange(n):
        a = (0.0, 0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            a = eq.moment_add(a, fk[i, k] * volume[j], dxs[i, k], dzs[i, k])
        b00, b01, b11, det_a[i], ok[i] = eq.moment_inverse(a[0], a[1], a[2], min_det)
        bmat[i, 0, 0] = b00
        bmat[i, 0, 1] = b01
        bmat[i, 1, 0] = b01
        bmat[i, 1, 1] = b11


@hot
def corrected_gradient(f, nbr, dxs, dzs, count, fk, volume, bmat, gx_out, gz_out):
    """sum_j V_j (f_j - f_i) B_i grad_i W_ij for every particle: exact for a linear f
    wherever B_i was formed, the standard difference gradient where B_i = I."""
    n = count.size
    for i in prange(n):
        s = (0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            s = eq.gradient_add(s, volume[j], f[i], f[j], fk[i, k], dxs[i, k], dzs[i, k])
        gx_out[i], gz_out[i] = eq.apply_b(bmat[i, 0, 0], bmat[i, 0, 1], bmat[i, 1, 1],
                                          s[0], s[1])


@hot
def kernel_sums(nbr, count, wk, fk, dxs, dzs, volume, self_w, wsum, cgx, cgz):
    """Shepard sum sum_j V_j W_ij (self term included) and the concentration gradient
    grad C_i = sum_j V_j grad_i W_ij of shifting, over every neighbour."""
    n = count.size
    for i in prange(n):
        s = self_w * volume[i]
        g = (0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            s += volume[j] * wk[i, k]
            g = eq.concentration_add(g, volume[j], fk[i, k], dxs[i, k], dzs[i, k])
        wsum[i] = s
        cgx[i], cgz[i] = g


@hot
def laplacian_weights(nbr, dxs, dzs, count, fk, volume, include, h, out):
    """g_i of the consistent Laplacian (``docs/equations.md``): Q_i g_i = (1, 0, 1) over
    the included neighbours; g_i = 0 where Q_i is singular."""
    eta2 = eq.eta_squared(h)
    for i in prange(count.size):
        q = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            dx = dxs[i, k]
            dz = dzs[i, k]
            c = eq.laplacian_weight(volume[j], fk[i, k], dx * dx + dz * dz, eta2)
            q = eq.laplacian_moment_add(q, c, dx, dz)
        out[i, 0], out[i, 1], out[i, 2] = eq.laplacian_solve(q)


#: what :func:`moments` sums beside B_i: nothing, eq. (19)'s surface sums
#: (:func:`backends.numba_ref.boundaries.surface_sums`) or the Shepard sum and
#: concentration gradient of shifting (:func:`kernel_sums`)
SUMS_NONE, SUMS_SURFACE, SUMS_SHEPARD = 0, 1, 2


@hot
def moments(nbr, dxs, dzs, count, wk, fk, volume, include, min_det, self_w, sums,
            gradients, u, w, bmat, det_a, ok, wsum, cgx, cgz, gux, guz, gwx, gwz):
    """Every per-particle sum over the neighbour table that a force evaluation needs
    before the interaction, in one pass (one read of the table instead of up to four):

    * B_i of eq. (4) over the included neighbours, as :func:`renormalisation`;
    * ``sums`` = SUMS_SURFACE: the sums of eq. (19) as
      :func:`backends.numba_ref.boundaries.surface_sums`; SUMS_SHEPARD: those of
      shifting as :func:`kernel_sums`; SUMS_NONE: neither (``wsum`` .. ``cgz`` untouched);
    * with ``gradients``: the corrected gradients of u and w as
      :func:`corrected_gradient` (over every neighbour, B_i applied after the sum).

    Each sum adds the same terms in the same order as the separate loop, so the results
    are bit-identical to theirs (``tests/test_operators.py``).
    """
    n = count.size
    for i in prange(n):
        a = (0.0, 0.0, 0.0)
        vi = volume[i]
        s = self_w if sums == SUMS_SURFACE else self_w * vi
        g = (0.0, 0.0)
        su = (0.0, 0.0)
        sw = (0.0, 0.0)
        u_i = u[i]
        w_i = w[i]
        for k in range(count[i]):
            j = nbr[i, k]
            f = fk[i, k]
            dx = dxs[i, k]
            dz = dzs[i, k]
            vj = volume[j]
            inc = include[j] != 0
            if inc:
                a = eq.moment_add(a, f * vj, dx, dz)
            if sums == SUMS_SURFACE:
                if inc:
                    s += wk[i, k]
                    g = eq.concentration_add(g, vj, f, dx, dz)
            elif sums == SUMS_SHEPARD:
                s += vj * wk[i, k]
                g = eq.concentration_add(g, vj, f, dx, dz)
            if gradients:
                su = eq.gradient_add(su, vj, u_i, u[j], f, dx, dz)
                sw = eq.gradient_add(sw, vj, w_i, w[j], f, dx, dz)
        b00, b01, b11, det_a[i], ok[i] = eq.moment_inverse(a[0], a[1], a[2], min_det)
        bmat[i, 0, 0] = b00
        bmat[i, 0, 1] = b01
        bmat[i, 1, 0] = b01
        bmat[i, 1, 1] = b11
        if sums == SUMS_SURFACE:
            wsum[i] = vi * s
            cgx[i], cgz[i] = g
        elif sums == SUMS_SHEPARD:
            wsum[i] = s
            cgx[i], cgz[i] = g
        if gradients:
            gux[i], guz[i] = eq.apply_b(b00, b01, b11, su[0], su[1])
            gwx[i], gwz[i] = eq.apply_b(b00, b01, b11, sw[0], sw[1])


@specialiser("moments")
def _moments_fixed(body, flags):
    """:func:`moments` with (``sums``, ``gradients``) fixed: the branches of the inner
    loop that a run never takes are gone (fast loops, case4 at dp 0.04: 0.84 of the
    generic loop's time, the same bits; ``docs/performance.md``)."""
    sums_c, gradients_c = flags

    def moments_fixed(nbr, dxs, dzs, count, wk, fk, volume, include, min_det, self_w, sums,
                      gradients, u, w, bmat, det_a, ok, wsum, cgx, cgz, gux, guz, gwx, gwz):
        return body(nbr, dxs, dzs, count, wk, fk, volume, include, min_det, self_w, sums_c,
                    gradients_c, u, w, bmat, det_a, ok, wsum, cgx, cgz, gux, guz, gwx, gwz)
    return moments_fixed
