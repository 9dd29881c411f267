"""Eq. (7) with a whole exponent by multiplications (the fast-math loops) against the
power: the same pressure to round-off, and only where the exponent is whole."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import eos
from backends.numba_ref.compile import reference_kernels
from backends.sph import equations


def test_whole_exponent_only_for_the_fast_loops_and_a_whole_gamma():
    assert eos.whole_exponent(7.0, True) == 7
    assert eos.whole_exponent(7.0, False) == 0
    assert eos.whole_exponent(7.5, True) == 0
    assert eos.whole_exponent(1.0, True) == 1


@pytest.mark.parametrize("gamma", [1.0, 3.0, 7.0])
def test_the_whole_power_gives_the_pow_pressure_to_round_off(gamma):
    rng = np.random.default_rng(3)
    rho0, c0, p_back = 1000.0, 20.0, 5.0
    rho = rho0 * (1.0 + rng.uniform(-0.02, 0.02, 5000))
    b = equations.tait_coefficient(c0, rho0, gamma)
    exact = b * ((rho / rho0) ** gamma - 1.0) + p_back  # numpy's pow
    k = reference_kernels(True)
    p_pow, p_whole = np.empty_like(rho), np.empty_like(rho)
    k.pressure(rho, rho0, c0, gamma, p_back, p_pow)
    k.pressure(rho, rho0, c0, gamma, p_back, p_whole, eos.whole_exponent(gamma, True))
    # squaring takes at most 2 ceil(log2 n) products of half an ulp each, pow half an
    # ulp: p differs by that relative error of b (rho/rho0)^n, plus the last operations'
    # rounding of p itself
    eps = np.finfo(float).eps
    steps = 2 * int(np.ceil(np.log2(gamma))) + 1
    tol = steps * eps * b * (rho / rho0) ** gamma + 2 * eps * np.abs(exact)
    assert np.all(np.abs(p_whole - exact) <= tol)
    assert np.all(np.abs(p_pow - exact) <= tol)
    assert not np.array_equal(p_whole, p_pow) or gamma == 1.0  # a different computation
