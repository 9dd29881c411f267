"""Nightly verification: a suite of studies and comparisons, thresholds, baseline, history.

``sph-harness nightly --suite FILE.toml --out DIR [--baseline DIR] [--accept]`` runs
every entry of the suite through the executor (:mod:`harness.executor`; cached by
spec, backend, versions and a fingerprint of the solver source, so an interrupted
night resumes and an unchanged night reruns nothing), computes its metrics, checks
each against its threshold and against the baseline (the last accepted night),
writes the report (:func:`harness.report.build_report`), appends the night to the
history and prints a pass/fail table. Exit status 0 when every check holds, 1 on
any regression (the failing metrics are named), 2 on bad input (one line).

The package, one job per module: :mod:`~harness.nightly.suite` (the suite file),
:mod:`~harness.nightly.judging` (metrics and verdicts), :mod:`~harness.nightly.records`
(the night's result, history and baseline), :mod:`~harness.nightly.night` (running a
night) and :mod:`~harness.nightly.printing` (the table).
"""

from __future__ import annotations

from .judging import Metric, entry_metrics, judge
from .night import run_nightly
from .printing import format_table, print_night
from .records import (HISTORY_COLUMNS, NightResult, read_baseline, read_history,
                      write_baseline)
from .suite import Entry, Suite, SuiteError, load_suite

__all__ = ["Entry", "HISTORY_COLUMNS", "Metric", "NightResult", "Suite", "SuiteError",
           "entry_metrics", "format_table", "judge", "load_suite", "print_night",
           "read_baseline", "read_history", "run_nightly", "write_baseline"]
