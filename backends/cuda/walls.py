"""Device kernels of the walls, the piston, the free surface and the damping zone.

The reference's ``backends/numba_ref/boundaries.py`` on the device, one thread per
particle, gather loops only (no write to another particle), every sum in the
reference's order and form:

* :func:`include_mask` -- the paper's Table 2, steps 5 and 6 (corrected scheme): bed
  particles behind the piston's back face, and piston particles above the free
  surface, leave every neighbourhood;
* :func:`free_surface` -- the four criteria of eq. (19), all at once, from the sums of
  :func:`.physics.moments` (det A_i, the Shepard sum, grad C_i, B_i); a free-surface
  particle falls back to the standard eqs. (9) and (11) (Table 2, step 7: corr = 0);
* :func:`wall_pressure` -- eq. (18) for the included wall and piston particles, with
  the one-sided B_i of their fluid neighbours, and the kernel-weighted extrapolation
  where det A_i <= min_det or the denominator times rho0 h <= ``WALL_DEN_MIN``
  (Adami, Hu and Adams 2012); p = 0 without fluid neighbours;
* :func:`shifting_gradient` -- grad C for shifting near a free surface: 0 at it, only
  its tangential part next to it (Lind et al. 2012);
* :func:`prescribe` (device function, called by :mod:`.integrate`) -- the piston's
  particles at x0 + X(t) with velocity X'(t), and DualSPHysics's dynamic boundary
  density floor rho >= rho0 (``boundaries.clamp_density``);
* :func:`damp_factor` (device function) -- the damping zone, eqs. (20)-(21) in
  DualSPHysics's form, max(0, 1 - dt lam s^2);
* :func:`count_modes` -- per evaluation, how many boundary particles took eq. (18),
  how many the extrapolation, and how many fluid particles are at the free surface
  (block sums, one atomic addition per block, into the step's flags[3:6], which the
  host reads with the step's other flags and adds up once the step stands).

Float arithmetic is in the dtype ``F`` the kernels are built for.
"""

from __future__ import annotations

import math

import numba
from numba import cuda

from backends.numba_ref.boundaries import WP_EQ18, WP_EXTRAPOLATED, WP_NO_FLUID, WP_NONE

FLUID_KIND, WALL_KIND, PISTON_KIND = 0, 1, 2


def build(F, threads: int, separation, kernel_w, kernel_f):
    """Compile (lazily) the boundary kernels for float type ``F``; ``separation``,
    ``kernel_w`` and ``kernel_f`` are the device functions of :mod:`.cells` and
    :mod:`.physics`."""
    ZERO, ONE = F(0.0), F(1.0)
    i32 = numba.int32

    @cuda.jit
    def include_mask(x, z, kind, nbr, count, back, has_piston, tol, include):
        """Step 5: a WALL particle with x < ``back`` (the piston's back face, its last
        layer less half a spacing) is excluded. Step 6: a PISTON particle without a fluid
        neighbour j with z_j + ``tol`` >= z_i (tol = dp / 2) is excluded."""
        i = cuda.grid(1)
        if i >= x.size:
            return
        k_i = kind[i]
        if k_i == FLUID_KIND:
            include[i] = 1
        elif k_i == WALL_KIND:
            include[i] = 0 if (has_piston and x[i] < back) else 1
        else:
            zi = z[i]
            wet = 0
            for k in range(count[i]):
                j = nbr[k, i]
                if kind[j] == FLUID_KIND and z[j] + tol >= zi:
                    wet = 1
                    break
            include[i] = wet

    @cuda.jit
    def free_surface(kind, det_a, ok, bmat, wsum, cg, h, t_det, t_sum, t_grad, t_normb,
                     fs, corr):
        """Eq. (19) for fluid particles (the reference's reading, ``boundaries.
        free_surface_flags``): det A_i <= t_det, omega_i sum_j W_ij < t_sum,
        h |grad C_i| > t_grad and |B_i|_F > t_normb (taken as met where B_i was not
        formed); then corr_i = 0 on the free surface."""
        i = cuda.grid(1)
        if i >= kind.size:
            return
        if kind[i] != FLUID_KIND:
            fs[i] = 0
            return
        gx = cg[0, i]
        gz = cg[1, i]
        c1 = det_a[i] <= t_det
        c2 = wsum[i] < t_sum
        c3 = h * math.sqrt(gx * gx + gz * gz) > t_grad
        if ok[i] == 1:
            b00 = bmat[0, i]
            b01 = bmat[1, i]
            b11 = bmat[2, i]
            c4 = math.sqrt(b00 * b00 + b01 * b01 + b01 * b01 + b11 * b11) > t_normb
        else:
            c4 = True
        if c1 and c2 and c3 and c4:
            fs[i] = 1
            corr[i] = 0
        else:
            fs[i] = 0

    @cuda.jit
    def wall_pressure(x, z, kind, include, mass, rho, nbr, count, lx, lz, px, pz, nrm,
                      gx, gz, a_piston, kernel, h, rho0, min_det, den_min, p, mode):
        """Eq. (18) (see ``backends/numba_ref/boundaries.py``): reads only fluid entries
        of ``p``, writes only boundary entries, so it updates ``p`` in place."""
        i = cuda.grid(1)
        if i >= x.size or kind[i] == FLUID_KIND:
            return
        if include[i] == 0:
            p[i] = ZERO
            mode[i] = WP_NONE
            return
        ex = gx - (a_piston if kind[i] == PISTON_KIND else ZERO)
        ez = gz
        xi = x[i]
        zi = z[i]
        a00 = ZERO
        a01 = ZERO
        a11 = ZERO
        sx = ZERO
        sz = ZERO
        tx = ZERO
        tz = ZERO
        ws = ZERO
        wp = ZERO
        for k in range(count[i]):
            j = nbr[k, i]
            if kind[j] != FLUID_KIND or include[j] == 0:
                continue
            dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
            r = math.sqrt(dx * dx + dz * dz)
            f = kernel_f(kernel, r, h)
            rho_j = rho[j]
            vol = mass[j] / rho_j
            a00 -= vol * f * dx * dx
            a01 -= vol * f * dx * dz
            a11 -= vol * f * dz * dz
            c = vol / rho_j * f
            sx += c * p[j] * dx
            sz += c * p[j] * dz
            tx += c * dx
            tz += c * dz
            wv = vol * kernel_w(kernel, r, h)
            ws += wv
            wp += wv * (p[j] + rho_j * (ex * dx + ez * dz))
        if ws <= ZERO:
            p[i] = ZERO
            mode[i] = WP_NO_FLUID
            return
        det = a00 * a11 - a01 * a01
        if det > min_det:
            inv = ONE / det
            b00 = a11 * inv
            b01 = -a01 * inv
            b11 = a00 * inv
            nx = nrm[0, i]
            nz = nrm[1, i]
            num = (b00 * sx + b01 * sz) * nx + (b01 * sx + b11 * sz) * nz - (ex * nx + ez * nz)
            den = (b00 * tx + b01 * tz) * nx + (b01 * tx + b11 * tz) * nz
            if den * rho0 * h > den_min:
                p[i] = num / den
                mode[i] = WP_EQ18
                return
        p[i] = wp / ws
        mode[i] = WP_EXTRAPOLATED

    @cuda.jit
    def shifting_gradient(kind, fs, cg, nbr, count, sg):
        """``boundaries.shifting_gradient``: the surface normal is the direction of the
        summed grad C of the free-surface neighbours."""
        i = cuda.grid(1)
        if i >= kind.size:
            return
        if kind[i] != FLUID_KIND or fs[i] != 0:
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
        gx = cg[0, i]
        gz = cg[1, i]
        nn = math.sqrt(nx * nx + nz * nz)
        if nn > ZERO:
            nx /= nn
            nz /= nn
            dot = gx * nx + gz * nz
            sg[0, i] = gx - dot * nx
            sg[1, i] = gz - dot * nz
        else:
            sg[0, i] = gx
            sg[1, i] = gz

    @cuda.jit(device=True, inline=True)
    def prescribe(kind_i, x_i, u_i, rho_i, px0_i, xp, up, piston, floor, rho0):
        """(x, u, rho) of particle i after ``solver.boundary_state``: a piston particle at
        x0 + X(t) with u = X'(t); with ``floor``, boundary density >= rho0."""
        if piston and kind_i == PISTON_KIND:
            x_i = px0_i + xp
            u_i = up
        if floor and kind_i != FLUID_KIND and rho_i < rho0:
            rho_i = rho0
        return x_i, u_i, rho_i

    @cuda.jit(device=True, inline=True)
    def damp_factor(dt, x_i, x0, span, lam):
        """max(0, 1 - dt lam s^2), s = min((x - x0) / span, 1); 1 where s <= 0."""
        s = (x_i - x0) / span
        if s <= ZERO:
            return ONE
        if s > ONE:
            s = ONE
        f = ONE - dt * lam * s * s
        if f < ZERO:
            f = ZERO
        return f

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
                prescribe=prescribe, damp_factor=damp_factor, count_modes=count_modes)

