"""Analytical references for the harness: pure numpy, no I/O.

- :mod:`.dispersion`: linear dispersion relation omega^2 = g k tanh(k d).
- :mod:`.stokes`: second-order Stokes wave in finite depth.
- :mod:`.piston`: Biesel / Madsen (1971) piston wavemaker law with start-up ramp.
- :mod:`.taylor_green`: 2-D periodic Taylor-Green vortex.
"""

from .dispersion import angular_frequency, wavelength, wavenumber
from .piston import (
    biesel_ratio,
    madsen_second_harmonic_amplitude,
    paddle_acceleration,
    paddle_amplitudes,
    paddle_position,
    paddle_velocity,
    ramp,
    ramp_derivative,
    ramp_second_derivative,
    stroke,
)
from .stokes import URSELL_LIMIT, StokesValidity, StokesWave2, ursell_number, validity
from .taylor_green import TaylorGreen

__all__ = [
    "angular_frequency",
    "wavelength",
    "wavenumber",
    "biesel_ratio",
    "madsen_second_harmonic_amplitude",
    "paddle_acceleration",
    "paddle_amplitudes",
    "paddle_position",
    "paddle_velocity",
    "ramp",
    "ramp_derivative",
    "ramp_second_derivative",
    "stroke",
    "URSELL_LIMIT",
    "StokesValidity",
    "StokesWave2",
    "ursell_number",
    "validity",
    "TaylorGreen",
]
