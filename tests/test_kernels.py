"""Smoothing kernels (``backends.sph``, compiled for the CPU): normalisation, derivative,
support, lattice sums; and the float32 hygiene of the shared equations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from backends.sph.cpu import kernel_f, kernel_w
from backends.sph.ids import CUBIC, KERNEL_IDS, SUPPORT, WENDLAND

KERNELS = pytest.mark.parametrize("kernel", [WENDLAND, CUBIC], ids=["wendland", "cubic"])
# h/dp of DualSPHysics's default coefh = 0.866025 (docs/conventions.md: h = coefh sqrt(2) dp)
COEFH = 0.866025
H_OVER_DP = COEFH * math.sqrt(2.0)


def test_kernel_ids_are_the_names_the_schemes_use():
    assert KERNEL_IDS == {"wendland": WENDLAND, "cubic": CUBIC}
    assert WENDLAND != CUBIC
    assert SUPPORT == 2.0


@KERNELS
@pytest.mark.parametrize("h", [0.05, 1.0, 3.7])
def test_integral_over_the_plane_is_one(kernel, h):
    # 2-D integral in polar coordinates: int W dA = 2 pi int_0^{2h} W(r) r dr.
    # quad on a polynomial (split at the cubic's knot r = h) is exact to ~1e-15;
    # 1e-8 leaves room for nothing but round-off.
    pts = [h] if kernel == CUBIC else None
    val, _ = integrate.quad(lambda r: kernel_w(kernel, r, h) * r, 0.0, SUPPORT * h,
                            points=pts, epsabs=1e-14, epsrel=1e-13, limit=200)
    assert abs(2.0 * math.pi * val - 1.0) < 1e-8


def test_wendland_matches_its_closed_form():
    # Wendland C2 (docs/equations.md): W = 7/(4 pi h^2) (1 - q/2)^4 (2q + 1)
    h = 0.3
    for q in (0.0, 0.25, 0.9, 1.0, 1.6, 1.99):
        expect = 7.0 / (4.0 * math.pi * h * h) * (1 - q / 2) ** 4 * (2 * q + 1)
        assert kernel_w(WENDLAND, q * h, h) == pytest.approx(expect, rel=1e-14)


@KERNELS
def test_f_is_one_over_r_times_dw_dr(kernel):
    h = 0.7
    # central difference of W with step e = 1e-5 h: truncation e^2 W'''/6 ~ 1e-10 W/h^3 relative,
    # round-off eps W / e ~ 1e-11 -- so agreement to 1e-7 (relative to |F(0)|) is a real check
    e = 1e-5 * h
    scale = abs(kernel_f(kernel, 0.0, h))
    # avoid the cubic's knot q = 1 (W''' jumps there) and the support end
    for q in np.concatenate([np.linspace(0.02, 0.97, 40), np.linspace(1.03, 1.98, 40)]):
        r = q * h
        dwdr = (kernel_w(kernel, r + e, h) - kernel_w(kernel, r - e, h)) / (2 * e)
        assert kernel_f(kernel, r, h) == pytest.approx(dwdr / r, abs=1e-7 * scale)


@KERNELS
def test_f_is_finite_and_continuous_at_the_origin(kernel):
    # the limit of (1/r) dW/dr at r -> 0 is W''(0): -5 a_D / h^2 (Wendland), -3 sigma / h^2 (cubic)
    h = 0.4
    if kernel == WENDLAND:
        expect = -5.0 * 7.0 / (4.0 * math.pi * h * h) / h**2
    else:
        expect = -3.0 * 10.0 / (7.0 * math.pi * h * h) / h**2
    assert kernel_f(kernel, 0.0, h) == pytest.approx(expect, rel=1e-14)
    # F is smooth at 0: a step of 1e-9 h changes it by O(1e-9) relative
    assert kernel_f(kernel, 1e-9 * h, h) == pytest.approx(expect, rel=1e-8)


@KERNELS
def test_compact_support_at_q_two(kernel):
    h = 0.25
    r2 = SUPPORT * h
    assert kernel_w(kernel, r2, h) == 0.0
    assert kernel_f(kernel, r2, h) == 0.0
    for r in (r2 * (1 + 1e-12), r2 * 1.5, 10 * h):
        assert kernel_w(kernel, r, h) == 0.0
        assert kernel_f(kernel, r, h) == 0.0
    # ... and W is continuous there: just inside, W ~ (1 - q/2)^3 or ^4, tiny but positive
    inside = r2 * (1 - 1e-3)
    assert 0.0 < kernel_w(kernel, inside, h) < 1e-7 * kernel_w(kernel, 0.0, h)


@KERNELS
def test_positive_and_decreasing_inside_the_support(kernel):
    h = 1.0
    q = np.linspace(0.0, 1.999, 400)
    w = np.array([kernel_w(kernel, qi * h, h) for qi in q])
    f = np.array([kernel_f(kernel, qi * h, h) for qi in q])
    assert (w > 0).all()
    assert (np.diff(w) < 0).all()
    assert (f < 0).all()  # grad_i W_ij points from j to i: attractive sign convention


def _lattice(dp, h, offset=(0.0, 0.0)):
    """Distances from the point `offset` to every point of dp Z^2 within the support."""
    n = int(math.ceil(SUPPORT * h / dp)) + 2
    i = np.arange(-n, n + 1) * dp
    xx, zz = np.meshgrid(i, i, indexing="ij")
    dx, dz = offset[0] - xx.ravel(), offset[1] - zz.ravel()
    return dx, dz


@KERNELS
@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.3, 0.1), (0.5, 0.5)])
def test_lattice_sum_is_one_up_to_the_aliasing_error(kernel, offset, lattice_poisson):
    dp = 0.1
    h = H_OVER_DP * dp
    dx, dz = _lattice(dp, h, (offset[0] * dp, offset[1] * dp))
    s = sum(dp * dp * kernel_w(kernel, math.hypot(a, b), h) for a, b in zip(dx, dz))
    # Poisson summation: s - 1 is exactly the sum of the kernel's Fourier transform over
    # the non-zero reciprocal lattice vectors (2 pi / dp)(m, n). At h/dp = 1.2247 that
    # aliasing error is +1.6 % (Wendland) / -0.05 % (cubic) at a lattice point; it does
    # not vanish under refinement at fixed h/dp. The prediction is independent of the
    # kernel code's lattice sum (quadrature of W times Bessel J0) and truncated with
    # the error bound TRUNCATION.
    pred = lattice_poisson.kernel_sum(kernel, h, dp, (offset[0] * dp, offset[1] * dp))
    assert abs(s - pred) < lattice_poisson.TRUNCATION
    # and so, by the size of the first reciprocal shells, within 2 % of one
    assert abs(s - 1.0) < 0.02


def test_lattice_sum_aliasing_at_the_default_resolution_is_wendland_1_6_percent(lattice_poisson):
    # a characterisation worth knowing (Shepard sums are not 1 on a regular lattice at
    # coefh 0.866): Wendland 1.0158, cubic 0.9995. Checked against the Poisson formula.
    dp = 1.0
    h = H_OVER_DP
    dx, dz = _lattice(dp, h)
    sw = sum(kernel_w(WENDLAND, math.hypot(a, b), h) for a, b in zip(dx, dz))
    sc = sum(kernel_w(CUBIC, math.hypot(a, b), h) for a, b in zip(dx, dz))
    assert 0.01 < sw - 1.0 < 0.02
    assert abs(sc - 1.0) < 1e-3
    assert abs(sw - lattice_poisson.kernel_sum(WENDLAND, h, dp)) < lattice_poisson.TRUNCATION


@KERNELS
@pytest.mark.parametrize("h_over_dp", [H_OVER_DP, 0.85 * math.sqrt(2.0), 1.7])
def test_gradient_sum_vanishes_on_a_full_regular_lattice(kernel, h_over_dp):
    dp = 0.05
    h = h_over_dp * dp
    dx, dz = _lattice(dp, h)
    keep = (dx != 0) | (dz != 0)
    dx, dz = dx[keep], dz[keep]
    f = np.array([kernel_f(kernel, math.hypot(a, b), h) for a, b in zip(dx, dz)])
    gx, gz = np.sum(dp * dp * f * dx), np.sum(dp * dp * f * dz)
    # every term has its mirror image: the sum cancels up to round-off of the terms,
    # eps times the sum of their magnitudes (times a few for the accumulation order)
    scale = np.sum(np.abs(dp * dp * f) * np.hypot(dx, dz))
    assert scale > 1.0 / h  # the individual terms are large: the cancellation is real
    assert abs(gx) < 1e-14 * scale
    assert abs(gz) < 1e-14 * scale


# --------------------------------------------------------------------------
# the shared equations (backends.sph): one source, every target
# --------------------------------------------------------------------------

def _shared_sources():
    import ast
    import inspect

    from backends.sph import equations, pairs

    return [(m.__name__, ast.parse(inspect.getsource(m))) for m in (equations, pairs)]


def test_shared_equations_write_every_float_constant_through_F():
    """A bare float literal in the shared source would make the float32 CUDA kernels
    compute in float64: every float constant of a function is an argument of F(...)."""
    import ast

    bare = []
    for name, tree in _shared_sources():
        wrapped = set()
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id == "F"):
                for a in ast.walk(node):
                    wrapped.add(id(a))
        for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
            for node in ast.walk(fn):
                if (isinstance(node, ast.Constant) and isinstance(node.value, float)
                        and id(node) not in wrapped):
                    bare.append(f"{name}.{fn.name}: {node.value!r} (line {node.lineno})")
    assert not bare, bare


def test_cpu_target_is_the_plain_python_bit_for_bit():
    """The compiled CPU copies compute what the Python source computes."""
    from backends.sph import cpu, equations

    rng = np.random.default_rng(3)
    for kernel in (WENDLAND, CUBIC):
        for r in rng.uniform(0.0, 2.2, 50):
            assert cpu.kernel_w(kernel, r, 1.1) == equations.kernel_w(kernel, r, 1.1)
            assert cpu.kernel_f(kernel, r, 1.1) == equations.kernel_f(kernel, r, 1.1)
    q = tuple(rng.uniform(0.5, 2.0, 6))
    assert cpu.laplacian_solve(q) == equations.laplacian_solve(q)
    a = (2.0, 0.3, 1.5)
    assert cpu.moment_inverse(*a, 0.05) == equations.moment_inverse(*a, 0.05)
    for eps in (1e-4, -3e-3, 0.1):
        args = (eps, *equations.hydrostatic_coefficients(7.0))
        assert cpu.hydrostatic_ratio(*args) == equations.hydrostatic_ratio(*args)


def test_every_target_has_every_shared_function():
    from backends.sph import cpu, targets

    names = set(targets.shared_functions())
    assert {"kernel_w", "moment_inverse", "wall_pressure_eq18", "free_surface_eq19",
            "interaction_add", "laplacian_solve", "damping_factor"} <= names
    assert all(hasattr(cpu, n) for n in names)
    assert cpu.F is float
