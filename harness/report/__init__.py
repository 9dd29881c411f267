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

The package has one concern per module: :mod:`.loading` reads the inputs,
:mod:`.sections`, :mod:`.sections_physics` and :mod:`.sections_perf` build the
sections, :mod:`.render` holds the page model and writes HTML and Markdown, and
:mod:`.formatting` the small value and text helpers.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import pandas as pd

from .. import storage
from .formatting import _slug
from .loading import (ReportError, _load_benchmarks, _load_history, _load_results,
                      collect_paths)
from .render import _Builder, _Details, _Fig, _render_html, _render_md
from .sections import _section_overview, _section_provenance, _section_status
from .sections_perf import _section_history, _section_performance
from .sections_physics import (_section_convergence, _section_decay, _section_probes,
                               _section_snapshots)

__all__ = ["ReportError", "ReportResult", "build_report", "collect_paths"]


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
    storage.check_writable(out / "figures")  # before drawing any figure

    b = _Builder()
    built = [
        ("status", _section_status(runs, flats)),
        ("convergence", _section_convergence(flats, b)),
        ("decay", _section_decay(runs, b)),
        ("snapshots", _section_snapshots(runs, b)),
        ("probes", _section_probes(runs, b, flats)),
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
                storage.write_bytes_atomic(target, blk.png, fsync=False)
                fig_paths.append(target)
            elif isinstance(blk, _Details):
                walk(blk.blocks)

    try:
        for s in sections:
            walk(s.blocks)
    except BaseException:  # a full disk part-way: leave no half of this report's figures
        for f in fig_paths:
            f.unlink(missing_ok=True)
        raise

    from .. import __version__

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    title = title or "sph-harness report"
    subtitle = (f"{len(files)} result file(s), {len(benches)} benchmark file(s); generated "
                f"{now} by sph-harness {__version__}.")
    html_path = out / "index.html"
    md_path = out / "summary.md"
    written = list(fig_paths)
    try:
        storage.write_bytes_atomic(html_path, _render_html(title, subtitle, sections),
                                   fsync=False)
        written.append(html_path)
        storage.write_bytes_atomic(md_path, _render_md(title, subtitle, sections), fsync=False)
    except BaseException:  # a report half written is no report: take this one's files back
        for f in written:
            f.unlink(missing_ok=True)
        raise
    return ReportResult(html=html_path, markdown=md_path, figures=tuple(fig_paths),
                        inputs=tuple(files), notes=tuple(b.notes))
