"""The engine's outputs as the harness's result Dataset.

The schema is the reference backend's (``backends/numba_ref``): particle fields
``x z u w p rho`` on (snapshot_time, particle), ``kind`` on (particle), probe series
``probe_u probe_w probe_eta probe_flag`` on (time, probe), run facts as attributes.
What differs, and is said in the attributes:

* the particles are DualSPHysics's (its lattice, count and order, :mod:`.layout`),
  ordered by its particle id ``Idp`` (coordinate ``particle_id``): boundaries first
  (fixed: bed and far wall, kind 1; moving: the piston, kind 2), then the fluid
  (kind 0); a particle the engine excluded is NaN from then on;
* a snapshot is the first PART file at or after the requested time
  (``snapshot_time`` is the requested time, ``snapshot_time_engine`` the PART's, at
  most one step later);
* ``p`` is the engine's equation of state applied to its density,
  p = B ((rho / rho0)^gamma - 1) with the B, rho0, gamma of ``Part_Head.ibi4`` (the
  engine does not store pressure);
* the probe series are the gauges' samples (taken at the first step at or after
  each multiple of the probe interval) interpolated linearly onto the multiples;
  velocity from the Shepard-normalised mesh gauge (NaN and flag bit 1 where the
  kernel sum is below 0.5, as the harness's probes), eta = SWL gauge surface minus the
  still-water level (NaN and flag bit 2 where the gauge found no crossing: it then
  reports its lowest or highest point).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import xarray as xr

from harness.problem import FLAG_ETA_NONE, FLAG_VELOCITY_THIN

from .case_xml import KC_DUMMY, Gauge
from .outputs import (Head, part_files, part_number, part_time, read_excluded,
                      read_mesh_velocity, read_part, read_swl_gauge)

FIELDS = ("x", "z", "u", "w", "p", "rho")


def interpolate(t_src: np.ndarray, v_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of (t_src, v_src) at t_dst; NaN outside [t_src[0], t_src[-1]]
    and wherever a bracketing sample is NaN."""
    t_src, v_src, t_dst = (np.asarray(a, float) for a in (t_src, v_src, t_dst))
    out = np.full(t_dst.shape, np.nan)
    if t_src.size == 0:
        return out
    order = np.argsort(t_src, kind="stable")
    t_src, v_src = t_src[order], v_src[order]
    if t_src.size == 1:
        out[np.isclose(t_dst, t_src[0], rtol=0, atol=1e-12)] = v_src[0]
        return out
    j = np.clip(np.searchsorted(t_src, t_dst, side="right"), 1, t_src.size - 1)
    t0, t1, v0, v1 = t_src[j - 1], t_src[j], v_src[j - 1], v_src[j]
    span = np.where(t1 > t0, t1 - t0, 1.0)
    f = np.clip((t_dst - t0) / span, 0.0, 1.0)
    val = v0 + f * (v1 - v0)
    val = np.where(f == 0.0, v0, np.where(f == 1.0, v1, val))
    inside = (t_dst >= t_src[0] - 1e-12) & (t_dst <= t_src[-1] + 1e-12)
    out[inside] = val[inside]
    return out


def probe_times(t_reached: float, interval: float) -> np.ndarray:
    n = int(math.floor(t_reached / interval + 1e-9)) + 1
    return np.arange(n) * interval


def probe_series(out_dir: Path, gauges: tuple[Gauge, ...], n_vel: int, n_eta: int,
                 still_level: float, times: np.ndarray) -> dict[str, np.ndarray]:
    """probe_u, probe_w, probe_eta, probe_flag on (time, probe) from the gauge CSVs."""
    npr = max(n_vel, n_eta)
    u = np.full((times.size, npr), np.nan)
    w = np.full((times.size, npr), np.nan)
    eta = np.full((times.size, npr), np.nan)
    for g in gauges:
        path = out_dir / g.csv_name
        if g.kind == "mesh":
            t, gu, gw = read_mesh_velocity(path, KC_DUMMY)
            u[:, g.probe] = interpolate(t, gu, times)
            w[:, g.probe] = interpolate(t, gw, times)
        elif g.kind == "swl":
            s = read_swl_gauge(path)
            tol = 1e-6
            none = (s["swlz"] <= s["z0"] + tol) | (s["swlz"] >= s["z2"] - tol)
            z = np.where(none, np.nan, s["swlz"])
            eta[:, g.probe] = interpolate(s["t"], z, times) - still_level
    flag = np.zeros((times.size, npr), np.int8)
    flag[:, :n_vel] |= np.where(np.isnan(u[:, :n_vel]), FLAG_VELOCITY_THIN, 0).astype(np.int8)
    flag[:, :n_eta] |= np.where(np.isnan(eta[:, :n_eta]), FLAG_ETA_NONE, 0).astype(np.int8)
    out = {"probe_flag": flag}
    if n_vel:
        out["probe_u"], out["probe_w"] = u, w
    if n_eta:
        out["probe_eta"] = eta
    return out


def select_parts(data_dir: Path, output_times, t_last: float | None = None,
                 tol: float = 1e-9) -> list[tuple[float, Path, float]]:
    """(requested time, PART file, its time) for each requested time a PART reached:
    the first PART at or after it (and not after ``t_last`` when given)."""
    files = part_files(data_dir)
    times = np.array([part_time(f) for f in files])
    chosen = []
    for t in output_times:
        idx = np.nonzero(times >= float(t) - tol)[0]
        if idx.size == 0:
            continue
        k = int(idx[0])
        if t_last is not None and times[k] > t_last + tol:
            continue
        chosen.append((float(t), files[k], float(times[k])))
    return chosen


def part_clock(chosen, parts: dict[str, np.ndarray]) -> tuple[list[float], list[int]]:
    """The engine's own clock at each chosen PART (``select_parts``), from the rows of
    ``RunPARTs.csv`` (:func:`.outputs.read_parts_csv`): ``SimRuntime`` (the solver's
    seconds since its simulation started, PART writing included) and the steps up to
    that PART (the sum of its ``Steps`` column, which counts each PART's own steps).
    NaN and -1 for a PART the file has no row of."""
    numbers = np.asarray(parts.get("Part", np.zeros(0)), float)
    runtime = np.asarray(parts.get("SimRuntime", np.full(numbers.size, np.nan)), float)
    steps = np.nan_to_num(np.asarray(parts.get("Steps", np.zeros(numbers.size)), float))
    cumulative = np.cumsum(steps)
    clock, taken = [], []
    for _, path, _ in chosen:
        rows = np.nonzero(numbers == float(part_number(path)))[0]
        if rows.size:
            clock.append(float(runtime[rows[0]]))
            taken.append(int(cumulative[rows[0]]))
        else:
            clock.append(math.nan)
            taken.append(-1)
    return clock, taken


def _fill(out: dict[str, np.ndarray], part, head: Head) -> None:
    i = part.idp
    out["x"][i] = part.pos[:, 0]
    out["z"][i] = part.pos[:, 2]
    out["u"][i] = part.vel[:, 0]
    out["w"][i] = part.vel[:, 2]
    rho = np.asarray(part.rho, np.float64)
    out["rho"][i] = rho
    v = head.values
    b, rho0, gamma = float(v["B"]), float(v["RhopZero"]), float(v["Gamma"])
    out["p"][i] = b * ((rho / rho0) ** gamma - 1.0)


def fields_of(path: Path, head: Head, excluded_from: Path | None = None
              ) -> dict[str, np.ndarray]:
    """x z u w p rho of every particle (by Idp) in a PART file: NaN for one the engine
    excluded, or, with ``excluded_from`` (the run's data folder), its state when it was
    excluded (from ``PartOut_*.obi4``, up to this PART's time)."""
    part = read_part(path)
    out = {k: np.full(head.n, np.nan) for k in FIELDS}
    if excluded_from is not None:
        for f in sorted(Path(excluded_from).glob("PartOut_*.obi4")):
            for gone in read_excluded(f):
                if gone.time <= part.time + 1e-12:
                    _fill(out, gone, head)
    _fill(out, part, head)
    return out


def snapshot_dataset(head: Head, chosen) -> xr.Dataset:
    n = head.n
    snaps = [fields_of(path, head) for _, path, _ in chosen]
    data = {k: (("snapshot_time", "particle"),
                np.stack([s[k] for s in snaps]) if snaps else np.zeros((0, n)))
            for k in FIELDS}
    data["kind"] = (("particle",), head.kinds())
    coords = {
        "snapshot_time": np.array([c[0] for c in chosen], float),
        "particle": np.arange(n),
        "particle_id": (("particle",), np.arange(n, dtype=np.int64),
                        {"long_name": "DualSPHysics particle id (Idp)"}),
        "snapshot_time_engine": (("snapshot_time",), np.array([c[2] for c in chosen], float),
                                 {"units": "s", "long_name": "time of the engine's PART file"}),
    }
    return xr.Dataset(data, coords=coords)
