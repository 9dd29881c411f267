"""Per-pair kernel values and the renormalised (kernel-gradient-corrected) gradient.

* :func:`kernel_table` evaluates W_ij and F_ij = (1/r) dW/dr once per force
  evaluation, so every later pass reuses them.
* :func:`renormalisation` builds the paper's eq. (4):
  B_i = [ sum_j V_j grad_i W_ij (x) (r_j - r_i) ]^-1,  V_j = m_j / rho_j
  (Randles and Libersky 1996; Bonet and Lok 1999). With grad_i W_ij = F (r_i - r_j)
  the moment matrix A_i = B_i^-1 is symmetric: A = -sum_j V_j F_ij dr dr^T.
  Where det(A_i) is below ``min_det`` (truncated support: free surface, isolated
  particles) B_i is set to the identity and the particle is flagged, so it falls
  back to the standard operator rather than amplifying noise.
* :func:`corrected_gradient` is sum_j V_j (f_j - f_i) B_i grad_i W_ij, exact for a
  linear f wherever B_i is used (the property the tests check); with B_i = I it is
  the standard (uncorrected) difference gradient.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .compile import hot

from .kernels import kernel_f, kernel_w


@hot
def kernel_table(kernel, h, nbr, dxs, dzs, count, wk, fk):
    n = count.size
    for i in prange(n):
        for k in range(count[i]):
            r = np.sqrt(dxs[i, k] ** 2 + dzs[i, k] ** 2)
            wk[i, k] = kernel_w(kernel, r, h)
            fk[i, k] = kernel_f(kernel, r, h)


@hot
def renormalisation(nbr, dxs, dzs, count, fk, volume, include, min_det, bmat, det_a, ok):
    """Fill bmat[i] (2 x 2) = B_i for every particle i; det_a[i] = det(A_i).

    Only neighbours j with ``include[j]`` true contribute (the paper's Table 2,
    steps 5-6, removes some boundary particles from the neighbourhood).
    ok[i] = 1 where B_i was used, 0 where the identity was substituted.
    """
    n = count.size
    for i in prange(n):
        a00 = 0.0
        a01 = 0.0
        a11 = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            f = fk[i, k] * volume[j]
            dx = dxs[i, k]
            dz = dzs[i, k]
            a00 -= f * dx * dx
            a01 -= f * dx * dz
            a11 -= f * dz * dz
        det = a00 * a11 - a01 * a01
        det_a[i] = det
        if det > min_det:
            inv = 1.0 / det
            bmat[i, 0, 0] = a11 * inv
            bmat[i, 0, 1] = -a01 * inv
            bmat[i, 1, 0] = -a01 * inv
            bmat[i, 1, 1] = a00 * inv
            ok[i] = 1
        else:
            bmat[i, 0, 0] = 1.0
            bmat[i, 0, 1] = 0.0
            bmat[i, 1, 0] = 0.0
            bmat[i, 1, 1] = 1.0
            ok[i] = 0


@hot
def corrected_gradient(f, nbr, dxs, dzs, count, fk, volume, bmat, gx_out, gz_out):
    """sum_j V_j (f_j - f_i) B_i grad_i W_ij for every particle."""
    n = count.size
    for i in prange(n):
        sx = 0.0
        sz = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            c = volume[j] * (f[j] - f[i]) * fk[i, k]
            sx += c * dxs[i, k]
            sz += c * dzs[i, k]
        gx_out[i] = bmat[i, 0, 0] * sx + bmat[i, 0, 1] * sz
        gz_out[i] = bmat[i, 1, 0] * sx + bmat[i, 1, 1] * sz


@hot
def kernel_sums(nbr, count, wk, fk, dxs, dzs, volume, self_w, wsum, cgx, cgz):
    """Shepard sum sum_j V_j W_ij (self term included) and the concentration gradient
    grad C_i = sum_j V_j grad_i W_ij used by shifting and free-surface detection."""
    n = count.size
    for i in prange(n):
        s = self_w * volume[i]
        gx = 0.0
        gz = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            s += volume[j] * wk[i, k]
            gx += volume[j] * fk[i, k] * dxs[i, k]
            gz += volume[j] * fk[i, k] * dzs[i, k]
        wsum[i] = s
        cgx[i] = gx
        cgz[i] = gz


@hot
def laplacian_weights(nbr, dxs, dzs, count, fk, volume, include, h, out):
    """Per-particle coefficients g_i of the consistent Laplacian.

    With c_ij = 2 V_j |F_ij| / (r^2 + eta^2) and m_ij = (x^2, 2xz, z^2) of
    r_ji, the operator  sum_j c_ij (g_i . m_ij) [f_j - f_i - r_ji . grad f_i]  is the
    Laplacian exactly for every quadratic f when g_i solves Q_i g_i = (1, 0, 1),
    Q_i = 1/2 sum_j c_ij m_ij m_ij^T (a second-order moment correction in the
    spirit of Fatehi and Manzari 2011). On a regular lattice g_i . m_ij is a constant
    times r^2, so the operator reduces to the Brookshaw/Morris form normalised to be
    exact for |r - r_i|^2. Where Q_i is singular, g_i = 0.
    """
    eta2 = 0.01 * h * h
    for i in prange(count.size):
        q00 = 0.0
        q01 = 0.0
        q02 = 0.0
        q11 = 0.0
        q12 = 0.0
        q22 = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            dx = dxs[i, k]
            dz = dzs[i, k]
            r2 = dx * dx + dz * dz
            c = volume[j] * (-fk[i, k]) / (r2 + eta2)  # = c_ij / 2
            m0 = dx * dx
            m1 = 2.0 * dx * dz
            m2 = dz * dz
            q00 += c * m0 * m0
            q01 += c * m0 * m1
            q02 += c * m0 * m2
            q11 += c * m1 * m1
            q12 += c * m1 * m2
            q22 += c * m2 * m2
        # solve the symmetric 3 x 3 system Q g = (1, 0, 1) by Cramer's rule
        det = (q00 * (q11 * q22 - q12 * q12) - q01 * (q01 * q22 - q12 * q02)
               + q02 * (q01 * q12 - q11 * q02))
        if abs(det) <= 1e-300:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
            continue
        b0 = 1.0
        b1 = 0.0
        b2 = 1.0
        out[i, 0] = (b0 * (q11 * q22 - q12 * q12) - q01 * (b1 * q22 - q12 * b2)
                     + q02 * (b1 * q12 - q11 * b2)) / det
        out[i, 1] = (q00 * (b1 * q22 - q12 * b2) - b0 * (q01 * q22 - q12 * q02)
                     + q02 * (q01 * b2 - b1 * q02)) / det
        out[i, 2] = (q00 * (q11 * b2 - b1 * q12) - q01 * (q01 * b2 - b1 * q02)
                     + b0 * (q01 * q12 - q11 * q02)) / det
