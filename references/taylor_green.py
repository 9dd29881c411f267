"""Exact solution of the 2-D periodic Taylor-Green vortex on [0, L]^2.

u = -U e^{bt} cos(2 pi x/L) sin(2 pi y/L),  v = U e^{bt} sin(2 pi x/L) cos(2 pi y/L),
p = -rho U^2 e^{2bt} (cos(4 pi x/L) + cos(4 pi y/L)) / 4,   b = -8 pi^2 nu / L^2.

It solves the incompressible Navier-Stokes equations exactly (Taylor and Green 1937;
``docs/conventions.md``, "Taylor-Green vortex", gives the check values). Here ``y``
is the harness's second coordinate ``z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaylorGreen:
    """Parameters of the vortex: peak velocity U, box length L, viscosity nu, density rho."""

    velocity: float = 1.0
    length: float = 1.0
    nu: float = 0.01
    rho: float = 1.0

    @classmethod
    def from_reynolds(cls, re: float, velocity: float = 1.0, length: float = 1.0,
                      rho: float = 1.0) -> "TaylorGreen":
        return cls(velocity, length, velocity * length / re, rho)

    @property
    def decay_rate(self) -> float:
        """b = -8 pi^2 nu / L^2 (velocity decays as e^{bt})."""
        return -8.0 * np.pi**2 * self.nu / self.length**2

    def peak_velocity(self, t):
        """U e^{bt}: the exact maximum of |v| at time t."""
        return self.velocity * np.exp(self.decay_rate * np.asarray(t, dtype=float))

    def velocity_field(self, x, y, t):
        """(u, v) at positions x, y and time t."""
        k = 2.0 * np.pi / self.length
        amp = self.peak_velocity(t)
        u = -amp * np.cos(k * x) * np.sin(k * y)
        v = amp * np.sin(k * x) * np.cos(k * y)
        return u, v

    def pressure(self, x, y, t):
        """Mean-free pressure p(x, y, t)."""
        k = 4.0 * np.pi / self.length
        amp = self.rho * self.velocity**2 * np.exp(2.0 * self.decay_rate * np.asarray(t, float))
        return -0.25 * amp * (np.cos(k * x) + np.cos(k * y))
