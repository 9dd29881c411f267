"""Verification metrics: error norms, observed orders, grid convergence indices.

Pure numpy/scipy, no I/O. Every result with more than one number is a frozen
dataclass. The formulas follow ``REFERENCES.md`` ("Verification metrics"):

* :func:`l1_relative` -- the paper's eq. (22),
  ``L1 = sum |V_ref - V_num| / sum |V_ref|`` with absolute values in the
  denominator (the signed sum of an oscillating velocity is near zero).
* :func:`fit_order` -- least-squares slope of ``ln E = ln C + p ln h`` with its
  standard error and a Student-t confidence interval.
* :func:`three_grid` -- Roache's observed order, Richardson extrapolation and
  grid convergence index (GCI) for three grids with a constant ratio ``r``;
  :func:`gci_two_grid` for two grids and an assumed order.
* :func:`cost_exponent` -- the exponent ``a`` of ``time ~ N^a``.
* :func:`amplitude_phase` -- amplitude ratio and phase lag of a periodic signal
  against its reference, by harmonic least squares.
* :func:`period_mean` -- the running one-period mean of a sampled series, which
  removes a periodic wave and its harmonics and keeps what is slower (a mean
  current, a seiche); :func:`l1_relative_wave_band` is eq. (22) with the
  slow part of the error taken out.
* :func:`incident_reflected` -- the incident and reflected first harmonics at a
  point from the elevation and the horizontal velocity there (linear theory).

Missing samples (NaN) are ignored pairwise by the error norms: a sample counts
only when every array involved has a value there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "AmplitudePhase",
    "OrderFit",
    "ThreeGrid",
    "amplitude_phase",
    "cost_exponent",
    "fit_order",
    "incident_reflected",
    "IncidentReflected",
    "gci_two_grid",
    "l1_relative",
    "l1_relative_wave_band",
    "l1_speed",
    "linf_peak_decay",
    "period_mean",
    "pressure_l1",
    "three_grid",
]

#: Roache's safety factor for three grids with an observed order.
FS_THREE_GRID = 1.25
#: Roache's safety factor for two grids with an assumed order.
FS_TWO_GRID = 3.0


# --------------------------------------------------------------------------
# error norms
# --------------------------------------------------------------------------

def _as_float_arrays(names: tuple[str, ...], arrays: tuple[object, ...]) -> list[np.ndarray]:
    out = []
    for name, a in zip(names, arrays):
        try:
            out.append(np.asarray(a, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"'{name}' is not a numeric array") from None
    try:
        return list(np.broadcast_arrays(*out))
    except ValueError:
        shapes = ", ".join(f"{n}{a.shape}" for n, a in zip(names, out))
        raise ValueError(f"array shapes do not match: {shapes}") from None


def _pairwise_valid(names: tuple[str, ...], arrays: list[np.ndarray]) -> list[np.ndarray]:
    """Drop the samples where any array is NaN; return the 1-D remainders.

    Raises ValueError when no sample with finite values in every array remains.
    Infinite values are kept (they are not missing data; a blown-up solution
    must not look accurate).
    """
    keep = np.ones(arrays[0].shape, dtype=bool)
    for a in arrays:
        keep &= ~np.isnan(a)
    kept = [a[keep] for a in arrays]
    finite = np.ones(kept[0].shape, dtype=bool)
    for a in kept:
        finite &= np.isfinite(a)
    if not finite.any():
        raise ValueError(
            f"no sample where all of {', '.join(names)} are finite; nothing to compare"
        )
    return kept


def _ratio(num: float, den: float, what: str) -> float:
    if not math.isfinite(den):
        raise ValueError(f"{what}: the reference is not finite")
    if den == 0.0:
        raise ValueError(f"{what}: the reference sum is zero, the relative error is undefined")
    return float(num / den)


def l1_relative(ref, num) -> float:
    """Relative L1 error of the paper's eq. (22).

    ``sum |ref - num| / sum |ref|`` over the samples where neither array is NaN.
    An infinite ``num`` gives ``inf``. Raises ValueError when the reference sum
    is zero or when no pair of finite values exists.
    """
    names = ("ref", "num")
    ref, num = _pairwise_valid(names, _as_float_arrays(names, (ref, num)))
    return _ratio(np.sum(np.abs(ref - num)), np.sum(np.abs(ref)), "l1_relative")


def l1_speed(u_ref, w_ref, u, w) -> float:
    """Relative L1 error of the 2-D velocity vector.

    ``sum_i |v_i - v_ref,i| / sum_i |v_ref,i|`` with ``v = (u, w)`` and ``|.|``
    the Euclidean norm of the vector *difference* (not the difference of the
    speeds, which would miss a rotated velocity of the right magnitude).
    Samples where any of the four arrays is NaN are ignored.
    """
    names = ("u_ref", "w_ref", "u", "w")
    u_ref, w_ref, u, w = _pairwise_valid(names, _as_float_arrays(names, (u_ref, w_ref, u, w)))
    err = np.hypot(u - u_ref, w - w_ref)
    return _ratio(np.sum(err), np.sum(np.hypot(u_ref, w_ref)), "l1_speed")


def linf_peak_decay(u, w, peak_ref: float) -> float:
    """Relative error of the peak speed: ``| max |v| - peak_ref | / peak_ref``.

    ``max |v|`` is taken over the samples where neither ``u`` nor ``w`` is NaN;
    ``peak_ref`` is the analytical peak speed (for Taylor-Green
    ``U exp(-2 nu k^2 t)``) and must be positive and finite.
    """
    peak_ref = float(peak_ref)
    if not (math.isfinite(peak_ref) and peak_ref > 0.0):
        raise ValueError(f"'peak_ref' = {peak_ref!r} must be positive and finite")
    names = ("u", "w")
    u, w = _pairwise_valid(names, _as_float_arrays(names, (u, w)))
    peak = float(np.max(np.hypot(u, w)))
    return abs(peak - peak_ref) / peak_ref


def pressure_l1(p_ref, p) -> float:
    """Mean-removed relative L1 error of pressure.

    ``sum |(p - mean p) - (p_ref - mean p_ref)| / sum |p_ref - mean p_ref|``;
    a weakly-compressible pressure is defined only up to a constant (the
    background pressure), so both means are removed first. Means are taken over
    the samples where neither array is NaN.
    """
    names = ("p_ref", "p")
    p_ref, p = _pairwise_valid(names, _as_float_arrays(names, (p_ref, p)))
    dref = p_ref - np.mean(p_ref)
    dnum = p - np.mean(p)
    return _ratio(np.sum(np.abs(dnum - dref)), np.sum(np.abs(dref)), "pressure_l1")


# --------------------------------------------------------------------------
# observed order by least squares
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class OrderFit:
    """Least-squares fit of ``ln y = ln C + p ln x``.

    ``order`` is the slope p, ``constant`` is C (so ``y ~ C x^p``), ``stderr``
    the standard error of p, ``[ci_low, ci_high]`` the two-sided interval of
    probability ``confidence`` from Student's t with ``n - 2`` degrees of
    freedom. With ``n = 2`` the slope is exact, ``stderr`` is NaN and the
    interval is infinite.
    """

    order: float
    constant: float
    stderr: float
    ci_low: float
    ci_high: float
    r_squared: float
    n: int
    confidence: float = 0.95

    def predict(self, x) -> np.ndarray:
        """The fitted ``C x^p``."""
        return self.constant * np.asarray(x, dtype=float) ** self.order


def _loglog_fit(x, y, xname: str, yname: str, confidence: float) -> OrderFit:
    if not (0.0 < float(confidence) < 1.0):
        raise ValueError(f"'confidence' = {confidence!r} must lie in (0, 1)")
    try:
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"'{xname}' and '{yname}' must be numeric sequences") from None
    if xa.ndim != 1 or ya.ndim != 1:
        raise ValueError(f"'{xname}' and '{yname}' must be one-dimensional")
    if xa.shape != ya.shape:
        raise ValueError(
            f"'{xname}' has {xa.size} values but '{yname}' has {ya.size}; they must match"
        )
    n = xa.size
    if n < 2:
        raise ValueError(f"need at least 2 points to fit an order, got {n}")
    for name, a in ((xname, xa), (yname, ya)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"'{name}' contains non-finite values: {a.tolist()}")
        if np.any(a <= 0.0):
            raise ValueError(
                f"'{name}' contains non-positive values: {a.tolist()} "
                "(a log-log fit needs positive values)"
            )
    lx, ly = np.log(xa), np.log(ya)
    if np.ptp(lx) == 0.0:
        raise ValueError(f"all '{xname}' values are equal ({xa[0]!r}); the slope is undefined")

    res = stats.linregress(lx, ly)
    slope, intercept = float(res.slope), float(res.intercept)
    if n == 2:
        se = math.nan
        lo, hi = -math.inf, math.inf
        r2 = 1.0
    else:
        # SE(p) = sqrt( (sum r^2 / (n - 2)) / sum (ln x_i - mean)^2 ), which is
        # what linregress reports; computed here explicitly so the formula is visible.
        resid = ly - (intercept + slope * lx)
        sxx = float(np.sum((lx - lx.mean()) ** 2))
        se = math.sqrt(float(np.sum(resid**2)) / (n - 2) / sxx)
        tq = float(stats.t.ppf(0.5 + 0.5 * float(confidence), n - 2))
        lo, hi = slope - tq * se, slope + tq * se
        r2 = float(res.rvalue) ** 2
    return OrderFit(
        order=slope,
        constant=math.exp(intercept),
        stderr=se,
        ci_low=lo,
        ci_high=hi,
        r_squared=r2,
        n=int(n),
        confidence=float(confidence),
    )


def fit_order(h, err, confidence: float = 0.95) -> OrderFit:
    """Observed order of convergence: least squares of ``ln E = ln C + p ln h``.

    ``h`` are the resolutions (e.g. particle spacings dp), ``err`` the error
    norms; both must be positive and finite (a diverged run has no error and is
    left out by the caller). Needs at least two distinct ``h``; three or more
    give a standard error and a confidence interval.
    """
    return _loglog_fit(h, err, "h", "err", confidence)


def cost_exponent(n_particles, seconds, confidence: float = 0.95) -> OrderFit:
    """Exponent ``a`` of ``seconds ~ C N^a``: the slope of ln t against ln N."""
    return _loglog_fit(n_particles, seconds, "n_particles", "seconds", confidence)


# --------------------------------------------------------------------------
# Roache's grid convergence index
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ThreeGrid:
    """Three-grid study (Roache) with constant refinement ratio ``r``.

    ``order`` is the observed order p, ``f_ext`` the Richardson extrapolate,
    ``gci_fine`` (GCI_12) and ``gci_coarse`` (GCI_23) are fractions (multiply
    by 100 for percent), ``asymptotic_ratio`` = GCI_23 / (r^p GCI_12) is near 1
    in the asymptotic range.
    """

    order: float
    f_ext: float
    gci_fine: float
    gci_coarse: float
    asymptotic_ratio: float
    r: float
    safety_factor: float = FS_THREE_GRID

    @property
    def p(self) -> float:
        return self.order


def _check_ratio(r: float) -> float:
    r = float(r)
    if not (math.isfinite(r) and r > 1.0):
        raise ValueError(f"refinement ratio r = {r!r} must be finite and greater than 1")
    return r


def _check_values(**values: float) -> None:
    for name, v in values.items():
        if not math.isfinite(float(v)):
            raise ValueError(f"'{name}' = {v!r} is not finite")


def three_grid(f_fine: float, f_medium: float, f_coarse: float, r: float) -> ThreeGrid:
    """Roache's three-grid GCI with a constant refinement ratio ``r > 1``.

    With ``f1, f2, f3`` the fine, medium and coarse values:
    ``p = ln((f3 - f2)/(f2 - f1)) / ln r``,
    ``f_ext = f1 + (f1 - f2)/(r^p - 1)``,
    ``GCI_12 = Fs |(f2 - f1)/f1| / (r^p - 1)``,
    ``GCI_23 = Fs |(f3 - f2)/f2| / (r^p - 1)``, ``Fs = 1.25``.

    Raises ValueError for oscillatory convergence (the differences change
    sign), for equal values (no observable order), and for monotonic
    divergence (differences that grow with refinement, p <= 0).
    """
    r = _check_ratio(r)
    _check_values(f_fine=f_fine, f_medium=f_medium, f_coarse=f_coarse)
    f1, f2, f3 = float(f_fine), float(f_medium), float(f_coarse)
    e21, e32 = f2 - f1, f3 - f2
    if e21 == 0.0:
        raise ValueError(
            f"fine and medium values are equal ({f1!r}); the observed order is undefined"
        )
    ratio = e32 / e21
    if ratio <= 0.0:
        raise ValueError(
            "oscillatory convergence: (f_coarse - f_medium)/(f_medium - f_fine) = "
            f"{ratio:.6g} <= 0 for f = ({f1!r}, {f2!r}, {f3!r}); Roache's GCI does not apply"
        )
    if ratio <= 1.0:
        raise ValueError(
            "no convergence: the difference between grids does not shrink with refinement "
            f"(ratio {ratio:.6g} <= 1, observed order <= 0) for f = ({f1!r}, {f2!r}, {f3!r})"
        )
    if f1 == 0.0 or f2 == 0.0:
        raise ValueError("the relative GCI is undefined when f_fine or f_medium is zero")
    p = math.log(ratio) / math.log(r)
    rp1 = ratio - 1.0  # r^p - 1, exact since r^p = ratio
    fs = FS_THREE_GRID
    gci12 = fs * abs(e21 / f1) / rp1
    gci23 = fs * abs(e32 / f2) / rp1
    return ThreeGrid(
        order=p,
        f_ext=f1 + (f1 - f2) / rp1,
        gci_fine=gci12,
        gci_coarse=gci23,
        asymptotic_ratio=gci23 / (ratio * gci12),
        r=r,
    )


def gci_two_grid(f1: float, f2: float, r: float, p_assumed: float) -> float:
    """Two-grid GCI with an assumed order: ``3.0 |(f2 - f1)/f1| / (r^p - 1)``.

    ``f1`` is the fine value, ``f2`` the coarse one; returns a fraction.
    """
    r = _check_ratio(r)
    _check_values(f1=f1, f2=f2, p_assumed=p_assumed)
    f1, f2, p = float(f1), float(f2), float(p_assumed)
    if p <= 0.0:
        raise ValueError(f"'p_assumed' = {p!r} must be positive")
    if f1 == 0.0:
        raise ValueError("the relative GCI is undefined when f1 is zero")
    return FS_TWO_GRID * abs((f2 - f1) / f1) / (r**p - 1.0)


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
    arrays = _as_float_arrays(names, (t, signal, reference))
    if arrays[0].ndim != 1:
        raise ValueError("'t', 'signal' and 'reference' must be one-dimensional")
    t, s, ref = _pairwise_valid(names, arrays)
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
    t, y = _as_float_arrays(names, (t, y))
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
    t, ref, num = _as_float_arrays(names, (t, ref, num))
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
    t, eta, u = _pairwise_valid(names, _as_float_arrays(names, (t, eta, u)))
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
