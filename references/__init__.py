"""Analytical references for the harness: pure numpy, no I/O.

- :mod:`.dispersion`: linear dispersion relation omega^2 = g k tanh(k d).
- :mod:`.stokes`: second-order Stokes wave in finite depth.
- :mod:`.longwave`: the mean flow (free long wave, return current) a wave train
  started in a closed flume carries.
- :mod:`.piston`: Biesel / Madsen (1971) piston wavemaker law with start-up ramp.
- :mod:`.taylor_green`: 2-D periodic Taylor-Green vortex.
"""

from .dispersion import angular_frequency, wavelength, wavenumber
from .longwave import StartupLongWave, startup_long_wave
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
    "StartupLongWave",
    "startup_long_wave",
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
