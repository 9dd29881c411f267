"""Device kernels of the walls, the piston, the free surface and the damping zone.

The reference's ``backends/numba_ref/boundaries.py`` on the device, one thread per
particle, gather loops only, with the same shared equations (:mod:`backends.sph`,
``docs/equations.md``):

* :func:`include_mask` -- Table 2, steps 5 and 6 (corrected scheme);
* :func:`free_surface` -- eq. (19) from the sums of :func:`.physics.moments`; a
  free-surface particle falls back to the standard operators (Table 2, step 7);
* :func:`wall_pressure` -- eq. (18) for the included wall and piston particles, or its
  fallbacks (``ids.WP_*``);
* :func:`shifting_gradient` -- grad C for shifting near a free surface;
* :func:`wall_guard` -- the kinematic no-penetration guard (``wall_guard = kinematic``),
  after the corrector; :func:`inside_walls` -- the first fluid particle behind the piston
  or inside a wall (the divergence check);
* :func:`prescribe` (device function, called by :mod:`.integrate`) -- the piston's
  particles at x0 + X(t) with velocity X'(t), and the dynamic boundary's density floor;
* :func:`count_modes` -- per evaluation, how many boundary particles took eq. (18), how
  many the extrapolation, and how many fluid particles are at the free surface (block
  sums, one atomic addition per block into flags[3:6]).
"""

from __future__ import annotations

import math

import numba
from numba import cuda

from backends.sph.ids import FLUID, PISTON, WP_EQ18, WP_EXTRAPOLATED, WP_NONE
from backends.sph.targets import device_functions


def build(F, threads: int, separation):
    """Compile (lazily) the boundary kernels for float type ``F``; ``separation`` is the
    minimum-image device function of :mod:`.cells`."""
    eq = device_functions(F)
    ZERO = F(0.0)
    ONE = F(1.0)
    i32 = numba.int32

    @cuda.jit
    def include_mask(x, z, kind, nbr, count, back, has_piston, tol, include):
        """``back``: the piston's back face (its last layer less half a spacing);
        ``tol`` = dp / 2."""
        i = cuda.grid(1)
        if i < x.size:
            include[i] = eq.included_table2(kind[i], x[i], z[i], back, has_piston, tol,
                                            nbr[:, i], count[i], kind, z)

    @cuda.jit
    def free_surface(kind, det_a, ok, bmat, wsum, cg, h, t_det, t_sum, t_grad, t_normb,
                     t_release, width, fs, corr, weight):
        """fs_i = 1 for the fluid particles that meet eq. (19) or were flagged before and
        are held (its hysteresis); then corr_i = 0; weight_i the corrected operators'
        share with the continuous switch over ``width`` (``boundaries.correction_weights``)."""
        i = cuda.grid(1)
        if i >= kind.size:
            return
        if kind[i] != FLUID:
            fs[i] = 0
            weight[i] = ONE if corr[i] == 1 else ZERO
            return
        if (eq.free_surface_eq19(det_a[i], wsum[i], cg[0, i], cg[1, i], ok[i] == 1,
                                 bmat[0, i], bmat[1, i], bmat[2, i], h,
                                 (t_det, t_sum, t_grad, t_normb))
                or eq.free_surface_held(fs[i], det_a[i], t_release)):
            fs[i] = 1
            corr[i] = 0
        else:
            fs[i] = 0
        if corr[i] == 1:
            weight[i] = eq.correction_weight(det_a[i], t_det, width)
        else:
            weight[i] = ZERO

    @cuda.jit
    def wall_pressure(x, z, kind, include, mass, rho, nbr, count, lx, lz, px, pz, nrm,
                      gx, gz, a_piston, kernel, h, rho0, min_det, den_min, p, mode):
        """Reads only fluid entries of ``p``, writes only boundary entries, so it updates
        ``p`` in place; ``nrm`` the walls' normals into the fluid."""
        i = cuda.grid(1)
        if i >= x.size or kind[i] == FLUID:
            return
        if include[i] == 0:
            p[i] = ZERO
            mode[i] = WP_NONE
            return
        ex, ez = eq.wall_acceleration(kind[i], gx, gz, a_piston)
        xi = x[i]
        zi = z[i]
        a = (ZERO, ZERO, ZERO)
        s = (ZERO, ZERO, ZERO, ZERO, ZERO, ZERO)
        for k in range(count[i]):
            j = nbr[k, i]
            if kind[j] != FLUID or include[j] == 0:
                continue
            dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
            r = math.sqrt(dx * dx + dz * dz)
            f = eq.kernel_f(kernel, r, h)
            vol = mass[j] / rho[j]
            a = eq.moment_add(a, vol * f, dx, dz)
            s = eq.wall_sums_add(s, vol, rho[j], p[j], f, eq.kernel_w(kernel, r, h), dx, dz,
                                 ex, ez)
        p[i], mode[i] = eq.wall_pressure_eq18(a, s, nrm[0, i], nrm[1, i], ex, ez, rho0, h,
                                              min_det, den_min)

    @cuda.jit
    def shifting_gradient(kind, fs, cg, nbr, count, sg):
        """``boundaries.shifting_gradient``: 0 at the free surface, its tangential part
        next to it, the surface normal being the summed grad C of the free-surface
        neighbours."""
        i = cuda.grid(1)
        if i >= kind.size:
            return
        if kind[i] != FLUID or fs[i] != 0:
            sg[0, i] = ZERO
            sg[1, i] = ZERO
            return
        nx = ZERO
        nz = ZERO
        for k in range(count[i]):
            j = nbr[k, i]
            if fs[j] != 0:
                nx += cg[0, j]
                nz += cg[1, j]
        sg[0, i], sg[1, i] = eq.tangential_part(cg[0, i], cg[1, i], nx, nz)

    @cuda.jit
    def wall_guard(x, z, u, w, kind, outer, nrm, nbr, count, half):
        """``boundaries.wall_guard`` (``wall_guard = kinematic``): a fluid particle in the
        cell of a first-layer boundary neighbour goes back onto the wall's face without
        its velocity into the wall, one in the cell of a column's top row onto its upper
        face (``outer``: ``boundaries.first_layer``'s bits, FACE = 1, TOP = 2); reads
        boundary entries, writes fluid ones, in place."""
        i = cuda.grid(1)
        if i >= x.size or kind[i] != FLUID:
            return
        xi = x[i]
        zi = z[i]
        ui = u[i]
        wi = w[i]
        for k in range(count[i]):
            j = nbr[k, i]
            if kind[j] == FLUID or outer[j] == 0:
                continue
            if outer[j] & 1:
                xi, zi, ui, wi = eq.wall_guard(xi, zi, ui, wi, x[j], z[j], u[j], w[j],
                                               nrm[0, j], nrm[1, j], half)
            if outer[j] & 2:
                zi, wi = eq.top_guard(xi, zi, wi, x[j], z[j], w[j], half)
        x[i] = xi
        z[i] = zi
        u[i] = ui
        w[i] = wi

    @cuda.jit
    def inside_walls(x, z, kind, outer, nrm, nbr, count, half, back, top, first):
        """``boundaries.inside_walls``: first[0] = min over the fluid particles behind the
        piston (x < ``back``, z < ``top``) or inside a wall of 4 i + reason (1 behind the
        piston, 1 + kind_j inside boundary particle j's wall); ``first[0]`` starts at
        4 n (none)."""
        i = cuda.grid(1)
        if i >= x.size or kind[i] != FLUID:
            return
        reason = 0
        if x[i] < back and z[i] < top:
            reason = 1
        else:
            for k in range(count[i]):
                j = nbr[k, i]
                if kind[j] == FLUID:
                    continue
                dn, dt = eq.wall_offset(x[i] - x[j], z[i] - z[j], nrm[0, j], nrm[1, j])
                if (eq.inside_wall(dn, dt, (outer[j] & 1) != 0, half)
                        and not eq.on_wall_top(z[i] - z[j], (outer[j] & 2) != 0)):
                    reason = 1 + kind[j]
                    break
        if reason != 0:
            cuda.atomic.min(first, 0, 4 * i + reason)

    @cuda.jit(device=True, inline=True)
    def prescribe(kind_i, x_i, u_i, rho_i, px0_i, xp, up, piston, floor, rho0):
        """(x, u, rho) of particle i after ``Simulation.boundary_state``: a piston
        particle at x0 + X(t) with u = X'(t); with ``floor``, boundary density >= rho0."""
        if piston and kind_i == PISTON:
            x_i = px0_i + xp
            u_i = up
        if floor:
            rho_i = eq.density_floor(kind_i, rho_i, rho0)
        return x_i, u_i, rho_i

    @cuda.jit
    def count_modes(mode, fs, flags):
        """flags[3:6] += (#mode == eq. (18), #mode == extrapolated, #free surface)."""
        sh = cuda.shared.array((3, threads), i32)
        t = cuda.threadIdx.x
        c0 = 0
        c1 = 0
        c2 = 0
        for i in range(cuda.grid(1), mode.size, cuda.gridsize(1)):
            m = mode[i]
            if m == WP_EQ18:
                c0 += 1
            elif m == WP_EXTRAPOLATED:
                c1 += 1
            if fs[i] != 0:
                c2 += 1
        sh[0, t] = c0
        sh[1, t] = c1
        sh[2, t] = c2
        cuda.syncthreads()
        s = threads // 2
        while s > 0:
            if t < s:
                sh[0, t] += sh[0, t + s]
                sh[1, t] += sh[1, t + s]
                sh[2, t] += sh[2, t + s]
            cuda.syncthreads()
            s //= 2
        if t == 0:
            cuda.atomic.add(flags, 3, sh[0, 0])
            cuda.atomic.add(flags, 4, sh[1, 0])
            cuda.atomic.add(flags, 5, sh[2, 0])

    return dict(include_mask=include_mask, free_surface=free_surface,
                wall_pressure=wall_pressure, shifting_gradient=shifting_gradient,
                wall_guard=wall_guard, inside_walls=inside_walls, prescribe=prescribe,
                count_modes=count_modes)
