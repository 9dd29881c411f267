"""Reports: turn run, study, comparison and perf files into one HTML page and a summary.

:func:`build_report` opens every input with :func:`harness.storage.open_result`
(a folder stands for every ``*.nc`` under it), gathers what each file holds and
writes, into the output folder,

* ``index.html`` -- one self-contained page: inline CSS, every figure embedded as
  a base64 PNG ``data:`` URI, no script and no external resource;
* ``summary.md`` -- the same tables in Markdown, linking the figure PNGs that are
  written to ``figures/`` beside it.

Sections (each appears only when its inputs hold the data it needs): overview,
run status, convergence (log-log L1 against dp with the fitted slope, its 95 %
band and a slope-one reference, as the paper's Figs. 3-4), Taylor-Green decay
of the peak velocity, particle snapshots (the paper's Fig. 2), probe time series
against theory, performance (particle-steps per second against particle count,
cost exponent, pytest-benchmark tables), nightly metric history, provenance and
parameters. The figures themselves are drawn by :mod:`harness.figures`.

A file that cannot be read, or is not a harness result, is a
:class:`~harness.errors.StorageError` naming it; a bad benchmark JSON or history
table is a :class:`ReportError`. Both are :class:`~harness.errors.HarnessError`,
which the command line reports on one line with exit status 2.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html as _html
import itertools
import json
import math
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from . import figures as figs
from . import metrics, storage
from .errors import HarnessError

__all__ = ["ReportError", "ReportResult", "build_report", "collect_paths"]

#: the particle kinds of the run schema (harness.problem.KIND_NAMES)
_DEFAULT_KINDS = {0: "fluid", 1: "wall", 2: "piston"}
#: names a free-surface flag on the particles may have (nonzero = on the surface)
_FREE_SURFACE_VARS = ("free_surface", "is_free_surface", "free_surface_flag", "fs", "surface")
#: short axis labels of the known norms
_METRIC_LABELS = {
    "l1_speed": "L1 relative error of |v| (eq. 22)",
    "l1_u": "L1 relative error of u (eq. 22)",
    "l1_w": "L1 relative error of w (eq. 22)",
    "l1_p": "L1 relative error of p (mean removed)",
    "linf_peak": "relative error of the peak speed",
    "probe_l1_u": "L1 relative error of u at the probe",
    "probe_l1_w": "L1 relative error of w at the probe",
    "probe_l1_eta": "L1 relative error of eta at the probe",
}
_PROVENANCE_KEYS = ("harness_version", "git_commit", "git_dirty", "host", "platform", "python",
                    "cpu_model", "n_cpus")
#: attributes that are results or bookkeeping, not parameters of a run
_NOT_PARAMETERS = {
    "title", "Conventions", storage.KIND_ATTR, storage.SCHEMA_ATTR, "spec_json",
    "spec_json_coarsest", "traceback", "start_time", "end_time", "status", "reason", "steps",
    "wall_time", "throughput", "throughput_units", "t_reached", "diverged_time", "dt_min",
    "dt_max", "probe_window_samples", "free_surface_particles_mean", "run_key",
    "source_fingerprint", "cached",
}
_RESULT_PREFIXES = ("time_", "probe_l1_", "amplitude_ratio_", "phase_lag_", "probe_mean_",
                    "version_")
_FIRST_PARAMETERS = ("case", "scheme", "variant", "backend", "backend_version", "dp", "nx", "h",
                     "nu", "c0_used", "t_end", "seed", "n_particles", "n_fluid", "n_wall",
                     "n_piston", "spec_hash")


class ReportError(HarnessError):
    """A report input other than a result file (benchmark JSON, history) is unusable."""


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote.

    ``html`` and ``markdown`` are the two pages, ``figures`` the PNG files of the
    figures (each also embedded once in the HTML page, in this order),
    ``inputs`` the result files read and ``notes`` anything that was skipped.
    """

    html: Path
    markdown: Path
    figures: tuple[Path, ...]
    inputs: tuple[Path, ...]
    notes: tuple[str, ...] = ()


# --------------------------------------------------------------------------
# the report's content, independent of its two renderings
# --------------------------------------------------------------------------

@dataclass
class _Text:
    text: str


@dataclass
class _Table:
    header: list[str]
    rows: list[list[str]]
    caption: str = ""
    status_col: int | None = None
    highlight: set[int] = field(default_factory=set)


@dataclass
class _Fig:
    slug: str
    caption: str
    png: bytes
    wide: bool = False
    number: int = 0
    file: str = ""


@dataclass
class _Details:
    summary: str
    blocks: list


@dataclass
class _Section:
    anchor: str
    title: str
    blocks: list


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------

def _py(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.item() if v.size == 1 else v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return v


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _num(v: Any, spec: str = ".3g") -> str:
    x = _f(v)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    return format(x, spec)


def _int(v: Any) -> str:
    x = _f(v)
    return str(int(round(x))) if math.isfinite(x) else "–"


def _text(v: Any, limit: int = 160) -> str:
    v = _py(v)
    if isinstance(v, float):
        s = _num(v, ".6g")
    elif isinstance(v, (list, tuple)):
        s = ", ".join(_text(e, 40) for e in v)
    else:
        s = " ".join(str(v).split())
    return s if len(s) <= limit else s[: limit - 1] + "…"


def _duration(seconds: Any) -> str:
    x = _f(seconds)
    if not math.isfinite(x):
        return "–"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if abs(x) >= scale or unit == "ns":
            return f"{x / scale:.4g} {unit}"
    return f"{x:.3g} s"


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()
    return s[:60] or "figure"


def _display(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _status_of(v: Any) -> str:
    s = str(_py(v) if v is not None else "").strip()
    return s or "unknown"


# --------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------

def collect_paths(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The result files named by *paths*: a file as given, a folder as every
    ``*.nc`` under it (recursively, sorted); duplicates are dropped."""
    out: list[Path] = []
    seen: set[Path] = set()
    given = list(paths)
    if not given:
        raise ReportError("no input given: name at least one result file or folder")
    for raw in given:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*.nc") if q.is_file())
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
    if "probes" in tree.children:
        run.probes = tree["probes"].to_dataset(inherit=False)
    return run


def _load_results(files: Sequence[Path]) -> tuple[list[_Run], list[_Flat]]:
    runs: list[_Run] = []
    flats: list[_Flat] = []
    counters = {"run": 0, "study": 0, "comparison": 0, "perf": 0}
    prefix = {"run": "R", "study": "S", "comparison": "C", "perf": "P"}
    for path in files:
        obj = storage.open_result(path)
        kind = str(_py(obj.attrs.get(storage.KIND_ATTR, "run")))
        counters[kind] = counters.get(kind, 0) + 1
        rid = f"{prefix.get(kind, 'X')}{counters[kind]}"
        if isinstance(obj, xr.DataTree):
            runs.append(_read_run(rid, path, obj))
        else:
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


# --------------------------------------------------------------------------
# figures, guarded: a figure that cannot be drawn becomes a note, not a crash
# --------------------------------------------------------------------------

class _Builder:
    def __init__(self) -> None:
        self.notes: list[str] = []

    def figure(self, slug: str, caption: str, draw, wide: bool = False) -> _Fig | None:
        try:
            fig = draw()
            png = figs.to_png(fig)
        except Exception as exc:  # a figure must not take the whole report down
            self.notes.append(f"figure '{slug}' could not be drawn: "
                              f"{type(exc).__name__}: {' '.join(str(exc).split())}")
            return None
        return _Fig(slug=slug, caption=caption, png=png, wide=wide)


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------

def _section_overview(runs, flats, benches, history, notes_missing) -> _Section:
    paths = [r.path for r in runs] + [f.path for f in flats] + [p for p, _ in benches]
    try:
        common = Path(os.path.commonpath([str(p.absolute().parent) for p in paths]))
    except ValueError:
        common = None

    def shown(p: Path) -> str:
        if common is not None and common != Path(common.anchor):
            try:
                return str(p.absolute().relative_to(common))
            except ValueError:
                pass
        return _display(p)

    rows = []
    for r in runs:
        a = r.attrs
        rows.append([r.id, "run", shown(r.path), r.label, _status_of(a.get("status"))])
    for f in flats:
        st = ""
        if "status" in f.ds:
            vals = [str(v) for v in np.asarray(f.ds["status"].values).ravel()]
            counts = {s: vals.count(s) for s in dict.fromkeys(vals)}
            st = ", ".join(f"{n} {s}" for s, n in counts.items())
        rows.append([f.id, f.kind, shown(f.path), f.label, st or "–"])
    for p, data in benches:
        rows.append(["B", "benchmark", shown(p), f"pytest-benchmark, "
                     f"{len(data['benchmarks'])} benchmarks", "–"])
    under = (f" (files under {_display(common)})" if common is not None
             and common != Path(common.anchor) else "")
    blocks: list = [_Table(["id", "kind", "file", "what", "status"], rows,
                           caption="Inputs" + under, status_col=4)]
    counts = defaultdict(int)
    for r in runs:
        counts[_status_of(r.attrs.get("status"))] += 1
    if runs:
        blocks.insert(0, _Text(f"{len(runs)} run file(s): " + ", ".join(
            f"{n} {s}" for s, n in sorted(counts.items())) + f"; {len(flats)} study, "
            "comparison or perf file(s)."))
    if history is not None:
        blocks.append(_Text(f"Nightly history: {history['night'].nunique()} night(s), "
                            f"{history['metric'].nunique()} metric(s)."))
    if notes_missing:
        blocks.append(_Text("Not in these inputs: " + "; ".join(notes_missing) + "."))
    return _Section("overview", "Overview", blocks)


def _section_status(runs: list[_Run], flats: list[_Flat]) -> _Section | None:
    header = ["id", "case", "scheme", "variant", "backend", "dp", "particles", "steps",
              "t reached [s]", "status", "reason"]
    rows = []
    have = {(str(r.attrs.get("spec_hash", "")), str(r.attrs.get("backend", "")))
            for r in runs}
    for r in runs:
        a = r.attrs
        rows.append([r.id, _text(a.get("case", "")), _text(a.get("scheme", "")),
                     _text(a.get("variant", "")) or "–", _text(a.get("backend", "")),
                     _num(a.get("dp"), ".4g"), _int(a.get("n_particles")), _int(a.get("steps")),
                     f"{_num(a.get('t_reached', r.last_time), '.4g')} / {_num(a.get('t_end'), '.4g')}",
                     _status_of(a.get("status")), _text(a.get("reason", "")) or "–"])
    for f in flats:
        ds = f.ds
        if "status" not in ds or "dp" not in ds["status"].dims:
            continue
        a = f.attrs
        st = ds["status"]
        other = [d for d in st.dims if d != "dp"]
        for combo in itertools.product(*(range(ds.sizes[d]) for d in other)):
            sel = dict(zip(other, combo))
            tag = ", ".join(str(_py(ds[d].values[i])) if d in ds.coords else f"{d} {i}"
                            for d, i in sel.items())
            for i in range(ds.sizes["dp"]):
                pt = {**sel, "dp": i}

                def get(name, default=""):
                    if name not in ds:
                        return default
                    v = ds[name]
                    return _py(v.isel({k: j for k, j in pt.items() if k in v.dims}).values)

                key = (str(get("spec_hash")), str(a.get("backend", "")))
                if key[0] and key in have:
                    continue
                rows.append([f.id, _text(a.get("case", "")),
                             _text(get("scheme") or a.get("scheme", "")) or "–",
                             tag or _text(a.get("variant", "")) or "–",
                             _text(a.get("backend", "")), _num(ds["dp"].values[i], ".4g"),
                             _int(get("n_particles", math.nan)), _int(get("steps", math.nan)),
                             "–", _status_of(get("status")), _text(get("reason")) or "–"])
    if not rows:
        return None
    bad = [r for r in rows if r[9] != "ok"]
    text = (f"{len(rows)} run(s); all ok." if not bad else
            f"{len(rows)} run(s); {len(bad)} not ok (diverged runs keep the snapshots they "
            "completed; failed runs record the error).")
    return _Section("status", "Run status", [_Text(text), _Table(header, rows, status_col=9)])


@dataclass
class _Conv:
    case: str
    metric: str
    ylabel: str
    source: str
    series: figs.ConvergenceSeries
    n_fit: int
    extra: dict
    points: list  # rows for the norms table: (dp, nx, n, status, err)


def _norm_names(ds: xr.Dataset) -> list[str]:
    if "metric" in ds.coords:
        cand = [str(m) for m in np.asarray(ds["metric"].values).ravel()]
    else:
        cand = [str(n) for n in ds.data_vars if re.match(r"^(probe_)?(l1|linf)_", str(n))]
    return [n for n in cand if n in ds.data_vars and "dp" in ds[n].dims
            and ds[n].dtype.kind == "f"]


def _pick(ds: xr.Dataset, name: str, sel: dict, default=math.nan):
    if name not in ds.variables:
        return default
    v = ds[name]
    v = v.isel({k: i for k, i in sel.items() if k in v.dims})
    return v


def _convergence_series(f: _Flat) -> list[_Conv]:
    ds = f.ds
    a = f.attrs
    out = []
    if "dp" not in ds.dims:
        return out
    dp = np.asarray(ds["dp"].values, float)
    for m in _norm_names(ds):
        other = [d for d in ds[m].dims if d != "dp"]
        for combo in itertools.product(*(range(ds.sizes[d]) for d in other)):
            sel = dict(zip(other, combo))
            err = np.asarray(_pick(ds, m, sel).values, float).ravel()
            st = _pick(ds, "status", sel, None)
            if st is not None and "dp" in st.dims and st.ndim == 1:
                status = [str(s) for s in st.values]
            else:
                status = ["ok"] * dp.size
            ok = np.array([s == "ok" for s in status])
            used = ok & np.isfinite(err) & (err > 0)

            def scalar(name):
                v = _pick(ds, name, sel, None)
                if v is None or "metric" not in v.dims:
                    return math.nan
                try:
                    return _f(v.sel(metric=m).values)
                except (KeyError, ValueError):
                    return math.nan

            order, lo, hi = scalar("order"), scalar("order_ci_low"), scalar("order_ci_high")
            const = math.nan
            for cname in ("order_constant", "fit_constant", "constant"):
                const = scalar(cname)
                if math.isfinite(const):
                    break
            if used.sum() >= 2 and not (math.isfinite(order) and math.isfinite(const)):
                try:
                    fit = metrics.fit_order(dp[used], err[used])
                except ValueError:
                    fit = None
                if fit is not None:
                    if not math.isfinite(order):
                        order, lo, hi = fit.order, fit.ci_low, fit.ci_high
                    lx, ly = np.log(dp[used]), np.log(err[used])
                    const = math.exp(float(ly.mean() - order * lx.mean()))
            tag = ", ".join(str(_py(ds[d].values[i])) if d in ds.coords else f"{d} {i}"
                            for d, i in sel.items())
            if f.kind == "study" or not tag:
                label = str(a.get("variant") or a.get("scheme") or f.id)
                if a.get("backend") and f.kind == "study":
                    label += f" · {a['backend']}"
                if tag:
                    label += f" · {tag}"
            else:
                label = tag
            nx = _pick(ds, "nx", sel, None)
            npart = _pick(ds, "n_particles", sel, None)
            pts = []
            for i in range(dp.size):
                pts.append((dp[i],
                            _f(nx.values[i]) if nx is not None and nx.ndim == 1 else math.nan,
                            _f(npart.values[i]) if npart is not None and npart.ndim == 1
                            else math.nan,
                            status[i], err[i]))
            extra = {k: scalar(k) for k in ("order_stderr", "order_r_squared", "gci_order",
                                             "gci_fine")}
            long = _METRIC_LABELS.get(m) or str(ds[m].attrs.get("long_name", m))
            if len(long) > 48:
                long = m
            out.append(_Conv(
                case=str(a.get("case", "?")), metric=m, ylabel=long, source=f.id,
                series=figs.ConvergenceSeries(label=label, dp=dp, err=err, used=used,
                                              order=order, ci_low=lo, ci_high=hi,
                                              constant=const),
                n_fit=int(used.sum()), extra=extra, points=pts))
    return out


def _section_convergence(flats: list[_Flat], b: _Builder) -> _Section | None:
    convs = [c for f in flats if f.kind in ("study", "comparison") or "dp" in f.ds.dims
             for c in _convergence_series(f)]
    if not convs:
        return None
    # unique labels within a case
    by_case_label = defaultdict(set)
    for c in convs:
        by_case_label[(c.case, c.series.label)].add(c.source)
    for c in convs:
        if len(by_case_label[(c.case, c.series.label)]) > 1:
            c.series = figs.ConvergenceSeries(**{**c.series.__dict__,
                                                 "label": f"{c.series.label} ({c.source})"})
    blocks: list = [_Text(
        "Error norms against the particle spacing on log-log axes (the paper's Figs. 3-4). "
        "Points are the runs; each line is the least-squares fit C dp^p, the shaded band "
        "the fit with slopes at the ends of the 95 % confidence interval of p, pivoting "
        "about the centroid of the fitted points; the dotted line has slope one. Hollow "
        "markers are runs that did not finish ok (left out of the fit).")]
    groups: dict[tuple[str, str], list[_Conv]] = defaultdict(list)
    for c in convs:
        groups[(c.case, c.metric)].append(c)
    figures = []
    for (case, metric), cs in groups.items():
        if not any(np.any(c.series.used) for c in cs):
            continue
        fig = b.figure(f"convergence-{case}-{metric}",
                       f"{case}: {cs[0].ylabel} against dp, {len(cs)} line(s).",
                       lambda cs=cs, case=case: figs.convergence(
                           f"{case}: {cs[0].ylabel}", cs[0].ylabel, [c.series for c in cs]),
                       wide=len(cs) > 6)
        if fig:
            figures.append(fig)
    blocks.extend(figures)
    order_rows = []
    for c in convs:
        s = c.series
        ci = (f"[{_num(s.ci_low, '.3f')}, {_num(s.ci_high, '.3f')}]"
              if math.isfinite(s.ci_low) or math.isinf(s.ci_low) else "–")
        order_rows.append([c.source, c.case, s.label, c.metric, _num(s.order, ".3f"),
                           _num(c.extra.get("order_stderr"), ".3f"), ci,
                           _num(c.extra.get("order_r_squared"), ".3f"),
                           _num(c.extra.get("gci_order"), ".3f"),
                           _num(c.extra.get("gci_fine"), ".2e"), str(c.n_fit)])
    blocks.append(_Table(["source", "case", "series", "metric", "order p", "± stderr",
                          "95 % CI", "R²", "three-grid p", "GCI fine", "points"], order_rows,
                         caption="Fitted orders of convergence"))
    # norms at each dp: one row per (source, series, dp), one column per metric
    table: dict[tuple, dict] = {}
    metrics_seen: list[str] = []
    for c in convs:
        if c.metric not in metrics_seen:
            metrics_seen.append(c.metric)
        for dp, nx, n, st, e in c.points:
            key = (c.source, c.series.label, float(dp))
            row = table.setdefault(key, {"nx": nx, "n": n, "status": st})
            row[c.metric] = e
    rows = [[src, lab, _num(dp, ".4g"), _int(v["nx"]), _int(v["n"]), v["status"],
             *(_num(v.get(m), ".3e") for m in metrics_seen)]
            for (src, lab, dp), v in table.items()]
    blocks.append(_Table(["source", "series", "dp", "nx", "particles", "status",
                          *metrics_seen], rows, caption="Error norms at each resolution",
                         status_col=5))
    for f in flats:  # the parameters of each variant of a comparison (Table 3)
        ds = f.ds
        if "variant" not in ds.dims:
            continue
        cols = [str(c) for c in ds.coords if c != "variant" and ds[c].dims == ("variant",)]
        if not cols:
            continue
        rows = [[str(_py(ds["variant"].values[i])),
                 *(_text(ds[c].values[i], 70) for c in cols)] for i in range(ds.sizes["variant"])]
        blocks.append(_Table(["variant", *cols], rows,
                             caption=f"Variants of {f.id} and their parameters"))
    return _Section("convergence", "Convergence", blocks)


def _section_decay(runs: list[_Run], b: _Builder) -> _Section | None:
    groups: dict[tuple, list[_Run]] = defaultdict(list)
    seen: set[tuple[str, str]] = set()
    for r in runs:
        a = r.attrs
        if str(a.get("case")) != "taylor_green" and "case_velocity" not in a:
            continue
        key = (str(a.get("spec_hash", "") or r.id), str(a.get("backend", "")))
        if key in seen:  # the same run stored twice (e.g. on its own and in a study)
            continue
        seen.add(key)
        U, L = _f(a.get("case_velocity")), _f(a.get("case_length"))
        nu = _f(a.get("nu"))
        if not math.isfinite(nu) and math.isfinite(_f(a.get("case_re"))):
            nu = U * L / _f(a.get("case_re"))
        if not (math.isfinite(U) and math.isfinite(L) and L > 0 and math.isfinite(nu)):
            continue
        if not np.isfinite(r.peak).any():
            continue
        groups[(round(U, 12), round(L, 12), round(nu, 15))].append(r)
    if not groups:
        return None
    # runs with only a start and an end snapshot say little about the decay's shape:
    # where some run has three or more snapshots, show those
    n_all = sum(len(rs) for rs in groups.values())
    rich = {k: [r for r in rs if np.isfinite(r.peak).sum() >= 3] for k, rs in groups.items()}
    if any(rich.values()):
        groups = {k: rs for k, rs in rich.items() if rs}
    n_shown = sum(len(rs) for rs in groups.values())
    blocks: list = [_Text(
        "Peak speed max|v| over the fluid particles at each snapshot against the exact "
        "decay U e^(bt) of the Taylor-Green vortex, b = -8 π² ν / L² (left), and its "
        "relative error (right). The particles need not sit where |v| peaks, so the "
        "sampled maximum starts slightly below U on a coarse lattice."
        + ("" if n_shown == n_all else
           f" Runs with three or more snapshots are shown ({n_shown} of {n_all})."))]
    for (U, L, nu), rs in groups.items():
        rate = -8.0 * math.pi ** 2 * nu / L ** 2
        rs = sorted(rs, key=lambda r: (r.group, -_f(r.attrs.get("dp"))))
        for k in range(0, len(rs), 10):
            chunk = rs[k:k + 10]
            series = [figs.DecaySeries(f"{r.id} {r.attrs.get('scheme', '')} "
                                       f"nx={_int(r.attrs.get('nx'))}", r.times, r.peak)
                      for r in chunk]
            title = f"Taylor-Green decay: U = {U:g} m/s, L = {L:g} m, ν = {nu:g} m²/s"
            fig = b.figure(f"tg-decay-{k}", title + f"; runs {', '.join(r.id for r in chunk)}.",
                           lambda series=series, title=title, U=U, rate=rate:
                           figs.taylor_green_decay(title, series, U, rate), wide=True)
            if fig:
                blocks.append(fig)
    return _Section("decay", "Taylor-Green decay of the peak velocity", blocks)


def _representatives(runs: list[_Run], need) -> list[_Run]:
    best: dict[tuple, _Run] = {}
    for r in runs:
        if not need(r):
            continue
        g = r.group
        if g not in best or _f(r.attrs.get("n_particles")) >= _f(best[g].attrs.get("n_particles")):
            best[g] = r
    return list(best.values())


def _section_snapshots(runs: list[_Run], b: _Builder) -> _Section | None:
    reps = _representatives(runs, lambda r: r.snap is not None)
    if not reps:
        return None
    n_with = sum(1 for r in runs if r.snap is not None)
    blocks: list = [_Text(
        "Particles at the last stored snapshot, coloured by velocity magnitude (with velocity "
        "vectors) and by pressure, as the paper's Fig. 2. Fluid particles are plain circles, "
        "free-surface particles circles with a magenta rim, wall particles squares with a black "
        "rim and piston particles diamonds with an orange rim. "
        f"One run per case, scheme, variant and backend (the finest): {len(reps)} of "
        f"{n_with} run(s) with snapshots.")]
    for r in reps:
        s = r.snap
        cats = s["cats"]
        counts = ", ".join(f"{int(np.count_nonzero(cats == c))} {c.replace('_', ' ')}"
                           for c in dict.fromkeys(cats.tolist()))
        status = _status_of(r.attrs.get("status"))
        cap = (f"{r.id}: {r.label}, t = {_num(r.last_time, '.4g')} s"
               f"{'' if status == 'ok' else f' ({status})'}; {counts}.")
        fig = b.figure(f"snapshot-{r.id}", cap,
                       lambda r=r, s=s: figs.particle_snapshot(
                           f"{r.id}: {r.label}", s["x"], s["z"], s["u"], s["w"], s["p"],
                           s["cats"], dp=_f(r.attrs.get("dp")), time=r.last_time), wide=True)
        if fig:
            blocks.append(fig)
    return _Section("snapshots", "Particle snapshots", blocks)


def _probe_window(r: _Run) -> tuple[float, float] | None:
    for src, k0, k1 in ((r.probes.attrs if r.probes is not None else {}, "window_start",
                         "window_end"), (r.attrs, "window_start", "window_end"),
                        (r.attrs, "case_window_start", "case_window_end")):
        a, b = _f(_py(src.get(k0))), _f(_py(src.get(k1)))
        if math.isfinite(a) and math.isfinite(b) and b > a:
            return a, b
    return None


_PROBE_UNITS = {"u": "u [m/s]", "w": "w [m/s]", "eta": "η [m]"}


def _section_probes(runs: list[_Run], b: _Builder) -> _Section | None:
    def usable(r: _Run) -> bool:
        pr = r.probes
        return (pr is not None and "time" in pr.dims and pr.sizes["time"] > 0
                and any(v in pr for v in ("u", "w", "eta")))

    reps = _representatives(runs, usable)
    if not reps:
        return None
    blocks: list = [_Text(
        "Probe time series of the simulation (solid) against theory (dashed); the shaded "
        "band is the settled window over which the probe norms are taken. One run per case, "
        "scheme, variant and backend (the finest).")]
    for r in reps:
        pr = r.probes
        t = np.asarray(pr["time"].values, float)
        nprobe = pr.sizes.get("probe", 1)
        cols = list(range(min(nprobe, 3)))
        panels = []
        for name in ("u", "w", "eta"):
            if name not in pr:
                continue
            columns = []
            for j in cols:
                sim = pr[name].isel(probe=j).values if "probe" in pr[name].dims else pr[name].values
                ref = None
                if f"{name}_ref" in pr:
                    rv = pr[f"{name}_ref"]
                    ref = rv.isel(probe=j).values if "probe" in rv.dims else rv.values
                head = f"probe {j}"
                if "probe_x" in pr and "probe_z" in pr:
                    head += (f" (x = {_f(pr['probe_x'].values[j]):g} m, "
                             f"z = {_f(pr['probe_z'].values[j]):g} m)")
                columns.append((head, np.asarray(sim, float),
                                None if ref is None else np.asarray(ref, float)))
            panels.append({"label": _PROBE_UNITS.get(name, name), "columns": columns})
        window = _probe_window(r)
        if window is None:
            cap = f"{r.id}: {r.label}; no settled window recorded."
        else:
            cap = f"{r.id}: {r.label}; settled window {window[0]:g}-{window[1]:g} s"
            if t.size and (window[0] >= float(np.nanmax(t)) or window[1] <= float(np.nanmin(t))):
                cap += f", beyond the series (which ends at t = {float(np.nanmax(t)):g} s)"
            cap += "."
        if nprobe > 3:
            cap += f" First 3 of {nprobe} probes."
        fig = b.figure(f"probes-{r.id}", cap,
                       lambda r=r, t=t, panels=panels, window=window:
                       figs.probe_series(f"{r.id}: {r.label}", t, panels, window), wide=True)
        if fig:
            blocks.append(fig)
    keys = []
    for r in runs:
        for k in r.attrs:
            if k.startswith(("probe_l1_", "amplitude_ratio_", "phase_lag_")) and k not in keys:
                keys.append(k)
    if keys:
        rows = [[r.id, r.label, *(_num(r.attrs.get(k), ".4g") for k in keys)]
                for r in runs if any(k in r.attrs for k in keys)]
        blocks.append(_Table(["id", "run", *keys], rows,
                             caption="Probe norms over the settled window"))
    return _Section("probes", "Probe time series", blocks)


def _perf_points(runs: list[_Run], flats: list[_Flat]) -> list[dict]:
    pts: list[dict] = []
    seen: set[tuple[str, str]] = set()

    def add(pt: dict) -> None:
        key = (str(pt.get("spec_hash") or ""), str(pt["backend"]))
        if key[0]:
            if key in seen:
                return
            seen.add(key)
        pts.append(pt)

    for r in runs:
        a = r.attrs
        add({"source": r.id, "case": str(a.get("case", "?")), "backend": str(a.get("backend", "?")),
             "scheme": str(a.get("scheme", "?")), "n": _f(a.get("n_particles")),
             "throughput": _f(a.get("throughput")), "wall_time": _f(a.get("wall_time")),
             "steps": _f(a.get("steps")), "status": _status_of(a.get("status")),
             "spec_hash": a.get("spec_hash", "")})
    for f in flats:
        ds = f.ds
        if "throughput" not in ds.data_vars:
            continue
        nname = next((n for n in ("n_particles", "particles", "n") if n in ds.variables), None)
        if nname is None:
            continue
        keep = ["throughput"] + [n for n in ("wall_time", "steps", "status", "spec_hash",
                                             "backend", "scheme", "case")
                                 if n in ds.data_vars and n != nname]
        sub = ds[keep]
        if nname in ds.data_vars:
            sub = sub.assign(_n=ds[nname])
        try:
            df = sub.to_dataframe().reset_index()
        except Exception:
            continue
        ncol = "_n" if "_n" in df.columns else nname
        a = f.attrs
        for _, row in df.iterrows():
            scheme = row.get("scheme") if "scheme" in df.columns else a.get("scheme")
            if scheme is None and "variant" in df.columns:
                scheme = row["variant"]
            add({"source": f.id, "case": str(row["case"]) if "case" in df.columns
                 else str(a.get("case", "?")),
                 "backend": str(row["backend"]) if "backend" in df.columns
                 else str(a.get("backend", "?")),
                 "scheme": str(scheme if scheme is not None else "?"), "n": _f(row[ncol]),
                 "throughput": _f(row["throughput"]),
                 "wall_time": _f(row["wall_time"]) if "wall_time" in df.columns else math.nan,
                 "steps": _f(row["steps"]) if "steps" in df.columns else math.nan,
                 "status": str(row["status"]) if "status" in df.columns else "ok",
                 "spec_hash": str(row["spec_hash"]) if "spec_hash" in df.columns else ""})
    return pts


def _section_performance(runs, flats, benches, b: _Builder) -> _Section | None:
    pts = _perf_points(runs, flats)
    good = [p for p in pts if p["status"] == "ok" and math.isfinite(p["n"]) and p["n"] > 0
            and math.isfinite(p["throughput"]) and p["throughput"] > 0]
    blocks: list = []
    if good:
        cases = {p["case"] for p in good}
        groups: dict[tuple, list[dict]] = defaultdict(list)
        for p in good:
            groups[(p["case"], p["backend"], p["scheme"])].append(p)
        series, rows = [], []
        for (case, backend, scheme), ps in sorted(groups.items()):
            n = np.array([p["n"] for p in ps])
            th = np.array([p["throughput"] for p in ps])
            fit = None
            if np.unique(n).size >= 2:
                try:
                    fit = metrics.cost_exponent(n, n / th)
                except ValueError:
                    fit = None
            label = f"{backend} · {scheme}" if len(cases) == 1 else f"{case} · {backend} · {scheme}"
            series.append(figs.ThroughputSeries(label, n, th,
                                                fit.order if fit else math.nan))
            if fit is None:
                a_txt = "– (one size)" if np.unique(n).size < 2 else "–"
            else:
                a_txt = _num(fit.order, ".3f")
                if math.isfinite(fit.stderr):
                    a_txt += (f" ± {fit.stderr:.3f} [{_num(fit.ci_low, '.3f')}, "
                              f"{_num(fit.ci_high, '.3f')}]")
            rows.append([case, backend, scheme, str(len(ps)),
                         f"{int(n.min())} – {int(n.max())}", _num(np.median(th), ".4g"),
                         f"{_num(th.min(), '.4g')} – {_num(th.max(), '.4g')}", a_txt])
        blocks.append(_Text(
            "Throughput in particle-steps per second (N × steps / wall time of the whole run) "
            "against the particle count N, per backend and scheme, from the run and study "
            "files. The cost exponent a is the least-squares slope of ln(time per step) "
            "against ln N (time per step ~ N^a; a = 1 is ideal), with its standard error and "
            "95 % interval where three or more runs allow. Runs that were not ok are left out; "
            "the first run in a process includes just-in-time compilation."))
        fig = b.figure("throughput", "Particle-steps per second against particle count.",
                       lambda: figs.throughput("Throughput", series), wide=len(series) > 6)
        if fig:
            blocks.append(fig)
        blocks.append(_Table(["case", "backend", "scheme", "runs", "particles",
                              "median pst/s", "range pst/s", "cost exponent a"], rows,
                             caption="Throughput per backend and scheme"))
        detail = [[p["source"], p["case"], p["backend"], p["scheme"], _int(p["n"]),
                   _int(p["steps"]), _num(p["wall_time"], ".3g"), _num(p["throughput"], ".4g")]
                  for p in sorted(good, key=lambda p: (p["case"], p["backend"], p["scheme"],
                                                       p["n"]))]
        blocks.append(_Details(f"All {len(good)} timed run(s)", [_Table(
            ["source", "case", "backend", "scheme", "particles", "steps", "wall s", "pst/s"],
            detail)]))
    if benches:
        blocks.append(_Text("pytest-benchmark results (times per call; IQR is the "
                            "interquartile range; ops = 1 / mean)."))
        all_names, meds, q1s, q3s, srcs = [], [], [], [], []
        for p, data in benches:
            mi = data.get("machine_info") or {}
            ci = data.get("commit_info") or {}
            cpu = mi.get("cpu") or {}
            cpu_name = cpu.get("brand_raw") or cpu.get("brand") if isinstance(cpu, dict) else cpu
            meta = ", ".join(x for x in (
                f"saved {data.get('datetime')}" if data.get("datetime") else "",
                f"commit {str(ci.get('id', ''))[:12]}{' (dirty)' if ci.get('dirty') else ''}"
                if ci.get("id") else "",
                f"host {mi.get('node')}" if mi.get("node") else "",
                f"CPU {cpu_name}" if cpu_name else "",
                f"Python {mi.get('python_version')}" if mi.get("python_version") else "",
                f"pytest-benchmark {data.get('version')}" if data.get("version") else "") if x)
            rows = []
            for bm in data["benchmarks"]:
                st = bm["stats"]
                extra = bm.get("extra_info") or {}
                ex = ", ".join(f"{k}={_num(v, '.4g') if isinstance(v, (int, float)) and not isinstance(v, bool) and k.endswith('_per_s') else _text(v, 40)}"
                               for k, v in extra.items())
                rows.append([_text(bm.get("name", "?"), 80), _text(bm.get("group") or "–"),
                             _duration(st.get("median")), _duration(st.get("iqr")),
                             _duration(st.get("mean")), _num(st.get("ops"), ".4g"),
                             _int(st.get("rounds")), ex or "–"])
                all_names.append(str(bm.get("name", "?")))
                med = _f(st.get("median"))
                meds.append(med)
                q1s.append(_f(st.get("q1", med)))
                q3s.append(_f(st.get("q3", med)))
                srcs.append(p.name)
            blocks.append(_Table(["benchmark", "group", "median", "IQR", "mean", "ops/s",
                                  "rounds", "extra_info"], rows,
                                 caption=f"{_display(p)}" + (f" ({meta})" if meta else "")))
        keep = [i for i, m in enumerate(meds) if math.isfinite(m) and m > 0]
        if keep and len(keep) <= 60:
            fig = b.figure("benchmarks", "pytest-benchmark medians with interquartile ranges.",
                           lambda: figs.benchmark_medians(
                               "pytest-benchmark", [all_names[i] for i in keep],
                               [meds[i] for i in keep], [q1s[i] for i in keep],
                               [q3s[i] for i in keep], [srcs[i] for i in keep]), wide=True)
            if fig:
                blocks.append(fig)
    if not blocks:
        return None
    return _Section("performance", "Performance", blocks)


_FAIL_WORDS = ("fail", "regress", "bad", "error")
#: most metric-history panels drawn (three figures of twelve)
_HISTORY_PANELS = 36


def _section_history(history: pd.DataFrame | None, b: _Builder) -> _Section | None:
    if history is None or history.empty:
        return None
    df = history
    nights = list(dict.fromkeys(df["night"].tolist()))
    labels = nights
    try:
        parsed = pd.to_datetime(pd.Series(nights), utc=True, format="mixed")
        if parsed.notna().all():
            pairs = sorted(zip(parsed, nights))
            nights = [n for _, n in pairs]
            short = [t.strftime("%Y-%m-%d %H:%M") for t, _ in pairs]
            labels = short if len(set(short)) == len(short) else nights
    except (ValueError, TypeError):
        pass
    index = {n: i for i, n in enumerate(nights)}
    metrics_ = list(dict.fromkeys(df["metric"].tolist()))
    panels = []
    rows = []
    for m in metrics_:
        sub = df[df["metric"] == m].copy()
        sub["_x"] = sub["night"].map(index)
        sub = sub.sort_values("_x", kind="stable").drop_duplicates("_x", keep="last")
        thr = sub["threshold"].to_numpy(float) if "threshold" in sub.columns else None
        failed = None
        if "verdict" in sub.columns:
            v = sub["verdict"].astype(str).str.lower()
            failed = v.map(lambda s: any(w in s for w in _FAIL_WORDS)).to_numpy(bool)
        panels.append({"metric": m, "x": sub["_x"].to_numpy(float),
                       "value": sub["value"].to_numpy(float), "threshold": thr,
                       "failed": failed})
        last = sub.iloc[-1]
        prev = sub.iloc[-2]["value"] if len(sub) > 1 else math.nan
        rows.append([m, str(last["night"]), _num(last["value"], ".4g"), _num(prev, ".4g"),
                     _num(last["threshold"], ".4g") if "threshold" in sub.columns else "–",
                     str(last["verdict"]) if "verdict" in sub.columns else "–"])
    blocks: list = []
    if len(nights) < 2:
        blocks.append(_Text(f"One night so far ({nights[0] if nights else '-'}): the history "
                            "plots start with the second night; the table holds its values."))
    else:
        # failing metrics first, then those with a threshold, then the rest; at most
        # _HISTORY_PANELS panels (the table below lists every metric)
        def rank(pnl):
            f = pnl["failed"]
            t = pnl["threshold"]
            return (0 if f is not None and len(f) and f[-1] else
                    1 if t is not None and np.isfinite(t).any() else 2)

        shown = sorted(panels, key=rank)[:_HISTORY_PANELS]  # stable: file order within
        more = (f" The {len(shown)} shown are the failing metrics first, then those with a "
                f"threshold; all {len(panels)} are in the table.") if len(shown) < len(panels) else ""
        blocks.append(_Text(f"Each metric over {len(nights)} nights; dashed: its threshold; "
                            "crosses: nights whose verdict failed." + more))
        for k in range(0, len(shown), 12):
            chunk = shown[k:k + 12]
            fig = b.figure(f"history-{k // 12 + 1}", "Nightly metric history "
                           f"({', '.join(p['metric'] for p in chunk)}).",
                           lambda chunk=chunk: figs.metric_history("Nightly history", labels,
                                                                   chunk),
                           wide=True)
            if fig:
                blocks.append(fig)
    blocks.append(_Table(["metric", "last night", "value", "previous", "threshold", "verdict"],
                         rows, caption="Latest value of each metric", status_col=5))
    return _Section("history", "Nightly history", blocks)


def _parameters(attrs: dict) -> dict[str, Any]:
    out = {}
    for k, v in attrs.items():
        if k in _NOT_PARAMETERS or k in _PROVENANCE_KEYS or k.startswith(_RESULT_PREFIXES):
            continue
        out[k] = v
    return out


def _param_order(keys: Iterable[str]) -> list[str]:
    keys = list(dict.fromkeys(keys))
    first = [k for k in _FIRST_PARAMETERS if k in keys]
    case = sorted(k for k in keys if k.startswith("case_"))
    scheme = sorted(k for k in keys if k.startswith("scheme_"))
    rest = sorted(k for k in keys if k not in first and k not in case and k not in scheme)
    return first + case + scheme + rest


def _section_provenance(runs: list[_Run], flats: list[_Flat]) -> _Section:
    items = [(r.id, r.path, "run", r.attrs) for r in runs] + \
            [(f.id, f.path, f.kind, f.attrs) for f in flats]
    envs: dict[tuple, list[str]] = {}
    files = []
    for rid, path, kind, a in items:
        commit = str(a.get("git_commit", "") or "")
        commit = (commit[:12] if commit else "not a git checkout") + (
            " (dirty)" if commit and int(_f(a.get("git_dirty", 0)) or 0) else "")
        pkgs = ", ".join(f"{k[len('version_'):]} {v}" for k, v in a.items()
                         if k.startswith("version_"))
        backend = a.get("backend", "")
        if a.get("backend_version"):
            backend = f"{backend} {a['backend_version']}"
        cpu = _text(a.get("cpu_model", "–"))
        if a.get("n_cpus"):
            cpu += f" ({_int(a['n_cpus'])} CPUs)"
        env = (_text(a.get("harness_version", "–")), commit, _text(a.get("host", "–")), cpu,
               _text(a.get("python", "–")), _text(a.get("platform", "–"), 80),
               _text(backend) or "–", pkgs or "–")
        envs.setdefault(env, []).append(rid)
        files.append([rid, kind, path.name, _text(a.get("start_time", "–")),
                      _text(a.get("end_time", "–")), _text(a.get("spec_hash", "–"))])
    rows = [[", ".join(ids), *env] for env, ids in envs.items()]
    blocks: list = [
        _Table(["inputs", "harness", "git commit", "host", "cpu", "python", "platform",
                "backend", "packages"], rows,
               caption="Where and with what the inputs were produced (one row per environment)"),
        _Table(["id", "kind", "file", "started", "ended", "spec hash"], files,
               caption="Input files")]
    by_case: dict[str, list[tuple[str, dict]]] = defaultdict(list)
    for rid, _, _, a in items:
        by_case[str(a.get("case", "?"))].append((rid, _parameters(a)))
    for case, params in by_case.items():
        keys = _param_order(k for _, p in params for k in p)
        if not keys:
            continue
        differ = {k for k in keys if len({_text(p.get(k, "–")) for _, p in params}) > 1}
        hl = {i for i, k in enumerate(keys) if k in differ}
        tables = []
        for c in range(0, len(params), 6):
            cols = params[c:c + 6]
            body = [[k, *(_text(p.get(k, "–"), 80) for _, p in cols)] for k in keys]
            tables.append(_Table(["parameter", *(rid for rid, _ in cols)], body, highlight=hl))
        if differ and len(params) > 1:
            dk = [k for k in keys if k in differ]
            body = [[k, *(_text(p.get(k, "–"), 80) for _, p in params[:12])] for k in dk]
            blocks.append(_Table(["parameter", *(rid for rid, _ in params[:12])], body,
                                 caption=f"{case}: parameters that differ between its "
                                 f"{len(params)} inputs"
                                 + (" (first 12 shown)" if len(params) > 12 else "")))
        blocks.append(_Details(f"{case}: every parameter of each input ({len(keys)} "
                               f"parameters; {len(differ)} differ, highlighted)", tables))
    return _Section("provenance", "Provenance and parameters", blocks)


# --------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------

_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;
margin:0;color:#1d2330;background:#f4f6f9;line-height:1.45;font-size:15px}
header{background:#1f3a5f;color:#fff;padding:18px 28px 14px}
header h1{margin:0;font-size:1.45em;font-weight:600}
header p{margin:4px 0 0;opacity:.85;font-size:.88em}
nav{background:#fff;border-bottom:1px solid #dde1e7;padding:7px 28px}
nav a{margin-right:16px;color:#1f3a5f;text-decoration:none;font-size:.9em;white-space:nowrap}
nav a:hover{text-decoration:underline}
main{max-width:1320px;margin:0 auto;padding:6px 24px 40px}
section{background:#fff;border:1px solid #dde1e7;border-radius:6px;padding:4px 20px 14px;
margin:16px 0}
h2{font-size:1.18em;border-bottom:2px solid #e4e8ee;padding-bottom:5px;margin:12px 0 10px}
p{margin:6px 0 10px}
.figs{display:grid;grid-template-columns:repeat(auto-fit,minmax(560px,1fr));gap:14px;
margin:10px 0}
figure{margin:0;border:1px solid #e4e8ee;border-radius:4px;padding:6px;background:#fff}
figure.wide{grid-column:1/-1}
figure img{display:block;max-width:100%;height:auto;margin:0 auto}
figcaption{font-size:.82em;color:#4a5263;margin-top:4px}
.scroll{overflow-x:auto;margin:8px 0 12px}
table{border-collapse:collapse;font-size:.8em}
caption{text-align:left;font-weight:600;font-size:1.05em;padding:4px 0;color:#2b3445}
th,td{border:1px solid #dde1e7;padding:3px 7px;text-align:left;white-space:nowrap;
vertical-align:top}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.wrap{white-space:normal;overflow-wrap:anywhere;min-width:220px;max-width:640px}
thead th{background:#eef1f5;position:sticky;top:0}
tbody tr:nth-child(even){background:#fafbfc}
tr.diff td{background:#fff4d6}
.badge{display:inline-block;padding:0 8px;border-radius:9px;font-size:.9em;font-weight:600;
background:#e8ebf0;color:#3a4252}
.badge.ok,.badge.pass{background:#d9f2e1;color:#17652f}
.badge.diverged,.badge.warn{background:#fde6c8;color:#8a4b00}
.badge.failed,.badge.fail,.badge.regression{background:#fad4d4;color:#8d1b1b}
details{margin:8px 0}
details summary{cursor:pointer;font-weight:600;color:#1f3a5f}
footer{color:#6a7282;font-size:.8em;text-align:center;padding:10px}
"""

_NUMERIC = re.compile(r"^[−+-]?(\d[\d,]*\.?\d*|\.\d+)([eE][−+-]?\d+)?( ?[a-zµ]*s)?$|^[–∞]$")


def _badge(status: str) -> str:
    s = status.strip().lower()
    if any(w in s for w in ("fail", "regress", "error")):
        cls = "failed"
    elif "diverg" in s or "warn" in s:
        cls = "diverged"
    elif re.search(r"\b(ok|pass|passed|accepted)\b", s):
        cls = "ok"
    else:
        cls = ""
    return f'<span class="badge {cls}">{_html.escape(status)}</span>'


def _html_table(t: _Table) -> str:
    out = ['<div class="scroll"><table>']
    if t.caption:
        out.append(f"<caption>{_html.escape(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_html.escape(h)}</th>" for h in t.header)
               + "</tr></thead><tbody>")
    for i, row in enumerate(t.rows):
        cells = []
        for j, c in enumerate(row):
            if t.status_col is not None and j == t.status_col and c not in ("–", ""):
                cells.append(f"<td>{_badge(c)}</td>")
                continue
            cls = "num" if _NUMERIC.match(c) else ("wrap" if len(c) > 60 else "")
            cells.append(f'<td class="{cls}">{_html.escape(c)}</td>' if cls
                         else f"<td>{_html.escape(c)}</td>")
        tr = '<tr class="diff">' if i in t.highlight else "<tr>"
        out.append(tr + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _html_blocks(blocks: list) -> str:
    out = []
    pending: list[_Fig] = []

    def flush():
        if pending:
            out.append('<div class="figs">' + "".join(
                f'<figure class="{"wide" if f.wide else ""}"><img alt="Figure {f.number}: '
                f'{_html.escape(f.caption, quote=True)}" src="data:image/png;base64,'
                f'{base64.b64encode(f.png).decode("ascii")}"><figcaption><b>Figure {f.number}.'
                f"</b> {_html.escape(f.caption)}</figcaption></figure>" for f in pending)
                + "</div>")
            pending.clear()

    for blk in blocks:
        if isinstance(blk, _Fig):
            pending.append(blk)
            continue
        flush()
        if isinstance(blk, _Text):
            out.append(f"<p>{_html.escape(blk.text)}</p>")
        elif isinstance(blk, _Table):
            out.append(_html_table(blk))
        elif isinstance(blk, _Details):
            out.append(f"<details><summary>{_html.escape(blk.summary)}</summary>"
                       f"{_html_blocks(blk.blocks)}</details>")
    flush()
    return "".join(out)


def _render_html(title: str, subtitle: str, sections: list[_Section]) -> str:
    nav = "".join(f'<a href="#{s.anchor}">{_html.escape(s.title)}</a>' for s in sections)
    body = "".join(f'<section id="{s.anchor}"><h2>{_html.escape(s.title)}</h2>'
                   f"{_html_blocks(s.blocks)}</section>" for s in sections)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{_html.escape(title)}</title><style>{_CSS}</style></head><body>"
            f"<header><h1>{_html.escape(title)}</h1><p>{_html.escape(subtitle)}</p></header>"
            f"<nav>{nav}</nav><main>{body}</main>"
            "<footer>Generated by sph-harness report. Self-contained page: figures are "
            "embedded, no external resources.</footer></body></html>\n")


def _md_cell(c: str) -> str:
    return c.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _md_table(t: _Table) -> str:
    lines = []
    if t.caption:
        lines.append(f"**{_md_cell(t.caption)}**\n")
    lines.append("| " + " | ".join(_md_cell(h) for h in t.header) + " |")
    lines.append("|" + "|".join("---" for _ in t.header) + "|")
    for i, row in enumerate(t.rows):
        cells = [_md_cell(c) for c in row]
        if i in t.highlight and cells:
            cells[0] = f"**{cells[0]}**"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _md_blocks(blocks: list, level: int = 3) -> str:
    out = []
    for blk in blocks:
        if isinstance(blk, _Text):
            out.append(blk.text + "\n")
        elif isinstance(blk, _Table):
            out.append(_md_table(blk))
        elif isinstance(blk, _Fig):
            out.append(f"![Figure {blk.number}]({blk.file})\n\n*Figure {blk.number}.* "
                       f"{blk.caption}\n")
        elif isinstance(blk, _Details):
            out.append(f"{'#' * level} {blk.summary}\n")
            out.append(_md_blocks(blk.blocks, level + 1))
    return "\n".join(out)


def _render_md(title: str, subtitle: str, sections: list[_Section]) -> str:
    parts = [f"# {title}\n", f"{subtitle}\n",
             "Contents: " + ", ".join(f"[{s.title}](#{s.anchor})" for s in sections) + "\n"]
    for s in sections:
        parts.append(f'<a id="{s.anchor}"></a>\n\n## {s.title}\n')
        parts.append(_md_blocks(s.blocks))
    return "\n".join(parts)


_FIG_NAME = re.compile(r"^fig\d{2,}_[a-z0-9-]+\.png$")


# --------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------

def build_report(paths: Iterable[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
                 extra_json: Iterable[str | os.PathLike[str]] = (),
                 history: pd.DataFrame | str | os.PathLike[str] | None = None, *,
                 title: str | None = None) -> ReportResult:
    """Write ``index.html`` and ``summary.md`` (plus ``figures/*.png``) into *out_dir*.

    *paths* are run, study, comparison or perf files, or folders (every ``*.nc``
    under them). *extra_json* are pytest-benchmark JSON files (as written with
    ``--benchmark-json`` or ``--benchmark-autosave``; a folder stands for every
    ``*.json`` under it). *history* is a DataFrame or CSV path with the columns
    ``night, metric, value`` and optionally ``threshold, verdict``.

    Raises :class:`~harness.errors.StorageError` for an unreadable or foreign
    result file and :class:`ReportError` for other bad inputs, before anything is
    written.
    """
    files = collect_paths(paths)
    runs, flats = _load_results(files)
    benches = _load_benchmarks(extra_json)
    hist = _load_history(history)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(exist_ok=True)
    except OSError as exc:
        raise ReportError(f"{out}: cannot create the report folder "
                          f"({exc.strerror or exc})") from exc

    b = _Builder()
    built = [
        ("status", _section_status(runs, flats)),
        ("convergence", _section_convergence(flats, b)),
        ("decay", _section_decay(runs, b)),
        ("snapshots", _section_snapshots(runs, b)),
        ("probes", _section_probes(runs, b)),
        ("performance", _section_performance(runs, flats, benches, b)),
        ("history", _section_history(hist, b)),
    ]
    missing_text = {
        "status": "run status (no run, study or comparison rows)",
        "convergence": "convergence (no study or comparison file)",
        "decay": "Taylor-Green decay (no Taylor-Green run file)",
        "snapshots": "particle snapshots (no run file with snapshots)",
        "probes": "probe time series (no run file with probes)",
        "performance": "performance (no timed run and no benchmark JSON)",
        "history": "nightly history (none given)",
    }
    missing = [missing_text[k] for k, s in built if s is None]
    sections = [_section_overview(runs, flats, benches, hist, missing)]
    sections += [s for _, s in built if s is not None]
    sections.append(_section_provenance(runs, flats))

    # number the figures in page order and write their PNGs
    for old in (out / "figures").iterdir():
        if old.is_file() and _FIG_NAME.match(old.name):
            old.unlink()
    fig_paths: list[Path] = []

    def walk(blocks):
        for blk in blocks:
            if isinstance(blk, _Fig):
                blk.number = len(fig_paths) + 1
                name = f"fig{blk.number:02d}_{_slug(blk.slug)}.png"
                blk.file = f"figures/{name}"
                target = out / "figures" / name
                target.write_bytes(blk.png)
                fig_paths.append(target)
            elif isinstance(blk, _Details):
                walk(blk.blocks)

    for s in sections:
        walk(s.blocks)

    from . import __version__

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    title = title or "sph-harness report"
    subtitle = (f"{len(files)} result file(s), {len(benches)} benchmark file(s); generated "
                f"{now} by sph-harness {__version__}.")
    html_path = out / "index.html"
    md_path = out / "summary.md"
    storage.write_bytes_atomic(html_path, _render_html(title, subtitle, sections), fsync=False)
    storage.write_bytes_atomic(md_path, _render_md(title, subtitle, sections), fsync=False)
    return ReportResult(html=html_path, markdown=md_path, figures=tuple(fig_paths),
                        inputs=tuple(files), notes=tuple(b.notes))
