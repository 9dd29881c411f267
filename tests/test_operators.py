"""Renormalisation matrix B (paper eq. (4)) and the corrected / standard gradients."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.numba_ref import operators
from backends.sph.ids import CUBIC, SUPPORT, WENDLAND
from backends.numba_ref.neighbours import NeighbourTable, make_grid
from harness.problem import Domain

KERNELS = pytest.mark.parametrize("kernel", [WENDLAND, CUBIC], ids=["wendland", "cubic"])
H_OVER_DP = 0.866025 * math.sqrt(2.0)


class Cloud:
    """Particles with their neighbour table, kernel table and volumes."""

    def __init__(self, x, z, dp, domain, kernel=WENDLAND, h_over_dp=H_OVER_DP):
        self.x, self.z, self.dp = x, z, dp
        self.n = x.size
        self.h = h_over_dp * dp
        radius = SUPPORT * self.h
        self.tab = NeighbourTable(self.n, stride=64)
        self.tab.update(x, z, radius, make_grid(domain, radius, x, z))
        t = self.tab
        self.wk = np.zeros_like(t.dx)
        self.fk = np.zeros_like(t.dx)
        operators.kernel_table(kernel, self.h, t.nbr, t.dx, t.dz, t.count, self.wk, self.fk)
        self.volume = np.full(self.n, dp * dp)

    def renormalise(self, min_det=0.05, include=None):
        t = self.tab
        self.bmat = np.zeros((self.n, 2, 2))
        self.det_a = np.zeros(self.n)
        self.ok = np.zeros(self.n, np.uint8)
        inc = np.ones(self.n, np.uint8) if include is None else include
        operators.renormalisation(t.nbr, t.dx, t.dz, t.count, self.fk, self.volume, inc,
                                  min_det, self.bmat, self.det_a, self.ok)
        return self.bmat

    def corrected(self, f):
        t = self.tab
        gx, gz = np.zeros(self.n), np.zeros(self.n)
        operators.corrected_gradient(f, t.nbr, t.dx, t.dz, t.count, self.fk, self.volume,
                                     self.bmat, gx, gz)
        return gx, gz

    def standard(self, f):
        """The uncorrected difference gradient: the same operator with B_i = I."""
        t = self.tab
        gx, gz = np.zeros(self.n), np.zeros(self.n)
        eye = np.zeros((self.n, 2, 2))
        eye[:, 0, 0] = eye[:, 1, 1] = 1.0
        operators.corrected_gradient(f, t.nbr, t.dx, t.dz, t.count, self.fk, self.volume,
                                     eye, gx, gz)
        return gx, gz

    def unwrapped(self):
        """Particles none of whose neighbours is seen across a periodic boundary."""
        t = self.tab
        mask = np.zeros(self.n, bool)
        for i in range(self.n):
            c = t.count[i]
            j = t.nbr[i, :c]
            mask[i] = (np.allclose(t.dx[i, :c], self.x[i] - self.x[j], rtol=0, atol=1e-12)
                       and np.allclose(t.dz[i, :c], self.z[i] - self.z[j], rtol=0, atol=1e-12))
        return mask


def _lattice(nx, length=1.0, perturbation=0.0, seed=0):
    dp = length / nx
    g = (np.arange(nx) + 0.5) * dp
    xx, zz = np.meshgrid(g, g, indexing="ij")
    x, z = xx.ravel().copy(), zz.ravel().copy()
    if perturbation:
        rng = np.random.default_rng(seed)
        a = perturbation * dp
        x = (x + rng.uniform(-a, a, x.size)) % length
        z = (z + rng.uniform(-a, a, z.size)) % length
    return x, z, dp


PERIODIC = Domain(0.0, 1.0, 0.0, 1.0, periodic_x=True, periodic_z=True)

# the linear test field f = G . r + 5
G = np.array([3.0, -2.0])


@KERNELS
@pytest.mark.parametrize("perturbation", [0.2, 0.3])
def test_corrected_gradient_of_a_linear_field_is_exact_on_a_disordered_lattice(kernel,
                                                                               perturbation):
    x, z, dp = _lattice(24, perturbation=perturbation, seed=1)
    c = Cloud(x, z, dp, PERIODIC, kernel)
    c.renormalise()
    assert c.ok.all()
    # a linear field is not periodic: compare where no neighbour is seen through the wrap
    # (there f_j - f_i = G . (r_j - r_i) holds with the table's dx, dz)
    inner = c.unwrapped()
    assert inner.sum() > 0.3 * c.n
    f = G[0] * x + G[1] * z + 5.0
    gx, gz = c.corrected(f)
    # B_i A_i = I holds to cond(A) eps; with ~20 neighbours and cond(A) = O(1) the
    # relative error is ~1e-14: 1e-10 is round-off with a wide margin, no discretisation
    err = np.hypot(gx[inner] - G[0], gz[inner] - G[1]) / np.hypot(*G)
    assert err.max() < 1e-10
    # the uncorrected gradient is not exact on disorder: its error is the deviation of
    # the moment matrix A_i from I, O(perturbation) -- far above round-off
    sx, sz = c.standard(f)
    serr = np.hypot(sx[inner] - G[0], sz[inner] - G[1]) / np.hypot(*G)
    assert serr.max() > 1e-3
    assert np.median(serr) > 1e-3


@KERNELS
def test_corrected_gradient_is_exact_even_with_truncated_support(kernel):
    # non-periodic random patch: boundary particles have one-sided neighbourhoods, and
    # the corrected gradient is still exact wherever B_i is used (ok = 1)
    rng = np.random.default_rng(4)
    dp = 0.05
    x, z = rng.uniform(0, 1, 500), rng.uniform(0, 1, 500)
    c = Cloud(x, z, dp, Domain(0.0, 1.0, 0.0, 1.0), kernel, h_over_dp=1.6)
    c.volume = np.full(c.n, 1.0 / c.n)
    c.renormalise(min_det=1e-3)
    used = c.ok == 1
    assert used.sum() > 0.9 * c.n
    f = G[0] * x + G[1] * z - 1.0
    gx, gz = c.corrected(f)
    # round-off bound as above, enlarged by cond(A) <~ 1e2 near the edges of the patch
    err = np.hypot(gx[used] - G[0], gz[used] - G[1]) / np.hypot(*G)
    assert err.max() < 1e-10
    edge = used & ((x < 0.05) | (x > 0.95) | (z < 0.05) | (z > 0.95))
    assert edge.sum() > 10  # truncated supports are part of the check


def test_b_matrix_is_the_inverse_of_the_moment_matrix():
    x, z, dp = _lattice(16, perturbation=0.25, seed=2)
    c = Cloud(x, z, dp, PERIODIC)
    b = c.renormalise()
    t = c.tab
    for i in range(0, c.n, 7):
        k = t.count[i]
        d = np.stack([t.dx[i, :k], t.dz[i, :k]])
        a = -(c.fk[i, :k] * c.volume[t.nbr[i, :k]] * d) @ d.T
        # symmetric 2 x 2 inversion in closed form vs numpy: round-off (cond(A) eps)
        assert c.det_a[i] == pytest.approx(np.linalg.det(a), rel=1e-12)
        np.testing.assert_allclose(b[i] @ a, np.eye(2), atol=1e-12)
        assert b[i, 0, 1] == b[i, 1, 0]


@KERNELS
def test_b_on_a_full_regular_lattice_is_a_multiple_of_the_identity(kernel, lattice_poisson):
    x, z, dp = _lattice(20)
    c = Cloud(x, z, dp, PERIODIC, kernel)
    b = c.renormalise()
    assert c.ok.all()
    # by the lattice's mirror symmetries the off-diagonal sums cancel term by term, and
    # by its x <-> z symmetry the two diagonal entries are equal: both to round-off
    # (eps times the O(1) diagonal, times the ~30 terms summed)
    assert np.abs(b[:, 0, 1]).max() < 1e-13
    assert np.abs(b[:, 0, 0] - b[:, 1, 1]).max() < 1e-13
    # ... and the diagonal is the same at every particle (translation invariance)
    assert np.ptp(b[:, 0, 0]) < 1e-13
    # but it is not exactly 1: the discrete second moment sum_j V_j (-F) dx^2 differs from
    # its integral (= 1) by the lattice's aliasing error, which depends only on h/dp.
    # Predicted independently by Poisson summation (conftest.LatticePoisson.moment):
    # A = c I with c = 0.9644 (Wendland) / 0.9957 (cubic) at h/dp = 1.2247.
    cpred = lattice_poisson.moment(kernel, c.h, dp)
    assert 1.0 / b[0, 0, 0] == pytest.approx(cpred, abs=2 * lattice_poisson.TRUNCATION)
    assert abs(b[0, 0, 0] - 1.0) < 0.05


def test_standard_gradient_on_a_regular_lattice_is_off_by_the_moment_factor():
    # on a regular lattice the standard gradient of a linear field is A G = c G, so it
    # misses by the aliasing factor c (not round-off) -- which B removes
    x, z, dp = _lattice(20)
    c = Cloud(x, z, dp, PERIODIC)
    b = c.renormalise()
    inner = c.unwrapped()
    f = G[0] * x + G[1] * z
    sx, sz = c.standard(f)
    cfac = 1.0 / b[0, 0, 0]
    np.testing.assert_allclose(sx[inner], cfac * G[0], rtol=1e-12)
    np.testing.assert_allclose(sz[inner], cfac * G[1], rtol=1e-12)
    assert abs(cfac - 1.0) > 1e-2


def test_isolated_particle_falls_back_to_the_identity():
    x, z, dp = _lattice(12)
    # one particle far away from the lattice (open box): no neighbour at all
    x = np.append(x, 5.0)
    z = np.append(z, 5.0)
    c = Cloud(x, z, dp, Domain(0.0, 6.0, 0.0, 6.0))
    b = c.renormalise(min_det=0.05)
    assert c.tab.count[-1] == 0
    assert c.ok[-1] == 0
    assert c.det_a[-1] == 0.0
    np.testing.assert_array_equal(b[-1], np.eye(2))
    # its gradient is then the standard one (here: zero, no neighbours)
    f = G[0] * x + G[1] * z
    gx, gz = c.corrected(f)
    assert gx[-1] == 0.0 and gz[-1] == 0.0
    # the interior of the lattice is renormalised
    centre = np.argmin(np.hypot(x[:-1] - 0.5, z[:-1] - 0.5))
    assert c.ok[centre] == 1
    assert abs(b[centre, 0, 0] - 1.0) < 0.05


def test_collinear_neighbours_and_min_det_threshold():
    # a particle with neighbours only on a line has det A = 0: fallback, never a division
    x = np.array([0.0, 0.05, 0.1, -0.05])
    z = np.zeros(4)
    c = Cloud(x, z, 0.05, Domain(-1.0, 1.0, -1.0, 1.0))
    b = c.renormalise(min_det=0.05)
    assert (c.ok == 0).all()
    assert np.all(np.isfinite(b))
    np.testing.assert_array_equal(b, np.broadcast_to(np.eye(2), b.shape))
    # min_det is the threshold on det(A): above the lattice's det (~c^2 ~ 0.93) every
    # particle falls back, below it every one is renormalised
    xl, zl, dp = _lattice(12)
    c = Cloud(xl, zl, dp, PERIODIC)
    c.renormalise(min_det=0.0)
    det = c.det_a[0]
    assert c.ok.all()
    c.renormalise(min_det=det * (1 + 1e-9))
    assert not c.ok.any()
    c.renormalise(min_det=det * (1 - 1e-9))
    assert c.ok.all()


def test_excluded_neighbours_do_not_contribute():
    x, z, dp = _lattice(12, perturbation=0.2, seed=3)
    c = Cloud(x, z, dp, PERIODIC)
    full = c.renormalise().copy()
    det_full = c.det_a.copy()
    include = np.ones(c.n, np.uint8)
    include[::3] = 0
    part = c.renormalise(include=include)
    # the moment matrix over fewer neighbours is smaller: det strictly decreases
    assert (c.det_a < det_full).all()
    assert not np.allclose(part, full)


@pytest.mark.parametrize("sums", [operators.SUMS_NONE, operators.SUMS_SURFACE,
                                  operators.SUMS_SHEPARD], ids=["none", "surface", "shepard"])
@pytest.mark.parametrize("gradients", [False, True], ids=["nograd", "grad"])
def test_fused_moments_pass_equals_the_separate_passes_bit_for_bit(sums, gradients):
    # the solver's one pass (B, kernel sums, velocity gradients) must give exactly what
    # renormalisation, surface_sums / kernel_sums and corrected_gradient give apart, on
    # a disordered non-periodic patch with an include mask that drops some neighbours
    from backends.numba_ref import boundaries
    rng = np.random.default_rng(7)
    x, z, dp = _lattice(20, perturbation=0.2, seed=3)
    c = Cloud(x, z, dp, Domain(0.0, 1.0, 0.0, 1.0))
    c.volume = dp * dp * rng.uniform(0.9, 1.1, c.n)
    include = (rng.uniform(size=c.n) > 0.2).astype(np.uint8)
    u, w = rng.normal(size=c.n), rng.normal(size=c.n)
    t, self_w = c.tab, 0.7
    c.renormalise(include=include)
    ref = {"bmat": c.bmat, "det_a": c.det_a, "ok": c.ok}
    ws, gx, gz = np.zeros(c.n), np.zeros(c.n), np.zeros(c.n)
    if sums == operators.SUMS_SURFACE:
        boundaries.surface_sums(t.nbr, t.count, c.wk, c.fk, t.dx, t.dz, c.volume, include,
                                self_w, ws, gx, gz)
    elif sums == operators.SUMS_SHEPARD:
        operators.kernel_sums(t.nbr, t.count, c.wk, c.fk, t.dx, t.dz, c.volume, self_w, ws,
                              gx, gz)
    ref.update(wsum=ws, cgx=gx, cgz=gz)
    for name, f in (("u", u), ("w", w)):
        ref["g" + name] = c.corrected(f) if gradients else (np.zeros(c.n), np.zeros(c.n))
    out = {k: np.zeros_like(v) for k, v in ref.items() if not k.startswith("g")}
    grads = [np.zeros(c.n) for _ in range(4)]
    operators.moments(t.nbr, t.dx, t.dz, t.count, c.wk, c.fk, c.volume, include, 0.05,
                      self_w, sums, gradients, u, w, out["bmat"], out["det_a"], out["ok"],
                      out["wsum"], out["cgx"], out["cgz"], *grads)
    for k in ("bmat", "det_a", "ok", "wsum", "cgx", "cgz"):
        assert np.array_equal(out[k], ref[k]), k
    assert np.array_equal(grads[0], ref["gu"][0]) and np.array_equal(grads[1], ref["gu"][1])
    assert np.array_equal(grads[2], ref["gw"][0]) and np.array_equal(grads[3], ref["gw"][1])
