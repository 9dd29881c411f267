"""Command line: ``sph-harness backends | params | run | verify | compare | nightly``.

Options are defined once (:func:`_common`, :func:`_executor_options`) and shared by
the subcommands. Exit status: 0 success, 1 a run diverged or failed (recorded in its
file) or, for ``nightly``, a regression, 2 bad input (one line on stderr, no
traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import crosscheck, perf, storage
from .api import verify_result
from .cases import get_case
from .cli_types import SetAction, assignment, comma_list, nonnegative_float, positive_int
from .comparison import compare
from .console import fmt, print_table
from .errors import HarnessError, SpecError
from .executor import make_executor
from .nightly import load_suite, print_night, run_nightly
from .registry import describe_backends, format_option, get_backend
from .resolve import all_params
from .runner import check_norms_setup, run_spec
from .sweep import spec_sweep

DEFAULT_OUT = Path("reports") / "runs"


def _executor_options() -> argparse.ArgumentParser:
    """How runs are executed: --jobs, --dask, --no-cache, --cached-only (shared by the sweeps)."""
    p = _OneLineParser(add_help=False)
    g = p.add_argument_group("execution")
    g.add_argument("--jobs", "-j", type=positive_int, default=None, metavar="N",
                   help="run N runs at once in a local process pool (default: one at a time)")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: a scheduler address (tcp://host:8786) or "
                        "'local' (needs sph-harness[dask])")
    c = g.add_mutually_exclusive_group()
    c.add_argument("--no-cache", dest="cache", action="store_false",
                   help="rerun every run even when a finished one is stored under --out")
    c.add_argument("--cached-only", dest="cache", action="store_const", const="only",
                   help="run nothing: use the runs stored under --out and fail, naming "
                        "them, when some are missing")
    return p


def _executor(args):
    return make_executor(jobs=args.jobs, dask=args.dask)


def _on_run_printer(args, stream):
    """A one-line note per finished run (pool and Dask runs have no progress bar)."""
    if args.quiet:
        return None

    def note(res):
        how = "cached" if res.cached else res.status
        label = res.spec.variant or res.spec.scheme
        print(f"  {label} dp={res.spec.dp:g}: {how}"
              f"{(' (' + res.reason + ')') if res.reason and res.status != 'ok' else ''}",
              file=stream, flush=True)
    return note


def _common(multi: bool, single_variant: bool = True) -> argparse.ArgumentParser:
    p = _OneLineParser(add_help=False)
    p.add_argument("case", help="verification case (see `sph-harness params CASE`)")
    p.add_argument("--backend", default="numba", metavar="NAME[:KEY=VALUE...]",
                   help="solver backend, with its own options as a label, e.g. "
                        "dualsphysics:threads=4:piston=wavegen (`sph-harness backends` "
                        "lists each backend's options; default: numba)")
    if single_variant:
        p.add_argument("--scheme", default=None, choices=("standard", "corrected"),
                       help="scheme variant (default: standard, or the variant's scheme)")
        p.add_argument("--variant", default=None,
                       help="named parameter preset (e.g. case4, SS)")
    if multi:
        p.add_argument("--nx", type=comma_list(int), help="particles per side, comma-separated")
        p.add_argument("--dp", type=comma_list(float), help="particle spacings, comma-separated")
        p.add_argument("--window", type=comma_list(float), default=None, metavar="START,END",
                       help="take the probe norms over START..END s of the stored series "
                            "(runs are found and kept with their own window; nothing is "
                            "rerun for this)")
    else:
        p.add_argument("--nx", type=int, help="particles per side")
        p.add_argument("--dp", type=float, help="particle spacing in metres")
    p.add_argument("--t-end", type=float, default=None, help="end time in seconds")
    p.add_argument("--set", dest="params", action=SetAction, type=assignment, default=[],
                   metavar="NAME=VALUE", help="override a case or scheme parameter (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="random seed (lattice perturbation)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder ({DEFAULT_OUT})")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _progress_factory(args):
    if args.quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    def make(spec):
        bar = tqdm(total=spec.t_end, unit="s", desc=f"{spec.case} dp={spec.dp:g}",
                   file=sys.stderr, bar_format="{l_bar}{bar}| t={n:.3f}/{total:.3f} s "
                   "[{elapsed}<{remaining}{postfix}]", leave=False)
        state = {"steps": 0}

        def update(t, steps):
            bar.n = min(t, spec.t_end)
            if steps - state["steps"] >= 25:
                rate = steps / max(bar.format_dict["elapsed"], 1e-9)
                bar.set_postfix_str(f"{steps} steps, {rate:.0f} steps/s", refresh=False)
                state["steps"] = steps
                bar.refresh()
        update.close = bar.close
        return update
    return make


TABLE_COLS = (("nx", "nx", "d"), ("dp", "dp", ".4g"), ("particles", "n_particles", "d"),
              ("steps", "steps", "d"), ("wall s", "wall_time", ".2f"),
              ("pst/s", "throughput", ".3g"))


def _row(values: dict, norms) -> list[str]:
    cells = []
    for _, key, f in TABLE_COLS:
        v = values.get(key)
        cells.append("-" if v is None or (isinstance(v, float) and not math.isfinite(v))
                     else format(int(v) if f == "d" else float(v), f))
    cells += [fmt(values.get(n)) for n in norms]
    cells.append(values.get("status", ""))
    return cells


def _norm_labels(case):
    return list(get_case(case).study_norms())


def cmd_backends(args) -> int:
    infos = describe_backends()
    if args.json:
        print(json.dumps([{
            "name": i.name, "version": i.version, "available": i.available, "reason": i.reason,
            "description": i.description,
            "capabilities": {k: sorted(getattr(i.capabilities, k)) for k in
                             ("cases", "schemes", "boundaries", "precisions", "devices")},
            "options": [{"name": o.name, "default": o.default, "unit": o.unit,
                         "allowed": o.range_text(), "doc": o.doc} for o in i.options],
        } for i in infos], indent=2))
        return 0
    for i in infos:
        state = "available" if i.available else f"unavailable ({i.reason})"
        print(f"{i.name} {i.version}: {state}")
        if i.description:
            print(f"    {i.description}")
        c = i.capabilities
        for k in ("cases", "schemes", "boundaries", "precisions", "devices"):
            print(f"    {k}: {', '.join(sorted(getattr(c, k))) or '-'}")
        if i.options:  # given as --backend NAME:KEY=VALUE:KEY=VALUE
            print(f"    options ({i.name}:key=value):")
            width = max(len(o.name) for o in i.options)
            for o in i.options:
                default = format_option(o.default) if o.default != "" else '""'
                print(f"      {o.name:<{width}}  {default:<8}  {o.doc}")
    return 0


def cmd_params(args) -> int:
    case = get_case(args.case)
    rows = []
    for owner, p in all_params(args.case):
        default = p.default
        if p.name in case.scheme_defaults and owner.startswith("scheme"):
            default = f"{p.default} ({case.name}: {case.scheme_defaults[p.name]})"
        if p.name == "c0":
            default = "case default"
        rows.append([p.name, owner, str(default), p.unit or "-", p.range_text(), p.doc])
    if args.json:
        print(json.dumps([dict(zip(("name", "owner", "default", "unit", "range", "doc"), r))
                          for r in rows], indent=2))
        return 0
    print_table(rows, ["name", "owner", "default", "unit", "allowed", "meaning"], sys.stdout)
    return 0


def _summary(result_norms, **extra):
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in {**extra, **result_norms}.items()}


def cmd_run(args) -> int:
    get_backend(args.backend)  # a bad label (name, option, value): one line, before any work
    (spec,) = spec_sweep(args.case, args.scheme, args.variant, nx=args.nx, dp=args.dp,
                     t_end=args.t_end, params=dict(args.params), seed=args.seed)
    check_norms_setup(spec)  # norms the run could not take: refuse before running
    factory = _progress_factory(args)
    progress = factory(spec) if factory else None
    try:
        res = run_spec(spec, args.backend, args.out, progress=progress,
                       resume_from=args.resume_from, checkpoint_every=args.checkpoint_every)
    finally:
        if progress is not None:
            progress.close()
    attrs = res.attrs
    norms = _norm_labels(args.case)
    out = sys.stderr if args.json else sys.stdout
    header = [c[0] for c in TABLE_COLS] + [f"L1 {n}" if n.startswith("l1") else n
                                           for n in norms] + ["status"]
    print_table([_row({**attrs, **res.norms}, norms)], header, out)
    if res.status != "ok":
        print(f"run {res.status}: {res.reason}", file=sys.stderr)
    print(f"run file: {res.path}", file=out)
    if args.json:
        print(json.dumps(_summary(res.norms, run_file=str(res.path), status=res.status,
                                  reason=res.reason, steps=attrs.get("steps"),
                                  wall_time=attrs.get("wall_time"),
                                  throughput=attrs.get("throughput"))))
    return 0 if res.status == "ok" else 1


def cmd_verify(args) -> int:
    get_backend(args.backend)  # a bad label (name, option, value): one line, before any work
    norms = _norm_labels(args.case)
    out = sys.stderr if args.json else sys.stdout
    executor = _executor(args)
    try:
        res = verify_result(args.case, args.scheme, backend=args.backend, nx=args.nx,
                            dp=args.dp, t_end=args.t_end, variant=args.variant,
                            params=dict(args.params), out=args.out, seed=args.seed,
                            progress_factory=_progress_factory(args), executor=executor,
                            cache=args.cache, window=args.window,
                            on_run=None if args.jobs is None and args.dask is None
                            else _on_run_printer(args, sys.stderr))
    finally:
        executor.close()
    ds = res.dataset
    header = [c[0] for c in TABLE_COLS] + [f"L1 {n}" if n.startswith("l1") else n
                                           for n in norms] + ["status"]
    rows = []
    for i in range(ds.sizes["dp"]):
        vals = {k: ds[k].values[i].item() for k in ds.data_vars if "dp" in ds[k].dims}
        vals["dp"] = float(ds["dp"].values[i])
        rows.append(_row(vals, norms))
    print_table(rows, header, out)
    print("", file=out)
    orders = {}
    for n in norms:
        f = ds.sel(metric=n)
        orders[n] = {k: float(f[k]) for k in ("order", "order_stderr", "order_ci_low",
                                               "order_ci_high", "gci_order", "gci_fine")}
        o = orders[n]
        print(f"order of {n:10s}: {fmt(o['order'], '.3f')} +- {fmt(o['order_stderr'], '.3f')}"
              f"  (95% CI {fmt(o['order_ci_low'], '.3f')} .. {fmt(o['order_ci_high'], '.3f')};"
              f" three-grid {fmt(o['gci_order'], '.3f')}, GCI_fine {fmt(o['gci_fine'], '.2e')})",
              file=out)
    print(f"study file: {res.path}", file=out)
    bad = [r for r in res.runs if r.status != "ok"]
    for r in bad:
        print(f"run dp={r.spec.dp:g} {r.status}: {r.reason}", file=sys.stderr)
    if args.json:
        clean = lambda d: {k: (None if not math.isfinite(v) else v) for k, v in d.items()}
        print(json.dumps({
            "study_file": str(res.path),
            "runs": [_summary(r.norms, dp=r.spec.dp, status=r.status, run_file=str(r.path),
                              throughput=r.attrs.get("throughput"), cached=r.cached)
                     for r in res.runs],
            "orders": {n: clean(o) for n, o in orders.items()},
        }))
    return 1 if bad else 0


def cmd_compare(args) -> int:
    if not args.nx and not args.dp:
        raise SpecError("give the resolutions with --dp (or --nx), comma-separated")
    out = sys.stderr if args.json else sys.stdout
    executor = _executor(args)
    note = None
    if not args.quiet:
        def note(res):  # one line per finished run, naming its backend
            how = "cached" if res.cached else res.status
            why = f" ({res.reason})" if res.reason and res.status != "ok" else ""
            print(f"  {res.backend} {res.spec.variant or res.spec.scheme} "
                  f"dp={res.spec.dp:g}: {how}{why}", file=sys.stderr, flush=True)
    try:
        res = compare(args.case, args.variants, dp=args.dp, nx=args.nx, backend=args.backend,
                      backends=args.backends, t_end=args.t_end, params=dict(args.params),
                      out=args.out, seed=args.seed, executor=executor, cache=args.cache,
                      progress_factory=_progress_factory(args) if args.jobs is None
                      and args.dask is None else None,
                      on_run=note, plots=not args.no_plots, window=args.window)
    finally:
        executor.close()
    for line in res.refused:
        print(f"left out: {line}", file=sys.stderr)
    if res.not_stored:
        print(f"--cached-only: tabulated the stored runs; not stored yet: "
              f"{'; '.join(res.not_stored)}", file=sys.stderr)
    print(res.table, file=out)
    print(f"comparison file: {res.path}", file=out)
    print(f"table: {res.markdown}  {res.csv}", file=out)
    for f in res.figures:
        print(f"figure: {f}", file=out)
    bad = [r for r in res.runs if r.status != "ok"]
    for r in bad:
        print(f"run {r.backend} {r.spec.variant or r.spec.scheme} dp={r.spec.dp:g} "
              f"{r.status}: {r.reason}", file=sys.stderr)
    if args.json:
        ds = res.dataset
        print(json.dumps({
            "comparison_file": str(res.path), "markdown": str(res.markdown),
            "csv": str(res.csv), "figures": [str(f) for f in res.figures],
            "backends": [str(b) for b in ds["backend"].values],
            "variants": [str(v) for v in ds["variant"].values],
            "dp": [float(d) for d in ds["dp"].values],
            "refused": res.refused, "not_stored": res.not_stored,
            # a run that did not finish has no norms at t_end (the ones it has are at the
            # last snapshot it reached, e.g. t = 0): null, as in the comparison file
            "runs": [_summary({**({k: math.nan for k in r.norms} if r.status != "ok"
                                  else r.norms), **_code_diffs(ds, r)}, backend=r.backend,
                              variant=r.spec.variant or r.spec.scheme, dp=r.spec.dp,
                              status=r.status, run_file=str(r.path), cached=r.cached)
                     for r in res.runs],
        }))
    return 1 if bad else 0


def _code_diffs(ds, r) -> dict:
    """The run's code-to-code differences in a comparison Dataset (empty with one backend)."""
    names = [str(v) for v in ds.data_vars if str(v).startswith("code_diff_")
             and ds[v].dims == ("backend", "variant", "dp")]
    if not names:
        return {}
    at = ds.sel(backend=r.backend, variant=r.spec.variant or r.spec.scheme).sel(
        dp=r.spec.dp, method="nearest")
    return {n: float(at[n]) for n in names}


def cmd_nightly(args) -> int:
    suite = load_suite(args.suite)  # bad input: exit 2 before any work
    out = sys.stderr if args.json else sys.stdout
    executor = _executor(args)
    try:
        night = run_nightly(suite, args.out, baseline_dir=args.baseline, accept=args.accept,
                            executor=executor, cache=args.cache, report=not args.no_report,
                            on_run=_on_run_printer(args, sys.stderr))
    finally:
        executor.close()
    print_night(night, out)
    if night.failures:
        names = ", ".join(m.id for m in night.failures)
        print(f"sph-harness nightly: regression in {len(night.failures)} metric(s): {names}",
              file=sys.stderr)
    if night.report_error:
        print(f"sph-harness nightly: the report failed: {night.report_error}", file=sys.stderr)
    if args.json:
        print(json.dumps({
            "night_id": night.night_id, "ok": night.ok,
            "failures": [m.id for m in night.failures],
            "history_file": str(night.history_file), "report_error": night.report_error,
            "metrics": [{"metric": m.id, "value": None if not math.isfinite(m.value)
                         else m.value, "threshold": m.threshold_text,
                         "baseline": m.baseline, "verdict": m.verdict, "note": m.note}
                        for m in night.metrics],
        }))
    return 0 if night.ok else 1


def cmd_report(args) -> int:
    from .report import build_report  # here: the report loads matplotlib

    res = build_report(args.paths, args.out, extra_json=args.benchmark_json or (),
                       history=args.history, title=args.title)
    for note in res.notes:
        print(f"sph-harness report: note: {note}", file=sys.stderr)
    print(res.html)
    print(res.markdown)
    return 0


def cmd_budget(args) -> int:
    """The flume budgets of stored wavemaker runs (:mod:`harness.cases.flume_budget`)."""
    from .cases.flume_budget import run_budget

    window = tuple(args.window) if args.window else (1.0, 10.0)
    if len(window) != 2:
        raise HarnessError(f"--window needs two numbers X0,X1, got {args.window}")
    for path in args.paths:
        tree = storage.open_result(path, "run")
        ds = tree.to_dataset()
        if ds.attrs.get("case") != "wavemaker":
            raise HarnessError(f"{path}: a flume budget is for wavemaker runs, this one is "
                               f"{ds.attrs.get('case')!r}")
        b = run_budget(ds, window=window, column=args.column)
        if args.json:
            print(json.dumps({"path": str(path), **{k: b[k].values.tolist() for k in b.data_vars},
                              "snapshot_time": b["snapshot_time"].values.tolist()}))
            continue
        print(f"{path}: {ds.attrs.get('variant') or ds.attrs.get('scheme')}, dp "
              f"{ds.attrs.get('dp')}, {ds.attrs.get('status')}; window "
              f"{window[0]:g}-{window[1]:g} m; changes from t = 0 (mm, kg/(m s))")
        print(f"{'t (s)':>7} {'expansion':>10} {'surface':>9} {'SPH level':>10} "
              f"{'centre z':>9} {'centre x':>9} {'volume':>10} {'momentum x':>11}")
        t = b["snapshot_time"].values
        last = -math.inf
        for s in range(t.size):
            if t[s] < last + args.every - 1e-9 and s != t.size - 1:
                continue
            last = t[s]
            d = {k: float(b[k].values[s] - (b[k].values[0] if k != "expansion" else 0.0))
                 for k in b.data_vars}
            print(f"{t[s]:7.2f} {1e3 * d['expansion']:10.1f} {1e3 * d['surface_level']:9.1f} "
                  f"{1e3 * d['volume_level']:10.1f} {1e3 * d['centre_z']:9.1f} "
                  f"{1e3 * d['centre_x']:9.1f} {d['volume'] / b['volume'].values[0]:10.2e} "
                  f"{float(b['momentum_x'].values[s]):11.2f}")
    return 0


def cmd_crosscheck(args) -> int:
    return crosscheck.run_cli(args)


def cmd_perf(args) -> int:
    return perf.run_cli(args)


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (exit status 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="sph-harness",
        description="Verification and benchmark harness for weakly-compressible SPH solvers.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    b = sub.add_parser("backends", help="list discovered solver backends")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_backends)
    pp = sub.add_parser("params", help="list every parameter of a case with defaults and ranges")
    pp.add_argument("case")
    pp.add_argument("--json", action="store_true")
    pp.set_defaults(func=cmd_params)
    r = sub.add_parser("run", parents=[_common(False)], help="run one simulation")
    r.add_argument("--resume-from", type=Path, default=None, metavar="FILE",
                   help="continue from a checkpoint or a finished run file whose spec differs "
                        "only in --t-end, snapshot times or the error-norm window")
    r.add_argument("--checkpoint-every", type=nonnegative_float, default=600.0,
                   metavar="SECONDS",
                   help="save the run's state beside its file every SECONDS of wall time and "
                        "on Ctrl-C; rerunning the same command resumes it (0: never; "
                        "default 600)")
    r.set_defaults(func=cmd_run)
    v = sub.add_parser("verify", parents=[_common(True), _executor_options()],
                       help="convergence study over several resolutions")
    v.set_defaults(func=cmd_verify)
    c = sub.add_parser("compare", parents=[_common(True, single_variant=False),
                                           _executor_options()],
                       help="scheme-variant and code comparison (e.g. the paper's Table 3, "
                            "or several backends side by side)")
    c.add_argument("--backends", default=None, metavar="A,B",
                   help="comma-separated backend labels (name or name:key=value), an axis "
                        "beside the variants; combinations a backend refuses are left out "
                        "and listed (default: the one --backend)")
    c.add_argument("--variants", default="table3", metavar="NAMES|table3",
                   help="comma-separated presets (case1..case11, SS, SSnew) or scheme names "
                        "(standard, corrected), or 'table3' (default)")
    c.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    c.set_defaults(func=cmd_compare)
    n = sub.add_parser("nightly", parents=[_executor_options()],
                       help="run a verification suite against thresholds and a baseline")
    n.add_argument("--suite", type=Path, required=True, metavar="FILE.toml",
                   help="suite file (see reports/suites/)")
    n.add_argument("--out", type=Path, default=Path("reports") / "nightly",
                   help="output folder: runs, report, history (default: reports/nightly)")
    n.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                   help="baseline folder (default: <out>/baseline)")
    n.add_argument("--accept", action="store_true",
                   help="make this night the new baseline")
    n.add_argument("--no-report", action="store_true", help="skip the HTML/Markdown report")
    n.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    n.add_argument("--quiet", action="store_true", help="no per-run notes")
    n.set_defaults(func=cmd_nightly)
    rp = sub.add_parser("report", help="one self-contained HTML page and a Markdown summary "
                                       "from run, study, comparison and perf files")
    rp.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                    help="result files, or folders (every *.nc under them)")
    rp.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="output folder: index.html, summary.md, figures/")
    rp.add_argument("--benchmark-json", type=Path, action="append", default=[], metavar="FILE",
                    help="include a saved pytest-benchmark JSON (--benchmark-json or "
                         "--benchmark-autosave output; repeatable; a folder: every *.json)")
    rp.add_argument("--history", type=Path, default=None, metavar="CSV",
                    help="nightly history (columns night, metric, value[, threshold, verdict])")
    rp.add_argument("--title", default=None, help="page title")
    rp.set_defaults(func=cmd_report)
    bg = sub.add_parser("budget", help="volume, level, centre of mass and momentum of stored "
                                       "wavemaker runs over their snapshots")
    bg.add_argument("paths", nargs="+", type=Path, metavar="RUN",
                    help="wavemaker run files (with the snapshot at t = 0)")
    bg.add_argument("--window", type=comma_list(float), default=None, metavar="X0,X1",
                    help="part of the flume the levels are taken over, m (1,10)")
    bg.add_argument("--column", type=nonnegative_float, default=0.1, metavar="M",
                    help="width of the columns whose top particles give the surface (0.1 m)")
    bg.add_argument("--every", type=nonnegative_float, default=1.0, metavar="S",
                    help="print a row every S seconds of snapshots (1; the last always)")
    bg.add_argument("--json", action="store_true", help="one JSON object per file")
    bg.set_defaults(func=cmd_budget)
    xc = sub.add_parser("crosscheck", help="run one spec N steps on several backends and "
                                           "compare the fields with the first")
    crosscheck.add_cli_arguments(xc)
    xc.set_defaults(func=cmd_crosscheck)
    pf = sub.add_parser("perf", help="throughput, phase times, peak memory and cost exponent "
                                     "of backends over sizes")
    perf.add_cli_arguments(pf)
    pf.set_defaults(func=cmd_perf)
    return parser



class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler's time limit, ``kill``): stop like Ctrl-C, so a run
    saves its checkpoint (:mod:`harness.checkpoint`) before the process ends."""


#: when a Ctrl-C or SIGTERM of this process last asked it to stop (empty: not yet)
_STOP_AT: list[float] = []
#: seconds after a stop request in which further SIGINT/SIGTERM are ignored, so a burst
#: of Ctrl-Cs cannot cut the clean-up (a run's checkpoint save is guarded by its loop,
#: :class:`harness.checkpoint.StopGuard`); one pressed later stops the clean-up itself
STOP_GRACE = 2.0


def _stop(exc_type, signum) -> None:
    import time

    now = time.monotonic()
    if _STOP_AT and now - _STOP_AT[-1] < STOP_GRACE:
        return  # a repeat of the stop already under way
    _STOP_AT.append(now)
    raise exc_type()


def _on_sigterm(signum, frame):
    _stop(Terminated, signum)


def _on_sigint(signum, frame):
    _stop(KeyboardInterrupt, signum)


#: the subcommands that write under ``--out``
_WRITES_OUT = ("run", "verify", "compare", "nightly", "report")


def main(argv=None) -> int:
    """The command line; in the main thread with this process's SIGTERM and SIGINT
    handlers for the duration (the previous ones are put back, for callers in-process)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return _main(argv)
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    _STOP_AT.clear()
    signal.signal(signal.SIGTERM, _on_sigterm)
    if before[signal.SIGINT] is not signal.SIG_IGN:  # a background job's ignored Ctrl-C
        signal.signal(signal.SIGINT, _on_sigint)     # stays ignored
    try:
        return _main(argv)
    finally:
        for s, h in before.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # _OneLineParser printed its one-line usage error
        return 0 if exc.code in (0, None) else 2
    try:
        if args.command in _WRITES_OUT and getattr(args, "out", None) is not None:
            storage.check_writable(args.out, create=False)  # refuse before any computing
        return int(args.func(args))
    except HarnessError as exc:
        print(f"sph-harness: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a write the harness did not translate: still one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"sph-harness: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("sph-harness: error: out of memory (a smaller problem, or fewer --jobs)",
              file=sys.stderr)
        return 2
    except Terminated:
        print("sph-harness: terminated (SIGTERM); a run in progress saved its checkpoint",
              file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("sph-harness: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
