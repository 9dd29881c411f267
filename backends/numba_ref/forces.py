"""Particle interactions: the acceleration and density rate of every particle.

One gather loop over each particle's neighbours; what a pair adds is
:func:`backends.sph.pairs.interaction_add` (continuity eqs. (8)/(16), density
diffusion eq. (11), momentum eqs. (9)/(17), viscosity eq. (10) and the laminar
terms: ``docs/equations.md``). A boundary particle gets a density rate from its fluid
neighbours only; only particles that move get an acceleration.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, prange

from backends.sph import cpu as eq
from backends.sph import equations, ids

from .compile import hot, ranges, specialiser
from .neighbours import minimum_image

#: the scalars of the interaction pass: ``prm`` of :mod:`backends.sph.pairs`
ForceParams = namedtuple("ForceParams", "h eta2 c0 rho0 b_eos alpha nu delta gx gz "
                                        "artificial laminar diffusion a c2 c3 c4 c5 "
                                        "continuity")


def force_params(h: float, c0: float, rho0: float, gamma: float, alpha: float, nu: float,
                 delta: float, gx: float, gz: float, visc: int, ddt: int,
                 laminar_form: str, continuity_form: str = "scheme") -> ForceParams:
    """The :class:`ForceParams` of a run (host side, float64). Fourtakas's diffusion
    comes as ``ids.DDT_FOURTAKAS_SERIES`` where no pair within the support reaches the
    power arm of its hydrostatic ratio (the same numbers, a loop free of calls)."""
    b_eos = equations.tait_coefficient(c0, rho0, gamma)
    reach = equations.series_reach(rho0, b_eos, float(np.hypot(gx, gz)), ids.SUPPORT * h)
    return ForceParams(h, equations.eta_squared(h), c0, rho0, b_eos, alpha, nu, delta, gx, gz,
                       ids.has_artificial(visc), ids.laminar_form(visc, laminar_form),
                       ids.diffusion_form(ddt, gx, gz, reach),
                       *equations.hydrostatic_coefficients(gamma),
                       ids.CONTINUITY_FORMS[continuity_form])


@njit(inline="always")
def _pair(i, k, stored, pairs, table, x, z, r2max, c_f):
    """(j, dx, dz, F_ij, within the support) of i's k-th entry: read from the stored
    table, or made from the k-th Verlet candidate (the arithmetic of
    :func:`.neighbours.compact_table`, so both give the same numbers)."""
    cand, _, _, lx, lz, px, pz, kernel, h = pairs
    nbr, dxs, dzs, _, fk = table
    if stored:
        # in float64 whatever the table's type: the pair's arithmetic is double in
        # either precision (and in the specialised loop, where the other branch is gone)
        return nbr[i, k], float(dxs[i, k]), float(dzs[i, k]), float(fk[i, k]), True
    j = cand[i, k]
    dx = minimum_image(x[i] - x[j], px, lx)
    dz = minimum_image(z[i] - z[j], pz, lz)
    if dx * dx + dz * dz >= r2max:
        return j, dx, dz, 0.0, False
    return j, dx, dz, eq.kernel_f_with(kernel, np.sqrt(dx ** 2 + dz ** 2), h, c_f), True


@njit(inline="always")
def _interact_rows(pairs, table, stored, x, z, fields, kind, moves, include, corrected, corr,
                   blend, bmat, prm, lap, ax, az, drho, mu_i, lo, hi):
    """The loop of :func:`interact` over the particles lo <= i < hi (the others untouched);
    returns max mu_i over them."""
    mass, volume, rho, u, w, p = fields
    blending, weight = blend
    lap_g, dudx, dudz, dwdx, dwdz = lap
    r2max = pairs[2] * pairs[2]
    c_f = eq.kernel_factors(pairs[7], pairs[8])[1]
    entries = table[3] if stored else pairs[1]
    for i in prange(lo, hi):
        rho_i = rho[i]
        fluid_i = kind[i] == ids.FLUID
        moves_i = moves[i] != 0
        c_i = corrected and corr[i] == 1
        own = (rho_i, p[i], u[i], w[i], fluid_i, moves_i)
        b_i = (bmat[i, 0, 0], bmat[i, 0, 1], bmat[i, 1, 1])
        g_i = (lap_g[i, 0], lap_g[i, 1], lap_g[i, 2])
        grad_i = (dudx[i], dudz[i], dwdx[i], dwdz[i])
        # one pass over the pairs, or two for a particle in the band of the continuous
        # switch: the corrected operators, then the standard ones, weighted after
        both = blending and c_i and weight[i] < 1.0
        acc = (0.0, 0.0, 0.0, 0.0, 0.0)
        acc_s = (0.0, 0.0, 0.0, 0.0, 0.0)
        for second in range(2 if both else 1):
            c = c_i and second == 0
            sums = (0.0, 0.0, 0.0, 0.0, 0.0)
            for k in range(entries[i]):
                j, dx, dz, f, near = _pair(i, k, stored, pairs, table, x, z, r2max, c_f)
                if not near:
                    continue
                fluid_j = kind[j] == ids.FLUID
                if not eq.interacts(fluid_i, fluid_j, include[j] != 0):
                    continue
                other = (mass[j], volume[j], rho[j], p[j], u[j], w[j], fluid_j)
                sums = eq.interaction_add(sums, c, own, b_i, other, dx, dz, f, prm, g_i,
                                          grad_i)
            if second == 0:
                acc = sums
            else:
                acc_s = sums
        if both:
            acc = eq.blend_sums(acc, acc_s, weight[i])
        ax[i], az[i], drho[i], mu_i[i] = eq.interaction_result(acc, rho_i, moves_i, prm)
    return np.max(mu_i[lo:hi]) if hi > lo else 0.0


@hot
def interact(pairs, table, stored, x, z, fields, kind, moves, include, corrected, corr,
             blend, bmat, prm, lap, ax, az, drho, mu_i):
    """Fill ax, az, drho and mu_i = max_j |mu_ij|; return max_i mu_i (for the time step).

    With ``stored`` the pairs come from ``table`` = (nbr, dx, dz, count, F_ij), the
    neighbour table of this evaluation; without it (the standard scheme, whose only
    pass over the pairs this is, so no table is made) each pair's r_ij and F_ij are
    computed here from ``pairs`` = (candidates, their counts, radius, lx, lz, periodic
    x, periodic z, kernel, h) of the Verlet list (:meth:`.neighbours.VerletList.pairs`).
    Computing a pair costs less than storing it and streaming it back once; where a
    table is made anyway (the corrected scheme) reading it is cheaper than computing
    again (``docs/neighbours.md``). Both give the same numbers. ``fields`` = (mass,
    volume = mass / rho, rho, u, w, p), ``prm`` a :class:`ForceParams`, ``lap`` = (g,
    du/dx, du/dz, dw/dx, dw/dz) for the consistent Laplacian. With ``corrected``,
    particle i takes the corrected operators where corr[i] = 1 (B_i formed, not at the
    free surface). ``blend`` = (on, weight): with ``on`` (``fs_blend``), a particle on
    the corrected operators with weight[i] < 1 goes over its pairs a second time with
    the standard operators and takes weight[i] of the corrected sums and the rest of the
    standard ones (:func:`backends.sph.pairs.blend_sums`); every other particle makes
    the one pass it makes without the blend (accumulating both operators in that one
    pass made the loop ~14 % slower for every particle, in an in-process comparison at
    dp 0.04).
    """
    return _interact_rows(pairs, table, stored, x, z, fields, kind, moves, include,
                          corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i, 0, x.size)


@hot
def interact_range(pairs, table, stored, x, z, fields, kind, moves, include, corrected,
                   corr, blend, bmat, prm, lap, ax, az, drho, mu_i, lo, hi):
    """:func:`interact` for the particles lo <= i < hi only (the others untouched); returns
    max mu_i over them. The parallel flavour's specialised interaction runs it serially
    over one range per share of the threads (:func:`_ranges_of`)."""
    return _interact_rows(pairs, table, stored, x, z, fields, kind, moves, include,
                          corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i, lo, hi)


def interact_flags(stored: bool, corrected: bool, kernel: int, prm: ForceParams,
                   blending: bool = False) -> tuple:
    """The switches of :func:`interact` that :meth:`.compile.Kernels.specialised` compiles
    in: (stored, corrected, kernel, artificial, laminar, diffusion, continuity,
    blending)."""
    return (bool(stored), bool(corrected), int(kernel), bool(prm.artificial),
            int(prm.laminar), int(prm.diffusion), int(prm.continuity), bool(blending))


@njit(inline="always")
def _switched(pairs, blend, prm, k_c, art_c, lam_c, dif_c, con_c, bl_c):
    """``pairs``, ``blend`` and ``prm`` with the switches of :func:`interact_flags` put in
    (the kernel in ``pairs``, the switch of ``blend``, four fields of ``prm``)."""
    cand, ccount, radius, lx, lz, px, pz, _, h = pairs
    fixed = (prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8],
             prm[9], art_c, lam_c, dif_c, prm[13], prm[14], prm[15], prm[16], prm[17],
             con_c)
    return (cand, ccount, radius, lx, lz, px, pz, k_c, h), (bl_c, blend[1]), fixed


@specialiser("interact")
def _interact_fixed(body, flags):
    """:func:`interact` with :func:`interact_flags` fixed (the arguments they replace are
    ignored: ``stored``, ``corrected``, the kernel in ``pairs``, four fields of ``prm``,
    the switch of ``blend``)."""
    s_c, c_c, k_c, art_c, lam_c, dif_c, con_c, bl_c = flags

    def interact_fixed(pairs, table, stored, x, z, fields, kind, moves, include, corrected,
                       corr, blend, bmat, prm, lap, ax, az, drho, mu_i):
        pf, bf, prmf = _switched(pairs, blend, prm, k_c, art_c, lam_c, dif_c, con_c, bl_c)
        return body(pf, table, s_c, x, z, fields, kind, moves, include, c_c, corr, bf, bmat,
                    prmf, lap, ax, az, drho, mu_i)
    return interact_fixed


@specialiser("interact_range")
def _interact_range_fixed(body, flags):
    """:func:`interact_range` with :func:`interact_flags` fixed (as :func:`_interact_fixed`)."""
    s_c, c_c, k_c, art_c, lam_c, dif_c, con_c, bl_c = flags

    def interact_range_fixed(pairs, table, stored, x, z, fields, kind, moves, include,
                             corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i, lo,
                             hi):
        pf, bf, prmf = _switched(pairs, blend, prm, k_c, art_c, lam_c, dif_c, con_c, bl_c)
        return body(pf, table, s_c, x, z, fields, kind, moves, include, c_c, corr, bf, bmat,
                    prmf, lap, ax, az, drho, mu_i, lo, hi)
    return interact_range_fixed


def _ranges_of(unit: int):
    """The factory (:func:`.compile.ranges`) of a parallel specialised interaction over
    ranges of ``unit`` particles each (1: :func:`interact_range`; LANE_BLOCK: the blocks of
    :func:`interact_lanes_range`): ``m`` ranges shared out over the threads by ``prange``
    (each thread a contiguous share, as ``prange``'s own split), each run by ``serial``,
    the specialised range loop compiled without ``parallel`` (:func:`.compile.ranges`
    says why). The same numbers as one loop over every particle: each particle's sums
    are its own."""
    def factory(serial, m):
        def interact_ranges(pairs, table, stored, x, z, fields, kind, moves, include,
                            corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i):
            units = (x.size + unit - 1) // unit
            best = np.empty(m)  # each range's max mu_i (0 for an empty one)
            for c in prange(m):
                best[c] = serial(pairs, table, stored, x, z, fields, kind, moves, include,
                                 corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i,
                                 c * units // m, (c + 1) * units // m)
            return np.max(best)
        return interact_ranges
    return factory


ranges("interact", "interact_range")(_ranges_of(1))


#: particles per block of :func:`interact_lanes` (one scratch per block)
LANE_BLOCK = 64
#: the rows of the scratch of :func:`interact_lanes`: j's fields, then the pair's
_M, _V, _RHO, _P, _U, _W, _FLUID, _DX, _DZ, _F, _MU = range(11)


@njit(inline="always")
def _lanes_sum(buf, m, c, own, b_i, kernel, h, c_f, stored, prm, g_i, grad_i):
    """The sums of one row staged in ``buf``: each pair's terms from
    :func:`backends.sph.pairs.interaction_add` started from zero, added up; |mu_ij|
    kept per pair in ``buf[_MU]`` and its maximum taken after (a running maximum would
    keep the loop scalar). No branch depends on the pair but through selects, so the
    compiler may run the pairs in vector lanes (with the fast-math flags, which let it
    reorder the sums)."""
    zero = (0.0, 0.0, 0.0, 0.0, 0.0)
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for k in range(m):
        dx = buf[_DX, k]
        dz = buf[_DZ, k]
        if stored:
            f = buf[_F, k]
        else:
            f = eq.kernel_f_with(kernel, np.sqrt(dx * dx + dz * dz), h, c_f)
        other = (buf[_M, k], buf[_V, k], buf[_RHO, k], buf[_P, k], buf[_U, k], buf[_W, k],
                 buf[_FLUID, k] != 0.0)
        t = eq.interaction_add(zero, c, own, b_i, other, dx, dz, f, prm, g_i, grad_i)
        s0 += t[0]
        s1 += t[1]
        s2 += t[2]
        s3 += t[3]
        buf[_MU, k] = t[4]
    mu = 0.0
    for k in range(m):
        if buf[_MU, k] > mu:
            mu = buf[_MU, k]
    return (s0, s1, s2, s3, mu)


@njit(inline="always")
def _lanes_rows(pairs, table, stored, x, z, fields, kind, moves, include, corrected, corr,
                blend, bmat, prm, lap, ax, az, drho, mu_i, blo, bhi):
    """The loop of :func:`interact_lanes` over its blocks blo <= b < bhi (particles
    blo x LANE_BLOCK up to bhi x LANE_BLOCK, the others untouched); returns max mu_i over
    them."""
    mass, volume, rho, u, w, p = fields
    blending, weight = blend
    lap_g, dudx, dudz, dwdx, dwdz = lap
    cand, ccount, radius, lx, lz, px, pz, kernel, h = pairs
    nbr, dxs, dzs, count, fk = table
    r2max = radius * radius
    c_f = eq.kernel_factors(kernel, h)[1]
    width = nbr.shape[1] if stored else cand.shape[1]
    n = x.size
    for b in prange(blo, bhi):
        buf = np.empty((11, max(width, 1)))
        for i in range(b * LANE_BLOCK, min(n, (b + 1) * LANE_BLOCK)):
            # i's own values and, below, the pair's offset as interact and _pair make them,
            # written out again: shared through numba-inlined helpers they were rejected by
            # the parallel array analysis or made the gather loop 4-5x slower (measured)
            rho_i = rho[i]
            fluid_i = kind[i] == ids.FLUID
            moves_i = moves[i] != 0
            c_i = corrected and corr[i] == 1
            own = (rho_i, p[i], u[i], w[i], fluid_i, moves_i)
            b_i = (bmat[i, 0, 0], bmat[i, 0, 1], bmat[i, 1, 1])
            g_i = (lap_g[i, 0], lap_g[i, 1], lap_g[i, 2])
            grad_i = (dudx[i], dudz[i], dwdx[i], dwdz[i])
            m = count[i] if stored else ccount[i]
            kept = 0
            for k in range(m):
                f = 0.0
                if stored:
                    j = nbr[i, k]
                    dx = float(dxs[i, k])
                    dz = float(dzs[i, k])
                    f = float(fk[i, k])
                    near = True
                else:
                    j = cand[i, k]
                    dx = minimum_image(x[i] - x[j], px, lx)
                    dz = minimum_image(z[i] - z[j], pz, lz)
                    near = dx * dx + dz * dz < r2max
                fluid_j = kind[j] == ids.FLUID
                if not (near and eq.interacts(fluid_i, fluid_j, include[j] != 0)):
                    continue
                buf[_F, kept] = f
                buf[_M, kept] = mass[j]
                buf[_V, kept] = volume[j]
                buf[_RHO, kept] = rho[j]
                buf[_P, kept] = p[j]
                buf[_U, kept] = u[j]
                buf[_W, kept] = w[j]
                buf[_FLUID, kept] = 1.0 if fluid_j else 0.0
                buf[_DX, kept] = dx
                buf[_DZ, kept] = dz
                kept += 1
            acc = _lanes_sum(buf, kept, c_i, own, b_i, kernel, h, c_f, stored, prm, g_i,
                             grad_i)
            if blending and c_i and weight[i] < 1.0:
                acc_s = _lanes_sum(buf, kept, False, own, b_i, kernel, h, c_f, stored, prm,
                                   g_i, grad_i)
                acc = eq.blend_sums(acc, acc_s, weight[i])
            ax[i], az[i], drho[i], mu_i[i] = eq.interaction_result(acc, rho_i, moves_i, prm)
    lo, hi = blo * LANE_BLOCK, min(n, bhi * LANE_BLOCK)
    return np.max(mu_i[lo:hi]) if hi > lo else 0.0


@hot
def interact_lanes(pairs, table, stored, x, z, fields, kind, moves, include, corrected,
                   corr, blend, bmat, prm, lap, ax, az, drho, mu_i):
    """:func:`interact` with each row staged first, for the fast-math loops.

    The same arguments and results. Each particle's row is done in two loops: the first
    copies the pairs that count (within the support, kept by
    :func:`backends.sph.pairs.interacts`) into a small scratch, contiguous by pair: the
    neighbour's fields and dx, dz (and F_ij from the table); the second
    (:func:`_lanes_sum`) calls the same pair function as :func:`interact` on the staged
    values. The gather loop's indirect loads and per-pair branches keep the compiler
    from using vector registers; the staged loop has neither, and with the fast-math
    flags it runs four pairs at a time (AVX2). Sums come in another order, so the
    results differ from :func:`interact`'s by round-off: the solver runs this loop with
    the fast-math flavour only, where that order is not promised anyway.
    """
    return _lanes_rows(pairs, table, stored, x, z, fields, kind, moves, include, corrected,
                       corr, blend, bmat, prm, lap, ax, az, drho, mu_i, 0,
                       (x.size + LANE_BLOCK - 1) // LANE_BLOCK)


@hot
def interact_lanes_range(pairs, table, stored, x, z, fields, kind, moves, include,
                         corrected, corr, blend, bmat, prm, lap, ax, az, drho, mu_i, blo,
                         bhi):
    """:func:`interact_lanes` for its blocks blo <= b < bhi only (of LANE_BLOCK particles
    each; the others untouched); returns max mu_i over them, for the parallel flavour's
    ranges (:func:`_ranges_of`)."""
    return _lanes_rows(pairs, table, stored, x, z, fields, kind, moves, include, corrected,
                       corr, blend, bmat, prm, lap, ax, az, drho, mu_i, blo, bhi)


specialiser("interact_lanes")(_interact_fixed)
specialiser("interact_lanes_range")(_interact_range_fixed)


ranges("interact_lanes", "interact_lanes_range")(_ranges_of(LANE_BLOCK))
