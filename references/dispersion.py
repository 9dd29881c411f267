"""Linear dispersion relation of surface gravity waves in water of finite depth.

    omega^2 = g k tanh(k d)          (Dean & Dalrymple 1991, eq. 4.29)

Written in the dimensionless form x tanh(x) = y with x = k d and
y = omega^2 d / g, the equation has exactly one positive root for every y > 0
(x tanh x increases strictly from 0 to infinity). The root is found with a
Newton iteration started from the explicit approximation of Fenton & McKee
(1990), x0 = y / tanh(y^(3/4))^(2/3), which is within a few per cent of the
root everywhere; each step is kept inside the bracket [lo, hi] below and falls
back to bisection should Newton ever leave it, so convergence is guaranteed.

Bracket: tanh x <= 1 and tanh x <= x give x >= max(y, sqrt(y)); tanh x >= x/(1 + x)
gives x^2 / (1 + x) <= y, i.e. x <= (y + sqrt(y^2 + 4 y)) / 2 <= y + sqrt(y).
"""

from __future__ import annotations

import numpy as np

__all__ = ["wavenumber", "wavelength", "angular_frequency"]

_REL_TOL = 1e-15     # Newton stops once a step is below this fraction of x
_MAX_ITER = 100


def _checked(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array; raise ValueError unless all entries are positive and finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if arr.size == 0:
        raise ValueError(f"{name} must be positive and finite, got an empty array")
    bad = ~(np.isfinite(arr) & (arr > 0.0))
    if np.any(bad):
        if arr.ndim == 0:
            shown = repr(value)
        else:
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            shown = f"{float(arr[index])!r} at index {index}"
        raise ValueError(f"{name} must be positive and finite, got {shown}")
    return arr


def _solve_x_tanh_x(y: np.ndarray) -> np.ndarray:
    """Positive root x of x tanh(x) = y for each entry of y > 0 (safeguarded Newton)."""
    lo = np.maximum(y, np.sqrt(y))
    hi = y + np.sqrt(y)
    x = y / np.tanh(y ** 0.75) ** (2.0 / 3.0)        # Fenton & McKee (1990)
    x = np.clip(x, lo, hi)
    for _ in range(_MAX_ITER):
        t = np.tanh(x)
        f = x * t - y
        # keep the bracket up to date: f is increasing in x
        lo = np.where(f < 0.0, x, lo)
        hi = np.where(f > 0.0, x, hi)
        fprime = t + x * (1.0 - t * t)
        x_new = x - f / fprime
        outside = (x_new <= lo) | (x_new >= hi)
        x_new = np.where(outside & (f != 0.0), 0.5 * (lo + hi), x_new)
        x_new = np.where(f == 0.0, x, x_new)
        done = np.abs(x_new - x) <= _REL_TOL * x
        x = x_new
        if np.all(done):
            return x
    raise RuntimeError("dispersion relation: Newton iteration did not converge")  # pragma: no cover


def wavenumber(period, depth, g: float = 9.81):
    """Wavenumber k [1/m] solving omega^2 = g k tanh(k d), omega = 2 pi / period.

    Dean & Dalrymple (1991), eq. 4.29. Accepts scalars or broadcastable arrays;
    returns a float for scalar input. Relative accuracy better than 1e-12.
    Raises ValueError naming the argument when period, depth or g is not
    positive and finite.
    """
    period_a = _checked("period", period)
    depth_a = _checked("depth", depth)
    g_a = _checked("g", g)
    omega = 2.0 * np.pi / period_a
    with np.errstate(over="ignore", under="ignore"):
        y = omega * omega * depth_a / g_a
    if not np.all(np.isfinite(y) & (y > 0.0)):
        raise ValueError("period and depth give omega^2 d / g outside the floating-point range")
    k = _solve_x_tanh_x(np.asarray(y, dtype=float)) / depth_a
    if k.ndim == 0:
        return float(k)
    return k


def wavelength(period, depth, g: float = 9.81):
    """Wavelength L = 2 pi / k [m] of the linear dispersion relation (Dean & Dalrymple eq. 4.29)."""
    return 2.0 * np.pi / wavenumber(period, depth, g)


def angular_frequency(k, depth, g: float = 9.81):
    """omega = sqrt(g k tanh(k d)) [rad/s]: the dispersion relation solved for omega (inverse of wavenumber)."""
    k_a = _checked("k", k)
    depth_a = _checked("depth", depth)
    g_a = _checked("g", g)
    omega = np.sqrt(g_a * k_a * np.tanh(k_a * depth_a))
    if omega.ndim == 0:
        return float(omega)
    return omega
