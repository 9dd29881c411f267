"""The interaction of one pair (i, j): continuity, density diffusion and momentum.

Composed from :mod:`.equations` and compiled with it for every target; each backend's
loop over a particle's neighbours calls :func:`interaction_add` per pair and
:func:`interaction_result` once. Particle i uses the standard operators (eqs. (8),
(9)) or the corrected ones (eqs. (16), (17)) as its ``corrected`` flag says: the
corrected scheme falls back to the standard operators on free-surface particles and
where B_i was not formed (Table 2, step 7); the standard scheme passes False.

``prm`` = (h, eta2, c0, rho0, B, alpha, nu, delta, gx, gz, artificial, laminar,
diffusion, a, c2, c3, c4, c5, continuity): ``artificial`` switches eq. (10) on,
``laminar`` is an ``ids.LAMINAR_*`` code, ``diffusion`` an ``ids.DDT_*`` code
(``ids.diffusion_form``: DDT_FOURTAKAS_SERIES is Fourtakas's term where no pair of the
run reaches the power arm of its hydrostatic ratio), (a, c2 .. c5) Fourtakas's series
(``equations.hydrostatic_coefficients``), ``continuity`` an ``ids.CONTINUITY_*`` code:
with CONTINUITY_STANDARD a particle with the corrected operators still takes eq. (8)
for its density rate (the corrected momentum eq. (17) is unchanged).
"""

from __future__ import annotations

from .equations import (
    F, apply_b, artificial_viscosity_eq10, continuity_eq8, continuity_eq16, density_rate,
    diffusion_fourtakas, diffusion_molteni_eq11, laminar_consistent, laminar_lo_shao,
    momentum_eq9, momentum_eq17, pair_reciprocal, viscous_mu,
)
from .ids import (
    CONTINUITY_STANDARD, DDT_FOURTAKAS, DDT_FOURTAKAS_SERIES, DDT_MOLTENI, LAMINAR_CONSISTENT,
    LAMINAR_LO_SHAO,
)


def interacts(fluid_i, fluid_j, included_j):
    """Whether neighbour j enters particle i's sums: only neighbours kept by Table 2
    (steps 5-6), and a boundary particle sums over fluid neighbours only (DualSPHysics's
    dynamic boundary condition)."""
    return included_j and (fluid_i or fluid_j)


def blend_sums(acc_c, acc_s, s):
    """The accumulations of :func:`interaction_add` of one particle with the corrected
    operators (``acc_c``) and the standard ones (``acc_s``) weighted s and 1 - s (the
    continuous switch, ``fs_blend``); the largest |mu_ij| of either."""
    r = F(1.0) - s
    return (s * acc_c[0] + r * acc_s[0], s * acc_c[1] + r * acc_s[1],
            s * acc_c[2] + r * acc_s[2], s * acc_c[3] + r * acc_s[3],
            max(acc_c[4], acc_s[4]))


def interaction_add(acc, corrected, own, b, other, dx, dz, f, prm, g_i, grad_i):
    """``acc`` = (a_x, a_z, continuity sum, diffusion sum, max_j |mu_ij|) of particle i
    with neighbour j added. ``own`` = (rho_i, p_i, u_i, w_i, fluid_i, moves_i),
    ``b`` = (b00, b01, b11) of B_i, ``other`` = (m_j, V_j, rho_j, p_j, u_j, w_j,
    fluid_j); ``g_i``, ``grad_i``: the consistent Laplacian's weights and velocity
    gradient at i (read only with ``laminar`` = LAMINAR_CONSISTENT). Only a particle
    that moves gets an acceleration."""
    acx, acz, dr, diff, mu_max = acc
    rho_i, p_i, u_i, w_i, fluid_i, moves_i = own
    m_j, vol_j, rho_j, p_j, u_j, w_j, fluid_j = other
    (h, eta2, c0, rho0, b_eos, alpha, nu, delta, gx, gz, artificial, laminar, diffusion,
     a, c2, c3, c4, c5, continuity) = prm
    r2 = dx * dx + dz * dz
    vx = u_i - u_j
    vz = w_i - w_j
    vdotr = vx * dx + vz * dz
    inv_d = pair_reciprocal(r2, eta2)
    mu = viscous_mu(h, vdotr, inv_d)
    if abs(mu) > mu_max:
        mu_max = abs(mu)
    gwx = f * dx
    gwz = f * dz
    if corrected:
        cgx, cgz = apply_b(b[0], b[1], b[2], gwx, gwz)
        if continuity == CONTINUITY_STANDARD:
            dr += continuity_eq8(vol_j, vx, vz, gwx, gwz)
        else:
            dr += continuity_eq16(vol_j, vx, vz, cgx, cgz)
    else:
        cgx, cgz = gwx, gwz
        dr += continuity_eq8(vol_j, vx, vz, gwx, gwz)
    if fluid_i and fluid_j:  # density diffusion between fluid particles only
        if diffusion == DDT_MOLTENI:
            diff += diffusion_molteni_eq11(rho_j - rho_i, f, r2, inv_d, vol_j)
        elif diffusion == DDT_FOURTAKAS or diffusion == DDT_FOURTAKAS_SERIES:
            diff += diffusion_fourtakas(rho_i, rho_j, rho0, b_eos, gx, gz, dx, dz,
                                        (a, c2, c3, c4, c5), f, r2, inv_d, vol_j,
                                        diffusion == DDT_FOURTAKAS_SERIES)
    if moves_i:
        if corrected:
            tx, tz = momentum_eq17(vol_j, p_i, p_j, rho_i, cgx, cgz)
        else:
            tx, tz = momentum_eq9(m_j, p_i, p_j, rho_i, rho_j, gwx, gwz)
        acx -= tx
        acz -= tz
        if artificial:
            tx, tz = artificial_viscosity_eq10(alpha, c0, mu, vdotr, rho_i, rho_j, m_j, gwx,
                                               gwz)
            acx -= tx
            acz -= tz
        if laminar == LAMINAR_CONSISTENT:
            tx, tz = laminar_consistent(nu, vol_j, f, inv_d, dx, dz, vx, vz, g_i, grad_i)
            acx += tx
            acz += tz
        elif laminar == LAMINAR_LO_SHAO:
            tx, tz = laminar_lo_shao(nu, m_j, f, r2, inv_d, rho_i, rho_j, vx, vz)
            acx += tx
            acz += tz
    return acx, acz, dr, diff, mu_max


def interaction_result(acc, rho_i, moves_i, prm):
    """(a_x, a_z, drho/dt, max_j |mu_ij|) of particle i from its sums: gravity added to
    the acceleration of a particle that moves (0 otherwise)."""
    acx, acz, dr, diff, mu_max = acc
    h, c0, delta, gx, gz = prm[0], prm[2], prm[7], prm[8], prm[9]
    drho = density_rate(rho_i, dr, diff, delta, h, c0)
    if moves_i:
        return acx + gx, acz + gz, drho, mu_max
    return F(0.0), F(0.0), drho, mu_max
