"""Report inputs: the result files named on the command line (runs as
:class:`_Run`, study, comparison and perf files as :class:`_Flat`),
pytest-benchmark JSON files and the nightly metric history."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from .. import storage
from ..errors import HarnessError
from ..problem import DIVERGED_GROUP
from .formatting import _f, _int, _py

#: the particle kinds of the run schema (harness.problem.KIND_NAMES)
_DEFAULT_KINDS = {0: "fluid", 1: "wall", 2: "piston"}
#: names a free-surface flag on the particles may have (nonzero = on the surface)
_FREE_SURFACE_VARS = ("free_surface", "is_free_surface", "free_surface_flag", "fs", "surface")


class ReportError(HarnessError):
    """A report input other than a result file (benchmark JSON, history) is unusable."""



def collect_paths(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The result files named by *paths*: a file as given, a folder as every
    ``*.nc`` under it (recursively, sorted) but checkpoints (``*.ckpt.nc``, runs
    still in progress); duplicates are dropped."""
    out: list[Path] = []
    seen: set[Path] = set()
    given = list(paths)
    if not given:
        raise ReportError("no input given: name at least one result file or folder")
    for raw in given:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*.nc")
                           if q.is_file() and not q.name.endswith(".ckpt.nc"))
            if not found:
                raise ReportError(f"{p}: folder holds no result files (*.nc)")
        else:
            found = [p]
        for q in found:
            key = q.resolve() if q.exists() else q.absolute()
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out


@dataclass
class _Run:
    id: str
    path: Path
    attrs: dict
    times: np.ndarray
    peak: np.ndarray
    last_time: float | None = None
    snap: dict | None = None          # x, z, u, w, p, cats at the last snapshot
    #: True when ``snap`` is the state a diverged run was stopped in (its
    #: ``diverged_state`` group), not a completed snapshot
    snap_at_divergence: bool = False
    probes: xr.Dataset | None = None

    @property
    def label(self) -> str:
        a = self.attrs
        parts = [str(a.get("case", "?")), str(a.get("scheme", "?"))]
        if a.get("variant"):
            parts[-1] += f" / {a['variant']}"
        parts.append(str(a.get("backend", "?")))
        dp = _f(a.get("dp"))
        res = f"dp = {dp:g}" if math.isfinite(dp) else ""
        if "nx" in a:
            res += f" (nx = {_int(a['nx'])})"
        return " · ".join(parts + ([res] if res else []))

    @property
    def group(self) -> tuple:
        a = self.attrs
        return (str(a.get("case", "")), str(a.get("scheme", "")), str(a.get("variant", "")),
                str(a.get("backend", "")))


@dataclass
class _Flat:
    """A study, comparison or perf file: a flat Dataset."""

    id: str
    path: Path
    kind: str
    ds: xr.Dataset

    @property
    def attrs(self) -> dict:
        return {k: _py(v) for k, v in self.ds.attrs.items()}

    @property
    def label(self) -> str:
        a = self.attrs
        if self.kind == "study":
            s = str(a.get("variant") or a.get("scheme") or "?")
            if a.get("variant") and a.get("scheme"):
                s = f"{a['scheme']} / {a['variant']}"
            return f"{a.get('case', '?')} · {s} · {a.get('backend', '?')}"
        return f"{a.get('case', '?')} · {self.kind}" + (
            f" · {a['backend']}" if a.get("backend") else "")


def _categories(root: xr.Dataset, it: int) -> np.ndarray:
    n = root.sizes.get("particle", 0)
    if "kind" not in root:
        return np.full(n, "fluid", dtype=object)
    kind = root["kind"]
    codes = kind.values[it] if "snapshot_time" in kind.dims else kind.values
    names = dict(_DEFAULT_KINDS)
    fv, fm = kind.attrs.get("flag_values"), kind.attrs.get("flag_meanings")
    if fv is not None and fm:
        vals = np.atleast_1d(np.asarray(fv)).tolist()
        means = str(fm).split()
        if len(vals) == len(means):
            names = {int(v): m for v, m in zip(vals, means)}
    cats = np.array([names.get(int(c), f"kind {int(c)}") for c in np.asarray(codes)], dtype=object)
    for name in _FREE_SURFACE_VARS:
        if name in root and "particle" in root[name].dims:
            flag = root[name]
            fl = flag.values[it] if "snapshot_time" in flag.dims else flag.values
            fl = np.asarray(fl)
            on = (fl != 0) if fl.dtype.kind != "f" else (np.nan_to_num(fl) != 0)
            cats[on & (cats == "fluid")] = "free_surface"
            break
    return cats


def _read_run(rid: str, path: Path, tree: xr.DataTree) -> _Run:
    root = tree.to_dataset(inherit=False)
    attrs = {k: _py(v) for k, v in tree.attrs.items()}
    # probe norms from the stored series: a file older than a norm still shows it
    from ..runner import probe_norms_of

    attrs.update({k: float(v) for k, v in probe_norms_of(tree).items()
                  if k not in ("probe_window_samples",)})
    times = np.asarray(root["snapshot_time"].values, float) if "snapshot_time" in root.coords \
        else np.zeros(0)
    nt = times.size
    peak = np.full(nt, math.nan)
    run = _Run(rid, path, attrs, times, peak)
    have = all(v in root and "snapshot_time" in root[v].dims for v in ("x", "z", "u", "w"))
    if nt and have:
        last = None
        for it in range(nt):
            cats = _categories(root, it)
            fluid = np.isin(cats, ("fluid", "free_surface"))
            u, w = root["u"].values[it], root["w"].values[it]
            sp = np.hypot(u, w)[fluid if fluid.any() else slice(None)]
            if np.isfinite(sp).any():
                peak[it] = float(np.nanmax(sp))
            if np.isfinite(root["x"].values[it]).any():
                last = it
        if last is not None:
            p = root["p"].values[last] if "p" in root else np.zeros(root.sizes["particle"])
            run.snap = {k: np.asarray(root[k].values[last], float) for k in ("x", "z", "u", "w")}
            run.snap["p"] = np.asarray(p, float)
            run.snap["cats"] = _categories(root, last)
            run.last_time = float(times[last])
    if DIVERGED_GROUP in tree.children:
        _use_diverged_state(run, root, tree[DIVERGED_GROUP].to_dataset(inherit=False))
    if "probes" in tree.children:
        run.probes = tree["probes"].to_dataset(inherit=False)
    return run


def _use_diverged_state(run: _Run, root: xr.Dataset, st: xr.Dataset) -> None:
    """Show a diverged run where it blew up: its ``diverged_state`` replaces the last
    snapshot in the particle figure (particles told apart by kind only; the
    free-surface flags of the last snapshot would be stale)."""
    if not all(v in st for v in ("x", "z", "u", "w")):
        return
    x, z = np.asarray(st["x"].values, float), np.asarray(st["z"].values, float)
    if not (np.isfinite(x) & np.isfinite(z)).any():
        return
    cats = _categories(root.drop_vars([v for v in _FREE_SURFACE_VARS if v in root]), 0)
    run.snap = {"x": x, "z": z, "u": np.asarray(st["u"].values, float),
                "w": np.asarray(st["w"].values, float),
                "p": np.asarray(st["p"].values, float) if "p" in st else np.zeros(x.size),
                "cats": cats}
    run.last_time = _f(st.attrs.get("time"))
    run.snap_at_divergence = True


def _load_results(files: Sequence[Path]) -> tuple[list[_Run], list[_Flat]]:
    runs: list[_Run] = []
    flats: list[_Flat] = []
    counters = {"run": 0, "study": 0, "comparison": 0, "perf": 0}
    prefix = {"run": "R", "study": "S", "comparison": "C", "perf": "P"}
    for path in files:
        obj = storage.open_result(path)
        kind = str(_py(obj.attrs.get(storage.KIND_ATTR, "run")))
        if kind == "checkpoint":
            raise ReportError(f"{path}: is a checkpoint (a run still in progress, at t = "
                              f"{_py(obj.attrs.get('t'))} s), not a result; rerun its "
                              "command to finish it")
        counters[kind] = counters.get(kind, 0) + 1
        rid = f"{prefix.get(kind, 'X')}{counters[kind]}"
        if isinstance(obj, xr.DataTree):
            runs.append(_read_run(rid, path, obj))
        else:
            if kind == "comparison":  # a file from before the backend axis: add it
                from ..comparison import with_backend_dim

                obj = with_backend_dim(obj)
            flats.append(_Flat(rid, path, kind, obj))
        del obj
    return runs, flats


def _load_benchmarks(paths: Iterable[str | os.PathLike[str]]) -> list[tuple[Path, dict]]:
    out = []
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.rglob("*.json"))
            if not found:
                raise ReportError(f"{p}: folder holds no pytest-benchmark JSON files")
            files.extend(found)
        else:
            files.append(p)
    for p in files:
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ReportError(f"{p}: cannot read benchmark JSON ({exc.strerror or exc})") from exc
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ReportError(f"{p}: not a JSON file ({' '.join(str(exc).split())})") from exc
        if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
            raise ReportError(f"{p}: not a pytest-benchmark JSON file (no 'benchmarks' list)")
        for b in data["benchmarks"]:
            if not isinstance(b, dict) or not isinstance(b.get("stats"), dict):
                raise ReportError(f"{p}: not a pytest-benchmark JSON file "
                                  "(a benchmark without 'stats')")
        out.append((p, data))
    return out


_HISTORY_COLUMNS = ("night", "metric", "value")


def _load_history(history: Any) -> pd.DataFrame | None:
    if history is None:
        return None
    if isinstance(history, pd.DataFrame):
        df = history.copy()
        where = "history table"
    else:
        p = Path(history)
        where = str(p)
        try:
            df = pd.read_csv(p)
        except FileNotFoundError:
            raise ReportError(f"{p}: no such history file") from None
        except pd.errors.EmptyDataError:  # an empty file: no night recorded yet
            return None
        except Exception as exc:
            raise ReportError(f"{p}: cannot read the history CSV "
                              f"({type(exc).__name__}: {' '.join(str(exc).split())})") from exc
    missing = [c for c in _HISTORY_COLUMNS if c not in df.columns]
    if missing:
        raise ReportError(f"{where}: history lacks the column(s) {', '.join(missing)} "
                          f"(needs night, metric, value[, threshold, verdict])")
    df = df.copy()
    df["night"] = df["night"].astype(str)
    df["metric"] = df["metric"].astype(str)
    df["value"] = pd.to_numeric(df["value"], errors="coerce")
    if "threshold" in df.columns:
        df["threshold"] = pd.to_numeric(df["threshold"], errors="coerce")
    return df
