"""Device kernels of the symplectic step and the reductions the host needs.

* :func:`predictor` -- half step rho, v, r (``integrator.predictor``), then the
  periodic wrap of positions;
* :func:`corrector` -- v^{n+1}, r^{n+1}, rho^{n+1} = rho^n (2 - eps)/(2 + eps)
  (``integrator.corrector``), then Fickian shifting dr = A h |v| dt grad C with the
  optional velocity carry v += (dr . grad) v (``integrator.shift``), then the wrap;
* :func:`reduce_step` -- max_i |a_i|^2 and max_i mu_i for the variable time step;
* :func:`reduce_check` -- max_i |rho_i / rho0 - 1| and flags[0] = 1 for any
  non-finite position, velocity or density (the reference's divergence checks).

Reductions: a grid-stride loop per thread, a tree in shared memory per block, one
atomic maximum per block into a small result array (values are >= 0, so
the result array starts at 0).
"""

from __future__ import annotations

import math

import numba
from numba import cuda


def build(F, threads: int):
    """Compile (lazily) the integration and reduction kernels for float type ``F``."""
    ZERO, HALF, ONE, TWO = F(0.0), F(0.5), F(1.0), F(2.0)
    NBF = numba.float32 if F(0).itemsize == 4 else numba.float64

    @cuda.jit(device=True, inline=True)
    def wrap(v, lo, length):
        return lo + (v - lo) % length

    @cuda.jit
    def predictor(dt, x0, z0, u0, w0, rho0_, ax, az, drho, xlo, zlo, lx, lz,
                  x, z, u, w, rho):
        i = cuda.grid(1)
        if i >= x0.size:
            return
        half = HALF * dt
        rho[i] = rho0_[i] + half * drho[i]
        u[i] = u0[i] + half * ax[i]
        w[i] = w0[i] + half * az[i]
        x[i] = wrap(x0[i] + half * u0[i], xlo, lx)
        z[i] = wrap(z0[i] + half * w0[i], zlo, lz)

    @cuda.jit
    def corrector(dt, x0, z0, u0, w0, rho_n, rho_half, ax, az, drho, h, coef, carry,
                  cg, grad, xlo, zlo, lx, lz, x, z, u, w, rho):
        i = cuda.grid(1)
        if i >= x0.size:
            return
        eps = -drho[i] / rho_half[i] * dt
        rho[i] = rho_n[i] * (TWO - eps) / (TWO + eps)
        un = u0[i] + dt * ax[i]
        wn = w0[i] + dt * az[i]
        xn = x0[i] + dt * HALF * (u0[i] + un)
        zn = z0[i] + dt * HALF * (w0[i] + wn)
        if coef != ZERO:
            speed = math.sqrt(un * un + wn * wn)
            s = coef * h * speed * dt
            ddx = s * cg[0, i]
            ddz = s * cg[1, i]
            xn += ddx
            zn += ddz
            if carry:
                un += ddx * grad[0, i] + ddz * grad[1, i]
                wn += ddx * grad[2, i] + ddz * grad[3, i]
        x[i] = wrap(xn, xlo, lx)
        z[i] = wrap(zn, zlo, lz)
        u[i] = un
        w[i] = wn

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
    def reduce_check(x, z, u, w, rho, rho0, out, flags):
        sh = cuda.shared.array(threads, NBF)
        t = cuda.threadIdx.x
        dev = ZERO
        for i in range(cuda.grid(1), rho.size, cuda.gridsize(1)):
            if not (math.isfinite(x[i]) and math.isfinite(z[i]) and math.isfinite(u[i])
                    and math.isfinite(w[i]) and math.isfinite(rho[i])):
                flags[0] = 1
            d = abs(rho[i] / rho0 - ONE)
            if d > dev:
                dev = d
        dev = block_max(sh, t, dev)
        if t == 0:
            cuda.atomic.max(out, 2, dev)

    @cuda.jit
    def reset(out, flags):
        i = cuda.grid(1)
        if i < out.size:
            out[i] = ZERO
        if i < flags.size:
            flags[i] = 0

    return dict(predictor=predictor, corrector=corrector, reduce_step=reduce_step,
                reduce_check=reduce_check, reset=reset)
