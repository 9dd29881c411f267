"""What the wavemaker's probe signals say against the Stokes reference.

Pure functions of the case parameters and the ``probes`` group of a run (simulated
u, w, eta and their references on (time, probe)); the first probe is analysed.
Everything is taken over the settled window [window_start, window_end]:

- ``probe_l1_<v>``: eq. (22) of the paper, sum |v_sph - v_ref| / sum |v_ref|;
- ``amplitude_ratio_<v>``, ``phase_lag_<v>``, ``probe_mean_<v>``: a least-squares fit of
  the first two harmonics plus a mean (:func:`.wave_signal.amplitude_phase`);
- ``probe_l1_wave_<v>``: eq. (22) with the running one-period mean of the error
  removed (:func:`.wave_signal.l1_relative_wave_band`), i.e. without the closed
  flume's return current and slow seiche; ``probe_slow_rms_<v>``: the root mean square
  of that running mean;
- ``probe_reflection`` and ``probe_incident_ratio``: the first harmonic of eta and u
  split into waves travelling in +x and -x by linear theory
  (:func:`.wave_signal.incident_reflected`), an apparent reflection (an upper
  bound: a velocity-to-elevation ratio off linear theory reads as reflection too).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import xarray as xr

from references import wavenumber

from .. import metrics
from . import wave_signal


def wave_probe_norms(p: Mapping[str, Any], probes: xr.Dataset) -> dict[str, float]:
    """Every probe metric of the module doc, for case parameters ``p``."""
    t = probes["time"].values
    sel = (t >= p["window_start"] - 1e-9) & (t <= p["window_end"] + 1e-9)
    out: dict[str, float] = {"probe_window_samples": int(np.count_nonzero(sel))}
    for name in ("u", "w", "eta"):
        if name not in probes:
            continue
        num_all = probes[name].values[:, 0]
        ref_all = probes[f"{name}_ref"].values[:, 0]
        num, ref = num_all[sel], ref_all[sel]
        try:
            out[f"probe_l1_{name}"] = metrics.l1_relative(ref, num)
        except ValueError:
            out[f"probe_l1_{name}"] = math.nan
        try:
            ap = wave_signal.amplitude_phase(t[sel], num, ref, p["period"])
            ratio, lag, mean = ap.amplitude_ratio, ap.phase_lag, ap.mean_signal
        except ValueError:
            ratio = lag = mean = math.nan
        out[f"amplitude_ratio_{name}"] = ratio
        out[f"phase_lag_{name}"] = lag
        out[f"probe_mean_{name}"] = mean
        out.update(slow_part_norms(name, t, sel, num_all, ref_all, p["period"]))
    out.update(apparent_reflection(p, t, sel, probes))
    return out


def apparent_reflection(p: Mapping[str, Any], t, sel, probes: xr.Dataset) -> dict[str, float]:
    """``probe_reflection`` (apparent reflected / incident first harmonic from eta and u
    at probe_x) and ``probe_incident_ratio`` (the incident wave against the theory's)."""
    if not all(v in probes for v in ("eta", "u", "eta_ref", "u_ref")):
        return {}
    d = p["depth"]
    z = float(probes["probe_z"].values[0]) if "probe_z" in probes.coords else p["probe_z"]
    k = wavenumber(p["period"], d, p["gravity"])
    gain = 2.0 * math.pi / p["period"] * math.cosh(k * z) / math.sinh(k * d)
    try:
        sim = wave_signal.incident_reflected(t[sel], probes["eta"].values[sel, 0],
                                             probes["u"].values[sel, 0], p["period"], gain)
        ref = wave_signal.incident_reflected(t[sel], probes["eta_ref"].values[sel, 0],
                                             probes["u_ref"].values[sel, 0], p["period"], gain)
        return {"probe_reflection": sim.reflection,
                "probe_incident_ratio": sim.incident / ref.incident}
    except (ValueError, ZeroDivisionError):
        return {"probe_reflection": math.nan, "probe_incident_ratio": math.nan}


def slow_part_norms(name: str, t, sel, num, ref, period: float) -> dict[str, float]:
    """``probe_l1_wave_<name>`` and ``probe_slow_rms_<name>`` from the whole signal
    ``num`` and its reference ``ref`` (the running mean needs the samples around the
    window's edges), over the window ``sel``."""
    try:
        slow = wave_signal.period_mean(t, num - ref, period)
        wave = wave_signal.l1_relative_wave_band(t, ref, num, period, select=sel)
        s = slow[sel]
        s = s[np.isfinite(s)]
        rms = float(np.sqrt(np.mean(s * s))) if s.size else math.nan
    except ValueError:  # too short a series, a period not on the sampling grid
        wave = rms = math.nan
    return {f"probe_l1_wave_{name}": wave, f"probe_slow_rms_{name}": rms}
