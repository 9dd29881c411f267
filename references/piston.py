"""Piston wavemaker: Biesel first-order transfer function and Madsen (1971) second-order paddle law.

    H / S0 = m1 = 2 (cosh 2kd - 1) / (sinh 2kd + 2kd)                  (Biesel & Suquet 1951)
    X(t) = F(t) [ (S0/2) sin(omega t + phi) + a2 sin(2 omega t + 2 phi) ],
    a2   = H^2 / (32 d) [3 cosh(kd) / sinh^3(kd) - 2 / m1]             (Madsen 1971)

The second harmonic a2 suppresses the spurious free second harmonic that a
purely sinusoidal paddle generates. F is the start-up ramp

    F(s) = 1 - (1 - s)^3 (1 + 3 s),   s = clip(t / t_ramp, 0, 1),

whose slope is zero at both ends (``docs/conventions.md``, "Piston wavemaker"); with
t_ramp = 0 the ramp is off (F = 1). The solver takes the motion as
X(t) = F(t) sum_n a_n sin(n (omega t + phi)); :func:`paddle_amplitudes` gives
(a_1, a_2) = (S0/2, a2).
"""

from __future__ import annotations

import math

import numpy as np

from .dispersion import wavenumber

__all__ = [
    "biesel_ratio",
    "stroke",
    "madsen_second_harmonic_amplitude",
    "paddle_amplitudes",
    "ramp",
    "ramp_derivative",
    "ramp_second_derivative",
    "paddle_position",
    "paddle_velocity",
    "paddle_acceleration",
]


def biesel_ratio(k, depth):
    """m1 = H/S0 = 2 (cosh 2kd - 1)/(sinh 2kd + 2kd), Biesel's piston transfer function.

    Evaluated as 2 tanh(kd) / (1 + 2kd / sinh 2kd), with
    2kd / sinh 2kd = 4 kd e^{-2kd} / (1 - e^{-4kd}), which is the same
    quantity without overflow in deep water. Limits: kd (shallow), 2 (deep).
    """
    kd = np.asarray(k, float) * np.asarray(depth, float)
    x_over_sinh = 4.0 * kd * np.exp(-2.0 * kd) / -np.expm1(-4.0 * kd)
    return 2.0 * np.tanh(kd) / (1.0 + x_over_sinh)


def stroke(height, k, depth):
    """Full paddle stroke S0 = H / m1 (Biesel first-order theory)."""
    return np.asarray(height, float) / biesel_ratio(k, depth)


def madsen_second_harmonic_amplitude(height, k, depth):
    """a2 = H^2/(32 d) [3 cosh(kd)/sinh^3(kd) - 2/m1], Madsen (1971) second-harmonic paddle amplitude.

    3 cosh(kd)/sinh^3(kd) is evaluated as 3 / (tanh(kd) sinh^2(kd)) so that it
    tends to 0, not NaN, in very deep water.
    """
    h = np.asarray(height, float)
    d = np.asarray(depth, float)
    kd = np.asarray(k, float) * d
    with np.errstate(over="ignore"):
        bound = 3.0 / (np.tanh(kd) * np.sinh(kd) ** 2)
    return h * h / (32.0 * d) * (bound - 2.0 / biesel_ratio(k, depth))


def paddle_amplitudes(height, period, depth, order: int = 2, g: float = 9.81):
    """Fourier amplitudes (a_1, a_2) = (S0/2, a2) of X = sum_n a_n sin(n (omega t + phi)).

    Biesel first order and Madsen (1971) second order; a_2 = 0 for ``order=1``.
    """
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    k = wavenumber(period, depth, g)
    a1 = 0.5 * float(stroke(height, k, depth))
    a2 = float(madsen_second_harmonic_amplitude(height, k, depth)) if order == 2 else 0.0
    return a1, a2


def _ramp_s(t, ramp_time):
    if not (np.isfinite(ramp_time) and ramp_time >= 0.0):
        raise ValueError(f"ramp_time must be non-negative and finite, got {ramp_time!r}")
    return np.clip(np.asarray(t, float) / ramp_time, 0.0, 1.0)


def ramp(t, ramp_time):
    """F = 1 - (1 - s)^3 (1 + 3 s), s = clip(t / ramp_time, 0, 1); F = 1 when ramp_time = 0.

    Start-up ramp of the paddle motion (``docs/conventions.md``, "Piston wavemaker").
    """
    t = np.asarray(t, float)
    if ramp_time == 0:
        return np.ones_like(t)
    s = _ramp_s(t, ramp_time)
    return 1.0 - (1.0 - s) ** 3 * (1.0 + 3.0 * s)


def ramp_derivative(t, ramp_time):
    """dF/dt = 12 s (1 - s)^2 / ramp_time inside the ramp, 0 outside (and when ramp_time = 0)."""
    t = np.asarray(t, float)
    if ramp_time == 0:
        return np.zeros_like(t)
    s = _ramp_s(t, ramp_time)
    inside = (t > 0.0) & (t < ramp_time)
    return np.where(inside, 12.0 * s * (1.0 - s) ** 2 / ramp_time, 0.0)


def ramp_second_derivative(t, ramp_time):
    """d2F/dt2 = 12 (1 - s)(1 - 3 s) / ramp_time^2 for 0 <= t < ramp_time, else 0.

    The value at t = 0 is the one-sided (t -> 0+) limit; d2F/dt2 jumps there.
    """
    t = np.asarray(t, float)
    if ramp_time == 0:
        return np.zeros_like(t)
    s = _ramp_s(t, ramp_time)
    inside = (t >= 0.0) & (t < ramp_time)
    return np.where(inside, 12.0 * (1.0 - s) * (1.0 - 3.0 * s) / ramp_time**2, 0.0)


def ramp_state(t: float, ramp_time: float) -> tuple[float, float, float]:
    """(F, dF/dt, d2F/dt2) at one time t, in plain float arithmetic: the numbers of
    :func:`ramp`, :func:`ramp_derivative` and :func:`ramp_second_derivative` to the last
    bit (``tests/test_piston.py``), without their array machinery (a solver asks for the
    piston's state several times a step)."""
    t = float(t)
    if not (math.isfinite(ramp_time) and ramp_time >= 0.0):
        raise ValueError(f"ramp_time must be non-negative and finite, got {ramp_time!r}")
    if ramp_time == 0:
        return 1.0, 0.0, 0.0
    s = min(max(t / ramp_time, 0.0), 1.0)
    f0 = 1.0 - (1.0 - s) ** 3 * (1.0 + 3.0 * s)
    f1 = 12.0 * s * (1.0 - s) ** 2 / ramp_time if 0.0 < t < ramp_time else 0.0
    f2 = (12.0 * (1.0 - s) * (1.0 - 3.0 * s) / ramp_time**2 if 0.0 <= t < ramp_time
          else 0.0)
    return f0, f1, f2


def _harmonics(t, height, period, depth, order, phase, g):
    """Unramped motion S = sum a_n sin(n psi), psi = omega t + phase, and its first two time derivatives."""
    a1, a2 = paddle_amplitudes(height, period, depth, order, g)
    omega = 2.0 * np.pi / period
    psi = omega * np.asarray(t, float) + phase
    s0 = a1 * np.sin(psi) + a2 * np.sin(2.0 * psi)
    s1 = omega * (a1 * np.cos(psi) + 2.0 * a2 * np.cos(2.0 * psi))
    s2 = -omega**2 * (a1 * np.sin(psi) + 4.0 * a2 * np.sin(2.0 * psi))
    return s0, s1, s2


def paddle_position(t, height, period, depth, order=2, phase=0.0, ramp_time=0.0, g=9.81):
    """X(t) = F(t) [(S0/2) sin(omega t + phase) + a2 sin(2 omega t + 2 phase)] (Biesel; Madsen 1971)."""
    s0, _, _ = _harmonics(t, height, period, depth, order, phase, g)
    return ramp(t, ramp_time) * s0


def paddle_velocity(t, height, period, depth, order=2, phase=0.0, ramp_time=0.0, g=9.81):
    """dX/dt = F' S + F S': exact derivative of :func:`paddle_position`, ramp included."""
    s0, s1, _ = _harmonics(t, height, period, depth, order, phase, g)
    return ramp_derivative(t, ramp_time) * s0 + ramp(t, ramp_time) * s1


def paddle_acceleration(t, height, period, depth, order=2, phase=0.0, ramp_time=0.0, g=9.81):
    """d2X/dt2 = F'' S + 2 F' S' + F S'': exact second derivative of :func:`paddle_position`."""
    s0, s1, s2 = _harmonics(t, height, period, depth, order, phase, g)
    return (ramp_second_derivative(t, ramp_time) * s0
            + 2.0 * ramp_derivative(t, ramp_time) * s1
            + ramp(t, ramp_time) * s2)
