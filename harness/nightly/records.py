"""What a night leaves behind: the :class:`NightResult`, its rows in the history
(one CSV per night under ``<out>/history``) and the accepted baseline
(``baseline.json``)."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..atomic import write_text_atomic
from .judging import Metric
from .suite import Suite, SuiteError

__all__ = ["HISTORY_COLUMNS", "NightResult", "read_baseline", "read_history",
           "write_baseline"]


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


def write_baseline(directory: Path, night: NightResult) -> Path:
    """Make ``night`` the baseline in ``directory`` (``baseline.json``, ``metrics.csv``)."""
    directory = Path(directory)
    data = {
        "night_id": night.night_id, "suite": night.suite.name, "accepted_at":
        _dt.datetime.now(_dt.timezone.utc).isoformat(), "started": night.started,
        "host": night.host, "git_commit": night.git_commit,
        "metrics": {m.id: {"value": _finite_or_none(m.value), "kind": m.kind,
                           "entry": m.entry, "unit": m.unit} for m in night.metrics},
    }
    write_text_atomic(directory / "metrics.csv",
                       night.frame()[["metric", "entry", "kind", "value", "unit",
                                      "night_id"]].to_csv(index=False))
    path = directory / "baseline.json"
    write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True))
    return path


def _finite_or_none(v):
    return float(v) if v is not None and math.isfinite(float(v)) else None
