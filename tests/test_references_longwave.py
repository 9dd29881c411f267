"""The start-up long wave of a closed flume (references.longwave) against the conservation
laws it is derived from, and its timing in the wavemaker case."""

from __future__ import annotations

import math

import pytest

from harness.cases import get_case
from harness.resolve import make_spec
from references.dispersion import wavenumber
from references.longwave import startup_long_wave

G, RHO = 9.81, 1000.0


@pytest.mark.parametrize("height,period,depth", [(0.15, 2.0, 0.66), (0.05, 1.2, 0.5),
                                                  (0.2, 3.0, 1.0)])
def test_jump_conditions_hold(height, period, depth):
    """Mass and momentum are conserved across the train's front (moving at c_g) and mass
    across the free wave's front (moving at c0); the piston supplies no net flux."""
    lw = startup_long_wave(height, period, depth, G, RHO)
    cg, c0, d = lw.group_velocity, lw.long_wave_speed, depth
    q_a = d * lw.free_u
    assert lw.mass_flux + d * lw.return_current == pytest.approx(0.0, abs=1e-15)
    assert q_a == pytest.approx(c0 * lw.free_eta, rel=1e-12)
    assert cg * (lw.free_eta - lw.level_behind) == pytest.approx(q_a, rel=1e-12)
    momentum = (-cg * RHO * q_a + RHO * G * d * lw.free_eta
                - (lw.radiation_stress + RHO * G * d * lw.level_behind))
    assert momentum == pytest.approx(0.0, abs=1e-12 * lw.radiation_stress)


def test_wave_quantities_against_linear_theory():
    """E, M and S_xx from their textbook forms at an independently computed k."""
    h, t, d = 0.15, 2.0, 0.66
    lw = startup_long_wave(h, t, d)
    k = float(wavenumber(t, d))
    c = 2 * math.pi / t / k
    assert lw.celerity == pytest.approx(c, rel=1e-12)
    assert lw.energy == pytest.approx(RHO * G * h * h / 8, rel=1e-12)
    assert lw.mass_flux == pytest.approx(lw.energy / (RHO * c), rel=1e-12)
    # deep-water-ish check of n: c_g / c lies between 1/2 and 1
    assert 0.5 < lw.group_velocity / c < 1.0
    # the free wave runs ahead (positive flux) and the level behind the front is set down
    assert lw.free_u > 0 and lw.free_eta > 0 and lw.level_behind < 0


def test_deep_water_radiation_stress():
    """kd large: n -> 1/2, S_xx -> E / 2."""
    lw = startup_long_wave(0.01, 1.0, 50.0)
    assert lw.radiation_stress == pytest.approx(0.5 * lw.energy, rel=1e-9)


def test_bad_input_named():
    with pytest.raises(ValueError, match="depth"):
        startup_long_wave(0.1, 2.0, -1.0)


def test_wavemaker_records_when_the_long_wave_returns():
    """The case's run attributes give the returns of the start-up long wave at the probe
    (from the far wall and from the damping zone's start) and whether one falls inside
    the norm's window; a longer flume without damping zone has none there."""
    case = get_case("wavemaker")
    pb = case.build(make_spec("wavemaker", "corrected", dp=0.1, t_end=0.01))
    a = pb.attrs
    lw = startup_long_wave(0.15, 2.0, 0.66)
    expect = 1.0 + (2 * 15.5 - 6.0) / lw.long_wave_speed
    assert a["long_wave_return_at_probe"] == pytest.approx(expect, rel=1e-12)
    assert 10.5 < expect < 11.0
    assert a["window_has_long_wave_return"] == 1
    assert a["return_current"] == pytest.approx(lw.return_current, rel=1e-12)
    zone = a["damping_x0"]
    assert a["long_wave_zone_return_at_probe"] == pytest.approx(
        1.0 + (2 * zone - 6.0) / lw.long_wave_speed, rel=1e-12)
    assert 7.0 < a["long_wave_zone_return_at_probe"] < 7.5
    # a 22 m flume without damping zone: the wall's reflection comes after the window
    long = case.build(make_spec("wavemaker", "corrected", dp=0.1, t_end=0.01,
                                overrides={"flume_length": 22.0, "damping_lambda": 0.0}))
    assert long.attrs["long_wave_return_at_probe"] > 15.0
    assert math.isnan(long.attrs["long_wave_zone_return_at_probe"])
    assert long.attrs["window_has_long_wave_return"] == 0
