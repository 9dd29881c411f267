"""Device kernels of one force evaluation: the reference's equations, one thread per
particle, each a gather loop over the particle's row of the neighbour table.

Every sum adds its terms in the reference's order, with its expressions written
in the same form, so in float64 the two backends differ only by the rounding of
the GPU's fused multiply-adds and math library (under the simulator: not at all).

* :func:`kernel_w`, :func:`kernel_f` -- Wendland C2 / cubic B-spline W and
  F = (1/r) dW/dr (``backends/numba_ref/kernels.py``);
* :func:`eos_volume` -- Tait equation of state, eq. (7), and V_i = m_i / rho_i;
* :func:`moments` -- in one pass over the neighbours, whatever the scheme needs:
  B_i of eq. (4) over the included neighbours (Table 2, steps 5-6; with the identity
  and flag 0 where det A_i <= min_det) and det A_i, the corrected velocity gradient
  sum_j V_j (v_j - v_i) B_i grad_i W_ij (``operators.corrected_gradient``, every
  neighbour), the concentration gradient sum_j V_j grad_i W_ij of shifting (every
  neighbour, ``operators.kernel_sums``; or, for eq. (19), the included ones with the
  Shepard sum omega_i (W_ii + sum_j W_ij), ``boundaries.surface_sums``), and the
  coefficients g_i of the consistent Laplacian (``operators.laplacian_weights``);
  corr_i = 1 where the corrected operators apply (corrected scheme and B_i formed);
* :func:`interact` -- continuity eqs. (8)/(16) with density diffusion eq. (11)
  (Molteni and Colagrossi, or Fourtakas with the hydrostatic part summed as
  :func:`hydrostatic_ratio`), momentum eqs. (9)/(17), artificial viscosity
  eq. (10) and laminar viscosity (Lo and Shao, or the consistent Laplacian), and
  mu_i = max_j |h v_ij . r_ij / (r^2 + eta^2)| for the time step; with the
  reference's kind rules (``forces.interact``): excluded neighbours are skipped, a
  boundary particle sums over fluid neighbours only (dynamic boundary condition),
  density diffusion acts between fluid particles only, and only particles that
  move get an acceleration.

Per-particle vectors are stored component-major (``bmat[c, i]``) for coalescing.
"""

from __future__ import annotations

import math

from numba import cuda

from backends.numba_ref.forces import SERIES_EPS

WENDLAND, CUBIC = 0, 1
VISC_NONE, VISC_ARTIFICIAL, VISC_LAMINAR, VISC_BOTH = 0, 1, 2, 3
DDT_NONE, DDT_MOLTENI, DDT_FOURTAKAS = 0, 1, 2
FLUID_KIND = 0


def binomial(gamma: float) -> tuple[float, float, float, float, float]:
    """(a, c2, c3, c4, c5): a = 1/gamma and the binomial coefficients of (1 + eps)^a,
    computed as ``forces.interact`` does (float64, host)."""
    a = 1.0 / gamma
    c2 = a * (a - 1.0) / 2.0
    c3 = c2 * (a - 2.0) / 3.0
    c4 = c3 * (a - 3.0) / 4.0
    c5 = c4 * (a - 4.0) / 5.0
    return a, c2, c3, c4, c5


def build(F, separation):
    """Compile (lazily) the force kernels for float type ``F``; ``separation`` is the
    minimum-image device function of :mod:`.cells`."""
    ZERO, HALF, ONE, TWO = F(0.0), F(0.5), F(1.0), F(2.0)
    PI = F(math.pi)
    TINY = F(1e-300)  # the reference's singular-Q threshold (0 in float32)
    SERIES = F(SERIES_EPS)

    @cuda.jit(device=True, inline=True)
    def hydrostatic_ratio(eps, a, c2, c3, c4, c5):
        """(1 + eps)^a - 1 of Fourtakas et al. (2019), as ``forces.hydrostatic_ratio``:
        its binomial series below |eps| = SERIES_EPS, the power above."""
        if abs(eps) < SERIES:
            return eps * (a + eps * (c2 + eps * (c3 + eps * (c4 + eps * c5))))
        return (ONE + eps) ** a - ONE

    @cuda.jit(device=True, inline=True)
    def kernel_w(kernel, r, h):
        q = r / h
        if q >= TWO:
            return ZERO
        if kernel == WENDLAND:
            a = F(7.0) / (F(4.0) * PI * h * h)
            t = ONE - HALF * q
            return a * t * t * t * t * (TWO * q + ONE)
        s = F(10.0) / (F(7.0) * PI * h * h)
        if q < ONE:
            return s * (ONE - F(1.5) * q * q + F(0.75) * q * q * q)
        t = TWO - q
        return F(0.25) * s * t * t * t

    @cuda.jit(device=True, inline=True)
    def kernel_f(kernel, r, h):
        q = r / h
        if q >= TWO:
            return ZERO
        if kernel == WENDLAND:
            a = F(7.0) / (F(4.0) * PI * h * h)
            t = ONE - HALF * q
            return F(-5.0) * a / (h * h) * t * t * t
        s = F(10.0) / (F(7.0) * PI * h * h)
        if q < ONE:
            return s * (F(-3.0) + F(2.25) * q) / (h * h)
        t = TWO - q
        return F(-0.75) * s * t * t / (h * h * q)

    @cuda.jit
    def eos_volume(rho, mass, rho0, b_eos, gamma, p_back, p, vol):
        i = cuda.grid(1)
        if i < rho.size:
            p[i] = b_eos * ((rho[i] / rho0) ** gamma - ONE) + p_back
            vol[i] = mass[i] / rho[i]

    @cuda.jit
    def moments(x, z, u, w, vol, include, nbr, count, lx, lz, px, pz, kernel, h, min_det,
                corrected, need_b, need_grad, need_cg, surface, need_lap, self_w,
                bmat, det_a, ok, corr, grad, cg, wsum, lap):
        """``surface``: grad C and the Shepard sum over the included neighbours (eq. (19)
        and its shifting); else grad C over every neighbour."""
        i = cuda.grid(1)
        if i >= x.size:
            return
        eta2 = F(0.01) * h * h
        xi = x[i]
        zi = z[i]
        ui = u[i]
        wi = w[i]
        a00 = ZERO  # moment matrix A_i = B_i^-1, eq. (4)
        a01 = ZERO
        a11 = ZERO
        sux = ZERO  # sum_j V_j (u_j - u_i) grad_i W_ij, likewise for w
        suz = ZERO
        swx = ZERO
        swz = ZERO
        gx = ZERO  # sum_j V_j grad_i W_ij
        gz = ZERO
        sw = self_w  # W_ii + sum_j W_ij
        q00 = ZERO  # Q_i of the consistent Laplacian
        q01 = ZERO
        q02 = ZERO
        q11 = ZERO
        q12 = ZERO
        q22 = ZERO
        for k in range(count[i]):
            j = nbr[k, i]
            inc = include[j] != 0
            dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
            r2 = dx * dx + dz * dz
            r = math.sqrt(r2)
            fk = kernel_f(kernel, r, h)
            vj = vol[j]
            if need_b and inc:
                f = fk * vj
                a00 -= f * dx * dx
                a01 -= f * dx * dz
                a11 -= f * dz * dz
            if need_grad:
                c = vj * (u[j] - ui) * fk
                sux += c * dx
                suz += c * dz
                c = vj * (w[j] - wi) * fk
                swx += c * dx
                swz += c * dz
            if need_cg and (inc or not surface):
                gx += vj * fk * dx
                gz += vj * fk * dz
                if surface:
                    sw += kernel_w(kernel, r, h)
            if need_lap and inc:
                c = vj * (-fk) / (r2 + eta2)  # = c_ij / 2
                m0 = dx * dx
                m1 = TWO * dx * dz
                m2 = dz * dz
                q00 += c * m0 * m0
                q01 += c * m0 * m1
                q02 += c * m0 * m2
                q11 += c * m1 * m1
                q12 += c * m1 * m2
                q22 += c * m2 * m2
        if need_b:
            det = a00 * a11 - a01 * a01
            det_a[i] = det
            if det > min_det:
                inv = ONE / det
                b00 = a11 * inv
                b01 = -a01 * inv
                b11 = a00 * inv
                ok[i] = 1
            else:
                b00 = ONE
                b01 = ZERO
                b11 = ONE
                ok[i] = 0
            corr[i] = 1 if (corrected and det > min_det) else 0
            bmat[0, i] = b00
            bmat[1, i] = b01
            bmat[2, i] = b11
            if need_grad:
                grad[0, i] = b00 * sux + b01 * suz  # du/dx
                grad[1, i] = b01 * sux + b11 * suz  # du/dz
                grad[2, i] = b00 * swx + b01 * swz  # dw/dx
                grad[3, i] = b01 * swx + b11 * swz  # dw/dz
        if need_cg:
            cg[0, i] = gx
            cg[1, i] = gz
            if surface:
                wsum[i] = vol[i] * sw
        if need_lap:
            # Q g = (1, 0, 1) by Cramer's rule, in the reference's form
            b0 = ONE
            b1 = ZERO
            b2 = ONE
            det = (q00 * (q11 * q22 - q12 * q12) - q01 * (q01 * q22 - q12 * q02)
                   + q02 * (q01 * q12 - q11 * q02))
            if abs(det) <= TINY:
                lap[0, i] = ZERO
                lap[1, i] = ZERO
                lap[2, i] = ZERO
            else:
                lap[0, i] = (b0 * (q11 * q22 - q12 * q12) - q01 * (b1 * q22 - q12 * b2)
                             + q02 * (b1 * q12 - q11 * b2)) / det
                lap[1, i] = (q00 * (b1 * q22 - q12 * b2) - b0 * (q01 * q22 - q12 * q02)
                             + q02 * (q01 * b2 - b1 * q02)) / det
                lap[2, i] = (q00 * (q11 * b2 - b1 * q12) - q01 * (q01 * b2 - b1 * q02)
                             + b0 * (q01 * q12 - q11 * q02)) / det

    @cuda.jit
    def interact(x, z, u, w, rho, p, vol, mass, kind, moves, include, corr, nbr, count, lx,
                 lz, px, pz, kernel, h, c0, rho0, b_eos, alpha, nu, visc, ddt, delta,
                 hydrostatic, a, c2, c3, c4, c5, gx, gz, hold_bound, bmat, lap_form, lap,
                 grad, ax, az, drho, mu_out):
        """``hydrostatic``: Fourtakas's hydrostatic part (gravity non-zero); ``a, c2 ..
        c5``: :func:`binomial`; ``hold_bound``: boundary density rate 0 (eq. (18))."""
        i = cuda.grid(1)
        if i >= x.size:
            return
        eta2 = F(0.01) * h * h
        xi = x[i]
        zi = z[i]
        rho_i = rho[i]
        p_i = p[i]
        u_i = u[i]
        w_i = w[i]
        fluid_i = kind[i] == FLUID_KIND
        moves_i = moves[i] != 0
        c_i = corr[i] == 1
        b00 = bmat[0, i] if c_i else ONE
        b01 = bmat[1, i] if c_i else ZERO
        b11 = bmat[2, i] if c_i else ONE
        laminar = visc == VISC_LAMINAR or visc == VISC_BOTH
        artificial = visc == VISC_ARTIFICIAL or visc == VISC_BOTH
        consistent = laminar and lap_form == 1
        if consistent and moves_i:
            l0 = lap[0, i]
            l1 = lap[1, i]
            l2 = lap[2, i]
            dudx = grad[0, i]
            dudz = grad[1, i]
            dwdx = grad[2, i]
            dwdz = grad[3, i]
        else:
            l0 = l1 = l2 = dudx = dudz = dwdx = dwdz = ZERO
        acx = ZERO
        acz = ZERO
        dr = ZERO
        diff = ZERO
        mu_max = ZERO
        for k in range(count[i]):
            j = nbr[k, i]
            if include[j] == 0:
                continue
            fluid_j = kind[j] == FLUID_KIND
            if not fluid_i and not fluid_j:
                continue  # a boundary particle sums over fluid neighbours only (DBC)
            dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
            r2 = dx * dx + dz * dz
            f = kernel_f(kernel, math.sqrt(r2), h)
            gwx = f * dx
            gwz = f * dz
            vx = u_i - u[j]
            vz = w_i - w[j]
            rho_j = rho[j]
            vol_j = vol[j]
            vdotr = vx * dx + vz * dz
            mu = h * vdotr / (r2 + eta2)
            if abs(mu) > mu_max:
                mu_max = abs(mu)
            if c_i:
                cgx = b00 * gwx + b01 * gwz
                cgz = b01 * gwx + b11 * gwz
            else:
                cgx = gwx
                cgz = gwz
            # continuity, eq. (8) / (16)
            dr += vol_j * (vx * cgx + vz * cgz)
            # density diffusion, eq. (11), fluid-fluid pairs
            if ddt != DDT_NONE and fluid_i and fluid_j:
                drho_ji = rho_j - rho_i
                if hydrostatic:  # g . (r_j - r_i) = -(g . dr)
                    ph = -rho0 * (gx * dx + gz * dz)
                    drho_ji -= rho0 * hydrostatic_ratio(ph / b_eos, a, c2, c3, c4, c5)
                diff += drho_ji * (-f * r2) / (r2 + eta2) * vol_j
            if not moves_i:
                continue
            # pressure, eq. (9) / (17)
            if c_i:
                dp_ij = (p[j] - p_i) * vol_j / rho_i
                acx -= dp_ij * cgx
                acz -= dp_ij * cgz
            else:
                pterm = mass[j] * (p_i + p[j]) / (rho_i * rho_j)
                acx -= pterm * gwx
                acz -= pterm * gwz
            # artificial viscosity, eq. (10)
            if artificial and vdotr < ZERO:
                pi_ij = -alpha * c0 * mu / (HALF * (rho_i + rho_j))
                acx -= mass[j] * pi_ij * gwx
                acz -= mass[j] * pi_ij * gwz
            # laminar viscosity: consistent Laplacian or Lo and Shao
            if consistent:
                lam = (TWO * nu * vol_j * (-f) / (r2 + eta2)
                       * (l0 * dx * dx + TWO * l1 * dx * dz + l2 * dz * dz))
                acx += lam * (-vx + dx * dudx + dz * dudz)
                acz += lam * (-vz + dx * dwdx + dz * dwdz)
            elif laminar:
                lam = F(4.0) * nu * mass[j] * (f * r2) / ((rho_i + rho_j) * (r2 + eta2))
                acx += lam * vx
                acz += lam * vz
        if hold_bound and not fluid_i:
            drho[i] = ZERO  # eq. (18) gives the boundary pressure: density held
        else:
            drho[i] = rho_i * dr + TWO * delta * h * c0 * diff
        if moves_i:
            ax[i] = acx + gx
            az[i] = acz + gz
        else:
            ax[i] = ZERO
            az[i] = ZERO
        mu_out[i] = mu_max

    return dict(kernel_w=kernel_w, kernel_f=kernel_f, hydrostatic_ratio=hydrostatic_ratio,
                eos_volume=eos_volume, moments=moments, interact=interact)
