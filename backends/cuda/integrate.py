"""Device kernels of the symplectic step and the reductions the host needs.

* :func:`predictor` -- half step rho, v, r (``integrator.predictor``; positions and
  velocities of the particles that move), then the prescribed boundary state at
  t + dt/2 (:func:`.walls.prescribe`: piston, density floor), then the periodic wrap;
* :func:`corrector` -- v^{n+1}, r^{n+1}, rho^{n+1} = rho^n (2 - eps)/(2 + eps)
  (``integrator.corrector``), then Fickian shifting dr = A h |v| dt grad C with the
  optional velocity carry v += (dr . grad) v (``integrator.apply_shift``), then the
  boundary state at t + dt, the damping zone (fluid only) and the wrap: the
  reference's order and equations (:mod:`backends.sph`), a pointwise update of
  particle i;
* :func:`reduce_step` -- max_i |a_i|^2 and max_i mu_i for the variable time step;
* :func:`reduce_check` -- max_i |rho_i / rho0 - 1|, flags[0] = 1 for any non-finite
  position, velocity or density and flags[2] = the lowest index of a particle outside
  the domain box on a non-periodic axis (the reference's divergence checks).

Reductions: a grid-stride loop per thread, a tree in shared memory per block, one
atomic maximum per block into a small result array (values are >= 0, so
the result array starts at 0).
"""

from __future__ import annotations

import math

import numba
from numba import cuda

from backends.sph.ids import FLUID
from backends.sph.targets import device_functions


def build(F, threads: int, prescribe):
    """Compile (lazily) the integration and reduction kernels for float type ``F``;
    ``prescribe`` is the device function of :mod:`.walls`."""
    eq = device_functions(F)
    ZERO, HALF, ONE = F(0.0), F(0.5), F(1.0)
    NBF = numba.float32 if F(0).itemsize == 4 else numba.float64

    @cuda.jit(device=True, inline=True)
    def wrap(v, lo, length):
        return lo + (v - lo) % length

    @cuda.jit
    def predictor(dt, x0, z0, u0, w0, rho0_, ax, az, drho, moves, kind, px0, xp, up,
                  piston, floor, rho_ref, xlo, zlo, lx, lz, px, pz, x, z, u, w, rho):
        i = cuda.grid(1)
        if i >= x0.size:
            return
        half = HALF * dt
        rn = eq.half_step(rho0_[i], drho[i], half)
        if moves[i] != 0:
            un = eq.half_step(u0[i], ax[i], half)
            wn = eq.half_step(w0[i], az[i], half)
            xn = eq.half_step(x0[i], u0[i], half)
            zn = eq.half_step(z0[i], w0[i], half)
        else:
            un = u0[i]
            wn = w0[i]
            xn = x0[i]
            zn = z0[i]
        xn, un, rn = prescribe(kind[i], xn, un, rn, px0[i], xp, up, piston, floor, rho_ref)
        x[i] = wrap(xn, xlo, lx) if px else xn
        z[i] = wrap(zn, zlo, lz) if pz else zn
        u[i] = un
        w[i] = wn
        rho[i] = rn

    @cuda.jit
    def corrector(dt, x0, z0, u0, w0, rho_n, rho_half, ax, az, drho, moves, kind, h, coef,
                  carry, sg, grad, px0, xp, up, piston, floor, rho_ref, damp, dx0, dspan,
                  lam, xlo, zlo, lx, lz, px, pz, x, z, u, w, rho):
        """``sg``: the shifting gradient (grad C, or :func:`.walls.shifting_gradient`);
        ``damp``: the damping zone [dx0, dx0 + dspan] with coefficient lam."""
        i = cuda.grid(1)
        if i >= x0.size:
            return
        rn = eq.corrector_density(rho_n[i], drho[i], rho_half[i], dt)
        un = u0[i]
        wn = w0[i]
        xn = x0[i]
        zn = z0[i]
        if moves[i] != 0:
            un = u0[i] + dt * ax[i]
            wn = w0[i] + dt * az[i]
            xn = eq.corrector_position(x0[i], u0[i], un, dt)
            zn = eq.corrector_position(z0[i], w0[i], wn, dt)
            if coef != ZERO:
                ddx, ddz = eq.shift_displacement(coef, h, un, wn, dt, sg[0, i], sg[1, i])
                xn += ddx
                zn += ddz
                if carry:
                    un += ddx * grad[0, i] + ddz * grad[1, i]
                    wn += ddx * grad[2, i] + ddz * grad[3, i]
        k_i = kind[i]
        xn, un, rn = prescribe(k_i, xn, un, rn, px0[i], xp, up, piston, floor, rho_ref)
        if damp and k_i == FLUID:
            f = eq.damping_factor(dt, xn, dx0, dspan, lam)
            un *= f
            wn *= f
        x[i] = wrap(xn, xlo, lx) if px else xn
        z[i] = wrap(zn, zlo, lz) if pz else zn
        u[i] = un
        w[i] = wn
        rho[i] = rn

    @cuda.jit(device=True, inline=True)
    def block_max(sh, t, v):
        """Maximum of v over the block (valid in thread 0)."""
        sh[t] = v
        cuda.syncthreads()
        s = threads // 2
        while s > 0:
            if t < s and sh[t + s] > sh[t]:
                sh[t] = sh[t + s]
            cuda.syncthreads()
            s //= 2
        return sh[0]

    @cuda.jit
    def reduce_step(ax, az, mu, out):
        sh = cuda.shared.array(threads, NBF)
        t = cuda.threadIdx.x
        a2 = ZERO
        m = ZERO
        for i in range(cuda.grid(1), ax.size, cuda.gridsize(1)):
            a = ax[i] * ax[i] + az[i] * az[i]
            if a > a2:
                a2 = a
            if mu[i] > m:
                m = mu[i]
        a2 = block_max(sh, t, a2)
        cuda.syncthreads()
        m = block_max(sh, t, m)
        if t == 0:
            cuda.atomic.max(out, 0, a2)
            cuda.atomic.max(out, 1, m)

    @cuda.jit
    def reduce_check(x, z, u, w, rho, rho0, box, bx, bz, out, flags):
        """``bx``, ``bz``: check the box [box[0], box[1]] x [box[2], box[3]] on x, z."""
        sh = cuda.shared.array(threads, NBF)
        t = cuda.threadIdx.x
        dev = ZERO
        for i in range(cuda.grid(1), rho.size, cuda.gridsize(1)):
            xi = x[i]
            zi = z[i]
            if not (math.isfinite(xi) and math.isfinite(zi) and math.isfinite(u[i])
                    and math.isfinite(w[i]) and math.isfinite(rho[i])):
                flags[0] = 1
            if ((bx and (xi < box[0] or xi > box[1]))
                    or (bz and (zi < box[2] or zi > box[3]))):
                cuda.atomic.min(flags, 2, i)
            d = abs(rho[i] / rho0 - ONE)
            if d > dev:
                dev = d
        dev = block_max(sh, t, dev)
        if t == 0:
            cuda.atomic.max(out, 2, dev)

    @cuda.jit
    def reset(out, flags, none):
        """out = 0, flags = (0, 0, none): ``none`` (the particle count) = no particle
        outside the box."""
        i = cuda.grid(1)
        if i < out.size:
            out[i] = ZERO
        if i < flags.size:
            flags[i] = none if i == 2 else 0

    return dict(predictor=predictor, corrector=corrector, reduce_step=reduce_step,
                reduce_check=reduce_check, reset=reset)
