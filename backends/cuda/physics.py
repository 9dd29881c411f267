"""Device kernels of one force evaluation, one thread per particle, each a gather loop
over the particle's row of the neighbour table.

The equations are the reference's, :mod:`backends.sph` compiled as device functions
(``docs/equations.md``), called in the reference's order, so in float64 the two
backends differ only by the GPU's fused multiply-adds and math library (under the
simulator: not at all).

* :func:`eos_volume` -- eq. (7) and V_i = m_i / rho_i;
* :func:`moments` -- in one pass over the neighbours what the scheme needs: B_i of
  eq. (4) over the included neighbours, the corrected velocity gradient, grad C_i
  (over every neighbour for shifting; over the included ones, with the Shepard sum,
  for eq. (19)) and the consistent Laplacian's g_i; corr_i = 1 where the corrected
  operators apply (corrected scheme and B_i formed);
* :func:`interact` -- per pair :func:`backends.sph.pairs.interaction_add`.

Per-particle vectors are stored component-major (``bmat[c, i]``) for coalescing.
"""

from __future__ import annotations

import math

from numba import cuda

from backends.sph.ids import FLUID, LAMINAR_CONSISTENT
from backends.sph.targets import device_functions


def build(F, separation):
    """Compile (lazily) the force kernels for float type ``F``; ``separation`` is the
    minimum-image device function of :mod:`.cells`."""
    eq = device_functions(F)
    ZERO = F(0.0)

    @cuda.jit
    def eos_volume(rho, mass, rho0, b_eos, gamma, p_back, p, vol):
        i = cuda.grid(1)
        if i < rho.size:
            p[i] = eq.tait_pressure(rho[i], rho0, b_eos, gamma, p_back)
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
        eta2 = eq.eta_squared(h)
        xi = x[i]
        zi = z[i]
        ui = u[i]
        wi = w[i]
        a = (ZERO, ZERO, ZERO)  # moment matrix A_i = B_i^-1, eq. (4)
        su = (ZERO, ZERO)  # sum_j V_j (u_j - u_i) grad_i W_ij, likewise for w
        sw = (ZERO, ZERO)
        g = (ZERO, ZERO)  # grad C_i
        shepard = self_w  # W_ii + sum_j W_ij
        q = (ZERO, ZERO, ZERO, ZERO, ZERO, ZERO)  # Q_i of the consistent Laplacian
        for k in range(count[i]):
            j = nbr[k, i]
            inc = include[j] != 0
            dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
            r2 = dx * dx + dz * dz
            r = math.sqrt(r2)
            fk = eq.kernel_f(kernel, r, h)
            vj = vol[j]
            if need_b and inc:
                a = eq.moment_add(a, fk * vj, dx, dz)
            if need_grad:
                su = eq.gradient_add(su, vj, ui, u[j], fk, dx, dz)
                sw = eq.gradient_add(sw, vj, wi, w[j], fk, dx, dz)
            if need_cg and (inc or not surface):
                g = eq.concentration_add(g, vj, fk, dx, dz)
                if surface:
                    shepard += eq.kernel_w(kernel, r, h)
            if need_lap and inc:
                q = eq.laplacian_moment_add(q, eq.laplacian_weight(vj, fk, r2, eta2), dx, dz)
        if need_b:
            b00, b01, b11, det, formed = eq.moment_inverse(a[0], a[1], a[2], min_det)
            det_a[i] = det
            ok[i] = formed
            corr[i] = 1 if (corrected and formed == 1) else 0
            bmat[0, i] = b00
            bmat[1, i] = b01
            bmat[2, i] = b11
            if need_grad:  # du/dx, du/dz, dw/dx, dw/dz
                grad[0, i], grad[1, i] = eq.apply_b(b00, b01, b11, su[0], su[1])
                grad[2, i], grad[3, i] = eq.apply_b(b00, b01, b11, sw[0], sw[1])
        if need_cg:
            cg[0, i] = g[0]
            cg[1, i] = g[1]
            if surface:
                wsum[i] = vol[i] * shepard
        if need_lap:
            lap[0, i], lap[1, i], lap[2, i] = eq.laplacian_solve(q)

    @cuda.jit
    def interact(x, z, u, w, rho, p, vol, mass, kind, moves, include, corr, nbr, count, lx,
                 lz, px, pz, kernel, h, c0, rho0, b_eos, alpha, nu, delta, artificial,
                 laminar, diffusion, continuity, a, c2, c3, c4, c5, gx, gz, hold_bound, bmat,
                 lap, grad, blending, weight, ax, az, drho, mu_out):
        """``artificial``, ``laminar``, ``diffusion``: the terms of ``pairs.prm``;
        ``a, c2 .. c5``: Fourtakas's series; ``hold_bound``: boundary density rate 0
        (eq. (18) gives their pressure); ``blending``: the continuous switch
        (``fs_blend``), a particle on the corrected operators with weight_i < 1 takes
        that share of their sums and the rest of the standard ones'."""
        i = cuda.grid(1)
        if i >= x.size:
            return
        prm = (h, eq.eta_squared(h), c0, rho0, b_eos, alpha, nu, delta, gx, gz, artificial,
               laminar, diffusion, a, c2, c3, c4, c5, continuity)
        xi = x[i]
        zi = z[i]
        rho_i = rho[i]
        fluid_i = kind[i] == FLUID
        moves_i = moves[i] != 0
        c_i = corr[i] == 1
        own = (rho_i, p[i], u[i], w[i], fluid_i, moves_i)
        b_i = (bmat[0, i], bmat[1, i], bmat[2, i])
        if laminar == LAMINAR_CONSISTENT and moves_i:
            g_i = (lap[0, i], lap[1, i], lap[2, i])
            grad_i = (grad[0, i], grad[1, i], grad[2, i], grad[3, i])
        else:
            g_i = (ZERO, ZERO, ZERO)
            grad_i = (ZERO, ZERO, ZERO, ZERO)
        # one pass over the pairs, or two for a particle in the band of the continuous
        # switch: the corrected operators, then the standard ones, weighted after
        both = blending and c_i and weight[i] < F(1.0)
        acc = (ZERO, ZERO, ZERO, ZERO, ZERO)
        acc_s = (ZERO, ZERO, ZERO, ZERO, ZERO)
        for second in range(2 if both else 1):
            c = c_i and second == 0
            sums = (ZERO, ZERO, ZERO, ZERO, ZERO)
            for k in range(count[i]):
                j = nbr[k, i]
                fluid_j = kind[j] == FLUID
                if not eq.interacts(fluid_i, fluid_j, include[j] != 0):
                    continue
                dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
                f = eq.kernel_f(kernel, math.sqrt(dx * dx + dz * dz), h)
                other = (mass[j], vol[j], rho[j], p[j], u[j], w[j], fluid_j)
                sums = eq.interaction_add(sums, c, own, b_i, other, dx, dz, f, prm, g_i,
                                          grad_i)
            if second == 0:
                acc = sums
            else:
                acc_s = sums
        if both:
            acc = eq.blend_sums(acc, acc_s, weight[i])
        ax[i], az[i], rate, mu_out[i] = eq.interaction_result(acc, rho_i, moves_i, prm)
        drho[i] = ZERO if (hold_bound and not fluid_i) else rate

    return dict(eos_volume=eos_volume, moments=moments, interact=interact)
