"""The equations of the scheme, one pair (i, j) or one particle i at a time.

Plain scalar Python, compiled for each target by :mod:`.targets` (``docs/equations.md``
maps each equation of the paper to its function here). Rules of this module:

* every float constant is written ``F(...)``: ``F`` is ``float`` here and on the CPU,
  and is rebound to ``np.float32`` / ``np.float64`` in the CUDA copies, so that a
  float32 kernel never computes in float64;
* a function only reads its arguments and calls other functions of this module;
* each expression keeps the order of operations of the loops it came from (a term
  the caller subtracts is returned as the product the caller subtracted), so the
  compiled backends were bit-for-bit what they had been; one change of arithmetic
  since, made for speed: the pair terms share one reciprocal of r^2 + eta^2
  (:func:`pair_reciprocal`), which moved every backend's results by round-off.

Pair quantities follow DualSPHysics: dx = x_i - x_j, dz = z_i - z_j, r2 = dx^2 + dz^2,
f = F_ij = (1/r) dW/dr, so grad_i W_ij = f (dx, dz); v_ij = v_i - v_j = (vx, vz);
V_j = m_j / rho_j.
"""

from __future__ import annotations

import math

from .ids import (
    FLUID, LAPLACIAN_DET_MIN, PISTON, SERIES_EPS, SUPPORT, WALL, WENDLAND, WP_EQ18,
    WP_EXTRAPOLATED, WP_NO_FLUID,
)

#: the float type of the constants (rebound per target by :mod:`.targets`)
F = float


# -- smoothing kernels: W and F = (1/r) dW/dr, q = r / h ------------------------------

def wendland_w_scaled(q, a):
    """Wendland C2 W with its factor a = a_D = 7 / (4 pi h^2) given."""
    t = F(1.0) - F(0.5) * q
    return a * t * t * t * t * (F(2.0) * q + F(1.0))


def wendland_f_scaled(q, c):
    """Wendland C2 F = (1/r) dW/dr with its factor c = -5 a_D / h^2 given."""
    t = F(1.0) - F(0.5) * q
    return c * t * t * t


def cubic_w(q, h):
    s = F(10.0) / (F(7.0) * F(math.pi) * h * h)
    if q < F(1.0):
        return s * (F(1.0) - F(1.5) * q * q + F(0.75) * q * q * q)
    t = F(2.0) - q
    return F(0.25) * s * t * t * t


def cubic_f(q, h):
    s = F(10.0) / (F(7.0) * F(math.pi) * h * h)
    if q < F(1.0):
        return s * (F(-3.0) + F(2.25) * q) / (h * h)
    t = F(2.0) - q
    return F(-0.75) * s * t * t / (h * h * q)


def kernel_w(kernel, r, h):
    """W(r, h) of ``kernel`` (Wendland C2 or cubic B-spline), 0 beyond SUPPORT h."""
    return kernel_w_with(kernel, r, h, kernel_factors(kernel, h)[0])


def kernel_f(kernel, r, h):
    """(1/r) dW/dr; finite as r -> 0 (-5 a_D / h^2, -3 sigma / h^2)."""
    return kernel_f_with(kernel, r, h, kernel_factors(kernel, h)[1])


def kernel_factors(kernel, h):
    """(c_w, c_f): the factors of W and F that depend on h alone, for
    :func:`kernel_w_with` and :func:`kernel_f_with` in a loop over pairs (made once per
    loop instead of once per pair; on the idle machine no step-level gain was measurable,
    ``docs/performance.md``).
    Wendland C2: (a_D, -5 a_D / h^2); the cubic spline takes none (0, 0)."""
    if kernel == WENDLAND:
        a = F(7.0) / (F(4.0) * F(math.pi) * h * h)
        return a, F(-5.0) * a / (h * h)
    return F(0.0), F(0.0)


def kernel_w_with(kernel, r, h, c_w):
    """:func:`kernel_w` with the factor of :func:`kernel_factors` made by the caller,
    once per loop (the same arithmetic, so the same number to the last bit)."""
    q = r / h
    if q >= F(SUPPORT):
        return F(0.0)
    return wendland_w_scaled(q, c_w) if kernel == WENDLAND else cubic_w(q, h)


def kernel_f_with(kernel, r, h, c_f):
    """:func:`kernel_f` with the factor of :func:`kernel_factors` given (bit-identical)."""
    q = r / h
    if q >= F(SUPPORT):
        return F(0.0)
    return wendland_f_scaled(q, c_f) if kernel == WENDLAND else cubic_f(q, h)


def eta_squared(h):
    """eta^2 = 0.01 h^2, the regularisation of 1 / r^2 in eqs. (10) and (11)."""
    return F(0.01) * h * h


# -- equation of state, eq. (7) --------------------------------------------------------

def tait_coefficient(c0, rho0, gamma):
    """B = c0^2 rho0 / gamma."""
    return c0 * c0 * rho0 / gamma


def tait_pressure(rho, rho0, b, gamma, p_back):
    """Eq. (7): p = B [(rho / rho0)^gamma - 1] + p_b."""
    return b * ((rho / rho0) ** gamma - F(1.0)) + p_back


def tait_pressure_whole(rho, rho0, b, n, p_back):
    """Eq. (7) for a whole exponent n = gamma >= 1: (rho / rho0)^n by multiplications
    (numba's power of an integer exponent, by squaring) rather than a call to pow, about
    six times cheaper per particle; it differs from :func:`tait_pressure` by round-off
    (a few ulp in the power, ~1e-11 of p where rho is within 1 % of rho0)."""
    return b * ((rho / rho0) ** n - F(1.0)) + p_back


# -- the renormalisation matrix of eq. (4) ---------------------------------------------

def moment_add(a, fv, dx, dz):
    """A_i = -sum_j V_j F_ij dr dr^T (symmetric: a00, a01, a11): the sum ``a`` with
    pair j added, ``fv`` = F_ij V_j."""
    a00, a01, a11 = a
    return a00 - fv * dx * dx, a01 - fv * dx * dz, a11 - fv * dz * dz


def moment_inverse(a00, a01, a11, min_det):
    """B_i = A_i^-1 where det A_i > min_det: (b00, b01, b11, det A_i, 1); else the
    identity (1, 0, 1, det A_i, 0) (truncated support: keep the standard operator)."""
    det = a00 * a11 - a01 * a01
    if det > min_det:
        inv = F(1.0) / det
        return a11 * inv, -a01 * inv, a00 * inv, det, 1
    return F(1.0), F(0.0), F(1.0), det, 0


def apply_b(b00, b01, b11, x, z):
    """B_i (x, z) for the symmetric B_i: the corrected gradient B_i grad_i W_ij."""
    return b00 * x + b01 * z, b01 * x + b11 * z


def gradient_add(g, vol_j, f_i, f_j, fk, dx, dz):
    """sum_j V_j (f_j - f_i) grad_i W_ij with pair j added (B_i applied after the sum)."""
    c = vol_j * (f_j - f_i) * fk
    return g[0] + c * dx, g[1] + c * dz


def concentration_add(g, vol_j, fk, dx, dz):
    """grad C_i = sum_j V_j grad_i W_ij with pair j added (shifting, eq. (19))."""
    return g[0] + vol_j * fk * dx, g[1] + vol_j * fk * dz


# -- the pair terms of continuity and momentum -----------------------------------------

def pair_reciprocal(r2, eta2):
    """1 / (r_ij^2 + eta^2): the denominator that mu_ij (eq. (10)), the diffusion term
    (eq. (11)) and the laminar terms share, made once per pair and passed to them as
    ``inv_d`` (one division where there were two or three; the compiler did not merge
    them, as they sit in different branches)."""
    return F(1.0) / (r2 + eta2)


def viscous_mu(h, vdotr, inv_d):
    """mu_ij = h v_ij . r_ij / (r_ij^2 + eta^2) (eq. (10); the time step's max), with
    ``inv_d`` = :func:`pair_reciprocal`."""
    return h * vdotr * inv_d


def continuity_eq8(vol_j, vx, vz, gx, gz):
    """Eq. (8): V_j v_ij . grad_i W_ij (times rho_i after the sum)."""
    return vol_j * (vx * gx + vz * gz)


def continuity_eq16(vol_j, vx, vz, cgx, cgz):
    """Eq. (16): eq. (8) with the corrected gradient (cgx, cgz) = B_i grad_i W_ij."""
    return continuity_eq8(vol_j, vx, vz, cgx, cgz)


def momentum_eq9(m_j, p_i, p_j, rho_i, rho_j, gwx, gwz):
    """Eq. (9), the pair's term m_j (p_i + p_j) / (rho_i rho_j) grad_i W_ij (subtracted)."""
    pterm = m_j * (p_i + p_j) / (rho_i * rho_j)
    return pterm * gwx, pterm * gwz


def momentum_eq17(vol_j, p_i, p_j, rho_i, cgx, cgz):
    """Eq. (17), the pair's term (1/rho_i) V_j (p_j - p_i) B_i grad_i W_ij (subtracted)."""
    dp = (p_j - p_i) * vol_j / rho_i
    return dp * cgx, dp * cgz


def artificial_viscosity_eq10(alpha, c0, mu, vdotr, rho_i, rho_j, m_j, gwx, gwz):
    """Eq. (10), the pair's term m_j Pi_ij grad_i W_ij (subtracted): Pi_ij =
    -alpha c0 mu_ij / rhobar for approaching pairs (v_ij . r_ij < 0), else 0."""
    if vdotr < F(0.0):
        pi_ij = -alpha * c0 * mu / (F(0.5) * (rho_i + rho_j))
        return m_j * pi_ij * gwx, m_j * pi_ij * gwz
    return F(0.0), F(0.0)


def laminar_lo_shao(nu, m_j, f, r2, inv_d, rho_i, rho_j, vx, vz):
    """Lo and Shao (2002): 4 nu m_j (r_ij . grad_i W_ij) v_ij / ((rho_i + rho_j)(r^2 + eta^2))
    (added); ``inv_d`` = :func:`pair_reciprocal`."""
    lam = F(4.0) * nu * m_j * (f * r2) * inv_d / (rho_i + rho_j)
    return lam * vx, lam * vz


def laminar_consistent(nu, vol_j, f, inv_d, dx, dz, vx, vz, g_i, grad_i):
    """The consistent Laplacian (added): nu c_ij (g_i . m_ij) [v_j - v_i - (r_ji . grad) v_i],
    g_i from :func:`laplacian_solve`, grad_i = (du/dx, du/dz, dw/dx, dw/dz) at i,
    ``inv_d`` = :func:`pair_reciprocal`."""
    l0, l1, l2 = g_i
    dudx, dudz, dwdx, dwdz = grad_i
    lam = (F(2.0) * nu * vol_j * (-f) * inv_d
           * (l0 * dx * dx + F(2.0) * l1 * dx * dz + l2 * dz * dz))
    # v_j - v_i - (r_ji . grad) v_i, r_ji = -(dx, dz)
    return lam * (-vx + dx * dudx + dz * dudz), lam * (-vz + dx * dwdx + dz * dwdz)


def density_rate(rho_i, continuity, diffusion, delta, h, c0):
    """drho_i/dt = rho_i sum_j (eq. (8) / (16)) + 2 delta h c0 sum_j (eq. (11))."""
    return rho_i * continuity + F(2.0) * delta * h * c0 * diffusion


# -- density diffusion, eq. (11) -------------------------------------------------------

def diffusion_molteni_eq11(drho_ji, f, r2, inv_d, vol_j):
    """Eq. (11), Molteni and Colagrossi: (rho_j - rho_i) (r_ji . grad_i W_ij) /
    (r^2 + eta^2) V_j, with r_ji . grad_i W_ij = -f r^2 and ``inv_d`` =
    :func:`pair_reciprocal`."""
    return drho_ji * (-f * r2) * inv_d * vol_j


def hydrostatic_coefficients(gamma):
    """(a, c2, c3, c4, c5): a = 1/gamma and the binomial coefficients of (1 + eps)^a."""
    a = F(1.0) / gamma
    c2 = a * (a - F(1.0)) / F(2.0)
    c3 = c2 * (a - F(2.0)) / F(3.0)
    c4 = c3 * (a - F(3.0)) / F(4.0)
    c5 = c4 * (a - F(4.0)) / F(5.0)
    return a, c2, c3, c4, c5


def hydrostatic_series(eps, a, c2, c3, c4, c5):
    """(1 + eps)^a - 1 as its binomial series to eps^5 (for |eps| < SERIES_EPS)."""
    return eps * (a + eps * (c2 + eps * (c3 + eps * (c4 + eps * c5))))


def hydrostatic_ratio(eps, a, c2, c3, c4, c5):
    """(1 + eps)^a - 1: its binomial series below |eps| = SERIES_EPS, the power above."""
    if abs(eps) < F(SERIES_EPS):
        return hydrostatic_series(eps, a, c2, c3, c4, c5)
    return (F(1.0) + eps) ** a - F(1.0)


def series_reach(rho0, b_eos, g, radius):
    """An upper bound of |eps| = rho0 |g . r_ij| / B over the pairs r_ij < radius (with a
    margin for the rounding of g . r_ij, in float32 too): below SERIES_EPS every pair of
    a run takes the series arm of :func:`hydrostatic_ratio` (``ids.DDT_FOURTAKAS_SERIES``)."""
    return rho0 * g * radius / b_eos * (F(1.0) + F(1e-5))


def diffusion_fourtakas(rho_i, rho_j, rho0, b_eos, gx, gz, dx, dz, series, f, r2, inv_d,
                        vol_j, series_only):
    """Eq. (11), Fourtakas et al. (2019): rho_j - rho_i less its hydrostatic part
    rho0 [(1 + rho0 g . r_ji / B)^(1/gamma) - 1]; ``series`` from
    :func:`hydrostatic_coefficients`. ``series_only``: the caller knows that |eps| <
    SERIES_EPS for this pair (:func:`series_reach`), so the series is taken without the
    test, the arm :func:`hydrostatic_ratio` would take: the same number. Without the
    power in reach a loop over pairs is free of calls, which lets the compiler run
    several pairs at once in vector registers (``docs/performance.md``)."""
    a, c2, c3, c4, c5 = series
    ph = -rho0 * (gx * dx + gz * dz)  # rho0 g . (r_j - r_i)
    if series_only:
        ratio = hydrostatic_series(ph / b_eos, a, c2, c3, c4, c5)
    else:
        ratio = hydrostatic_ratio(ph / b_eos, a, c2, c3, c4, c5)
    drho_ji = rho_j - rho_i - rho0 * ratio
    return diffusion_molteni_eq11(drho_ji, f, r2, inv_d, vol_j)


# -- the consistent Laplacian -----------------------------------------------------------

def laplacian_weight(vol_j, f, r2, eta2):
    """c_ij / 2 = V_j |F_ij| / (r^2 + eta^2)."""
    return vol_j * (-f) / (r2 + eta2)


def laplacian_moment_add(q, c, dx, dz):
    """Q_i = 1/2 sum_j c_ij m_ij m_ij^T, m_ij = (dx^2, 2 dx dz, dz^2): the six entries
    (q00, q01, q02, q11, q12, q22) with pair j added, ``c`` = c_ij / 2."""
    q00, q01, q02, q11, q12, q22 = q
    m0 = dx * dx
    m1 = F(2.0) * dx * dz
    m2 = dz * dz
    return (q00 + c * m0 * m0, q01 + c * m0 * m1, q02 + c * m0 * m2, q11 + c * m1 * m1,
            q12 + c * m1 * m2, q22 + c * m2 * m2)


def laplacian_solve(q):
    """g_i solving Q_i g_i = (1, 0, 1) by Cramer's rule; 0 where Q_i is singular."""
    q00, q01, q02, q11, q12, q22 = q
    det = (q00 * (q11 * q22 - q12 * q12) - q01 * (q01 * q22 - q12 * q02)
           + q02 * (q01 * q12 - q11 * q02))
    if abs(det) <= F(LAPLACIAN_DET_MIN):
        return F(0.0), F(0.0), F(0.0)
    b0 = F(1.0)
    b1 = F(0.0)
    b2 = F(1.0)
    return ((b0 * (q11 * q22 - q12 * q12) - q01 * (b1 * q22 - q12 * b2)
             + q02 * (b1 * q12 - q11 * b2)) / det,
            (q00 * (b1 * q22 - q12 * b2) - b0 * (q01 * q22 - q12 * q02)
             + q02 * (q01 * b2 - b1 * q02)) / det,
            (q00 * (q11 * b2 - b1 * q12) - q01 * (q01 * b2 - b1 * q02)
             + b0 * (q01 * q12 - q11 * q02)) / det)


# -- walls, piston, free surface: eqs. (18), (19), Table 2 steps 5-6 -------------------

def included_table2(kind_i, x_i, z_i, back, has_piston, tol, row, count_i, kind, z):
    """1 if particle i stays in the neighbourhoods, else 0. Step 5: a WALL particle with
    x_i < ``back`` (the piston's back face) leaves; step 6: a PISTON particle stays only
    with a fluid neighbour j, ``row[:count_i]``, at z_j + ``tol`` >= z_i."""
    if kind_i == FLUID:
        return 1
    if kind_i == WALL:
        return 0 if (has_piston and x_i < back) else 1
    for k in range(count_i):
        j = row[k]
        if kind[j] == FLUID and z[j] + tol >= z_i:
            return 1
    return 0


def wall_acceleration(kind_i, gx, gz, a_piston):
    """(g - a_wall) of eq. (18): the piston's particles move with a_piston along x."""
    return gx - (a_piston if kind_i == PISTON else F(0.0)), gz


def wall_sums_add(s, vol, rho_j, p_j, f, w, dx, dz, ex, ez):
    """The sums of eq. (18) and of its extrapolation fallback with fluid pair j added:
    (sum V_j p_j / rho_j F dr, sum V_j / rho_j F dr, sum V_j W, sum V_j W [p_j + rho_j
    (g - a) . r_ij]) as (sx, sz, tx, tz, ws, wp)."""
    sx, sz, tx, tz, ws, wp = s
    c = vol / rho_j * f
    wv = vol * w
    return (sx + c * p_j * dx, sz + c * p_j * dz, tx + c * dx, tz + c * dz, ws + wv,
            wp + wv * (p_j + rho_j * (ex * dx + ez * dz)))


def wall_pressure_eq18(a, s, nx, nz, ex, ez, rho0, h, min_det, den_min):
    """(p_i, outcome) of a wall particle from its one-sided moments ``a`` and sums ``s``
    (:func:`wall_sums_add`): eq. (18) where B_i exists and the denominator times
    rho0 h exceeds ``den_min``, else the kernel-weighted extrapolation; p = 0 without
    fluid neighbours."""
    sx, sz, tx, tz, ws, wp = s
    if ws <= F(0.0):
        return F(0.0), WP_NO_FLUID
    b00, b01, b11, det, ok = moment_inverse(a[0], a[1], a[2], min_det)
    if ok:
        bsx, bsz = apply_b(b00, b01, b11, sx, sz)
        btx, btz = apply_b(b00, b01, b11, tx, tz)
        num = bsx * nx + bsz * nz - (ex * nx + ez * nz)
        den = btx * nx + btz * nz
        if den * rho0 * h > den_min:
            return num / den, WP_EQ18
    return wp / ws, WP_EXTRAPOLATED


def free_surface_eq19(det_a, wsum, cgx, cgz, b_ok, b00, b01, b11, h, limits):
    """Eq. (19): det A_i <= t_det and, ANDed, each further criterion whose threshold is
    positive: omega_i sum_j W_ij < t_sum, h |grad C_i| > t_grad, |B_i|_F > t_normb (met
    where B_i was not formed); ``limits`` = (t_det, t_sum, t_grad, t_normb). A threshold
    <= 0 leaves its criterion out (t_sum = t_grad = t_normb = 0: det A_i alone)."""
    t_det, t_sum, t_grad, t_normb = limits
    c1 = det_a <= t_det
    c2 = t_sum <= F(0.0) or wsum < t_sum
    c3 = t_grad <= F(0.0) or h * math.sqrt(cgx * cgx + cgz * cgz) > t_grad
    c4 = True
    if b_ok and t_normb > F(0.0):
        c4 = math.sqrt(b00 * b00 + b01 * b01 + b01 * b01 + b11 * b11) > t_normb
    return c1 and c2 and c3 and c4


def free_surface_held(flagged_before, det_a, t_release):
    """The hysteresis of eq. (19)'s flag: a particle flagged at the previous force
    evaluation stays flagged while det A_i <= ``t_release`` (> t_det), so that a
    particle whose det A_i hovers about t_det does not switch between the standard and
    the corrected operators from one evaluation to the next (t_release <= t_det: no
    hysteresis, the flag is eq. (19)'s alone)."""
    return flagged_before != 0 and det_a <= t_release


def correction_weight(det_a, t_det, width):
    """The weight of the corrected operators of a particle that Table 2 step 7 leaves on
    them, with the switch made continuous over a band of det A_i (scheme parameter
    ``fs_blend`` = ``width``): (det A_i - t_det) / width within the band above the
    threshold t_det of eq. (19), 0 below it (where eq. (19)'s other criteria left a
    particle with det A_i <= t_det unflagged), 1 above it or with no band."""
    if width <= F(0.0):
        return F(1.0)
    s = (det_a - t_det) / width
    if s <= F(0.0):
        return F(0.0)
    if s >= F(1.0):
        return F(1.0)
    return s


def wall_offset(dx, dz, nx, nz):
    """(dn, dt): the offset r_i - r_j = (dx, dz) of a fluid particle i from boundary
    particle j, along j's normal (nx, nz) into the fluid and along its tangent (-nz, nx)."""
    return dx * nx + dz * nz, dz * nx - dx * nz


def in_wall_cell(dn, dt, half):
    """Whether (dn, dt) (:func:`wall_offset`) lies in boundary particle j's cell, the square
    of side 2 ``half`` (one particle spacing) centred on j along its normal."""
    return abs(dt) <= half and dn >= -half and dn < half


def inside_wall(dn, dt, outer_j, half):
    """A fluid particle deep inside a wall: in the cell of a boundary particle below the
    wall's first layer, or past the centre line of a first-layer (``outer_j``) particle,
    i.e. more than half a spacing behind the wall's face."""
    if not in_wall_cell(dn, dt, half):
        return False
    return dn < F(0.0) or not outer_j


def on_wall_top(dz, top_j):
    """Whether a fluid particle in the cell of boundary particle j lies in the upper half
    of it where j is in the top row of a wall column (``top_j``: no particle of its wall
    above it), i.e. within half a spacing of the wall's upper face, not inside the wall
    (``dz`` = z_i - z_j)."""
    return top_j and dz >= F(0.0)


def wall_guard(x_i, z_i, u_i, w_i, x_j, z_j, u_j, w_j, nx, nz, half):
    """The kinematic no-penetration guard of fluid particle i against a boundary particle
    j of a wall's first layer (normal (nx, nz) into the fluid, velocity (u_j, w_j)): where
    i lies in j's cell, i.e. behind the wall's face (half a spacing in front of j), it is
    put back on the face and its velocity relative to j loses its component into the
    wall. Returns (x_i, z_i, u_i, w_i)."""
    dn, dt = wall_offset(x_i - x_j, z_i - z_j, nx, nz)
    if in_wall_cell(dn, dt, half):
        push = half - dn
        x_i = x_i + push * nx
        z_i = z_i + push * nz
        vn = (u_i - u_j) * nx + (w_i - w_j) * nz
        if vn < F(0.0):
            u_i = u_i - vn * nx
            w_i = w_i - vn * nz
    return x_i, z_i, u_i, w_i


def top_guard(x_i, z_i, w_i, x_j, z_j, w_j, half):
    """The kinematic guard of a wall column's upper face (the top of the piston): a fluid
    particle in the cell of a top-row boundary particle j, strictly within its width
    (|x_i - x_j| < half, so that a particle already put on the column's side face by
    :func:`wall_guard` is left there), goes up onto the face, half a spacing above j,
    and loses its downward velocity relative to j. Returns (z_i, w_i)."""
    dz = z_i - z_j
    if abs(x_i - x_j) < half and dz >= -half and dz < half:
        z_i = z_j + half
        if w_i < w_j:
            w_i = w_j
    return z_i, w_i


def density_floor(kind_i, rho_i, rho0):
    """Dynamic boundary particles keep rho >= rho0 (DualSPHysics)."""
    if kind_i != FLUID and rho_i < rho0:
        return rho0
    return rho_i


def damping_factor(dt, x_i, x0, span, lam):
    """Eqs. (20)-(21), DualSPHysics's form: max(0, 1 - dt lam s^2),
    s = min((x - x0) / span, 1); 1 where s <= 0."""
    s = (x_i - x0) / span
    if s <= F(0.0):
        return F(1.0)
    if s > F(1.0):
        s = F(1.0)
    f = F(1.0) - dt * lam * s * s
    if f < F(0.0):
        f = F(0.0)
    return f


def period_mean_update(mean, v, dt, period):
    """The running mean of a particle's velocity over about one wave period, an
    exponential average: mean + (dt / period) (v - mean) (dt <= period)."""
    return mean + (dt / period) * (v - mean)


def damping_wave_part(v, mean, f):
    """``damping_form = wave``: the damping factor f of eq. (21) applied to the part of the
    velocity that oscillates about its period mean only, mean + f (v - mean), so that the
    zone damps the waves but not a slow flow through it (a long wave, the return
    current): docs/wavemaker-window.md."""
    return mean + f * (v - mean)


# -- shifting and time integration ------------------------------------------------------

def tangential_part(gx, gz, nx, nz):
    """(gx, gz) less its component along (nx, nz) (unchanged where that is 0)."""
    nn = math.sqrt(nx * nx + nz * nz)
    if nn > F(0.0):
        nx = nx / nn
        nz = nz / nn
        dot = gx * nx + gz * nz
        return gx - dot * nx, gz - dot * nz
    return gx, gz


def shift_displacement(coef, h, u, w, dt, gx, gz):
    """Fickian shifting dr_i = A h |v_i| dt grad C_i, A = ``coef``."""
    speed = math.sqrt(u * u + w * w)
    s = coef * h * speed * dt
    return s * gx, s * gz


def half_step(q, rate, half):
    """The predictor: q^{n+1/2} = q^n + (dt/2) rate^n, ``half`` = dt/2."""
    return q + half * rate


def corrector_density(rho_n, drho, rho_half, dt):
    """rho^{n+1} = rho^n (2 - eps) / (2 + eps), eps = -(D^{n+1/2} / rho^{n+1/2}) dt."""
    eps = -drho / rho_half * dt
    return rho_n * (F(2.0) - eps) / (F(2.0) + eps)


def corrector_position(x0, u0, u1, dt):
    """r^{n+1} = r^n + dt (v^n + v^{n+1}) / 2."""
    return x0 + dt * F(0.5) * (u0 + u1)


def time_step(cfl, h, c0, a_max, mu_max, nu, laminar):
    """CFL min(sqrt(h / max|a|), h / (c0 + max mu_ij)), at most 0.125 h^2 / nu with
    laminar viscosity (host code: called with Python floats)."""
    dt_force = math.sqrt(h / a_max) if a_max > F(0.0) else math.inf
    dt_cv = h / (c0 + mu_max)
    dt = cfl * min(dt_force, dt_cv)
    if laminar and nu > F(0.0):
        dt = min(dt, F(0.125) * h * h / nu)
    return dt
