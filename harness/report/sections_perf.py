"""The report's performance section (throughput, cost exponent, pytest-benchmark
tables) and its nightly metric history."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pandas as pd

from .. import figures as figs
from .. import hostprobe, metrics
from ..perf import HOST_VARIABLES, steady_time_per_step
from .formatting import _display, _duration, _f, _int, _num, _status_of, _text
from .loading import _Flat, _Run
from .render import _Builder, _Details, _Section, _Table, _Text

#: a perf file's host probe per point (``harness.hostprobe``), shown beside its timing
_HOST = tuple(HOST_VARIABLES)


def _host_text(p: dict) -> tuple[str, str]:
    """(compute / stream speed-up, one-thread GB/s) of a point's host probe, or dashes."""
    return hostprobe.cells(*(p.get(k, math.nan) for k in _HOST), missing="–")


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
             "spec_hash": a.get("spec_hash", ""), "steady": steady_time_per_step(a)})
    for f in flats:
        ds = f.ds
        if "throughput" not in ds.data_vars:
            continue
        nname = next((n for n in ("n_particles", "particles", "n") if n in ds.variables), None)
        if nname is None:
            continue
        keep = ["throughput"] + [n for n in ("wall_time", "steps", "status", "spec_hash",
                                             "backend", "scheme", "case",
                                             "time_per_step_steady", *_HOST)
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
        # a perf file over several thread counts: one series per backend and count
        by_threads = ("threads_requested" in df.columns
                      and ds.sizes.get("threads_requested", 1) > 1)
        # a perf file timed over a window of a developed flow: series of their own
        win = np.atleast_1d(a.get("timing_window", []))
        win_txt = (f" · t {float(win[0]):g}-{float(win[1]):g} s" if win.size == 2 else "")
        for _, row in df.iterrows():
            if by_threads or win_txt:
                row = row.copy()
            if by_threads:
                row["backend"] = f"{row['backend']} · {int(row['threads_requested'])} thr"
            if win_txt and "backend" in df.columns:
                row["backend"] = f"{row['backend']}{win_txt}"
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
                 "spec_hash": str(row["spec_hash"]) if "spec_hash" in df.columns else "",
                 "steady": _f(row["time_per_step_steady"])
                 if "time_per_step_steady" in df.columns else math.nan,
                 **{k: _f(row[k]) if k in df.columns else math.nan for k in _HOST}})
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
            fit = _exponent_fit(n, n / th)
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
                         f"{_num(th.min(), '.4g')} – {_num(th.max(), '.4g')}", a_txt,
                         _steady_exponent(ps)])
        blocks.append(_Text(
            "Throughput in particle-steps per second (N × steps / wall time of the whole run; "
            "in a perf file, an external engine's own step count and solver time from its "
            "log, without its start-up and file conversion) against the particle count N, "
            "per backend and scheme (and thread count, where a perf file has several), from "
            "the run, study, comparison and perf files. The cost exponent a is the "
            "least-squares slope of ln(time per step) against ln N (time per step ~ N^a; a = 1 is ideal), with its standard error and "
            "95 % interval where three or more runs allow; 'after the 1st step' is the same "
            "fit of the time loop's time per step after its first step (which pays once per "
            "run for the neighbour table's allocation and the first search), for the runs "
            "that record it. Runs that were not ok are left out; "
            "the first run in a process includes just-in-time compilation."))
        fig = b.figure("throughput", "Particle-steps per second against particle count.",
                       lambda: figs.throughput("Throughput", series), wide=len(series) > 6)
        if fig:
            blocks.append(fig)
        blocks.append(_Table(["case", "backend", "scheme", "runs", "particles",
                              "median pst/s", "range pst/s", "cost exponent a",
                              "a after the 1st step"], rows,
                             caption="Throughput per backend and scheme"))
        detail = [[p["source"], p["case"], p["backend"], p["scheme"], _int(p["n"]),
                   _int(p["steps"]), _num(p["wall_time"], ".3g"), _num(p["throughput"], ".4g"),
                   *_host_text(p)]
                  for p in sorted(good, key=lambda p: (p["case"], p["backend"], p["scheme"],
                                                       p["n"]))]
        blocks.append(_Details(f"All {len(good)} timed run(s)", [_Table(
            ["source", "case", "backend", "scheme", "particles", "steps", "wall s", "pst/s",
             "host x (compute / stream)", "host GB/s"],
            detail, caption="host: the state of the machine before the round of a perf "
                            "point's kept run (harness.hostprobe); low values mean "
                            "neighbours on the host took memory bandwidth")]))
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


def _exponent_fit(n: np.ndarray, time_per_step: np.ndarray):
    """The cost-exponent fit of time per step against N, None with fewer than two sizes
    or where the fit refuses the data."""
    if np.unique(n).size < 2:
        return None
    try:
        return metrics.cost_exponent(n, time_per_step)
    except ValueError:
        return None


def _steady_exponent(ps: list[dict]) -> str:
    """The cost exponent of the points' time per step after the first step, with its
    standard error; a dash where fewer than two sizes record it."""
    good = [p for p in ps if math.isfinite(p.get("steady", math.nan)) and p["steady"] > 0]
    fit = _exponent_fit(np.array([p["n"] for p in good]), np.array([p["steady"] for p in good]))
    if fit is None:
        return "–"
    return _num(fit.order, ".3f") + (f" ± {fit.stderr:.3f}" if math.isfinite(fit.stderr)
                                     else "")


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

