"""Tests of harness.cases.wave_signal: the wave-signal analysis of the wavemaker's probes.

Each function is checked on synthetic signals whose answer is known by construction
(a delayed, scaled copy; a wave plus a drift or a seiche; a partial standing wave).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness import metrics
from harness.cases import wave_signal
from harness.cases.wave_signal import (
    AmplitudePhase,
    amplitude_phase,
    incident_reflected,
    l1_relative_wave_band,
    period_mean,
)
from harness.metrics import l1_relative


def test_public_names_moved_out_of_metrics():
    for name in wave_signal.__all__:
        assert hasattr(wave_signal, name)
        assert not hasattr(metrics, name), f"{name} is wave-signal analysis, not a metric"


# --------------------------------------------------------------------------
# amplitude and phase
# --------------------------------------------------------------------------

def test_amplitude_phase_recovers_ratio_and_lag():
    period = 2.0
    omega = 2.0 * np.pi / period
    t = np.arange(0.0, 5 * period, 0.01)
    lag = 0.13

    def wave(tt, amp):  # second-order Stokes-like, with a mean offset
        return 0.02 + amp * np.cos(omega * tt + 0.4) + 0.2 * amp * np.cos(2 * omega * tt + 0.8)

    ref = wave(t, 0.5)
    sig = wave(t - lag, 0.5 * 0.87)
    res = amplitude_phase(t, sig, ref, period)
    assert isinstance(res, AmplitudePhase)
    assert res.amplitude_ratio == pytest.approx(0.87, rel=1e-10)
    assert res.phase_lag == pytest.approx(lag, abs=1e-10)
    assert res.phase_lag_rad == pytest.approx(omega * lag, abs=1e-10)
    assert res.amplitude_reference == pytest.approx(0.5, rel=1e-10)
    assert res.mean_reference == pytest.approx(0.02, abs=1e-10)
    # a signal that leads has a negative lag
    lead = amplitude_phase(t, wave(t + 0.3, 0.5), ref, period)
    assert lead.phase_lag == pytest.approx(-0.3, abs=1e-10)
    assert lead.amplitude_ratio == pytest.approx(1.0, rel=1e-10)


def test_amplitude_phase_lag_wraps_to_half_period():
    period = 1.0
    t = np.linspace(0.0, 4.0, 801)
    ref = np.sin(2 * np.pi * t)
    sig = np.sin(2 * np.pi * (t - 0.8))  # a lag of 0.8 T is a lead of 0.2 T
    res = amplitude_phase(t, sig, ref, period, second_harmonic=False)
    assert res.phase_lag == pytest.approx(-0.2, abs=1e-9)


def test_amplitude_phase_noise_and_nans():
    rng = np.random.default_rng(7)
    period = 2.0
    t = np.arange(0.0, 20.0, 0.01)
    ref = np.cos(np.pi * t)
    sig = 0.9 * np.cos(np.pi * (t - 0.05)) + rng.normal(0.0, 0.02, t.size)
    sig[::37] = np.nan
    res = amplitude_phase(t, sig, ref, period)
    assert res.amplitude_ratio == pytest.approx(0.9, abs=5e-3)
    assert res.phase_lag == pytest.approx(0.05, abs=5e-3)


def test_amplitude_phase_bad_inputs():
    t = np.linspace(0.0, 4.0, 401)
    ref = np.cos(np.pi * t)
    with pytest.raises(ValueError, match="period"):
        amplitude_phase(t, ref, ref, 0.0)
    with pytest.raises(ValueError, match="first harmonic"):
        amplitude_phase(t, ref, np.zeros_like(t), 2.0)
    with pytest.raises(ValueError, match="samples"):
        amplitude_phase(t[:3], ref[:3], ref[:3], 2.0)
    with pytest.raises(ValueError, match="shape"):
        amplitude_phase(t, ref[:10], ref, 2.0)


# --------------------------------------------------------------------------
# slow part of a wave signal
# --------------------------------------------------------------------------

def test_period_mean_removes_the_wave_and_its_harmonics_and_keeps_a_slow_signal():
    t = np.arange(0.0, 15.0 + 1e-9, 0.01)
    period = 2.0
    wave = np.cos(math.pi * t + 0.3) + 0.3 * np.sin(2 * math.pi * t) + 0.1 * np.cos(3 * math.pi * t)
    assert np.abs(period_mean(t, wave, period)).max() < 1e-14
    # a linear drift is kept exactly (the trapezoidal window is symmetric) away from the ends
    drift = -0.02 + 0.001 * t
    m = period_mean(t, wave + drift, period)
    assert np.abs(m[100:-100] - drift[100:-100]).max() < 1e-14
    # within half a period of the ends, the nearest whole window's value is held
    assert np.all(m[:100] == m[100]) and np.all(m[-100:] == m[-101])
    # a seiche of 12 s loses only its curvature over one period: 1 - sinc-like factor
    slow = 0.01 * np.sin(2 * math.pi * t / 12.0)
    ms = period_mean(t, slow, period)[100:-100]
    w = 2 * math.pi / 12.0
    # trapezoidal mean of sin over [t - 1, t + 1]: ~ sin(w t) * sin(w) / w
    assert np.allclose(ms, slow[100:-100] * math.sin(w) / w, atol=2e-6)


def test_period_mean_skips_nan_and_rejects_bad_sampling():
    t = np.arange(0.0, 6.0 + 1e-9, 0.1)
    y = np.full(t.size, 2.0)
    y[10] = np.nan
    assert np.allclose(period_mean(t, y, 1.0), 2.0)
    with pytest.raises(ValueError, match="even whole number"):
        period_mean(t, y, 1.05)
    with pytest.raises(ValueError, match="uniformly spaced"):
        period_mean(np.r_[t[:5], t[6:]], np.r_[y[:5], y[6:]], 1.0)
    with pytest.raises(ValueError, match="shorter than one period"):
        period_mean(t[:5], y[:5], 1.0)
    with pytest.raises(ValueError, match="positive"):
        period_mean(t, y, -1.0)


def test_l1_wave_band_drops_a_return_current_and_keeps_amplitude_and_phase_errors():
    t = np.arange(0.0, 15.0 + 1e-9, 0.01)
    sel = t >= 5.0
    ref = 0.2 * np.cos(math.pi * t) + 0.03 * np.cos(2 * math.pi * t)
    current = -0.017
    # a pure return current: eq. (22) sees it, the wave band does not
    assert l1_relative(ref[sel], ref[sel] + current) > 0.1
    assert l1_relative_wave_band(t, ref, ref + current, 2.0, select=sel) < 1e-14
    # a wave 10 % low and 0.05 s late is all wave band: both norms agree
    late = 0.9 * (0.2 * np.cos(math.pi * (t - 0.05)) + 0.03 * np.cos(2 * math.pi * (t - 0.05)))
    full = l1_relative(ref[sel], late[sel])
    assert l1_relative_wave_band(t, ref, late, 2.0, select=sel) == pytest.approx(full, rel=1e-12)
    # both together: the wave band recovers the wave-only error
    assert l1_relative_wave_band(t, ref, late + current, 2.0, select=sel) == pytest.approx(
        full, rel=1e-12)


def test_incident_reflected_recovers_a_partial_standing_wave():
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    omega, kx, gain = math.pi, 1.37 * 6.0, 1.9
    a, r, phi = 0.075, 0.06, 0.8
    inc = a * np.cos(kx - omega * t)
    refl = r * a * np.cos(kx + omega * t + phi)
    # a mean current and a second harmonic change neither amplitude
    eta = inc + refl + 0.01 * np.cos(2 * (kx - omega * t))
    u = gain * (inc - refl) - 0.02 + 0.05 * np.sin(2 * omega * t)
    res = incident_reflected(t, eta, u, 2.0, gain)
    assert res.incident == pytest.approx(a, rel=1e-10)
    assert res.reflected == pytest.approx(r * a, rel=1e-9)
    assert res.reflection == pytest.approx(r, rel=1e-9)
    # a progressive wave has none; with the velocity's gain wrong it reads as reflection
    assert incident_reflected(t, inc, gain * inc, 2.0, gain).reflection < 1e-12
    assert incident_reflected(t, inc, 0.9 * gain * inc, 2.0, gain).reflection == pytest.approx(
        0.1 / 1.9, rel=1e-9)
    with pytest.raises(ValueError, match="transfer"):
        incident_reflected(t, eta, u, 2.0, 0.0)
