"""Nightly verification: a suite of studies and comparisons, thresholds, baseline, history.

``sph-harness nightly --suite FILE.toml --out DIR [--baseline DIR] [--accept]`` runs
every entry of the suite through the executor (:mod:`harness.executor`; cached by
spec, backend, versions and a fingerprint of the solver source, so an interrupted
night resumes and an unchanged night reruns nothing), computes its metrics, checks
each against its threshold and against the baseline (the last accepted night),
writes the report (:func:`harness.report.build_report`), appends the night to the
history and prints a pass/fail table. Exit status 0 when every check holds, 1 on
any regression (the failing metrics are named), 2 on bad input (one line).

Suite file (TOML)::

    [suite]
    name = "smoke"                 # default: the file's stem
    description = "..."
    backend = "numba"              # default backend of the entries
    l1_tolerance = 0.10            # vs baseline: an L1 may grow by at most 10 %
    order_tolerance = 0.2          # vs baseline: an order may drop by at most 0.2
    max_slowdown = 2.0             # vs baseline: baseline throughput / tonight's <= 2
    throughput_same_host_only = true   # gate the slowdown only against a baseline
                                       # measured on this host (default true)

    [[study]]                      # a convergence study (like `sph-harness verify`)
    name = "tg_standard"           # unique; letters, digits, '_', '-', '.'
    case = "taylor_green"
    scheme = "standard"            # and/or variant = "SS"
    nx = [16, 32, 64]              # or dp = [...]: at least two resolutions
    t_end = 0.2
    params = { perturbation = 0.0 }    # any case or scheme parameter (as --set)
    seed = 0
    norms = ["l1_speed", "l1_u"]   # default: the case's norms
    max_l1 = { l1_speed = 0.05 }   # largest allowed L1 at the finest resolution
    min_order = { l1_speed = 0.8 } # smallest allowed fitted order
    # backend, max_slowdown, l1_tolerance, order_tolerance override [suite]

    [[comparison]]                 # a scheme-variant comparison (like `sph-harness compare`)
    name = "tg_table3"
    case = "taylor_green"
    variants = "table3"            # or ["SS", "case4", "corrected"]
    nx = [16, 32, 64]              # or dp; one resolution is allowed (no orders then)
    t_end = 0.2
    max_l1 = { l1_u = 0.05 }       # per variant, at the finest resolution
    min_order = { l1_u = 0.5 }     # per variant

Metrics (one row each in the table and in the history)
    ``<entry>.<norm>@dp=<dp>`` the L1 at every resolution (threshold: the finest only),
    ``<entry>.order(<norm>)``, ``<entry>.throughput`` (particle-steps per second of
    all the entry's runs together) and ``<entry>.failed_runs`` (runs not ``ok``; must
    be 0). A comparison adds the variant: ``<entry>.<variant>.<norm>@dp=<dp>``.

Verdicts
    An L1 fails above its ``max_l1`` or above ``(1 + l1_tolerance)`` times the
    baseline's value; an order fails below its ``min_order`` or more than
    ``order_tolerance`` below the baseline's; the throughput fails when the
    baseline's is more than ``max_slowdown`` times tonight's (only against a
    baseline from this host, unless ``throughput_same_host_only = false``); a metric
    without a value (a failed run, an order from too few runs) fails where it has a
    threshold or a baseline value. Cached runs keep the throughput they were
    measured with. With ``--accept`` the comparisons with the old baseline are only
    noted (the night replaces it), the absolute thresholds still hold, and the
    baseline becomes tonight's metrics.

Files under ``--out``
    ``runs/``      run, study and comparison files (and the cache index);
    ``report/``    the report (``index.html``, ``summary.md``), with ``history.csv``
                   (every night's rows, the history the report plots) and
                   ``nightly.csv`` (tonight's rows);
    ``history/``   one ``<night_id>.csv`` per night, written atomically (temporary
                   file + rename), so concurrent nights and crashed nights never leave
                   a partial or interleaved history; :func:`read_history` reads them;
    ``baseline/``  the default ``--baseline``: ``baseline.json`` (+ ``metrics.csv``)
                   of the last accepted night (``--accept``);
    ``nightly.json`` tonight's summary.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import re
import socket
import sys
import tomllib
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .errors import HarnessError

__all__ = ["Suite", "SuiteError", "load_suite", "run_nightly", "read_history",
           "NightResult", "Metric"]


class SuiteError(HarnessError):
    """A suite file that cannot be read or has unknown keys or bad values."""


SUITE_KEYS = {"name": str, "description": str, "backend": str, "l1_tolerance": float,
              "order_tolerance": float, "max_slowdown": float,
              "throughput_same_host_only": bool}
COMMON_ENTRY_KEYS = {"name": str, "case": str, "nx": list, "dp": list, "t_end": float,
                     "params": dict, "seed": int, "backend": str, "norms": list,
                     "max_l1": dict, "min_order": dict, "max_slowdown": float,
                     "l1_tolerance": float, "order_tolerance": float}
STUDY_KEYS = {**COMMON_ENTRY_KEYS, "scheme": str, "variant": str}
COMPARISON_KEYS = {**COMMON_ENTRY_KEYS, "variants": (str, list)}
TOP_KEYS = ("suite", "study", "comparison")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")

DEFAULT_L1_TOLERANCE = 0.10
DEFAULT_ORDER_TOLERANCE = 0.2


@dataclass
class Entry:
    kind: str  # "study" | "comparison"
    name: str
    case: str
    backend: str
    labels: list[str]  # study: one label (variant or scheme); comparison: the variants
    specs: dict[str, list]  # label -> specs (one per resolution)
    norms: list[str]
    max_l1: dict[str, float]
    min_order: dict[str, float]
    max_slowdown: float | None
    l1_tolerance: float
    order_tolerance: float


@dataclass
class Suite:
    path: Path
    name: str
    description: str
    entries: list[Entry]
    same_host_only: bool = True


# --------------------------------------------------------------------------
# reading a suite
# --------------------------------------------------------------------------

def _type_ok(value, kind) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    for k in kinds:
        if k is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if k is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if k not in (float, int) and isinstance(value, k):
            return True
    return False


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {str: "a string", float: "a number", int: "an integer", list: "a list",
             dict: "a table", bool: "true or false"}
    return " or ".join(names[k] for k in kinds)


def _check_table(where: str, table: dict, allowed: dict, path: Path) -> None:
    for key, value in table.items():
        if key not in allowed:
            raise SuiteError(f"{path}: unknown key '{key}' in {where}; "
                             f"allowed: {', '.join(allowed)}")
        if not _type_ok(value, allowed[key]):
            raise SuiteError(f"{path}: '{key}' in {where} must be {_type_name(allowed[key])}, "
                             f"got {value!r}")


def _thresholds(path, where, table, key, norms) -> dict[str, float]:
    out = {}
    for norm, v in (table.get(key) or {}).items():
        if norm not in norms:
            raise SuiteError(f"{path}: {key}.{norm} in {where}: unknown norm '{norm}'; "
                             f"known: {', '.join(norms)}")
        if not _type_ok(v, float) or not math.isfinite(float(v)):
            raise SuiteError(f"{path}: {key}.{norm} in {where} must be a number, got {v!r}")
        out[norm] = float(v)
    return out


def _positive(path, where, key, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise SuiteError(f"{path}: '{key}' in {where} must be a positive number, got {value!r}")
    return v


def load_suite(path: str | os.PathLike) -> Suite:
    """Read and validate a suite file; builds (and so validates) every run spec."""
    from .cases import get_case
    from .comparison import build_specs, resolve_variants

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SuiteError(f"{path}: no such suite file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SuiteError(f"{path}: cannot read the suite file ({exc})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: invalid TOML: {' '.join(str(exc).split())}") from None
    for key in raw:
        if key not in TOP_KEYS:
            raise SuiteError(f"{path}: unknown key '{key}' at the top level; "
                             f"allowed: [suite], [[study]], [[comparison]]")
    head = raw.get("suite", {})
    if not isinstance(head, dict):
        raise SuiteError(f"{path}: 'suite' must be a table ([suite])")
    _check_table("[suite]", head, SUITE_KEYS, path)
    defaults = {
        "backend": head.get("backend", "numba"),
        "l1_tolerance": float(head.get("l1_tolerance", DEFAULT_L1_TOLERANCE)),
        "order_tolerance": float(head.get("order_tolerance", DEFAULT_ORDER_TOLERANCE)),
        "max_slowdown": head.get("max_slowdown"),
    }
    entries: list[Entry] = []
    names: set[str] = set()
    for kind, allowed in (("study", STUDY_KEYS), ("comparison", COMPARISON_KEYS)):
        items = raw.get(kind, [])
        if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
            raise SuiteError(f"{path}: '{kind}' must be an array of tables ([[{kind}]])")
        for i, t in enumerate(items):
            label = t.get("name", f"#{i + 1}")
            where = f"[[{kind}]] '{label}'"
            _check_table(where, t, allowed, path)
            for req in ("name", "case"):
                if req not in t:
                    raise SuiteError(f"{path}: {where} needs '{req}'")
            name = t["name"]
            if not _NAME.match(name):
                raise SuiteError(f"{path}: name {name!r} in {where} may hold only letters, "
                                 "digits, '_', '-' and '.'")
            if name in names:
                raise SuiteError(f"{path}: two entries are named '{name}'")
            names.add(name)
            if ("nx" in t) == ("dp" in t):
                raise SuiteError(f"{path}: {where} needs exactly one of 'nx' and 'dp'")
            try:
                case = get_case(t["case"])
                norms = list(t.get("norms") or case.norms)
                bad = [n for n in norms if n not in case.study_norms()]
                if bad:
                    raise SuiteError(f"{path}: unknown norm '{bad[0]}' in {where}; "
                                     f"known: {', '.join(case.study_norms())}")
                res = {"nx": t.get("nx"), "dp": t.get("dp"), "t_end": t.get("t_end"),
                       "params": t.get("params") or {}, "seed": t.get("seed", 0)}
                if kind == "study":
                    if len(res["nx"] or res["dp"]) < 2:
                        raise SuiteError(f"{path}: {where} needs at least two resolutions")
                    lab = t.get("variant") or t.get("scheme") or "standard"
                    from .api import _specs

                    specs = {lab: _specs(t["case"], t.get("scheme"), t.get("variant"),
                                         nx=res["nx"], dp=res["dp"], t_end=res["t_end"],
                                         params=res["params"], seed=res["seed"])}
                    labels = [lab]
                else:
                    if "variants" not in t:
                        raise SuiteError(f"{path}: {where} needs 'variants'")
                    labels = resolve_variants(t["variants"])
                    specs = build_specs(t["case"], labels, nx=res["nx"], dp=res["dp"],
                                        t_end=res["t_end"], params=res["params"],
                                        seed=res["seed"])
            except SuiteError:
                raise
            except HarnessError as exc:
                raise SuiteError(f"{path}: {where}: {exc}") from None
            ms = t.get("max_slowdown", defaults["max_slowdown"])
            entries.append(Entry(
                kind=kind, name=name, case=t["case"], backend=t.get("backend",
                                                                    defaults["backend"]),
                labels=labels, specs=specs, norms=norms,
                max_l1=_thresholds(path, where, t, "max_l1", norms),
                min_order=_thresholds(path, where, t, "min_order", norms),
                max_slowdown=None if ms is None else _positive(path, where, "max_slowdown", ms),
                l1_tolerance=float(t.get("l1_tolerance", defaults["l1_tolerance"])),
                order_tolerance=float(t.get("order_tolerance", defaults["order_tolerance"])),
            ))
    if not entries:
        raise SuiteError(f"{path}: the suite has no [[study]] or [[comparison]] entries")
    return Suite(path, head.get("name", path.stem), head.get("description", ""), entries,
                 bool(head.get("throughput_same_host_only", True)))


# --------------------------------------------------------------------------
# metrics and verdicts
# --------------------------------------------------------------------------

@dataclass
class Metric:
    id: str
    entry: str
    kind: str  # l1 | order | throughput | failed_runs
    value: float
    unit: str = ""
    max: float | None = None      # absolute thresholds
    min: float | None = None
    baseline: float | None = None
    baseline_rule: str = ""       # how tonight compares with the baseline
    verdict: str = "pass"
    note: str = ""
    #: parameters of the check against the baseline
    tolerance: float = 0.0
    max_slowdown: float | None = None

    @property
    def threshold_text(self) -> str:
        parts = []
        if self.max is not None:
            parts.append(f"<= {self.max:.3g}")
        if self.min is not None:
            parts.append(f">= {self.min:.3g}")
        if self.kind == "throughput" and self.max_slowdown is not None:
            parts.append(f"slowdown <= {self.max_slowdown:g}x")
        return ", ".join(parts) or "-"


def _entry_metrics(entry: Entry, datasets: dict[str, Any], runs: list) -> list[Metric]:
    """Metrics of one entry from its study/comparison Dataset(s)."""
    out: list[Metric] = []
    for lab in entry.labels:
        ds = datasets[lab]
        prefix = entry.name if entry.kind == "study" else f"{entry.name}.{lab}"
        dps = ds["dp"].values
        finest = len(dps) - 1  # sorted coarse to fine
        for n in entry.norms:
            for i, d in enumerate(dps):
                ok = str(ds["status"].values[i]) == "ok"
                v = float(ds[n].values[i]) if ok else math.nan
                out.append(Metric(f"{prefix}.{n}@dp={d:g}", entry.name, "l1", v, "1",
                                  max=entry.max_l1.get(n) if i == finest else None,
                                  baseline_rule="relative", tolerance=entry.l1_tolerance))
        if len(dps) >= 2:
            for n in entry.norms:
                o = float(ds["order"].sel(metric=n))
                out.append(Metric(f"{prefix}.order({n})", entry.name, "order", o, "1",
                                  min=entry.min_order.get(n), baseline_rule="absolute",
                                  tolerance=entry.order_tolerance))
    steps = sum(float(r.attrs.get("n_particles", 0)) * float(r.attrs.get("steps", 0))
                for r in runs if r.status == "ok")
    wall = sum(float(r.attrs.get("wall_time", 0.0)) for r in runs if r.status == "ok")
    thr = steps / wall if wall > 0 else math.nan
    out.append(Metric(f"{entry.name}.throughput", entry.name, "throughput", thr,
                      "particle-steps s-1", baseline_rule="ratio",
                      max_slowdown=entry.max_slowdown))
    bad = [r for r in runs if r.status != "ok"]
    note = "; ".join(f"{r.spec.variant or r.spec.scheme} dp={r.spec.dp:g} {r.status}: "
                     f"{r.reason}" for r in bad[:3])
    out.append(Metric(f"{entry.name}.failed_runs", entry.name, "failed_runs",
                      float(len(bad)), "runs", max=0.0, note=note))
    return out


def judge(m: Metric, baseline: dict[str, dict] | None, same_host: bool,
          accept: bool = False) -> Metric:
    """Set ``m.verdict`` (pass / FAIL) and its note from thresholds and the baseline."""
    reasons = []
    v = m.value
    finite = v is not None and math.isfinite(v)
    if m.max is not None and not (finite and v <= m.max):
        reasons.append(f"above the largest allowed {m.max:.3g}" if finite else "no value")
    if m.min is not None and not (finite and v >= m.min):
        reasons.append(f"below the smallest allowed {m.min:.3g}" if finite else "no value")
    b = (baseline or {}).get(m.id)
    soft = []  # baseline checks (informational when accepting)
    if b is not None and b.get("value") is not None and math.isfinite(float(b["value"])):
        bv = float(b["value"])
        m.baseline = bv
        if m.baseline_rule == "relative":
            limit = bv * (1.0 + m.tolerance) + 1e-14
            if not finite:
                soft.append("no value (baseline has one)")
            elif v > limit:
                soft.append(f"{v / bv:.2f}x the baseline (allowed {1 + m.tolerance:.2f}x)"
                            if bv > 0 else "above the baseline")
        elif m.baseline_rule == "absolute":
            if not finite:
                soft.append("no value (baseline has one)")
            elif v < bv - m.tolerance:
                soft.append(f"dropped {bv - v:.3f} below the baseline (allowed {m.tolerance:g})")
        elif m.baseline_rule == "ratio" and m.max_slowdown is not None:
            if same_host:
                if not finite or v <= 0:
                    soft.append("no throughput")
                elif bv / v > m.max_slowdown:
                    soft.append(f"{bv / v:.2f}x slower than the baseline "
                                f"(allowed {m.max_slowdown:g}x)")
            else:
                m.note = (m.note + "; " if m.note else "") + \
                    "baseline from another host: slowdown not gated"
    if accept and soft:
        m.note = (m.note + "; " if m.note else "") + "accepted: " + "; ".join(soft)
        soft = []
    reasons += soft
    if reasons:
        m.verdict = "FAIL"
        m.note = "; ".join(reasons) + (f"; {m.note}" if m.note else "")
    else:
        m.verdict = "pass"
    return m


# --------------------------------------------------------------------------
# baseline and history
# --------------------------------------------------------------------------

def read_baseline(directory: Path) -> dict | None:
    """The accepted baseline in ``directory`` (``baseline.json``), or None when absent."""
    path = Path(directory) / "baseline.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("metrics"), dict):
            raise ValueError("no 'metrics' table")
    except (OSError, ValueError) as exc:
        raise SuiteError(f"{path}: not a readable baseline ({' '.join(str(exc).split())})") \
            from None
    return data


def write_baseline(directory: Path, night: "NightResult") -> Path:
    from .executor import _write_text_atomic

    directory = Path(directory)
    data = {
        "night_id": night.night_id, "suite": night.suite.name, "accepted_at":
        _dt.datetime.now(_dt.timezone.utc).isoformat(), "started": night.started,
        "host": night.host, "git_commit": night.git_commit,
        "metrics": {m.id: {"value": _finite_or_none(m.value), "kind": m.kind,
                           "entry": m.entry, "unit": m.unit} for m in night.metrics},
    }
    _write_text_atomic(directory / "metrics.csv",
                       night.frame()[["metric", "entry", "kind", "value", "unit",
                                      "night_id"]].to_csv(index=False))
    path = directory / "baseline.json"
    _write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True))
    return path


def _finite_or_none(v):
    return float(v) if v is not None and math.isfinite(float(v)) else None


#: columns of a history file; ``night`` is the night's start time (ISO 8601, UTC),
#: ``threshold`` the numeric absolute threshold (max for L1 and failed runs, min for
#: orders; empty where none), ``threshold_text`` all checks in words.
HISTORY_COLUMNS = ["night", "night_id", "suite", "entry", "metric", "kind", "value", "unit",
                   "threshold", "threshold_text", "baseline", "verdict", "note", "accepted",
                   "host", "git_commit"]


def read_history(out_dir: str | os.PathLike) -> pd.DataFrame:
    """Every night's rows under ``out_dir/history`` (one CSV per night), oldest first.

    Files that cannot be parsed are skipped with a warning (none should exist: each
    is written whole, by rename).
    """
    hdir = Path(out_dir) / "history"
    frames = []
    for f in sorted(hdir.glob("*.csv")) if hdir.is_dir() else []:
        if f.name.startswith("."):
            continue
        try:
            df = pd.read_csv(f, dtype={"night": str, "night_id": str, "metric": str,
                                       "verdict": str})
            missing = [c for c in ("night", "night_id", "metric", "value")
                       if c not in df.columns]
            if missing:
                raise ValueError(f"no column(s) {', '.join(missing)}")
        except Exception as exc:  # noqa: BLE001
            warnings.warn(f"history file {f} skipped: {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())}", RuntimeWarning, stacklevel=2)
            continue
        frames.append(df)
    if not frames:
        return pd.DataFrame(columns=HISTORY_COLUMNS)
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values(["night", "night_id", "metric"], kind="stable",
                          ignore_index=True)


# --------------------------------------------------------------------------
# the night
# --------------------------------------------------------------------------

@dataclass
class NightResult:
    suite: Suite
    night_id: str
    started: str
    host: str
    git_commit: str
    metrics: list[Metric]
    out_dir: Path
    baseline_dir: Path
    baseline_night: str | None
    files: list[Path] = field(default_factory=list)
    report: Any = None
    report_error: str = ""
    report_note: str = ""
    history_file: Path | None = None
    accepted: bool = False

    @property
    def failures(self) -> list[Metric]:
        return [m for m in self.metrics if m.verdict == "FAIL"]

    @property
    def ok(self) -> bool:
        return not self.failures and not self.report_error

    def frame(self) -> pd.DataFrame:
        rows = [{
            "night": self.started, "night_id": self.night_id, "suite": self.suite.name,
            "entry": m.entry, "metric": m.id, "kind": m.kind, "value": m.value,
            "unit": m.unit,
            "threshold": m.max if m.max is not None else (math.nan if m.min is None
                                                          else m.min),
            "threshold_text": m.threshold_text,
            "baseline": math.nan if m.baseline is None else m.baseline,
            "verdict": m.verdict, "note": m.note, "accepted": int(self.accepted),
            "host": self.host, "git_commit": self.git_commit,
        } for m in self.metrics]
        return pd.DataFrame(rows, columns=HISTORY_COLUMNS)


def _night_id(now: _dt.datetime) -> str:
    host = re.sub(r"[^A-Za-z0-9-]+", "-", socket.gethostname())[:24] or "host"
    return f"{now:%Y%m%dT%H%M%S%f}_{host}_{os.getpid()}_{uuid.uuid4().hex[:6]}"


def _report_paths(entry_files: list[tuple[str, Any]]) -> list[Path]:
    paths: list[Path] = []
    for kind, obj in entry_files:
        if getattr(obj, "path", None):
            paths.append(Path(obj.path))
        if kind == "study":  # the finest run too (snapshots, probe series)
            finest = min(obj.runs, key=lambda r: r.spec.dp)
            if finest.path:
                paths.append(Path(finest.path))
    return paths


def _build_report(paths: list[Path], report_dir: Path, history_csv: Path, title: str):
    try:
        from .report import build_report
    except ImportError:
        return None, "skipped: harness.report is not installed"
    import inspect

    kwargs = {}
    try:
        params = inspect.signature(build_report).parameters
        if "history" in params:
            kwargs["history"] = history_csv
        if "title" in params:
            kwargs["title"] = title
    except (TypeError, ValueError):
        pass
    return build_report(paths, report_dir, **kwargs), ""


def run_nightly(suite: Suite | str | os.PathLike, out_dir, *, baseline_dir=None,
                accept: bool = False, executor=None, cache: bool | str = True,
                report: bool = True, on_run=None, progress_factory=None) -> NightResult:
    """Run a night: every entry of the suite, metrics, verdicts, history, report."""
    from .comparison import finish_comparison
    from .executor import _write_text_atomic, run_many, source_fingerprint
    from .provenance import collect
    from .study import study_from_runs

    if not isinstance(suite, Suite):
        suite = load_suite(suite)
    out_dir = Path(out_dir)
    baseline_dir = Path(baseline_dir) if baseline_dir is not None else out_dir / "baseline"
    baseline = read_baseline(baseline_dir)  # a corrupt baseline is bad input, before work
    now = _dt.datetime.now(_dt.timezone.utc)
    night_id = _night_id(now)
    prov = collect()
    runs_dir = out_dir / "runs"

    tasks = [(s, e.backend) for e in suite.entries for lab in e.labels for s in e.specs[lab]]
    results = run_many(tasks, runs_dir, executor=executor, cache=cache,
                       source=source_fingerprint(), on_run=on_run,
                       progress_factory=progress_factory)
    it = iter(results)
    metrics: list[Metric] = []
    produced: list[tuple[str, Any]] = []
    for e in suite.entries:
        by_label = {lab: [next(it) for _ in e.specs[lab]] for lab in e.labels}
        entry_runs = [r for lab in e.labels for r in by_label[lab]]
        if e.kind == "study":
            (lab,) = e.labels
            st = study_from_runs(by_label[lab], e.norms, runs_dir)
            produced.append(("study", st))
            datasets = {lab: st.dataset}
        else:
            cmp = finish_comparison(e.case, e.labels, by_label, e.norms, runs_dir)
            produced.append(("comparison", cmp))
            datasets = {lab: cmp.dataset.sel(variant=lab) for lab in e.labels}
        metrics += _entry_metrics(e, datasets, entry_runs)

    same_host = (not suite.same_host_only or baseline is None
                 or str(baseline.get("host", "")) == prov.host)
    bm = baseline["metrics"] if baseline else None
    for m in metrics:
        judge(m, bm, same_host, accept)

    night = NightResult(suite, night_id, now.isoformat(), prov.host, prov.git_commit,
                        metrics, out_dir, baseline_dir,
                        baseline.get("night_id") if baseline else None, accepted=accept)
    # history first: a failing report must not lose the night's numbers
    frame = night.frame()
    night.history_file = out_dir / "history" / f"{night_id}.csv"
    _write_text_atomic(night.history_file, frame.to_csv(index=False))
    report_dir = out_dir / "report"
    history_csv = report_dir / "history.csv"
    _write_text_atomic(history_csv, read_history(out_dir).to_csv(index=False))
    _write_text_atomic(report_dir / "nightly.csv", frame.to_csv(index=False))
    night.files = _report_paths(produced)
    if report:
        try:
            night.report, night.report_note = _build_report(
                night.files, report_dir, history_csv,
                f"sph-harness nightly: {suite.name} ({night.started[:16]} UTC)")
        except Exception as exc:  # noqa: BLE001 - recorded, the night's verdict stands
            night.report_error = f"{type(exc).__name__}: {exc}".splitlines()[0]
    if accept:
        write_baseline(baseline_dir, night)
    summary = {
        "night_id": night_id, "suite": suite.name, "started": night.started,
        "host": night.host, "git_commit": night.git_commit, "ok": night.ok,
        "failures": [m.id for m in night.failures], "report_error": night.report_error,
        "baseline": str(baseline_dir), "baseline_night": night.baseline_night,
        "accepted": accept, "history_file": str(night.history_file),
        "report_note": night.report_note,
        "report_dir": str(report_dir),
        "files": [str(p) for p in night.files],
    }
    _write_text_atomic(out_dir / "nightly.json", json.dumps(summary, indent=1))
    return night


def format_table(night: NightResult) -> list[list[str]]:
    def num(v, kind):
        if v is None or not math.isfinite(v):
            return "nan" if v is not None else "-"
        if kind in ("order",):
            return f"{v:.3f}"
        if kind == "failed_runs":
            return f"{int(v)}"
        return f"{v:.4g}" if kind == "throughput" else f"{v:.4e}"
    rows = []
    for m in night.metrics:
        rows.append([m.id, num(m.value, m.kind), m.threshold_text,
                     num(m.baseline, m.kind) if m.baseline is not None else "-",
                     m.verdict, m.note])
    return rows


def print_night(night: NightResult, stream=None) -> None:
    from .cli import _print_table

    stream = stream or sys.stdout
    header = ["metric", "value", "threshold", "baseline", "verdict", "note"]
    _print_table(format_table(night), header, stream)
    print("", file=stream)
    base = (f"baseline {night.baseline_night} ({night.baseline_dir})" if night.baseline_night
            else f"no baseline yet in {night.baseline_dir}")
    print(f"night {night.night_id}: {len(night.metrics)} metrics, "
          f"{len(night.failures)} failed; {base}", file=stream)
    print(f"history: {night.history_file}", file=stream)
    if night.report is not None:
        html = getattr(night.report, "html", None)
        md = getattr(night.report, "markdown", None)
        print(f"report: {html or ''}{'  ' if html and md else ''}{md or ''}", file=stream)
    elif night.report_note:
        print(f"report: {night.report_note}", file=stream)
    if night.report_error:
        print(f"report FAILED: {night.report_error}", file=stream)
    if night.accepted:
        print(f"accepted as the new baseline: {night.baseline_dir / 'baseline.json'}",
              file=stream)


__all__ += ["format_table", "print_night", "read_baseline", "write_baseline", "judge"]
