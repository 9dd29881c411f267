"""Tests of references.taylor_green against docs/conventions.md and the Navier-Stokes equations.

Finite-difference tolerances follow from the step: a centred first difference
of step h errs by at most h^2/6 max|f'''|, the 3-point second difference by
h^2/12 max|f''''|, plus round-off of order eps |f| / h (resp. eps |f| / h^2).
For a Fourier mode of wavenumber q and amplitude A, max|f^(n)| = A q^n.
"""

from __future__ import annotations

import numpy as np
import pytest

from references import TaylorGreen

EPS = np.finfo(float).eps


def assert_to_digits(value: float, expected: str) -> None:
    decimals = len(expected.split(".")[1])
    assert abs(value - float(expected)) <= 0.5 * 10.0**-decimals * (1 + 1e-9), (value, expected)


@pytest.fixture(scope="module")
def re100() -> TaylorGreen:
    return TaylorGreen.from_reynolds(100.0, velocity=1.0, length=1.0)


def test_from_reynolds(re100):
    assert re100.nu == pytest.approx(0.01, rel=1e-15)
    other = TaylorGreen.from_reynolds(400.0, velocity=2.0, length=0.5, rho=1000.0)
    assert other.nu == pytest.approx(2.0 * 0.5 / 400.0, rel=1e-15) and other.rho == 1000.0


def test_check_values(re100):
    assert_to_digits(re100.decay_rate, "-0.789568")
    assert_to_digits(float(re100.peak_velocity(1.0)), "0.45404")     # e^{b}
    assert_to_digits(float(re100.peak_velocity(2.0)), "0.20615")     # e^{2b}, t = 2
    assert_to_digits(float(re100.peak_velocity(5.0)), "0.019296")    # e^{5b}, t = 5


@pytest.mark.parametrize("t", [0.0, 2.0, 5.0])
def test_peak_velocity_is_field_maximum(re100, t):
    n = 64  # the grid contains the extrema at x, y in {0, L/4, L/2, 3L/4}
    x, y = np.meshgrid(np.arange(n) / n, np.arange(n) / n, indexing="ij")
    u, v = re100.velocity_field(x, y, t)
    peak = float(re100.peak_velocity(t))
    assert np.abs(u).max() == pytest.approx(peak, rel=1e-14)
    assert np.abs(v).max() == pytest.approx(peak, rel=1e-14)
    assert np.sqrt(u**2 + v**2).max() == pytest.approx(peak, rel=1e-14)
    # sign convention of docs/conventions.md: u(0, L/4) = -U e^{bt}, v(L/4, 0) = +U e^{bt}
    assert float(re100.velocity_field(0.0, 0.25, t)[0]) == pytest.approx(-peak, rel=1e-14)
    assert float(re100.velocity_field(0.25, 0.0, t)[1]) == pytest.approx(peak, rel=1e-14)


def test_pressure_values_and_mean(re100):
    t = 2.0
    e2bt = np.exp(2 * re100.decay_rate * t)
    assert float(re100.pressure(0.0, 0.0, t)) == pytest.approx(-0.5 * e2bt, rel=1e-14)
    assert float(re100.pressure(0.25, 0.25, t)) == pytest.approx(0.5 * e2bt, rel=1e-14)
    n = 32
    x, y = np.meshgrid(np.arange(n) / n, np.arange(n) / n, indexing="ij")
    assert abs(re100.pressure(x, y, t).mean()) < 1e-15


@pytest.mark.parametrize("tg", [
    TaylorGreen.from_reynolds(100.0),
    TaylorGreen(velocity=2.0, length=0.5, nu=0.003, rho=1000.0),
], ids=["Re100", "scaled"])
def test_periodic(tg):
    rng = np.random.default_rng(0)
    x, y, t = rng.uniform(0, tg.length, 50), rng.uniform(0, tg.length, 50), rng.uniform(0, 3, 50)
    u0, v0 = tg.velocity_field(x, y, t)
    u1, v1 = tg.velocity_field(x + tg.length, y - tg.length, t)
    np.testing.assert_allclose(u1, u0, atol=1e-13 * tg.velocity)
    np.testing.assert_allclose(v1, v0, atol=1e-13 * tg.velocity)


def _fd_derivatives(tg, x, y, t, h, dt):
    """Centred differences of the fields needed by the momentum and continuity equations."""
    def uv(xx, yy, tt):
        return np.stack(tg.velocity_field(xx, yy, tt))

    c = uv(x, y, t)
    xp, xm = uv(x + h, y, t), uv(x - h, y, t)
    yp, ym = uv(x, y + h, t), uv(x, y - h, t)
    ddt = (uv(x, y, t + dt) - uv(x, y, t - dt)) / (2 * dt)
    ddx = (xp - xm) / (2 * h)
    ddy = (yp - ym) / (2 * h)
    lap = (xp + xm + yp + ym - 4 * c) / h**2
    dpdx = (tg.pressure(x + h, y, t) - tg.pressure(x - h, y, t)) / (2 * h)
    dpdy = (tg.pressure(x, y + h, t) - tg.pressure(x, y - h, t)) / (2 * h)
    return c, ddt, ddx, ddy, lap, np.stack([dpdx, dpdy])


def _momentum_residual(tg, x, y, t, h, dt, nu):
    c, ddt, ddx, ddy, lap, gradp = _fd_derivatives(tg, x, y, t, h, dt)
    advection = c[0] * ddx + c[1] * ddy
    return ddt + advection + gradp / tg.rho - nu * lap


def _momentum_tolerance(tg, t, h, dt):
    """Bound on the FD error of du/dt + (u.grad)u + grad p / rho - nu lap u.

    Velocity modes have wavenumber q = 2 pi / L in x and y and amplitude
    A = U e^{bt}; the pressure modes have 2q and rho U^2 e^{2bt} / 4; time
    dependence e^{bt}. Safety factor 2.
    """
    q = 2 * np.pi / tg.length
    a = tg.peak_velocity(t)
    b = abs(tg.decay_rate)
    p_amp = tg.rho * tg.velocity**2 * np.exp(2 * tg.decay_rate * t) / 4
    time = dt**2 / 6 * b**3 * a * np.exp(b * dt) + EPS * a / dt
    advection = 2 * a * (h**2 / 6 * q**3 * a + EPS * a / h)
    pressure = (h**2 / 6 * (2 * q) ** 3 * p_amp + EPS * p_amp / h) / tg.rho
    viscous = tg.nu * 2 * (h**2 / 12 * q**4 * a + 4 * EPS * a / h**2)
    return 2.0 * (time + advection + pressure + viscous)


CASES = [
    TaylorGreen.from_reynolds(100.0),
    TaylorGreen.from_reynolds(10.0, velocity=0.5, length=2.0, rho=1000.0),
    TaylorGreen(velocity=3.0, length=0.25, nu=0.02, rho=1.2),
]


@pytest.mark.parametrize("tg", CASES, ids=["Re100", "Re10-rho1000", "small-box"])
def test_divergence_free(tg):
    rng = np.random.default_rng(42)
    x = rng.uniform(0, tg.length, 400)
    y = rng.uniform(0, tg.length, 400)
    t = rng.uniform(0, 2.0 * tg.length / tg.velocity, 400)
    h = 1e-4 * tg.length
    _, _, ddx, ddy, _, _ = _fd_derivatives(tg, x, y, t, h, h)
    div = ddx[0] + ddy[1]
    q = 2 * np.pi / tg.length
    a = tg.peak_velocity(t)
    tol = 2.0 * 2 * (h**2 / 6 * q**3 * a + EPS * a / h)
    assert np.all(np.abs(div) < tol)
    assert np.all(tol < 1e-6 * q * a)  # resolves a millionth of the velocity gradient


@pytest.mark.parametrize("tg", CASES, ids=["Re100", "Re10-rho1000", "small-box"])
def test_navier_stokes_momentum(tg):
    rng = np.random.default_rng(7)
    n = 400
    x = rng.uniform(0, tg.length, n)
    y = rng.uniform(0, tg.length, n)
    t_end = 5.0 * tg.length / tg.velocity
    t = rng.uniform(0, t_end, n)
    h = 1e-3 * tg.length
    dt = 1e-4 * t_end
    residual = _momentum_residual(tg, x, y, t, h, dt, tg.nu)
    tol = _momentum_tolerance(tg, t, h, dt)
    assert np.all(np.abs(residual) < tol)
    # the individual terms are far larger than the tolerance, so the balance is not trivial
    q = 2 * np.pi / tg.length
    viscous_scale = tg.nu * 2 * q**2 * tg.peak_velocity(t)
    assert np.all(viscous_scale > 1e3 * tol)


def test_momentum_check_detects_wrong_viscosity_or_pressure():
    """Negative control: the same residual and tolerance reject a 1 % error in nu or in p."""
    tg = TaylorGreen.from_reynolds(100.0)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 1, (2, 200))
    t = rng.uniform(0, 3, 200)
    h, dt = 2e-4, 1e-4
    tol = _momentum_tolerance(tg, t, h, dt)
    wrong_nu = _momentum_residual(tg, x, y, t, h, dt, 1.01 * tg.nu)
    assert np.abs(wrong_nu).max() > 10 * tol.max()
    heavier = TaylorGreen(tg.velocity, tg.length, tg.nu, 1.01 * tg.rho)  # pressure 1 % too large for rho
    _, _, _, _, _, gradp = _fd_derivatives(heavier, x, y, t, h, dt)
    c, ddt, ddx, ddy, lap, _ = _fd_derivatives(tg, x, y, t, h, dt)
    wrong_p = ddt + c[0] * ddx + c[1] * ddy + gradp / tg.rho - tg.nu * lap
    assert np.abs(wrong_p).max() > 10 * tol.max()
