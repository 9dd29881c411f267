"""Host side of the probes: the reference's sampling on a copy of the device state.

At each multiple of ``problem.probe_interval`` (every ~100 steps in the wavemaker)
the solver copies x, z, u, w, rho to the host as float64 and calls the reference's
own ``backends/numba_ref/probes.py`` with the arguments of
``Simulation.sample_probes``: the Shepard-normalised velocity at ``problem.probes``
and the free-surface elevation at ``problem.eta_probes``, each with its flag bit
(the same bits as ``harness.cases.wavemaker``). :func:`add_probes` stores the
samples as ``probe_u``, ``probe_w``, ``probe_eta``, ``probe_flag`` on (time, probe),
as the reference's ``Simulation.add_probes``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from backends.numba_ref import probes
from backends.numba_ref.solver import FLAG_ETA_NONE, FLAG_VELOCITY_THIN


def probe_count(pb) -> int:
    return max(pb.probes.shape[0], pb.eta_probes.size)


def sample(pb, kernel: int, h: float, x, z, u, w, rho, mass, kind):
    """(u, w, eta, flag) at the probes from host float64 arrays (problem order)."""
    npr = probe_count(pb)
    pu = np.full(npr, np.nan)
    pw = np.full(npr, np.nan)
    eta = np.full(npr, np.nan)
    flag = np.zeros(npr, np.int8)
    if pb.probes.size:
        m = pb.probes.shape[0]
        su = np.empty(m)
        probes.probe_velocity(np.ascontiguousarray(pb.probes[:, 0]),
                              np.ascontiguousarray(pb.probes[:, 1]), x, z, u, w, mass, rho,
                              kind, kernel, h, pu[:m], pw[:m], su)
        flag[:m] |= np.where(np.isnan(pu[:m]), FLAG_VELOCITY_THIN, 0).astype(np.int8)
    if pb.eta_probes.size:
        m = pb.eta_probes.size
        # z is measured from the bed; start clear of the bed's own kernel deficit
        z_start = min(2.0 * h, 0.5 * pb.still_level)
        probes.probe_eta(np.ascontiguousarray(pb.eta_probes, dtype=float), x, z, mass, rho,
                         kind, kernel, h, z_start, pb.domain.zmax, 0.25 * pb.dp,
                         pb.still_level, eta[:m])
        flag[:m] |= np.where(np.isnan(eta[:m]), FLAG_ETA_NONE, 0).astype(np.int8)
    return pu, pw, eta, flag


def add_probes(ds: xr.Dataset, pb, samples, sample_times) -> None:
    """The samples as (time, probe) variables of ``ds`` (the reference's schema)."""
    npr = probe_count(pb)
    ds.coords["time"] = np.asarray(sample_times, float)
    ds.coords["probe"] = np.arange(npr)
    for k, name in enumerate(("probe_u", "probe_w", "probe_eta", "probe_flag")):
        if name == "probe_eta" and not pb.eta_probes.size:
            continue
        if name in ("probe_u", "probe_w") and not pb.probes.size:
            continue
        arr = (np.stack([s[k] for s in samples]) if samples
               else np.zeros((0, npr), np.int8 if k == 3 else float))
        ds[name] = (("time", "probe"), arr)
