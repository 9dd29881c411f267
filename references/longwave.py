"""The mean flow a regular wave train starts in a closed flume (linear long-wave theory).

Second-order Stokes theory, the reference of the wavemaker's error norm, is a steady wave
with zero mean Eulerian velocity below the troughs. A wave train started by a piston in
a closed flume carries more than that: its mean mass flux M = E / c (E = rho g H^2 / 8,
Longuet-Higgins & Stewart 1962) must come from somewhere, and while the piston (fixed
mean position) supplies no net volume, the train's front sheds a free long wave that
runs ahead at c0 = sqrt(g d). Here, for the quantities averaged over a wave period and
linearised in the mean level, the jump conditions at the front of the train (moving at
the group velocity c_g) and at the front of the free wave (moving at c0):

* behind the train's front, zero net flux (the piston's condition):
  M / rho + d u_behind = 0, so u_behind = -M / (rho d), the *return current*;
* mass across the train's front: c_g (eta_a - eta_behind) = q_a - 0, and across the free
  wave's front q_a = c0 eta_a, q_a = d u_a (the long wave's flux);
* momentum across the train's front, with the radiation stress S_xx = E (2 n - 1/2),
  n = c_g / c, and the mean pressure rho g d eta (moving front: flux of momentum
  rho q against c_g):
  -c_g rho q_a + rho g d eta_a - (S_xx + rho g d eta_behind) = 0.

Eliminating eta_behind gives the free long wave's elevation and velocity

    eta_a = S_xx c_g / (rho c0 (c0^2 - c_g^2)),      u_a = c0 eta_a / d,

and the level behind the front eta_behind = eta_a (c_g - c0) / c_g (a set-down). For the
harness's default flume (H 0.15 m, T 2 s, d 0.66 m): u_a = +26.1 mm/s, eta_a = +6.8 mm,
return current -18.5 mm/s, set-down -2.7 mm.

The free wave reflects at the closed far wall (x = L from the piston at rest) and comes
back with the same elevation and the opposite velocity, so at a probe at x_p inside the
train the mean velocity steps by -u_a when it arrives, at about

    t_return = t_0 + (2 L - x_p) / c0,

t_0 the middle of the piston's start-up ramp (the long wave is launched as the
amplitude builds). A long wave sent back from the start x_d of a damping zone reaches
the probe at t_0 + (2 x_d - x_p) / c0 (:meth:`StartupLongWave.return_time` with either
distance). With L = 15.5 m, x_d = 11 m, x_p = 6 m and the one-period ramp of 2 s these
are 10.8 s and 7.3 s, both inside the paper's error window of 5-15 s, and the flume's
mean flow at the probe departs from a longer flume's when the second is due
(``docs/wavemaker-window.md``; what in the zone sends the flow back is not resolved
there). None of this flow is in the Stokes reference, and a solver that converges to
the flow in the flume does not converge to it: the wave's velocity is ~0.17 m/s at the
probe, so each 0.01 m/s of mean flow is ~6 % of L1(u).

All in SI units; pure numpy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .dispersion import wavenumber

__all__ = ["StartupLongWave", "startup_long_wave"]


@dataclass(frozen=True)
class StartupLongWave:
    """The period-mean flow of a regular train started in a closed flume (module doc)."""

    depth: float
    #: wave celerity c, group velocity c_g, long-wave speed c0 = sqrt(g d) (m/s)
    celerity: float
    group_velocity: float
    long_wave_speed: float
    #: wave energy E (J/m^2), mass flux M / rho (m^2/s), radiation stress S_xx (N/m)
    energy: float
    mass_flux: float
    radiation_stress: float
    #: the free long wave ahead of the train: elevation (m), velocity (m/s)
    free_eta: float
    free_u: float
    #: behind the train's front: the return current -M / (rho d) (m/s), mean level (m)
    return_current: float
    level_behind: float

    def return_time(self, x: float, length: float, t0: float) -> float:
        """When the free wave launched at t0, reflected at ``length`` from the piston (the
        far wall, or the start of a damping zone), reaches x."""
        return t0 + (2.0 * length - x) / self.long_wave_speed


def startup_long_wave(height: float, period: float, depth: float, g: float = 9.81,
                      rho: float = 1000.0) -> StartupLongWave:
    """The :class:`StartupLongWave` of a train of height H, period T in depth d."""
    for name, v in (("height", height), ("period", period), ("depth", depth), ("g", g),
                    ("rho", rho)):
        if not (v > 0.0 and math.isfinite(v)):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    k = float(wavenumber(period, depth, g))
    omega = 2.0 * math.pi / period
    c = omega / k
    kd2 = 2.0 * k * depth
    n = 0.5 * (1.0 + kd2 / math.sinh(kd2))
    cg = n * c
    c0 = math.sqrt(g * depth)
    e = rho * g * height ** 2 / 8.0
    q = e / (rho * c)
    sxx = e * (2.0 * n - 0.5)
    eta_a = sxx * cg / (rho * c0 * (c0 ** 2 - cg ** 2))
    return StartupLongWave(
        depth=depth, celerity=c, group_velocity=cg, long_wave_speed=c0, energy=e,
        mass_flux=q, radiation_stress=sxx, free_eta=eta_a, free_u=c0 * eta_a / depth,
        return_current=-q / depth, level_behind=eta_a * (cg - c0) / cg)
