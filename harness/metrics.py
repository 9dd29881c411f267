"""Verification metrics: error norms, observed orders, grid convergence indices.

Pure numpy/scipy, no I/O. Every result with more than one number is a frozen
dataclass. The formulas and their check values are written out in
``docs/conventions.md`` ("Verification metrics"):

* :func:`l1_relative` -- the paper's eq. (22),
  ``L1 = sum |V_ref - V_num| / sum |V_ref|`` with absolute values in the
  denominator (the signed sum of an oscillating velocity is near zero).
* :func:`fit_order` -- least-squares slope of ``ln E = ln C + p ln h`` with its
  standard error and a Student-t confidence interval.
* :func:`three_grid` -- Roache's observed order, Richardson extrapolation and
  grid convergence index (GCI) for three grids with a constant ratio ``r``;
  :func:`gci_two_grid` for two grids and an assumed order.
* :func:`cost_exponent` -- the exponent ``a`` of ``time ~ N^a``.
* :func:`l1_difference`, :func:`l1_speed_difference`, :func:`pressure_l1_difference`
  -- code-to-code differences: two solutions of the same problem compared with each
  other, normalised as eq. (22) against theory (the same denominator), so a
  difference reads on the scale of each code's error; :func:`resample_onto` puts
  two time series on common sample times first.

The analysis of a wave signal at a probe (harmonic amplitude and phase, the
running one-period mean, the incident/reflected split) lives beside the
wavemaker's probes, in :mod:`harness.cases.wave_signal`.

Missing samples (NaN) are ignored pairwise by the error norms: a sample counts
only when every array involved has a value there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "OrderFit",
    "ThreeGrid",
    "cost_exponent",
    "fit_order",
    "float_arrays",
    "gci_two_grid",
    "l1_difference",
    "l1_relative",
    "l1_speed",
    "l1_speed_difference",
    "linf_peak_decay",
    "pairwise_valid",
    "pressure_l1",
    "pressure_l1_difference",
    "resample_onto",
    "three_grid",
]

#: Roache's safety factor for three grids with an observed order.
FS_THREE_GRID = 1.25
#: Roache's safety factor for two grids with an assumed order.
FS_TWO_GRID = 3.0


# --------------------------------------------------------------------------
# error norms
# --------------------------------------------------------------------------

def float_arrays(names: tuple[str, ...], arrays: tuple[object, ...]) -> list[np.ndarray]:
    """``arrays`` as float arrays broadcast to one shape; a ValueError names the
    argument (from ``names``) that is not numeric, or every shape when they clash."""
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


def pairwise_valid(names: tuple[str, ...], arrays: list[np.ndarray]) -> list[np.ndarray]:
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
    ref, num = pairwise_valid(names, float_arrays(names, (ref, num)))
    return _ratio(np.sum(np.abs(ref - num)), np.sum(np.abs(ref)), "l1_relative")


def l1_speed(u_ref, w_ref, u, w) -> float:
    """Relative L1 error of the 2-D velocity vector.

    ``sum_i |v_i - v_ref,i| / sum_i |v_ref,i|`` with ``v = (u, w)`` and ``|.|``
    the Euclidean norm of the vector *difference* (not the difference of the
    speeds, which would miss a rotated velocity of the right magnitude).
    Samples where any of the four arrays is NaN are ignored.
    """
    names = ("u_ref", "w_ref", "u", "w")
    u_ref, w_ref, u, w = pairwise_valid(names, float_arrays(names, (u_ref, w_ref, u, w)))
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
    u, w = pairwise_valid(names, float_arrays(names, (u, w)))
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
    p_ref, p = pairwise_valid(names, float_arrays(names, (p_ref, p)))
    dref = p_ref - np.mean(p_ref)
    dnum = p - np.mean(p)
    return _ratio(np.sum(np.abs(dnum - dref)), np.sum(np.abs(dref)), "pressure_l1")


# --------------------------------------------------------------------------
# code-to-code differences
# --------------------------------------------------------------------------

def l1_difference(ref, a, b) -> float:
    """Code-to-code L1 difference normalised as eq. (22): ``sum |b - a| / sum |ref|``.

    ``a`` and ``b`` are two solutions at the same samples, ``ref`` the analytical
    reference there; the sums run over the samples where none of the three is NaN,
    so ``l1_difference(ref, ref, b) == l1_relative(ref, b)`` and the triangle
    inequality ``|L1(a) - L1(b)| <= diff <= L1(a) + L1(b)`` holds. Raises ValueError
    as :func:`l1_relative` does.
    """
    names = ("ref", "a", "b")
    ref, a, b = pairwise_valid(names, float_arrays(names, (ref, a, b)))
    return _ratio(np.sum(np.abs(b - a)), np.sum(np.abs(ref)), "l1_difference")


def l1_speed_difference(u_ref, w_ref, ua, wa, ub, wb) -> float:
    """``sum |v_b - v_a| / sum |v_ref|`` with the Euclidean norm of the vector
    difference (the code-to-code form of :func:`l1_speed`)."""
    names = ("u_ref", "w_ref", "ua", "wa", "ub", "wb")
    u_ref, w_ref, ua, wa, ub, wb = pairwise_valid(
        names, float_arrays(names, (u_ref, w_ref, ua, wa, ub, wb)))
    return _ratio(np.sum(np.hypot(ub - ua, wb - wa)), np.sum(np.hypot(u_ref, w_ref)),
                  "l1_speed_difference")


def pressure_l1_difference(p_ref, pa, pb) -> float:
    """``sum |(p_b - mean p_b) - (p_a - mean p_a)| / sum |p_ref - mean p_ref|`` (the
    code-to-code form of :func:`pressure_l1`: each mean removed first)."""
    names = ("p_ref", "pa", "pb")
    p_ref, pa, pb = pairwise_valid(names, float_arrays(names, (p_ref, pa, pb)))
    da, db = pa - np.mean(pa), pb - np.mean(pb)
    return _ratio(np.sum(np.abs(db - da)), np.sum(np.abs(p_ref - np.mean(p_ref))),
                  "pressure_l1_difference")


#: sample times closer than this (relative to the sampling interval) are the same time
SAME_TIME_RTOL = 1e-6


def resample_onto(t, t_b, b) -> tuple[np.ndarray, np.ndarray, bool]:
    """A series ``b`` sampled at ``t_b``, at the times ``t``: ``(inside, values,
    interpolated)``.

    ``inside`` marks the times of ``t`` within the span of ``t_b``; ``values`` are
    ``b`` at ``t[inside]``. When each of those times is also a time of ``t_b``
    (within :data:`SAME_TIME_RTOL` of ``t``'s sampling interval) the samples are
    taken as they are (``interpolated`` False); otherwise ``b`` is interpolated
    linearly between its neighbouring samples (``interpolated`` True; a NaN sample
    that is used gives NaN). Raises ValueError for times and values of different
    lengths, times that do not increase, or series that do not overlap.
    """
    t, t_b, b = (np.asarray(v, dtype=float) for v in (t, t_b, b))
    if t_b.ndim != 1 or t_b.shape != b.shape:
        raise ValueError(f"{b.size} values for {t_b.size} sample times")
    for name, tt in (("t", t), ("t_b", t_b)):
        if tt.ndim != 1 or tt.size == 0:
            raise ValueError(f"'{name}' must be a non-empty one-dimensional array")
        if np.any(np.diff(tt) <= 0):
            raise ValueError(f"'{name}': sample times must increase")
    step = float(np.min(np.diff(t))) if t.size > 1 else 1.0
    tol = SAME_TIME_RTOL * step
    inside = (t >= t_b[0] - tol) & (t <= t_b[-1] + tol)
    if not inside.any():
        raise ValueError(f"the series do not overlap in time ({t[0]:g}..{t[-1]:g} s "
                         f"against {t_b[0]:g}..{t_b[-1]:g} s)")
    tt = t[inside]
    j = np.clip(np.searchsorted(t_b, tt), 0, t_b.size - 1)
    jl = np.clip(j - 1, 0, t_b.size - 1)
    near = np.where(np.abs(t_b[jl] - tt) < np.abs(t_b[j] - tt), jl, j)
    if np.all(np.abs(t_b[near] - tt) <= tol):
        return inside, b[near], False
    if t_b.size == 1:
        raise ValueError("one sample cannot be interpolated onto other times")
    hi = np.clip(np.searchsorted(t_b, tt, side="right"), 1, t_b.size - 1)
    lo = hi - 1
    f = np.clip((tt - t_b[lo]) / (t_b[hi] - t_b[lo]), 0.0, 1.0)
    vals = b[lo] + f * (b[hi] - b[lo])
    vals = np.where(f == 0.0, b[lo], np.where(f == 1.0, b[hi], vals))
    return inside, vals, True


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
