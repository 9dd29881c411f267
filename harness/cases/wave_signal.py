"""Wave-signal analysis of the wavemaker's probe series.

What only a periodic wave at a fixed point needs, beside the generic norms and fits
of :mod:`harness.metrics` (whose input checks it shares). Pure numpy, no I/O:

* :func:`amplitude_phase` -- amplitude ratio and phase lag of a periodic signal
  against its reference, by harmonic least squares.
* :func:`period_mean` -- the running one-period mean of a sampled series, which
  removes a periodic wave and its harmonics and keeps what is slower (a mean
  current, a seiche); :func:`l1_relative_wave_band` is eq. (22) with the
  slow part of the error taken out.
* :func:`incident_reflected` -- the incident and reflected first harmonics at a
  point from the elevation and the horizontal velocity there (linear theory).

:mod:`harness.cases.wave_probes` turns these into the probe norms of a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..metrics import float_arrays, l1_relative, pairwise_valid

__all__ = [
    "AmplitudePhase",
    "IncidentReflected",
    "amplitude_phase",
    "incident_reflected",
    "l1_relative_wave_band",
    "period_mean",
]


# --------------------------------------------------------------------------
# amplitude and phase of a periodic signal
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class AmplitudePhase:
    """First-harmonic comparison of a periodic signal with its reference.

    ``amplitude_ratio`` = A_signal / A_reference of the first harmonics;
    ``phase_lag`` in seconds, in ``(-period/2, period/2]``, positive when the
    signal lags (its crests arrive later); ``phase_lag_rad`` the same in
    radians. ``mean_*`` are the fitted constant terms.
    """

    amplitude_ratio: float
    phase_lag: float
    phase_lag_rad: float
    amplitude_signal: float
    amplitude_reference: float
    mean_signal: float
    mean_reference: float
    period: float


def amplitude_phase(t, signal, reference, period: float,
                    second_harmonic: bool = True) -> AmplitudePhase:
    """Amplitude ratio and phase lag by harmonic least squares.

    Both series are fitted to ``a0 + a1 cos(w t) + b1 sin(w t)`` (plus
    ``a2 cos(2 w t) + b2 sin(2 w t)`` when ``second_harmonic``; a second-order
    Stokes wave has one) with ``w = 2 pi / period``. The first harmonic is
    ``A cos(w t - phi)`` with ``A = hypot(a1, b1)``, ``phi = atan2(b1, a1)``; a
    signal equal to the reference delayed by ``d`` has ``phi_s = phi_r + w d``,
    so ``phase_lag = (phi_s - phi_r) / w``. Samples where any of the three
    arrays is NaN are dropped. Fit over whole periods for the cleanest result.
    """
    period = float(period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"'period' = {period!r} must be positive and finite")
    names = ("t", "signal", "reference")
    arrays = float_arrays(names, (t, signal, reference))
    if arrays[0].ndim != 1:
        raise ValueError("'t', 'signal' and 'reference' must be one-dimensional")
    t, s, ref = pairwise_valid(names, arrays)
    for name, a in zip(names, (t, s, ref)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"'{name}' contains infinite values")
    omega = 2.0 * math.pi / period
    cols = [np.ones_like(t), np.cos(omega * t), np.sin(omega * t)]
    if second_harmonic:
        cols += [np.cos(2 * omega * t), np.sin(2 * omega * t)]
    a = np.column_stack(cols)
    if t.size < a.shape[1]:
        raise ValueError(
            f"need at least {a.shape[1]} valid samples for the harmonic fit, got {t.size}"
        )
    coef, _, rank, _ = np.linalg.lstsq(a, np.column_stack([s, ref]), rcond=None)
    if rank < a.shape[1]:
        raise ValueError(
            "the samples do not determine the harmonics (too short a time span "
            "or sampling aliased with the period)"
        )
    (m_s, a1_s, b1_s), (m_r, a1_r, b1_r) = coef[:3, 0], coef[:3, 1]
    amp_s, amp_r = math.hypot(a1_s, b1_s), math.hypot(a1_r, b1_r)
    if amp_r == 0.0:
        raise ValueError("the reference has no first harmonic; the ratio is undefined")
    if amp_s == 0.0:
        lag_rad = math.nan
    else:
        dphi = math.atan2(b1_s, a1_s) - math.atan2(b1_r, a1_r)
        lag_rad = -((-dphi + math.pi) % (2.0 * math.pi) - math.pi)  # in (-pi, pi]
    return AmplitudePhase(
        amplitude_ratio=amp_s / amp_r,
        phase_lag=lag_rad / omega,
        phase_lag_rad=lag_rad,
        amplitude_signal=amp_s,
        amplitude_reference=amp_r,
        mean_signal=float(m_s),
        mean_reference=float(m_r),
        period=period,
    )


# --------------------------------------------------------------------------
# the slow part of a wave signal
# --------------------------------------------------------------------------

def period_mean(t, y, period: float) -> np.ndarray:
    """Centred running mean of ``y`` over one ``period`` (uniform samples ``t``).

    The window holds the ``n + 1`` samples from ``t - period/2`` to ``t + period/2``
    (``n = period / dt``, an even whole number) with half weights at its two ends,
    i.e. the trapezoidal mean over one period: it is exactly zero for ``cos`` and
    ``sin`` of the period and of its harmonics, and leaves a constant or a slow
    variation (a return current, a seiche of the closed flume) nearly unchanged.
    Within half a period of either end of the series there is no whole window;
    there the value of the nearest whole window is held (a slow signal barely
    changes over half a period, and a one-sided mean would let the wave leak in).
    NaN samples are left out of every window (a window with none left gives NaN).
    """
    period = float(period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"'period' = {period!r} must be positive and finite")
    names = ("t", "y")
    t, y = float_arrays(names, (t, y))
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError("'t' and 'y' must be one-dimensional and of the same length")
    if t.size < 2:
        raise ValueError("need at least two samples for a running mean")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not (step > 0.0) or np.max(np.abs(dt - step)) > 1e-6 * step:
        raise ValueError("'t' must be uniformly spaced and increasing")
    n = period / step
    if abs(n - round(n)) > 1e-6 * max(n, 1.0) or round(n) < 2 or round(n) % 2:
        raise ValueError(f"'period' = {period:g} must be an even whole number of "
                         f"sample intervals ({step:g})")
    n = int(round(n))
    if t.size < n + 1:
        raise ValueError(f"the series ({t.size} samples) is shorter than one period "
                         f"({n + 1} samples)")
    kernel = np.ones(n + 1)
    kernel[0] = kernel[-1] = 0.5
    valid = np.isfinite(y)
    num = np.convolve(np.where(valid, y, 0.0), kernel, mode="valid")
    den = np.convolve(valid.astype(float), kernel, mode="valid")
    with np.errstate(invalid="ignore", divide="ignore"):
        whole = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.nan)
    half = n // 2
    return np.concatenate([np.full(half, whole[0]), whole, np.full(half, whole[-1])])


def l1_relative_wave_band(t, ref, num, period: float, select=None) -> float:
    """Eq. (22) without the slow part of the error.

    The error ``e = num - ref`` loses its running one-period mean
    (:func:`period_mean`, taken over the whole series so that the window's first
    samples see the half-period before it), and ``sum |e - mean_T(e)| / sum |ref|``
    is taken over the samples ``select`` (a boolean mask; all when None). What is
    left is the error in the wave band: amplitude, phase and shape of the wave and
    its harmonics; what is taken out is a mean current, a seiche or a drift, which
    a closed flume has and Stokes theory does not.
    """
    names = ("t", "ref", "num")
    t, ref, num = float_arrays(names, (t, ref, num))
    if not (t.shape == ref.shape == num.shape):
        raise ValueError("'t', 'ref' and 'num' must have the same shape")
    err = num - ref
    slow = period_mean(t, err, period)
    mask = np.ones(t.shape, dtype=bool) if select is None else np.asarray(select, dtype=bool)
    if mask.shape != t.shape:
        raise ValueError("'select' must have the shape of 't'")
    return l1_relative(ref[mask], (num - slow)[mask])


# --------------------------------------------------------------------------
# incident and reflected waves at one point
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class IncidentReflected:
    """First-harmonic amplitudes (of the elevation) of the waves travelling in +x
    (``incident``) and -x (``reflected``) at one point, and ``reflection`` =
    reflected / incident."""

    incident: float
    reflected: float
    reflection: float


def incident_reflected(t, eta, u, period: float, transfer: float) -> IncidentReflected:
    """Split the first harmonic at a point into incident and reflected waves.

    Linear theory: a wave of elevation ``a cos(k x - w t)`` has horizontal velocity
    ``G a cos(k x - w t)`` at height z, ``G = w cosh(k z) / sinh(k d)``
    (``transfer``), and a wave travelling the other way has ``-G``. With the complex
    first harmonics ``E`` of ``eta`` and ``U`` of ``u`` (harmonic least squares
    with mean and second harmonic, as :func:`amplitude_phase`), the incident part is
    ``(E + U / G) / 2`` and the reflected part ``(E - U / G) / 2``. A velocity whose
    ratio to the elevation is off for another reason (a wrong vertical profile)
    shows up here as reflection too, so read it as an apparent reflection.
    Samples where any array is NaN are dropped.
    """
    period, transfer = float(period), float(transfer)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"'period' = {period!r} must be positive and finite")
    if not (math.isfinite(transfer) and transfer > 0.0):
        raise ValueError(f"'transfer' = {transfer!r} must be positive and finite")
    names = ("t", "eta", "u")
    t, eta, u = pairwise_valid(names, float_arrays(names, (t, eta, u)))
    omega = 2.0 * math.pi / period
    a = np.column_stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t),
                         np.cos(2 * omega * t), np.sin(2 * omega * t)])
    if t.size < a.shape[1]:
        raise ValueError(f"need at least {a.shape[1]} valid samples, got {t.size}")
    coef, _, rank, _ = np.linalg.lstsq(a, np.column_stack([eta, u]), rcond=None)
    if rank < a.shape[1]:
        raise ValueError("the samples do not determine the harmonics")
    e = complex(coef[1, 0], -coef[2, 0])
    v = complex(coef[1, 1], -coef[2, 1]) / transfer
    inc, ref = abs(e + v) / 2.0, abs(e - v) / 2.0
    return IncidentReflected(incident=inc, reflected=ref,
                             reflection=ref / inc if inc > 0.0 else math.nan)
