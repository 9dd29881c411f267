"""Reference computations the tests compare the backends with (not used by them)."""

from __future__ import annotations

import numpy as np


def brute_force_pairs(x, z, radius, lx=None, lz=None):
    """O(N^2) neighbour sets: for each i, the set of j != i with r_ij < radius (minimum
    image on the axes whose period lx, lz is given)."""
    dx = x[:, None] - x[None, :]
    dz = z[:, None] - z[None, :]
    if lx:
        dx -= lx * np.round(dx / lx)
    if lz:
        dz -= lz * np.round(dz / lz)
    close = dx * dx + dz * dz < radius * radius
    np.fill_diagonal(close, False)
    return [set(np.nonzero(row)[0].tolist()) for row in close]


def density_from_pressure(p, rho0: float, c0: float, gamma: float, p_back: float = 0.0):
    """Inverse of eq. (7): rho = rho0 (1 + (p - p_b) / B)^(1/gamma), B = c0^2 rho0 / gamma."""
    b = c0 * c0 * rho0 / gamma
    return rho0 * (1.0 + (np.asarray(p, dtype=float) - p_back) / b) ** (1.0 / gamma)


#: scheme parameters for a test of what ``sph-harness perf`` writes, not of how fast: the
#: generic loops. ``perf`` times the specialised loops by default (``specialise=on``), and
#: on a cold numba cache each specialised interaction compiles for 10-80 s (measured on a
#: busy 2-core machine, fast-math and parallel flavours the slowest); the generic loops are
#: compiled for the rest of the suite anyway. ``tests/test_perf.py`` checks the default.
GENERIC_LOOPS = {"specialise": "off"}
