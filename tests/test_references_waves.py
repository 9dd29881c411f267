"""Tests of references.dispersion, references.stokes and references.piston.

Check values come from the table of docs/conventions.md for the paper's flume
(H = 0.15 m, T = 2 s, d = 0.66 m, g = 9.81). Finite-difference tolerances are
derived from the step size: a centred difference of step h has truncation error
h^2/6 |f'''| (first derivative), and round-off of order eps |f| / h.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from references import (
    URSELL_LIMIT,
    StokesWave2,
    biesel_ratio,
    madsen_second_harmonic_amplitude,
    paddle_acceleration,
    paddle_amplitudes,
    paddle_position,
    paddle_velocity,
    ramp,
    ramp_derivative,
    stroke,
    ursell_number,
    validity,
    wavelength,
    wavenumber,
)

G = 9.81
H, T, D = 0.15, 2.0, 0.66
EPS = np.finfo(float).eps


def assert_to_digits(value: float, expected: str) -> None:
    """value rounds to ``expected`` at the number of decimals written in it."""
    decimals = len(expected.split(".")[1])
    assert abs(value - float(expected)) <= 0.5 * 10.0**-decimals * (1 + 1e-9), (value, expected)


# --------------------------------------------------------------------------- check values
@pytest.fixture(scope="module")
def flume() -> StokesWave2:
    return StokesWave2(H, T, D, G)


def test_check_value_k(flume):
    assert_to_digits(wavenumber(T, D, G), "1.388958")
    assert_to_digits(flume.k, "1.388958")


def test_check_value_wavelength(flume):
    assert_to_digits(wavelength(T, D, G), "4.52367")
    assert_to_digits(flume.wavelength, "4.52367")


def test_check_value_kd(flume):
    assert_to_digits(flume.kd, "0.916712")


def test_check_value_biesel_ratio(flume):
    assert_to_digits(float(biesel_ratio(flume.k, D)), "0.904532")


def test_check_value_stroke(flume):
    assert_to_digits(float(stroke(H, flume.k, D)), "0.165832")
    a1, _ = paddle_amplitudes(H, T, D, order=2, g=G)
    assert_to_digits(2.0 * a1, "0.165832")


def test_check_value_second_harmonic_paddle_amplitude_mm(flume):
    assert_to_digits(1e3 * float(madsen_second_harmonic_amplitude(H, flume.k, D)), "1.6419")
    _, a2 = paddle_amplitudes(H, T, D, order=2, g=G)
    assert_to_digits(1e3 * a2, "1.6419")


def test_check_value_second_order_eta_amplitude_mm(flume):
    assert_to_digits(1e3 * flume.second_order_eta_amplitude, "12.722")


def test_second_order_eta_amplitude_is_the_cos2theta_coefficient_of_eta(flume):
    # project eta on cos(2 theta) over one wavelength (exact for a trigonometric polynomial)
    x = np.linspace(0.0, flume.wavelength, 64, endpoint=False)
    eta = flume.eta(x, 0.0)
    theta = flume.k * x
    assert_to_digits(1e3 * 2.0 * np.mean(eta * np.cos(2 * theta)), "12.722")
    assert np.mean(eta * np.cos(theta)) * 2.0 == pytest.approx(H / 2, rel=1e-12)
    assert abs(np.mean(eta)) < 1e-15


def test_check_value_ursell(flume):
    assert_to_digits(float(ursell_number(H, flume.wavelength, D)), "10.68")
    assert_to_digits(flume.ursell, "10.68")


def test_validity_flags():
    ok = validity(H, wavelength(T, D), D)
    assert ok.valid and ok.limit == pytest.approx(8 * np.pi**2 / 3, rel=1e-15)
    assert ok.limit == pytest.approx(26.3, abs=0.05)
    assert "10.68" in ok.message
    # a long wave in shallow water: Ur = 0.15 * L^2 / 0.2^3 far above the limit
    bad = validity(0.15, wavelength(6.0, 0.2), 0.2)
    assert bad.ursell > URSELL_LIMIT and not bad.valid
    assert bad.message != ok.message


# --------------------------------------------------------------------------- dispersion
def test_dispersion_residual_on_grid():
    periods, depths = np.meshgrid(np.logspace(-1.5, 2.5, 41), np.logspace(-3, 4, 43))
    k = wavenumber(periods, depths, G)
    omega = 2 * np.pi / periods
    residual = np.abs(omega**2 - G * k * np.tanh(k * depths)) / omega**2
    assert residual.max() < 1e-12
    assert k.shape == periods.shape


@pytest.mark.parametrize("period, depth", [(0.5, 0.01), (2.0, 0.66), (8.0, 3.0), (20.0, 0.5), (1.0, 500.0)])
def test_wavenumber_matches_independent_root(period, depth):
    omega = 2 * np.pi / period
    x_ref = brentq(lambda x: x * np.tanh(x) - omega**2 * depth / G, 1e-12, 1e6, xtol=1e-300, rtol=4 * EPS)
    assert wavenumber(period, depth, G) == pytest.approx(x_ref / depth, rel=1e-12)


def test_vectorised_equals_scalar():
    periods = np.array([0.3, 1.0, 2.0, 7.5, 30.0])
    depths = np.array([5.0, 0.66, 0.66, 2.0, 0.1])
    vector = wavenumber(periods, depths)
    scalar = [wavenumber(float(p), float(d)) for p, d in zip(periods, depths)]
    np.testing.assert_allclose(vector, scalar, rtol=1e-14, atol=0)
    assert isinstance(wavenumber(2.0, 0.66), float)


def test_deep_water_limit():
    # kd > 20: tanh(kd) = 1 to double precision, so k = omega^2 / g
    for period in (0.5, 1.0, 2.0):
        k = wavenumber(period, 1000.0, G)
        assert k * 1000.0 > 20
        assert k == pytest.approx((2 * np.pi / period) ** 2 / G, rel=1e-14)


@pytest.mark.parametrize("period", [50.0, 200.0, 1000.0])
def test_shallow_water_limit(period):
    # x tanh x = y  =>  x = sqrt(y) (1 + x^2/6 - x^4/40 + ...), x = kd
    depth = 0.5
    k = wavenumber(period, depth, G)
    k_shallow = 2 * np.pi / period / np.sqrt(G * depth)
    kd = k * depth
    assert kd < 0.05
    deviation = k / k_shallow - 1.0
    assert abs(deviation - kd**2 / 6) <= 0.05 * kd**4 + 1e-15


@pytest.mark.parametrize("kwargs, name", [
    (dict(period=0.0, depth=1.0), "period"),
    (dict(period=-2.0, depth=1.0), "period"),
    (dict(period=np.nan, depth=1.0), "period"),
    (dict(period=np.inf, depth=1.0), "period"),
    (dict(period=2.0, depth=0.0), "depth"),
    (dict(period=2.0, depth=-0.66), "depth"),
    (dict(period=2.0, depth=np.inf), "depth"),
    (dict(period=2.0, depth=np.array([1.0, -1.0])), "depth"),
    (dict(period=2.0, depth=1.0, g=0.0), "g"),
    (dict(period=2.0, depth=1.0, g=np.nan), "g"),
])
def test_bad_input_raises(kwargs, name):
    with pytest.raises(ValueError) as info:
        wavenumber(**kwargs)
    message = str(info.value)
    assert message.startswith(name + " ") and "\n" not in message


def test_stokes_rejects_bad_parameters():
    with pytest.raises(ValueError, match="order"):
        StokesWave2(H, T, D, order=3)
    with pytest.raises(ValueError, match="height"):
        StokesWave2(-H, T, D)
    with pytest.raises(ValueError, match="depth"):
        StokesWave2(H, T, 0.0)


# --------------------------------------------------------------------------- Stokes field
def _direct_formulas(wave, x, z, t):
    """docs/conventions.md's formulas with cosh/sinh as printed (moderate kd only)."""
    k, om, d, h = wave.k, wave.omega, wave.depth, wave.height
    th = k * x - om * t
    kd = k * d
    eta = h / 2 * np.cos(th) + k * h**2 / 16 * np.cosh(kd) * (2 + np.cosh(2 * kd)) / np.sinh(kd) ** 3 * np.cos(2 * th)
    u = (h * om / 2 * np.cosh(k * (z + d)) / np.sinh(kd) * np.cos(th)
         + 3 / 16 * h**2 * om * k * np.cosh(2 * k * (z + d)) / np.sinh(kd) ** 4 * np.cos(2 * th))
    w = (h * om / 2 * np.sinh(k * (z + d)) / np.sinh(kd) * np.sin(th)
         + 3 / 16 * h**2 * om * k * np.sinh(2 * k * (z + d)) / np.sinh(kd) ** 4 * np.sin(2 * th))
    return eta, u, w


@pytest.mark.parametrize("period, depth", [(2.0, 0.66), (1.0, 0.66), (6.0, 0.66), (1.0, 3.0)])
def test_fields_equal_printed_formulas(period, depth):
    wave = StokesWave2(0.05, period, depth)
    rng = np.random.default_rng(1)
    x = rng.uniform(0, wave.wavelength, 200)
    z = rng.uniform(-depth, 0.05, 200)
    t = rng.uniform(0, period, 200)
    eta, u, w = _direct_formulas(wave, x, z, t)
    np.testing.assert_allclose(wave.eta(x, t), eta, rtol=0, atol=1e-13 * np.abs(eta).max())
    uu, ww = wave.velocity(x, z, t)
    np.testing.assert_allclose(uu, u, rtol=0, atol=1e-13 * np.abs(u).max())
    np.testing.assert_allclose(ww, w, rtol=0, atol=1e-13 * np.abs(w).max())


def test_order_one_drops_second_order_terms(flume):
    linear = StokesWave2(H, T, D, G, order=1)
    x = np.linspace(0, flume.wavelength, 33)
    theta = flume.k * x - flume.omega * 0.4
    np.testing.assert_allclose(linear.eta(x, 0.4), H / 2 * np.cos(theta), rtol=0, atol=1e-15)
    assert linear.second_order_eta_amplitude == 0.0
    z = -0.26  # the paper's probe, 0.4 m above the bed
    u1, w1 = linear.velocity(x, z, 0.4)
    u2, w2 = flume.velocity(x, z, 0.4)
    ratio = np.cosh(flume.k * (z + D)) / np.sinh(flume.kd)
    np.testing.assert_allclose(u1, H * flume.omega / 2 * ratio * np.cos(theta), atol=1e-15)
    assert np.abs(u2 - u1).max() > 1e-3  # the second harmonic is present at order 2


def _random_points_below_surface(wave, n, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, wave.wavelength, n)
    t = rng.uniform(0, wave.period, n)
    z = -wave.depth + rng.uniform(0, 1, n) * (wave.eta(x, t) + wave.depth)
    return x, z, t


def _div_curl_fd(field, x, z, t, h):
    """Centred differences of du/dx + dw/dz and du/dz - dw/dx."""
    u_xp, w_xp = field(x + h, z, t)
    u_xm, w_xm = field(x - h, z, t)
    u_zp, w_zp = field(x, z + h, t)
    u_zm, w_zm = field(x, z - h, t)
    div = (u_xp - u_xm + w_zp - w_zm) / (2 * h)
    curl = (u_zp - u_zm - (w_xp - w_xm)) / (2 * h)
    return div, curl


def _fd_tolerance(wave, h):
    """Bound on the FD error of a sum of two centred first derivatives of the field.

    Each harmonic n has wavenumber n k in x and z, so |f'''| <= (n k)^2 |grad f|
    <= (2k)^2 G with G = sum_n n k |amplitude_n| the largest velocity gradient
    (taken at the highest crest). Truncation h^2/6 (2k)^2 G per derivative, two
    derivatives; round-off 2 eps V / h per difference. Safety factor 2.
    """
    k = wave.k
    z_top = wave.first_order_eta_amplitude + abs(wave.second_order_eta_amplitude)
    a1 = 0.5 * wave.height * wave.omega * np.cosh(k * (z_top + wave.depth)) / np.sinh(wave.kd)
    a2 = 3 / 16 * wave.height**2 * wave.omega * k * np.cosh(2 * k * (z_top + wave.depth)) / np.sinh(wave.kd) ** 4
    grad = k * a1 + 2 * k * a2
    speed = a1 + a2
    return 2.0 * (2 * (h**2 / 6) * (2 * k) ** 2 * grad + 2 * 2 * EPS * speed / h), grad


@pytest.mark.parametrize("period, depth, height", [(2.0, 0.66, 0.15), (1.2, 0.66, 0.08), (5.0, 1.5, 0.2)])
def test_velocity_divergence_free_and_irrotational(period, depth, height):
    wave = StokesWave2(height, period, depth)
    h = 1e-4
    tol, grad = _fd_tolerance(wave, h)
    assert tol < 1e-6 * grad  # the check resolves a millionth of the field's gradient
    x, z, t = _random_points_below_surface(wave, 500, seed=7)
    div, curl = _div_curl_fd(wave.velocity, x, z, t, h)
    assert np.abs(div).max() < tol
    assert np.abs(curl).max() < tol


def test_div_curl_check_detects_inconsistent_field(flume):
    """Negative control: the same check rejects fields whose second-order parts do not match."""
    linear = StokesWave2(H, T, D, G, order=1)
    h = 1e-4
    tol, _ = _fd_tolerance(flume, h)
    x, z, t = _random_points_below_surface(flume, 200, seed=3)

    def w_missing_second_order(x, z, t):
        return flume.velocity(x, z, t)[0], linear.velocity(x, z, t)[1]

    def u_second_harmonic_off_by_one_percent(x, z, t):
        u2, w2 = flume.velocity(x, z, t)
        u1, _ = linear.velocity(x, z, t)
        return u1 + 1.01 * (u2 - u1), w2

    for field in (w_missing_second_order, u_second_harmonic_off_by_one_percent):
        div, curl = _div_curl_fd(field, x, z, t, h)
        assert np.abs(div).max() > 100 * tol
        assert np.abs(curl).max() > 100 * tol


def test_linear_kinematic_surface_condition(flume):
    # d eta1/dt = w1 at z = 0, eta1 and w1 the linear parts
    linear = StokesWave2(H, T, D, G, order=1)
    rng = np.random.default_rng(11)
    x = rng.uniform(0, flume.wavelength, 300)
    t = rng.uniform(0, T, 300)
    dt = 1e-4
    deta_dt = (linear.eta(x, t + dt) - linear.eta(x, t - dt)) / (2 * dt)
    _, w1 = linear.velocity(x, 0.0, t)
    amp = H / 2 * flume.omega  # |d eta1/dt| max
    tol = 2.0 * (dt**2 / 6 * flume.omega**2 * amp + 2 * EPS * (H / 2) / dt)
    assert np.abs(deta_dt - w1).max() < tol
    # the full second-order w does not satisfy the linearised condition (sensitivity)
    _, w = flume.velocity(x, 0.0, t)
    assert np.abs(deta_dt - w).max() > 1e3 * tol


def test_bed_condition(flume):
    x = np.linspace(0, flume.wavelength, 101)
    for t in (0.0, 0.3, 1.7):
        _, w = flume.velocity(x, -D, t)
        _, w_mid = flume.velocity(x, -D / 2, t)
        assert np.abs(w).max() <= 1e-14 * np.abs(w_mid).max()


def _surface_residuals(wave, t=0.37, n=400, h=1e-6):
    """Max |residual| over one wavelength of the exact (nonlinear) free-surface conditions at z = eta.

    Kinematic: eta_t + u eta_x - w. Dynamic (Bernoulli, phi_t = -c u for a
    progressive wave): -c u + (u^2 + w^2)/2 + g eta, less its mean over x (the
    Bernoulli constant).
    """
    x = np.linspace(0, wave.wavelength, n, endpoint=False)
    eta = wave.eta(x, t)
    u, w = wave.velocity(x, eta, t)
    eta_t = (wave.eta(x, t + h) - wave.eta(x, t - h)) / (2 * h)
    eta_x = (wave.eta(x + h, t) - wave.eta(x - h, t)) / (2 * h)
    kinematic = eta_t + u * eta_x - w
    dynamic = -wave.celerity * u + 0.5 * (u**2 + w**2) + wave.g * eta
    dynamic -= dynamic.mean()
    return np.abs(kinematic).max(), np.abs(dynamic).max()


@pytest.mark.parametrize("period, depth", [(2.0, 0.66), (1.0, 0.66), (4.0, 0.66), (1.2, 2.0)])
def test_surface_conditions_hold_to_second_order(period, depth):
    """Residuals of the exact surface conditions are O(H^2) at order 1 and O(H^3) at order 2."""
    for order, expected in ((1, 2.0), (2, 3.0)):
        big = _surface_residuals(StokesWave2(0.01, period, depth, order=order))
        small = _surface_residuals(StokesWave2(0.005, period, depth, order=order))
        slopes = np.log2(np.array(big) / np.array(small))
        np.testing.assert_allclose(slopes, expected, atol=0.1)


# --------------------------------------------------------------------------- piston
def test_biesel_limits():
    assert float(biesel_ratio(1e-3, 1.0)) == pytest.approx(1e-3, rel=1e-6)  # shallow: H/S0 = kd
    assert float(biesel_ratio(50.0, 1.0)) == pytest.approx(2.0, rel=1e-14)  # deep: H/S0 = 2
    assert float(biesel_ratio(1e4, 1.0)) == 2.0  # no overflow
    kd = np.linspace(0.05, 6, 40)
    direct = 2 * (np.cosh(2 * kd) - 1) / (np.sinh(2 * kd) + 2 * kd)
    np.testing.assert_allclose(biesel_ratio(kd, 1.0), direct, rtol=1e-13)


def test_paddle_amplitudes_order_one():
    a1, a2 = paddle_amplitudes(H, T, D, order=1)
    assert a2 == 0.0
    assert a1 == pytest.approx(0.5 * float(stroke(H, wavenumber(T, D), D)), rel=1e-15)
    with pytest.raises(ValueError, match="order"):
        paddle_amplitudes(H, T, D, order=3)


RAMP = 2 * T


def test_ramp_shape():
    assert float(ramp(0.0, RAMP)) == 0.0 and float(ramp(RAMP, RAMP)) == 1.0
    assert float(ramp(-1.0, RAMP)) == 0.0 and float(ramp(3 * RAMP, RAMP)) == 1.0
    assert float(ramp(RAMP / 2, RAMP)) == pytest.approx(1 - 0.5**3 * 2.5, rel=1e-15)
    np.testing.assert_array_equal(ramp(np.linspace(-1, 10, 7), 0.0), 1.0)
    s = np.linspace(0, RAMP, 1001)
    assert np.all(np.diff(ramp(s, RAMP)) > 0)
    with pytest.raises(ValueError, match="ramp_time"):
        ramp(1.0, -1.0)


def test_ramp_zero_slope_at_both_ends():
    dt = 1e-5
    for end in (0.0, RAMP):
        assert float(ramp_derivative(end, RAMP)) == 0.0
        one_sided = (float(ramp(end + dt, RAMP)) - float(ramp(end - dt, RAMP))) / (2 * dt)
        # F ~ 6 s^2 near 0 and 1 - 6 (1 - s)^2 near 1: the slope over dt is O(dt)
        assert abs(one_sided) < 10 * dt / RAMP**2
    mid = (float(ramp(RAMP / 2 + dt, RAMP)) - float(ramp(RAMP / 2 - dt, RAMP))) / (2 * dt)
    assert mid == pytest.approx(float(ramp_derivative(RAMP / 2, RAMP)), rel=1e-8)
    assert mid == pytest.approx(1.5 / RAMP, rel=1e-8)  # 12 s (1-s)^2 = 1.5 at s = 1/2


@pytest.mark.parametrize("phase", [0.0, 0.7])
def test_paddle_starts_from_rest(phase):
    args = dict(height=H, period=T, depth=D, phase=phase, ramp_time=RAMP)
    assert float(paddle_position(0.0, **args)) == 0.0
    assert float(paddle_velocity(0.0, **args)) == 0.0
    # without the ramp, a nonzero phase would start the paddle moving
    assert abs(float(paddle_velocity(0.0, **{**args, "ramp_time": 0.0}))) > 0.1


@pytest.mark.parametrize("order, phase", [(2, 0.0), (2, 1.1), (1, 0.3)])
def test_paddle_velocity_and_acceleration_are_derivatives(order, phase):
    args = dict(height=H, period=T, depth=D, order=order, phase=phase, ramp_time=RAMP)
    omega = 2 * np.pi / T
    t = np.random.default_rng(5).uniform(1e-3, 3 * RAMP, 400)
    dt = 1e-5
    fd_v = (paddle_position(t + dt, **args) - paddle_position(t - dt, **args)) / (2 * dt)
    fd_a = (paddle_velocity(t + dt, **args) - paddle_velocity(t - dt, **args)) / (2 * dt)
    # X = F S with |F^(n)| <= 4^n / RAMP^n (n <= 4) and |S^(n)| <= 2^n omega^n (a1 + a2), a1 + a2 <= H,
    # so by Leibniz |X'''| <= (2 omega + 4/RAMP)^3 H and |X''''| <= (2 omega + 4/RAMP)^4 H
    third = (2 * omega + 4 / RAMP) ** 3 * H
    tol_v = 2 * (dt**2 / 6 * third + 2 * EPS * H / dt)
    tol_a = 2 * (dt**2 / 6 * third * (2 * omega + 4 / RAMP) + 2 * EPS * H * omega / dt)
    # F'' jumps at t = 0 and F''' at t = RAMP: skip points whose stencil straddles them
    keep = np.abs(t - RAMP) > dt
    np.testing.assert_array_less(np.abs(fd_v - paddle_velocity(t, **args))[keep], tol_v)
    np.testing.assert_array_less(np.abs(fd_a - paddle_acceleration(t, **args))[keep], tol_a)


def test_paddle_after_ramp_equals_madsen_law():
    k = wavenumber(T, D)
    s0 = float(stroke(H, k, D))
    a2 = float(madsen_second_harmonic_amplitude(H, k, D))
    omega = 2 * np.pi / T
    phase = 0.4
    t = np.linspace(RAMP, RAMP + 3 * T, 301)
    psi = omega * t + phase
    x_law = s0 / 2 * np.sin(psi) + a2 * np.sin(2 * psi)
    v_law = omega * (s0 / 2 * np.cos(psi) + 2 * a2 * np.cos(2 * psi))
    a_law = -omega**2 * (s0 / 2 * np.sin(psi) + 4 * a2 * np.sin(2 * psi))
    args = dict(height=H, period=T, depth=D, phase=phase, ramp_time=RAMP)
    np.testing.assert_allclose(paddle_position(t, **args), x_law, rtol=0, atol=1e-15)
    np.testing.assert_allclose(paddle_velocity(t, **args), v_law, rtol=0, atol=1e-15)
    np.testing.assert_allclose(paddle_acceleration(t, **args), a_law, rtol=0, atol=1e-14)
    # the unramped law (ramp_time = 0) is the same motion at all times
    np.testing.assert_allclose(paddle_position(t, H, T, D, phase=phase), x_law, rtol=0, atol=1e-15)
    # order 1 has no second harmonic
    np.testing.assert_allclose(paddle_position(t, H, T, D, order=1, phase=phase, ramp_time=RAMP),
                               s0 / 2 * np.sin(psi), rtol=0, atol=1e-15)
    # during the ramp, 0 <= F < 1 scales the law down pointwise
    t_in = np.linspace(0.05, 0.95 * RAMP, 97)
    psi_in = omega * t_in + phase
    law_in = s0 / 2 * np.sin(psi_in) + a2 * np.sin(2 * psi_in)
    ramped = paddle_position(t_in, **args)
    assert np.all(np.abs(ramped) <= np.abs(law_in))
    np.testing.assert_allclose(ramped, ramp(t_in, RAMP) * law_in, rtol=1e-14, atol=1e-17)


@pytest.mark.parametrize("ramp_time", [0.0, 0.3, RAMP, 3.7])
def test_ramp_state_is_the_array_functions_at_one_time_to_the_last_bit(ramp_time):
    """What the solvers call several times a step, against ramp and its derivatives
    called on one time (the array path itself may differ by an ulp: numpy's vectorised
    power), over the ramp, both ends, before and after it; and bad ramp times refused."""
    from references.piston import ramp_second_derivative, ramp_state

    rng = np.random.default_rng(7)
    span = max(ramp_time, 1.0)
    ts = np.concatenate([rng.uniform(-0.5 * span, 2.0 * span, 3000),
                         [0.0, ramp_time, ramp_time * (1 - 1e-16), 1e-300, -1e-300]])
    for t in ts:
        want = (float(ramp(t, ramp_time)), float(ramp_derivative(t, ramp_time)),
                float(ramp_second_derivative(t, ramp_time)))
        assert ramp_state(t, ramp_time) == want, t
    with pytest.raises(ValueError, match="ramp_time"):
        ramp_state(1.0, -1.0)
    with pytest.raises(ValueError, match="ramp_time"):
        ramp_state(1.0, float("nan"))
