"""Particle interactions: acceleration and density rate for every particle.

One gather loop over each particle's neighbours computes, for particle i:

* continuity -- standard eq. (8): drho_i = rho_i sum_j V_j v_ij . grad_i W_ij,
  corrected eq. (16): the same with grad_i W_ij replaced by B_i grad_i W_ij;
* density diffusion (eq. (11)) -- Molteni and Colagrossi (2009):
  D_i = 2 delta h c0 sum_j (rho_j - rho_i) (r_ji . grad_i W_ij) / (r_ij^2 + eta^2) V_j,
  Fourtakas et al. (2019): rho_j - rho_i less its hydrostatic part
  rho0 [(1 + rho0 g . (r_j - r_i) / B)^(1/gamma) - 1]; between fluid particles only,
  always with the uncorrected kernel gradient (as in eq. (16));
* momentum -- standard eq. (9): -sum_j m_j (p_i + p_j)/(rho_i rho_j) grad_i W_ij,
  corrected eq. (17): -(1/rho_i) sum_j V_j (p_j - p_i) B_i grad_i W_ij;
* artificial viscosity eq. (10): -sum_j m_j Pi_ij grad_i W_ij,
  Pi_ij = -alpha cbar mu_ij / rhobar for v_ij . r_ij < 0,
  mu_ij = h v_ij . r_ij / (r_ij^2 + eta^2), eta^2 = 0.01 h^2;
* laminar viscosity (Lo and Shao 2002; Morris et al. 1997):
  sum_j 4 nu m_j (r_ij . grad_i W_ij) v_ij / ((rho_i + rho_j)(r_ij^2 + eta^2));
  or, with ``lap_form`` = 1, the consistent Laplacian (this harness's extension of
  the corrected scheme, in the spirit of Fatehi and Manzari 2011):
  nu kappa_i 2 sum_j V_j |F_ij| r^2/(r^2 + eta^2) [v_j - v_i - (r_ji . grad) v_i],
  with grad v_i the corrected gradient and kappa_i = 2 / sum_j V_j |F_ij| r^4/(r^2 + eta^2),
  which is exact for linear and isotropic quadratic fields on any particle set. The
  Lo and Shao form underestimates the Laplacian by ~5 % on a regular lattice at
  h/dp = 1.2 (a resolution-independent error that stalls Taylor-Green convergence).

``corr[i]`` chooses the operator of particle i (1: corrected, 0: standard), so the
corrected scheme can fall back to eqs. (9) and (11) on free-surface particles
(the paper's Table 2, step 7) and the standard scheme is simply corr = 0.
Only particles with ``moves[i]`` get an acceleration; boundary particles get a
density rate from their fluid neighbours only (DualSPHysics's dynamic boundary
condition).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .compile import hot

VISC_NONE, VISC_ARTIFICIAL, VISC_LAMINAR, VISC_BOTH = 0, 1, 2, 3
DDT_NONE, DDT_MOLTENI, DDT_FOURTAKAS = 0, 1, 2
#: below this |eps| Fourtakas's (1 + eps)^(1/gamma) - 1 is summed as its Taylor series
SERIES_EPS = 0.005


@njit(cache=True)
def hydrostatic_ratio(eps, a, c2, c3, c4, c5):
    """(1 + eps)^a - 1, the hydrostatic density ratio of Fourtakas et al. (2019).

    eps = rho0 g . r_ji / B is at most gamma g 2h / c0^2 (~3e-3 in the wavemaker at
    c0 = 20 sqrt(g d)), so the series a eps + c2 eps^2 + ... + c5 eps^5 (c_k the
    binomial coefficients of a) agrees with the power to 4e-13 relative at
    |eps| = 0.005 (1e-14 at 3e-3, round-off below) and costs a few multiplications
    instead of a power per pair, which took two thirds of the interaction pass in the
    wavemaker; larger |eps| falls back to the power.
    """
    if abs(eps) < SERIES_EPS:
        return eps * (a + eps * (c2 + eps * (c3 + eps * (c4 + eps * c5))))
    return (1.0 + eps) ** a - 1.0


@hot
def interact(nbr, dxs, dzs, count, fk, mass, rho, u, w, p, kind, moves, corr, bmat, include,
             h, c0, rho0, gamma, alpha, nu, visc, ddt, delta, gx, gz,
             lap_form, lap_norm, dudx, dudz, dwdx, dwdz,
             ax, az, drho, mu_i):
    """Fill ax, az, drho and mu_i = max_j |h v_ij . r_ij / (r^2 + eta^2)|; return
    max_i mu_i (for the time step)."""
    n = count.size
    eta2 = 0.01 * h * h
    b_eos = c0 * c0 * rho0 / gamma
    # Fourtakas's hydrostatic part is exactly zero without gravity: skip its power
    hydrostatic = ddt == DDT_FOURTAKAS and (gx != 0.0 or gz != 0.0)
    a = 1.0 / gamma  # binomial coefficients of (1 + eps)^a for hydrostatic_ratio
    c2 = a * (a - 1.0) / 2.0
    c3 = c2 * (a - 2.0) / 3.0
    c4 = c3 * (a - 3.0) / 4.0
    c5 = c4 * (a - 4.0) / 5.0
    for i in prange(n):
        rho_i = rho[i]
        p_i = p[i]
        u_i = u[i]
        w_i = w[i]
        c_i = corr[i]
        b00 = bmat[i, 0, 0]
        b01 = bmat[i, 0, 1]
        b10 = bmat[i, 1, 0]
        b11 = bmat[i, 1, 1]
        fluid_i = kind[i] == 0
        acx = 0.0
        acz = 0.0
        dr = 0.0
        diff = 0.0
        mu_max = 0.0
        for k in range(count[i]):
            j = nbr[i, k]
            if not include[j]:
                continue
            if not fluid_i and kind[j] != 0:
                # a boundary particle's density rate sums over fluid neighbours only
                # (DualSPHysics's dynamic boundary condition)
                continue
            dx = dxs[i, k]
            dz = dzs[i, k]
            f = fk[i, k]
            gwx = f * dx
            gwz = f * dz
            r2 = dx * dx + dz * dz
            vx = u_i - u[j]
            vz = w_i - w[j]
            rho_j = rho[j]
            vol_j = mass[j] / rho_j
            vdotr = vx * dx + vz * dz
            mu = h * vdotr / (r2 + eta2)
            if abs(mu) > mu_max:
                mu_max = abs(mu)
            if c_i:
                cgx = b00 * gwx + b01 * gwz
                cgz = b10 * gwx + b11 * gwz
            else:
                cgx = gwx
                cgz = gwz
            # continuity, eq. (8) / (16)
            dr += vol_j * (vx * cgx + vz * cgz)
            # density diffusion, eq. (11), fluid-fluid pairs
            if ddt != DDT_NONE and fluid_i and kind[j] == 0:
                drho_ji = rho_j - rho_i
                if hydrostatic:
                    # hydrostatic density difference, g . (r_j - r_i) = -(g . dr)
                    ph = -rho0 * (gx * dx + gz * dz)
                    drho_ji -= rho0 * hydrostatic_ratio(ph / b_eos, a, c2, c3, c4, c5)
                # r_ji . grad_i W_ij = -f r^2
                diff += drho_ji * (-f * r2) / (r2 + eta2) * vol_j
            if not moves[i]:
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
            if (visc == VISC_ARTIFICIAL or visc == VISC_BOTH) and vdotr < 0.0:
                pi_ij = -alpha * c0 * mu / (0.5 * (rho_i + rho_j))
                acx -= mass[j] * pi_ij * gwx
                acz -= mass[j] * pi_ij * gwz
            # laminar viscosity (Lo and Shao)
            if visc == VISC_LAMINAR or visc == VISC_BOTH:
                if lap_form == 1:
                    lam = (2.0 * nu * vol_j * (-f) / (r2 + eta2)
                           * (lap_norm[i, 0] * dx * dx + 2.0 * lap_norm[i, 1] * dx * dz
                              + lap_norm[i, 2] * dz * dz))
                    # v_j - v_i - (r_ji . grad) v_i, r_ji = -(dx, dz)
                    acx += lam * (-vx + dx * dudx[i] + dz * dudz[i])
                    acz += lam * (-vz + dx * dwdx[i] + dz * dwdz[i])
                else:
                    lam = 4.0 * nu * mass[j] * (f * r2) / ((rho_i + rho_j) * (r2 + eta2))
                    acx += lam * vx
                    acz += lam * vz
        drho[i] = rho_i * dr + 2.0 * delta * h * c0 * diff
        mu_i[i] = mu_max
        if moves[i]:
            ax[i] = acx + gx
            az[i] = acz + gz
        else:
            ax[i] = 0.0
            az[i] = 0.0
    return np.max(mu_i) if n > 0 else 0.0
