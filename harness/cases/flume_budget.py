"""Budgets of a flume run over its snapshots: volume, level, centre of mass, momentum.

What a closed wave flume must conserve, and what the particles actually do, from the
stored snapshots of a run (``x``, ``z``, ``u``, ``w``, ``rho`` on (snapshot_time,
particle) and ``kind``), per snapshot:

* ``volume``: the fluid's SPH volume, sum_i m_i / rho_i (constant when the density
  field follows the particles: mass is fixed);
* ``volume_level``: that volume over a window [x0, x1) of the flume divided by the
  window's length, the mean depth the densities say the water has there;
* ``surface_level``: the mean over columns of width ``column`` in the window of the
  highest fluid particle's z plus dp / 2, the depth the particles occupy;
* ``expansion``: surface_level - volume_level, less its value in the first snapshot:
  how far the particles have spread beyond what their densities account for (zero
  when the particle spacing and the density agree, as with a consistent continuity
  equation; positive when the particles drift apart unseen by rho);
* ``centre_x``, ``centre_z``: the fluid's centre of mass (mass transport and
  potential energy: a regular wave raises centre_z by about a^2 / (4 d) where it has
  arrived);
* ``momentum_x``: sum_i m_i u_i over the fluid (per metre of width in 2-D).

Masses come from the first snapshot, which must be t = 0: m_i = rho_i(0) dp^2, the
wavemaker's initial particles (``harness.cases.wavemaker``: mass = rho dx dz on a
lattice of spacing dp). What the budgets showed for the corrected scheme is in
``docs/wavemaker-window.md``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from harness.errors import HarnessError
from harness.problem import FLUID

__all__ = ["snapshot_budget", "run_budget"]

#: the budgets, in order, with their units
UNITS = {"volume": "m2", "volume_level": "m", "surface_level": "m", "expansion": "m",
         "centre_x": "m", "centre_z": "m", "momentum_x": "kg m-1 s-1"}


def snapshot_budget(x, z, u, rho, mass, dp: float, window: tuple[float, float],
                    column: float) -> dict[str, float]:
    """The budget of one snapshot of the fluid particles (arrays of the fluid only);
    ``expansion`` is left to :func:`run_budget` (it needs the first snapshot)."""
    x0, x1 = window
    vol_i = mass / rho
    sel = (x >= x0) & (x < x1)
    if not np.any(sel):
        raise HarnessError(f"no fluid particle in the budget window {x0:g}..{x1:g} m")
    col = np.floor((x[sel] - x0) / column).astype(np.int64)
    tops = np.full(int(col.max()) + 1, -np.inf)
    np.maximum.at(tops, col, z[sel])
    m = mass.sum()
    return {
        "volume": float(vol_i.sum()),
        "volume_level": float(vol_i[sel].sum() / (x1 - x0)),
        "surface_level": float(tops[np.isfinite(tops)].mean() + 0.5 * dp),
        "centre_x": float((mass * x).sum() / m),
        "centre_z": float((mass * z).sum() / m),
        "momentum_x": float((mass * u).sum()),
    }


def run_budget(ds: xr.Dataset, window: tuple[float, float] = (1.0, 10.0),
               column: float = 0.1) -> xr.Dataset:
    """The budgets of every snapshot of the run Dataset ``ds`` (the root of a run file)
    on ``snapshot_time``; ``window`` (m from the piston's rest position) should lie
    between the piston's travel and the damping zone."""
    for name in ("x", "z", "u", "rho", "kind"):
        if name not in ds:
            raise HarnessError(f"a flume budget needs the run's {name!r}; this file has none")
    t = np.asarray(ds["snapshot_time"].values, float)
    if t.size == 0 or abs(t[0]) > 1e-12:
        raise HarnessError("a flume budget needs the snapshot at t = 0 (for the masses)")
    if not (window[1] > window[0] and column > 0.0):
        raise HarnessError(f"bad budget window {window} or column {column}")
    dp = float(ds.attrs["dp"])
    fluid = np.asarray(ds["kind"].values) == FLUID
    mass = np.asarray(ds["rho"].values[0], float)[fluid] * dp * dp
    rows = []
    for s in range(t.size):
        rows.append(snapshot_budget(*(np.asarray(ds[k].values[s], float)[fluid]
                                      for k in ("x", "z", "u", "rho")),
                                    mass, dp, window, column))
    out = xr.Dataset(coords={"snapshot_time": t})
    for k, unit in UNITS.items():
        if k == "expansion":
            gap = np.array([r["surface_level"] - r["volume_level"] for r in rows])
            values = gap - gap[0]
        else:
            values = np.array([r[k] for r in rows])
        out[k] = ("snapshot_time", values, {"units": unit})
    out.attrs.update(window_start=float(window[0]), window_end=float(window[1]),
                     column=float(column))
    return out
