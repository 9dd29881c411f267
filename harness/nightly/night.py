"""A night: every entry of a suite run (cached) through the executor, its metrics
judged, the history, report and baseline written (:func:`run_nightly`).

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
import inspect
import json
import os
import re
import socket
import uuid
from pathlib import Path
from typing import Any

from ..atomic import write_text_atomic
from ..comparison import finish_comparison
from ..executor import run_many
from ..provenance import collect
from ..runcache import source_fingerprint
from ..study import study_from_runs
from .judging import Metric, entry_metrics, judge
from .records import NightResult, read_baseline, read_history, write_baseline
from .suite import Suite, load_suite

__all__ = ["run_nightly"]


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
        from ..report import build_report
    except ImportError:
        return None, "skipped: harness.report is not installed"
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
        metrics += entry_metrics(e, datasets, entry_runs)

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
    write_text_atomic(night.history_file, frame.to_csv(index=False))
    report_dir = out_dir / "report"
    history_csv = report_dir / "history.csv"
    write_text_atomic(history_csv, read_history(out_dir).to_csv(index=False))
    write_text_atomic(report_dir / "nightly.csv", frame.to_csv(index=False))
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
    write_text_atomic(out_dir / "nightly.json", json.dumps(summary, indent=1))
    return night
