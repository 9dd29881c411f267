"""The per-step kernels around the force evaluation: the integrator writes every entry of
the buffers it is given (the solver reuses them from step to step instead of copying the
state), the run's health check gives what numpy's formulas give, and the periodic wrap."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import boundaries, integrator


def _state(rng, n, dtype):
    x, z = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    u, w = (rng.normal(0, 1, n).astype(dtype) for _ in range(2))
    rho = rng.uniform(990, 1010, n).astype(dtype)
    ax, az, drho = (rng.normal(0, 10, n).astype(dtype) for _ in range(3))
    moves = (rng.uniform(0, 1, n) < 0.7).astype(np.uint8)
    return x, z, u, w, rho, ax, az, drho, moves


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_predictor_and_corrector_write_every_entry_of_stale_buffers(dtype):
    rng = np.random.default_rng(3)
    n, dt = 500, 1e-3
    x, z, u, w, rho, ax, az, drho, moves = _state(rng, n, dtype)
    for kernel, extra in ((integrator.predictor, ()), (integrator.corrector, (rho * 1.001,))):
        out = [np.full(n, np.nan), np.full(n, np.nan)] + [np.full(n, np.nan, dtype) for _ in range(3)]
        args = (dt, x, z, u, w, rho) + extra + (ax, az, drho, moves)
        kernel(*args, *out)
        xo, zo, uo, wo, rhoo = out
        assert all(np.isfinite(a).all() for a in out)
        still = moves == 0
        for a, b in ((xo, x), (zo, z), (uo, u), (wo, w)):
            np.testing.assert_array_equal(a[still], b[still])
        half = 0.5 * dt if kernel is integrator.predictor else dt
        np.testing.assert_allclose(uo[~still], u[~still] + half * ax[~still],
                                   rtol=1e-6 if dtype == np.float32 else 1e-13)
        assert not np.array_equal(rhoo, rho)  # every particle's density advances


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_state_health_matches_numpy(dtype):
    rng = np.random.default_rng(4)
    n = 300
    x, z, u, w, rho, *_ = _state(rng, n, dtype)
    one = np.dtype(dtype).type
    args = (1000.0, 1.0, -0.5, 1.5, -0.5, 1.5)
    finite, ratio, first = boundaries.state_health(x, z, u, w, rho, one(args[0]), one(1.0),
                                                   *args[2:], True, True)
    assert finite and first == -1
    assert ratio == float(np.max(np.abs(rho / 1000.0 - 1.0)))
    x2 = x.copy()
    x2[[17, 40]] = 2.0
    assert boundaries.state_health(x2, z, u, w, rho, one(1000.0), one(1.0), *args[2:],
                                   True, True)[2] == 17
    # a periodic axis is not a box edge
    assert boundaries.state_health(x2, z, u, w, rho, one(1000.0), one(1.0), *args[2:],
                                   False, True)[2] == -1
    w2 = w.copy()
    w2[5] = np.nan
    assert not boundaries.state_health(x, z, u, w2, rho, one(1000.0), one(1.0), *args[2:],
                                       True, True)[0]


def test_wrap_brings_outside_particles_into_the_period_and_leaves_the_rest():
    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 2.0, 1000)
    inside = x.copy()
    integrator.wrap(x, 0.0, 2.0)  # nothing outside: untouched
    np.testing.assert_array_equal(x, inside)
    x[[3, 8, 9]] = (-0.25, 2.0, 4.5)
    integrator.wrap(x, 0.0, 2.0)
    np.testing.assert_array_equal(x[[3, 8, 9]], (1.75, 0.0, 0.5))
    keep = np.ones(x.size, bool)
    keep[[3, 8, 9]] = False
    np.testing.assert_array_equal(x[keep], inside[keep])
