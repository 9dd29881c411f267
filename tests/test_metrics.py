"""Tests of harness.metrics against hand computations and published check values."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from harness import metrics
from harness.metrics import (
    OrderFit,
    ThreeGrid,
    cost_exponent,
    fit_order,
    gci_two_grid,
    l1_relative,
    l1_speed,
    linf_peak_decay,
    pressure_l1,
    three_grid,
)


# --------------------------------------------------------------------------
# L1 norms
# --------------------------------------------------------------------------

def test_l1_relative_hand_value():
    ref = np.array([1.0, -2.0, 3.0, -4.0])
    num = np.array([1.5, -2.0, 2.0, -3.0])
    # |diff| = 0.5, 0, 1, 1 -> 2.5 ; sum |ref| = 10
    assert l1_relative(ref, num) == pytest.approx(0.25, rel=1e-15)


def test_l1_relative_uses_absolute_denominator():
    # signed sum of the reference is zero; eq. (22) uses sum |ref|
    ref = np.array([1.0, -1.0, 1.0, -1.0])
    num = ref * 1.1
    assert l1_relative(ref, num) == pytest.approx(0.1, rel=1e-12)


def test_l1_of_phase_shifted_sinusoid_matches_analytic():
    # sum |sin(x + phi) - sin x| / sum |sin x| -> 2 |sin(phi / 2)| over whole periods
    n = 200_000
    x = np.linspace(0.0, 6.0 * np.pi, n, endpoint=False)
    for phi in (0.05, 0.3, 1.0, np.pi / 2):
        got = l1_relative(np.sin(x), np.sin(x + phi))
        assert got == pytest.approx(2.0 * abs(math.sin(phi / 2.0)), rel=1e-4)


def test_l1_relative_ignores_nan_pairwise():
    ref = np.array([1.0, np.nan, 2.0, 4.0])
    num = np.array([2.0, 5.0, np.nan, 4.0])
    # only samples 0 and 3 count: |1 - 2| + 0 over 1 + 4
    assert l1_relative(ref, num) == pytest.approx(0.2)


def test_l1_relative_infinite_solution_is_not_accurate():
    assert l1_relative([1.0, 2.0], [1.0, np.inf]) == math.inf


@pytest.mark.parametrize(
    "ref, num, match",
    [
        ([0.0, 0.0], [1.0, 2.0], "zero"),
        ([np.nan, 1.0], [1.0, np.nan], "finite"),
        ([np.nan, np.nan], [np.nan, np.nan], "finite"),
        ([1.0, 2.0, 3.0], [1.0, 2.0], "shape"),
    ],
)
def test_l1_relative_bad_inputs(ref, num, match):
    with pytest.raises(ValueError, match=match):
        l1_relative(ref, num)


def test_l1_speed_vector_difference():
    u_ref = np.array([1.0, 0.0])
    w_ref = np.array([0.0, 1.0])
    # the first sample is rotated by 90 degrees: same speed, vector error sqrt(2)
    u = np.array([0.0, 0.0])
    w = np.array([1.0, 1.0])
    assert l1_speed(u_ref, w_ref, u, w) == pytest.approx(math.sqrt(2.0) / 2.0)


def test_l1_speed_nan_pairwise_and_zero_reference():
    u_ref = np.array([3.0, np.nan, 0.0])
    w_ref = np.array([4.0, 1.0, 0.0])
    u = np.array([3.0, 1.0, 1.0])
    w = np.array([5.0, 1.0, 0.0])
    # samples 0 and 2: errors 1 and 1 over speeds 5 and 0
    assert l1_speed(u_ref, w_ref, u, w) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="zero"):
        l1_speed([0.0], [0.0], [1.0], [1.0])


def test_linf_peak_decay():
    u = np.array([0.3, -0.6, np.nan])
    w = np.array([0.4, 0.8, 5.0])
    # max |v| = 1.0 (the NaN sample is ignored)
    assert linf_peak_decay(u, w, 0.8) == pytest.approx(0.25)
    assert linf_peak_decay(u, w, 1.25) == pytest.approx(0.2)
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="peak_ref"):
            linf_peak_decay(u, w, bad)


def test_pressure_l1_removes_means():
    p_ref = np.array([1.0, -1.0, 2.0, -2.0])
    # a constant offset (background pressure) costs nothing
    assert pressure_l1(p_ref, p_ref + 1e5) == pytest.approx(0.0, abs=1e-12)
    p = p_ref * 1.5 + 7.0
    assert pressure_l1(p_ref, p) == pytest.approx(0.5)
    p_ref2 = np.array([10.0, 12.0, 14.0])  # deviations -2, 0, 2
    p2 = np.array([0.0, 3.0, 3.0])  # deviations -2, 1, 1
    assert pressure_l1(p_ref2, p2) == pytest.approx((0 + 1 + 1) / 4)
    with pytest.raises(ValueError, match="zero"):
        pressure_l1([5.0, 5.0], [1.0, 2.0])


# --------------------------------------------------------------------------
# fit_order
# --------------------------------------------------------------------------

def test_fit_order_exact_without_noise():
    h = np.array([0.04, 0.02, 0.01, 0.005])
    err = 3.7 * h**1.83
    fit = fit_order(h, err)
    assert isinstance(fit, OrderFit)
    assert fit.order == pytest.approx(1.83, rel=1e-12)
    assert fit.constant == pytest.approx(3.7, rel=1e-10)
    assert fit.stderr == pytest.approx(0.0, abs=1e-10)
    assert fit.ci_low == pytest.approx(1.83, abs=1e-9)
    assert fit.ci_high == pytest.approx(1.83, abs=1e-9)
    assert fit.r_squared == pytest.approx(1.0, abs=1e-12)
    assert fit.n == 4
    np.testing.assert_allclose(fit.predict(h), err, rtol=1e-10)


def test_fit_order_is_frozen():
    fit = fit_order([1.0, 0.5, 0.25], [1.0, 0.3, 0.1])
    with pytest.raises(dataclasses.FrozenInstanceError):
        fit.order = 2.0  # type: ignore[misc]


def test_fit_order_stderr_hand_computation():
    h = [0.1, 0.05, 0.025, 0.0125]
    err = [0.21, 0.048, 0.0135, 0.0031]
    x = [math.log(v) for v in h]
    y = [math.log(v) for v in err]
    n = len(x)
    mx, my = sum(x) / n, sum(y) / n
    sxx = sum((xi - mx) ** 2 for xi in x)
    sxy = sum((xi - mx) * (yi - my) for xi, yi in zip(x, y))
    p = sxy / sxx
    c = my - p * mx
    ssr = sum((yi - (c + p * xi)) ** 2 for xi, yi in zip(x, y))
    se = math.sqrt((ssr / (n - 2)) / sxx)
    fit = fit_order(h, err)
    assert fit.order == pytest.approx(p, rel=1e-12)
    assert fit.constant == pytest.approx(math.exp(c), rel=1e-12)
    assert fit.stderr == pytest.approx(se, rel=1e-10)
    assert fit.ci_low == pytest.approx(p - 4.302652729911275 * se, rel=1e-10)
    assert fit.ci_high == pytest.approx(p + 4.302652729911275 * se, rel=1e-10)
    sst = sum((yi - my) ** 2 for yi in y)
    assert fit.r_squared == pytest.approx(1.0 - ssr / sst, rel=1e-10)


@pytest.mark.parametrize("n, t975", [(3, 12.706), (4, 4.303), (5, 3.182)])
def test_fit_order_t_quantiles(n, t975):
    rng = np.random.default_rng(n)
    h = 0.1 / 2.0 ** np.arange(n)
    err = 2.0 * h**2 * np.exp(rng.normal(0.0, 0.1, n))
    fit = fit_order(h, err)
    assert fit.stderr > 0
    half = (fit.ci_high - fit.ci_low) / 2.0
    assert half / fit.stderr == pytest.approx(t975, abs=5e-4)
    assert (fit.ci_high + fit.ci_low) / 2.0 == pytest.approx(fit.order, abs=1e-12)


def test_fit_order_confidence_level():
    h = [0.1, 0.05, 0.025, 0.0125, 0.00625]
    err = [0.21, 0.048, 0.0135, 0.0031, 0.0009]
    f95 = fit_order(h, err)
    f99 = fit_order(h, err, confidence=0.99)
    assert (f99.ci_high - f99.order) / f99.stderr == pytest.approx(stats.t.ppf(0.995, 3))
    assert f99.ci_high > f95.ci_high and f99.ci_low < f95.ci_low
    with pytest.raises(ValueError, match="confidence"):
        fit_order(h, err, confidence=1.5)


def test_fit_order_two_points():
    fit = fit_order([0.02, 0.01], [8e-4, 2e-4])
    assert fit.order == pytest.approx(2.0, rel=1e-12)
    assert fit.constant == pytest.approx(2.0, rel=1e-10)
    assert math.isnan(fit.stderr)
    assert fit.ci_low == -math.inf and fit.ci_high == math.inf
    assert fit.n == 2


@pytest.mark.parametrize("n_points", [4, 6])
def test_fit_order_interval_coverage(n_points):
    # With Student's t the 95 % interval covers the true slope in 95 % of trials;
    # with n = 4 a normal quantile (1.96 instead of 4.30) would cover only ~ 80 %.
    trials, p_true, c_true, sigma = 2000, 1.7, 0.8, 0.15
    rng = np.random.default_rng(20240611 + n_points)
    h = 0.08 / 2.0 ** np.arange(n_points)
    covered = 0
    for _ in range(trials):
        err = c_true * h**p_true * np.exp(rng.normal(0.0, sigma, n_points))
        fit = fit_order(h, err)
        covered += fit.ci_low <= p_true <= fit.ci_high
    # binomial(2000, 0.95): sd = 0.0049; accept +- 4 sd
    sd = math.sqrt(0.95 * 0.05 / trials)
    assert abs(covered / trials - 0.95) < 4 * sd, covered / trials


@pytest.mark.parametrize(
    "h, err, match",
    [
        ([0.1, 0.05, 0.025], [0.1, 0.0, 0.01], "non-positive"),
        ([0.1, -0.05, 0.025], [0.1, 0.02, 0.01], "non-positive"),
        ([0.1, 0.05, 0.025], [0.1, np.nan, 0.01], "non-finite"),
        ([0.1, 0.05, np.inf], [0.1, 0.02, 0.01], "non-finite"),
        ([0.1, 0.05], [0.1, 0.02, 0.01], "match"),
        ([0.1], [0.1], "at least 2"),
        ([0.1, 0.1, 0.1], [0.1, 0.2, 0.3], "equal"),
    ],
)
def test_fit_order_bad_inputs(h, err, match):
    with pytest.raises(ValueError, match=match):
        fit_order(h, err)


def test_cost_exponent():
    n = np.array([1e3, 4e3, 1.6e4, 6.4e4])
    t = 2e-6 * n**1.15
    fit = cost_exponent(n, t)
    assert fit.order == pytest.approx(1.15, rel=1e-12)
    assert fit.constant == pytest.approx(2e-6, rel=1e-9)
    with pytest.raises(ValueError, match="seconds"):
        cost_exponent(n, [1.0, 2.0, 0.0, 3.0])


# --------------------------------------------------------------------------
# grid convergence index
# --------------------------------------------------------------------------

def test_three_grid_nparc_check_values():
    g = three_grid(0.97050, 0.96854, 0.96178, 2.0)
    assert isinstance(g, ThreeGrid)
    assert round(g.order, 5) == 1.78617
    assert g.p == g.order
    assert round(g.f_ext, 6) == 0.971300
    assert round(100 * g.gci_fine, 5) == 0.10308
    assert round(100 * g.gci_coarse, 5) == 0.35625
    assert round(g.asymptotic_ratio, 4) == 1.0020
    assert g.r == 2.0


def test_three_grid_recovers_exact_power_law():
    # f(h) = f0 + a h^p sampled at h, 2h, 4h
    f0, a, p, h = 1.5, 0.3, 2.0, 0.1
    f = [f0 + a * (k * h) ** p for k in (1, 2, 4)]
    g = three_grid(*f, r=2.0)
    assert g.order == pytest.approx(p, rel=1e-10)
    assert g.f_ext == pytest.approx(f0, rel=1e-12)
    assert g.asymptotic_ratio == pytest.approx(f[0] / f[1], rel=1e-10)


@pytest.mark.parametrize(
    "f, r, match",
    [
        ((1.00, 1.01, 1.00), 2.0, "oscillatory"),
        ((1.00, 0.99, 1.02), 2.0, "oscillatory"),
        ((1.00, 1.00, 1.02), 2.0, "equal"),
        ((1.00, 1.01, 1.01), 2.0, "oscillatory"),
        ((1.00, 1.04, 1.06), 2.0, "no convergence"),
        ((1.00, 1.01, 1.04), 1.0, "greater than 1"),
        ((1.00, np.nan, 1.04), 2.0, "not finite"),
    ],
)
def test_three_grid_bad_inputs(f, r, match):
    with pytest.raises(ValueError, match=match):
        three_grid(*f, r)


def test_gci_two_grid():
    # 3.0 |(f2 - f1)/f1| / (r^p - 1) = 3 * 0.02 / 3 = 0.02
    assert gci_two_grid(1.0, 1.02, 2.0, 2.0) == pytest.approx(0.02)
    # consistent with the three-grid GCI up to the safety factors
    g = three_grid(0.97050, 0.96854, 0.96178, 2.0)
    two = gci_two_grid(0.97050, 0.96854, 2.0, g.order)
    assert two == pytest.approx(g.gci_fine * 3.0 / 1.25, rel=1e-12)
    with pytest.raises(ValueError, match="p_assumed"):
        gci_two_grid(1.0, 1.02, 2.0, 0.0)
    with pytest.raises(ValueError, match="r ="):
        gci_two_grid(1.0, 1.02, 0.5, 2.0)


def test_public_names():
    for name in metrics.__all__:
        assert hasattr(metrics, name)
