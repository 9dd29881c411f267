"""Second-order Stokes wave in water of finite depth (Dean & Dalrymple 1991, ch. 11; Fenton 1985).

Conventions (``docs/conventions.md``): theta = k x - omega t; z from the still-water
level, positive up, bed at z = -d; k from the linear dispersion relation.

    eta = (H/2) cos(theta) + (k H^2/16) cosh(kd) (2 + cosh 2kd) / sinh^3(kd) cos(2 theta)
    u   = (H omega/2) cosh k(z+d) / sinh(kd) cos(theta)
          + (3/16) H^2 omega k cosh 2k(z+d) / sinh^4(kd) cos(2 theta)
    w   = (H omega/2) sinh k(z+d) / sinh(kd) sin(theta)
          + (3/16) H^2 omega k sinh 2k(z+d) / sinh^4(kd) sin(2 theta)

The celerity is unchanged at second order. The theory contains no return
current: in a closed flume the measured Eulerian velocity also carries the
mean flow that returns the Stokes drift.

The hyperbolic ratios are evaluated in the algebraically identical forms
below, with q = exp(-2 k d), so that deep water does not overflow:

    cosh k(z+d) / sinh kd             = (e^{kz} +/- e^{-k(z+2d)}) / (1 - q)      (sinh: minus)
    cosh 2k(z+d) / sinh^4 kd          = 8 (e^{2k(z-d)} +/- e^{-2k(z+3d)}) / (1 - q)^4
    cosh kd (2 + cosh 2kd) / sinh^3 kd = 2 (1 + q) (1 + 4 q + q^2) / (1 - q)^3
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dispersion import wavenumber

__all__ = [
    "StokesWave2",
    "StokesValidity",
    "MICHE_COEFFICIENT",
    "URSELL_LIMIT",
    "miche_limit",
    "ursell_number",
    "validity",
    "second_order_eta_coefficient",
]

#: Ursell number above which second-order Stokes theory develops a secondary
#: crest (the second harmonic exceeds a quarter of the first): 8 pi^2 / 3.
URSELL_LIMIT = 8.0 * np.pi**2 / 3.0


#: Miche's breaking criterion: a wave breaks when H / L > 0.142 tanh(kd).
MICHE_COEFFICIENT = 0.142


def miche_limit(kd):
    """Largest steepness H / L of a wave that does not break, 0.142 tanh(kd) (Miche 1944)."""
    return MICHE_COEFFICIENT * np.tanh(np.asarray(kd, float))


def _one_minus_q(kd: float) -> float:
    """1 - exp(-2 kd), accurate also for small kd."""
    return -np.expm1(-2.0 * kd)


def second_order_eta_coefficient(kd: float) -> float:
    """cosh(kd) (2 + cosh 2kd) / sinh^3(kd), the depth factor of the cos(2 theta) term of eta.

    Dean & Dalrymple (1991), ch. 11 (second-order Stokes theory); tends to 2 in deep water.
    """
    q = np.exp(-2.0 * kd)
    return 2.0 * (1.0 + q) * (1.0 + 4.0 * q + q * q) / _one_minus_q(kd) ** 3


def ursell_number(height, wavelength, depth):
    """Ursell number U_r = H L^2 / d^3 (Ursell 1953; ``docs/conventions.md``, "Stokes wave").

    Second-order theory holds below :data:`URSELL_LIMIT`."""
    return np.asarray(height, float) * np.asarray(wavelength, float) ** 2 / np.asarray(depth, float) ** 3


@dataclass(frozen=True)
class StokesValidity:
    """Outcome of the checks of second-order Stokes theory: the Ursell number (no
    secondary crest) and Miche's breaking limit of the steepness; ``valid`` is both."""

    ursell: float
    limit: float
    valid: bool
    message: str
    steepness: float = float("nan")
    steepness_limit: float = float("nan")
    ursell_ok: bool = True
    steepness_ok: bool = True


def validity(height: float, wavelength: float, depth: float) -> StokesValidity:
    """Check U_r = H L^2 / d^3 < 8 pi^2 / 3 (no secondary crest; Dean & Dalrymple 1991,
    ch. 11) and H / L <= 0.142 tanh(kd) (Miche's breaking limit), kd = 2 pi d / L."""
    ur = float(ursell_number(height, wavelength, depth))
    ur_ok = ur < URSELL_LIMIT
    steep = float(height) / float(wavelength)
    kd = 2.0 * np.pi * float(depth) / float(wavelength)
    steep_lim = float(miche_limit(kd))
    steep_ok = steep <= steep_lim
    if ur_ok:
        msg = f"Ursell number {ur:.4g} below {URSELL_LIMIT:.4g}: second-order Stokes theory applies"
    else:
        msg = (f"Ursell number {ur:.4g} not below {URSELL_LIMIT:.4g}: second-order Stokes theory "
               "gives a secondary crest; use cnoidal or stream-function theory")
    if steep_ok:
        msg += f"; steepness H/L {steep:.4g} within the Miche limit {steep_lim:.4g}"
    else:
        msg += f"; steepness H/L {steep:.4g} above the Miche limit {steep_lim:.4g}: the wave breaks"
    return StokesValidity(ursell=ur, limit=float(URSELL_LIMIT), valid=ur_ok and steep_ok,
                          message=msg, steepness=steep, steepness_limit=steep_lim,
                          ursell_ok=ur_ok, steepness_ok=steep_ok)


@dataclass(frozen=True)
class StokesWave2:
    """Regular progressive Stokes wave of height H, period T in depth d, to order 1 or 2.

    ``order=2`` (default) gives the second-order solution of the module doc;
    ``order=1`` keeps only the linear (Airy) terms.
    """

    height: float
    period: float
    depth: float
    g: float = 9.81
    order: int = 2

    def __post_init__(self):
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        if not (np.isfinite(self.height) and self.height > 0.0):
            raise ValueError(f"height must be positive and finite, got {self.height!r}")
        wavenumber(self.period, self.depth, self.g)  # validates period, depth, g

    # --- wave parameters -------------------------------------------------
    @property
    def k(self) -> float:
        """Wavenumber from omega^2 = g k tanh(k d)."""
        return wavenumber(self.period, self.depth, self.g)

    @property
    def omega(self) -> float:
        """Angular frequency 2 pi / T."""
        return 2.0 * np.pi / self.period

    @property
    def wavelength(self) -> float:
        """L = 2 pi / k."""
        return 2.0 * np.pi / self.k

    @property
    def celerity(self) -> float:
        """Phase speed c = omega / k (unchanged at second order)."""
        return self.omega / self.k

    @property
    def kd(self) -> float:
        """Relative depth k d."""
        return self.k * self.depth

    @property
    def first_order_eta_amplitude(self) -> float:
        """H / 2, the amplitude of the cos(theta) term of eta."""
        return 0.5 * self.height

    @property
    def second_order_eta_amplitude(self) -> float:
        """(k H^2/16) cosh(kd)(2 + cosh 2kd)/sinh^3(kd): amplitude of the cos(2 theta) term of eta.

        Dean & Dalrymple (1991), ch. 11. Zero when ``order == 1`` (eta then has no such term).
        """
        if self.order == 1:
            return 0.0
        return self.k * self.height**2 / 16.0 * second_order_eta_coefficient(self.kd)

    @property
    def ursell(self) -> float:
        """Ursell number H L^2 / d^3."""
        return float(ursell_number(self.height, self.wavelength, self.depth))

    def validity(self) -> StokesValidity:
        """Ursell-number and breaking check of this wave (see :func:`validity`)."""
        return validity(self.height, self.wavelength, self.depth)

    # --- fields ------------------------------------------------------------
    def phase(self, x, t):
        """theta = k x - omega t."""
        return self.k * np.asarray(x, float) - self.omega * np.asarray(t, float)

    def eta(self, x, t):
        """Free-surface elevation above SWL (Dean & Dalrymple 1991, ch. 11)."""
        theta = self.phase(x, t)
        return (self.first_order_eta_amplitude * np.cos(theta)
                + self.second_order_eta_amplitude * np.cos(2.0 * theta))

    def velocity(self, x, z, t):
        """Orbital velocity (u, w) at (x, z) and time t, z from SWL positive up.

        Dean & Dalrymple (1991), ch. 11 (Eulerian, no return current).
        Above z = 0 the formulas are the analytic continuation of the field.
        """
        k, kd, h_, om = self.k, self.kd, self.height, self.omega
        theta = self.phase(x, t)
        z = np.asarray(z, float)
        kz = k * z
        one_minus_q = _one_minus_q(kd)
        # cosh k(z+d)/sinh kd and sinh k(z+d)/sinh kd
        grow, decay = np.exp(kz), np.exp(-k * (z + 2.0 * self.depth))
        c1 = (grow + decay) / one_minus_q
        s1 = (grow - decay) / one_minus_q
        u = 0.5 * h_ * om * c1 * np.cos(theta)
        w = 0.5 * h_ * om * s1 * np.sin(theta)
        if self.order == 2:
            # cosh 2k(z+d)/sinh^4 kd and sinh 2k(z+d)/sinh^4 kd
            grow2 = np.exp(2.0 * k * (z - self.depth))
            decay2 = np.exp(-2.0 * k * (z + 3.0 * self.depth))
            c2 = 8.0 * (grow2 + decay2) / one_minus_q**4
            s2 = 8.0 * (grow2 - decay2) / one_minus_q**4
            amp2 = 3.0 / 16.0 * h_**2 * om * k
            u = u + amp2 * c2 * np.cos(2.0 * theta)
            w = w + amp2 * s2 * np.sin(2.0 * theta)
        return u, w
