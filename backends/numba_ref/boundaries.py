"""Walls, piston, free surface and damping zone (the wavemaker's physics).

Compiled gather loops over one particle at a time (or pointwise updates), none
scattering into a neighbour (but the serial :func:`bin_boundary` and the serial first
loop of :func:`shifting_gradient`): Table 2 steps 5-6
(:func:`include_mask`), the sums and the criteria of eq. (19) (:func:`surface_sums`,
:func:`free_surface_flags`), eq. (18) (:func:`wall_pressure`), the dynamic boundary's
density floor, the damping zone of eqs. (20)-(21), shifting along the free surface, and
the no-penetration guard and the check that no fluid got into a wall
(:func:`first_layer`, :func:`bin_boundary`, :func:`wall_guard`, :func:`inside_walls`).
The equations are :mod:`backends.sph.equations`; their reading is in
``docs/equations.md`` and ``docs/free-surface.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from backends.sph import cpu as eq
from backends.sph.ids import FLUID, WP_EQ18, WP_EXTRAPOLATED, WP_NONE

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
                       t_normb, t_release, fs):
    """fs[i] = 1 for the fluid particles that meet eq. (19): det A_i <= t_det and each
    further criterion whose threshold is > 0 (:func:`backends.sph.equations.free_surface_eq19`),
    or that were flagged (``fs`` on entry: the previous evaluation's flags) and have
    det A_i <= t_release (:func:`backends.sph.equations.free_surface_held`)."""
    for i in prange(kind.size):
        if kind[i] != FLUID:
            fs[i] = 0
            continue
        at_surface = eq.free_surface_eq19(det_a[i], wsum[i], cgx[i], cgz[i], b_ok[i],
                                          bmat[i, 0, 0], bmat[i, 0, 1], bmat[i, 1, 1], h,
                                          (t_det, t_sum, t_grad, t_normb))
        held = eq.free_surface_held(fs[i], det_a[i], t_release)
        fs[i] = 1 if (at_surface or held) else 0


@hot(streaming=True)
def surface_operators(b_ok, fs, corr):
    """Table 2, step 7: corr[i] = 1 where particle i takes the corrected operators, its B
    of eq. (4) usable (``b_ok``) and i not at the free surface (fs[i] = 1: the standard
    operators there). Returns how many particles are flagged at the surface."""
    flagged = 0
    for i in prange(fs.size):
        at = fs[i] == 1
        corr[i] = 0 if at else b_ok[i]
        flagged += int(at)
    return flagged


@hot
def correction_weights(kind, corr, det_a, t_det, width, weight):
    """weight[i]: the corrected operators' share of fluid particle i's forces with the
    continuous switch (``fs_blend``; :func:`backends.sph.equations.correction_weight`)
    where i takes them (corr[i] = 1, after step 7's flags), 0 where it does not; a
    boundary particle keeps its operators (1), as eq. (19) flags fluid only."""
    for i in prange(kind.size):
        if corr[i] != 1:
            weight[i] = 0.0
        elif kind[i] != FLUID:
            weight[i] = 1.0
        else:
            weight[i] = eq.correction_weight(det_a[i], t_det, width)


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
def wall_mode_counts(mode, at):
    """(how many of the boundary particles ``at`` took eq. (18), how many the
    extrapolation): the run's statistics of :func:`wall_pressure`'s ``mode``."""
    n_eq18 = 0
    n_extrapolated = 0
    for q in range(at.size):
        m = mode[at[q]]
        if m == WP_EQ18:
            n_eq18 += 1
        elif m == WP_EXTRAPOLATED:
            n_extrapolated += 1
    return n_eq18, n_extrapolated


@hot(streaming=True)
def clamp_density(rho, kind, rho0):
    """Dynamic boundary particles never drop below rho0 (DualSPHysics: keeps the
    boundary from sucking fluid particles in)."""
    for i in prange(rho.size):
        rho[i] = eq.density_floor(kind[i], rho[i], rho0)


@hot(streaming=True)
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


@hot(streaming=True)
def damp_wave(dt, x, u, w, kind, x0, x1, lam, period, u_mean, w_mean):
    """``damping_form = wave``: every fluid particle's period mean of u, w is updated
    (:func:`backends.sph.equations.period_mean_update`), then in the zone only the part
    about that mean is damped by eq. (21)'s factor (``damping_wave_part``)."""
    span = x1 - x0
    rate = min(dt, period)
    for i in prange(x.size):
        if kind[i] != FLUID:
            continue
        u_mean[i] = eq.period_mean_update(u_mean[i], u[i], rate, period)
        w_mean[i] = eq.period_mean_update(w_mean[i], w[i], rate, period)
        f = eq.damping_factor(dt, x[i], x0, span, lam)
        u[i] = eq.damping_wave_part(u[i], u_mean[i], f)
        w[i] = eq.damping_wave_part(w[i], w_mean[i], f)


#: bits of :func:`first_layer`'s code: the particle is in its wall's first layer along
#: its normal (the face the guard pushes onto), and in the top row of a wall column
#: whose normal is not vertical (the piston's top, the far wall's top)
FACE = 1
TOP = 2


def first_layer(x, z, kind, normal_x, normal_z, dp):
    """Per particle, which faces of its wall a boundary particle carries (bits, 0 for
    fluid): ``FACE`` where no boundary particle of its kind and normal lies one spacing
    in front of it (along its normal, within half a spacing), i.e. its wall's first layer;
    ``TOP`` where its normal is not vertical and no boundary particle of its kind lies one
    spacing above it, i.e. the upper face of a wall column such as the piston, onto which
    a particle thrown over the wall can fall. Found once, from the initial lattice (a
    piston moves rigidly, so its layers keep their order)."""
    from scipy.spatial import cKDTree

    out = np.zeros(kind.size, np.uint8)
    bound = np.flatnonzero(kind != FLUID)
    if bound.size == 0:
        return out
    pts = np.column_stack([x[bound], z[bound]])
    tree = cKDTree(pts)

    def _pairs(ahead):
        """(particle, boundary particle within half a spacing of ``ahead``) index pairs,
        as arrays from the two trees (a ball query per point returns Python lists: the
        whole function took 9.2 ms that way at dp 0.02, 3.8 ms this way)."""
        near = cKDTree(ahead).sparse_distance_matrix(tree, 0.5 * dp, output_type="ndarray")
        return bound[near["i"]], bound[near["j"]]

    i, j = _pairs(pts + dp * np.column_stack([normal_x[bound], normal_z[bound]]))
    same = ((j != i) & (kind[j] == kind[i]) & (np.abs(normal_x[j] - normal_x[i]) < 1e-9)
            & (np.abs(normal_z[j] - normal_z[i]) < 1e-9))
    face = np.zeros(kind.size, bool)
    face[bound] = True
    face[i[same]] = False
    i, j = _pairs(pts + np.array([0.0, dp]))
    top = np.zeros(kind.size, bool)
    top[bound] = np.abs(normal_z[bound]) < 0.5
    top[i[(j != i) & (kind[j] == kind[i])]] = False
    out[face] |= FACE
    out[top] |= TOP
    return out


@hot(streaming=True)
def bin_boundary(x, z, kind, x0, z0, cell, ncx, ncz, head, nxt, near, binned):
    """A linked cell list of the boundary particles, cells of side ``cell`` from (x0, z0):
    head[c] is the first boundary particle in cell c = iz ncx + ix, nxt[i] the next one
    (-1 ends a list); particles off the grid are clamped into its edge cells. near[c] = 1
    where a boundary particle is in c or one of its eight neighbours, so that the guard
    and the wall check pass over a fluid particle far from every wall after one load
    (most of them: in one process on case4 at dp 0.04 the two loops took ~25 ns per
    fluid particle going over the nine cells' lists).

    ``binned[i]`` is the cell the lists hold particle i in (-1: not in them, a fluid
    particle; -1 everywhere before the first call). The lists are a function of that
    map alone, so where no particle's cell has changed they are left as they are and the
    call returns False; else they are rebuilt and it returns True. Only the piston moves,
    by about 1/500 of a cell per step at dp 0.02, so the lists are rebuilt every few
    hundred steps (and after a renumbering of the particles, which changes the map: the
    lists and ``binned`` are in the numbering they were built in and are not permuted).
    Measured at dp 0.02 (80,093 cells, 3,552 boundary particles, ``docs/performance.md``):
    building the lists took ~90 us a call, most of it on the boundary particles' cells."""
    changed = 0  # a count, so that the parallel flavour splits this pass over the threads
    for i in prange(x.size):
        c = -1 if kind[i] == FLUID else _cell_of(x[i], z[i], x0, z0, cell, ncx, ncz)
        if c != binned[i]:
            binned[i] = c
            changed += 1
    if changed == 0:
        return False
    for c in range(head.size):
        head[c] = -1
        near[c] = 0
    for i in range(x.size):
        c = binned[i]
        if c < 0:
            continue
        nxt[i] = head[c]
        head[c] = i
        z_lo, z_hi, x_lo, x_hi = _block_of(c, ncx, ncz)
        for oz in range(z_lo, z_hi):
            for ox in range(x_lo, x_hi):
                near[oz * ncx + ox] = 1
    return True


@njit(inline="always")
def _block_of(c, ncx, ncz):
    """(first row, row past the last, first column, column past the last) of the cells
    within one cell of cell c = iz ncx + ix, clipped to the grid."""
    cx, cz = c % ncx, c // ncx
    return max(cz - 1, 0), min(cz + 2, ncz), max(cx - 1, 0), min(cx + 2, ncx)


@njit(inline="always")
def _cell_of(x, z, x0, z0, cell, ncx, ncz):
    ix = min(max(int(np.floor((x - x0) / cell)), 0), ncx - 1)
    iz = min(max(int(np.floor((z - z0) / cell)), 0), ncz - 1)
    return iz * ncx + ix


@hot
def wall_guard(x, z, u, w, kind, outer, normal_x, normal_z, half, x0, z0, cell, ncx, ncz,
               head, nxt, near, moved):
    """The kinematic no-penetration guard (``wall_guard = kinematic``): every fluid particle
    in the cell of a first-layer boundary particle (behind that wall's face) goes back onto
    the face, its velocity relative to the wall losing its part into the wall
    (:func:`backends.sph.equations.wall_guard`), and one in the cell of a wall column's
    top row goes up onto its upper face (:func:`backends.sph.equations.top_guard`;
    ``outer`` holds :func:`first_layer`'s bits); the boundary particles within one cell
    of :func:`bin_boundary` (side >= 2 ``half``) around it are tried. Reads boundary
    entries and writes fluid ones only, so it updates (x, z, u, w) in place; moved[i] = 1
    where it moved particle i."""
    for i in prange(x.size):
        moved[i] = 0
        if kind[i] != FLUID:
            continue
        xi, zi, ui, wi = x[i], z[i], u[i], w[i]
        c = _cell_of(xi, zi, x0, z0, cell, ncx, ncz)
        if near[c] == 0:  # no boundary particle in the nine cells
            continue
        z_lo, z_hi, x_lo, x_hi = _block_of(c, ncx, ncz)
        for oz in range(z_lo, z_hi):
            for ox in range(x_lo, x_hi):
                j = head[oz * ncx + ox]
                while j >= 0:
                    if outer[j] & FACE:
                        xi, zi, ui, wi = eq.wall_guard(xi, zi, ui, wi, x[j], z[j], u[j],
                                                       w[j], normal_x[j], normal_z[j], half)
                    if outer[j] & TOP:
                        zi, wi = eq.top_guard(xi, zi, wi, x[j], z[j], w[j], half)
                    j = nxt[j]
        if xi != x[i] or zi != z[i]:
            moved[i] = 1
        x[i], z[i], u[i], w[i] = xi, zi, ui, wi


@hot
def inside_walls(x, z, kind, outer, normal_x, normal_z, half, back, top, x0, z0, cell, ncx,
                 ncz, head, nxt, near, flag):
    """flag[i] = 1 for a fluid particle behind the piston (x < ``back``, its back face, and
    z < ``top``, its top; ``back`` = -inf without a piston), 1 + kind_j for one inside a
    wall (more than half a spacing behind the face of boundary particle j's wall:
    :func:`backends.sph.equations.inside_wall`, and not within half a spacing of its
    upper face where j is in a column's top row: ``on_wall_top``), else 0; the boundary
    particles within one cell of :func:`bin_boundary` around it are tried."""
    for i in prange(x.size):
        flag[i] = 0
        if kind[i] != FLUID:
            continue
        if x[i] < back and z[i] < top:
            flag[i] = 1
            continue
        c = _cell_of(x[i], z[i], x0, z0, cell, ncx, ncz)
        if near[c] == 0:
            continue
        z_lo, z_hi, x_lo, x_hi = _block_of(c, ncx, ncz)
        for oz in range(z_lo, z_hi):
            for ox in range(x_lo, x_hi):
                j = head[oz * ncx + ox]
                while j >= 0 and flag[i] == 0:
                    dn, dt = eq.wall_offset(x[i] - x[j], z[i] - z[j], normal_x[j],
                                            normal_z[j])
                    if (eq.inside_wall(dn, dt, (outer[j] & FACE) != 0, half)
                            and not eq.on_wall_top(z[i] - z[j], (outer[j] & TOP) != 0)):
                        flag[i] = 1 + kind[j]
                    j = nxt[j]


@hot(streaming=True)
def state_health(x, z, u, w, rho, rho0, one, xmin, xmax, zmin, zmax, box_x, box_z):
    """One pass over the state for the run's checks: (every x, z, u, w, rho finite,
    max_i |rho_i / rho0 - 1|, the first particle outside the box on the axes that
    ``box_x`` / ``box_z`` check or -1). ``rho0`` and ``one`` come in the density's
    float type, so the ratio is the one numpy's ``abs(rho / rho0 - 1.0).max()`` gives
    where every density is finite (where one is not, the run stops on ``finite``).

    Written as reductions (a count, a maximum, a minimum index), which the parallel
    flavour's ``prange`` splits over the threads: the same three results in any order."""
    bad = 0
    ratio = 0.0
    first = x.size
    for i in prange(x.size):
        if not (np.isfinite(x[i]) and np.isfinite(z[i]) and np.isfinite(u[i])
                and np.isfinite(w[i]) and np.isfinite(rho[i])):
            bad += 1
        ratio = max(ratio, abs(rho[i] / rho0 - one))
        if ((box_x and (x[i] < xmin or x[i] > xmax))
                or (box_z and (z[i] < zmin or z[i] > zmax))):
            first = min(first, i)
    return bad == 0, ratio, (first if first < x.size else -1)


@hot
def shifting_gradient(nbr, count, kind, fs, cgx, cgz, gx_out, gz_out):
    """The concentration gradient that drives shifting near a free surface: 0 at it;
    next to it only its part along the surface, whose normal is the direction of the
    summed grad C of the free-surface neighbours (Lind et al. 2012); else grad C_i.

    The normal's sums are made from the free-surface particles' own rows, each of their
    neighbours i taking their grad C: the table is symmetric (j is in i's row exactly
    when i is in j's: r_ij^2 is the same number from either side) and its rows list
    neighbours in ascending index, so a loop over the surface particles in ascending j
    adds to each i's sum in the order a loop over i's own row would (the same bits as
    such a loop in the exact flavour; the fast-math flags let the compiler reorder a
    row loop's sums, not this one's), while reading only the few surface rows instead
    of every row. That loop scatters into the neighbours and stays serial in every
    flavour (a few hundred rows); the projection after it is per particle."""
    n = count.size
    sum_x = np.zeros(n)
    sum_z = np.zeros(n)
    for j in range(n):
        if fs[j]:
            for k in range(count[j]):
                i = nbr[j, k]
                sum_x[i] += cgx[j]
                sum_z[i] += cgz[j]
    for i in prange(n):
        if kind[i] != FLUID or fs[i]:
            gx_out[i] = 0.0
            gz_out[i] = 0.0
            continue
        gx_out[i], gz_out[i] = eq.tangential_part(cgx[i], cgz[i], sum_x[i], sum_z[i])
