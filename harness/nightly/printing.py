"""The night's pass/fail table on a terminal (``sph-harness nightly``)."""

from __future__ import annotations

import math
import sys

from ..console import print_table
from .records import NightResult

__all__ = ["format_table", "print_night"]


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
    stream = stream or sys.stdout
    header = ["metric", "value", "threshold", "baseline", "verdict", "note"]
    print_table(format_table(night), header, stream)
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
