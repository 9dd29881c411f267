"""The report's physics sections: convergence, Taylor-Green decay, particle
snapshots and probe time series."""

from __future__ import annotations

import itertools
import math
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .. import figures as figs
from .. import metrics, storage
from .formatting import _f, _int, _num, _py, _status_of, _text
from .loading import _Flat, _Run
from .render import _Builder, _Section, _Table, _Text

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
    "probe_l1_wave_u": "L1 of u at the probe, slow part removed",
    "probe_l1_wave_w": "L1 of w at the probe, slow part removed",
}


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
            if status and all(s == "refused" for s in status):
                continue  # a backend x variant the backend refused: nothing ran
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
            # a comparison's one backend is in the file's label, not in each line's
            tag = " · ".join(str(_py(ds[d].values[i])) if d in ds.coords else f"{d} {i}"
                             for d, i in sel.items()
                             if not (d == "backend" and ds.sizes[d] == 1))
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
    for f in flats:  # several codes side by side: each against theory and against the first
        blocks.extend(_code_blocks(f))
    return _Section("convergence", "Convergence", blocks)


def _code_blocks(f: _Flat) -> list:
    """A comparison's code-to-code table (``code_diff_*``) and the combinations its
    backends refused."""
    ds = f.ds
    out: list = []
    refused = [x for x in str(f.attrs.get("refused", "") or "").splitlines() if x.strip()]
    if refused:
        out.append(_Text(f"Left out of {f.id} (refused by the backend's check; not run, "
                         "not failures): " + "; ".join(refused) + "."))
    if "code_diff_reference" not in ds or "backend" not in ds.dims:
        return out
    ds = ds.transpose("backend", "variant", "dp", ...)
    names = [str(v)[len("code_diff_"):] for v in ds.data_vars
             if str(v).startswith("code_diff_") and str(v)[len("code_diff_"):] in ds.data_vars]
    if not names:
        return out
    rows = []
    for iv in range(ds.sizes["variant"]):
        for i in range(ds.sizes["dp"]):
            ref = str(_py(ds["code_diff_reference"].values[iv, i]))
            if not ref:
                continue
            for ib in range(ds.sizes["backend"]):
                code = str(_py(ds["backend"].values[ib]))
                if str(_py(ds["status"].values[ib, iv, i])) != "ok":
                    continue
                interp = int(_f(ds["code_diff_interpolated"].values[ib, iv, i])) == 1 \
                    if "code_diff_interpolated" in ds else False
                cells = [f.id, str(_py(ds["variant"].values[iv])),
                         _num(ds["dp"].values[i], ".4g"), code]
                for n in names:
                    cells.append(_num(ds[n].values[ib, iv, i], ".3e"))
                    cells.append("(reference)" if code == ref else
                                 _num(ds[f"code_diff_{n}"].values[ib, iv, i], ".3e")
                                 + (" (interpolated)" if interp else ""))
                rows.append(cells)
    if rows:
        head = ["source", "variant", "dp", "backend"]
        for n in names:
            head += [f"{n} vs theory", f"{n} vs reference code"]
        out.append(_Text(
            "Codes side by side: each code's error against theory beside its difference "
            "from the reference code (the first listed backend that ran the point), "
            "sum |v_code - v_reference code| / sum |v_theory| over the same samples and "
            "window as the L1 against theory (eq. (22)); where the probe sample times "
            "differ, the series is interpolated onto the reference code's times."))
        out.append(_Table(head, rows, caption=f"Code-to-code differences of {f.id}"))
    notes = [x for x in str(f.attrs.get("code_diff_notes", "") or "").splitlines() if x]
    if notes:
        out.append(_Text("Not compared: " + "; ".join(notes[:6])
                         + (f" (and {len(notes) - 6} more)" if len(notes) > 6 else "") + "."))
    return out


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
        when = (f"the state it diverged in, t = {_num(r.last_time, '.4g')} s "
                f"({r.attrs.get('reason', '')})" if r.snap_at_divergence
                else f"t = {_num(r.last_time, '.4g')} s"
                f"{'' if status == 'ok' else f' ({status})'}")
        cap = f"{r.id}: {r.label}, {when}; {counts}."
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


#: at most this many figures of several codes on one axis per report
_MAX_CODE_FIGURES = 8


def _probes_for(f: _Flat, ib: int, iv: int, i: int, runs: list[_Run]) -> xr.Dataset | None:
    """The probes group of one point of a comparison: from a run file among the inputs
    (same spec hash and backend), else from the run file the comparison names (as
    stored, or beside the comparison file)."""
    ds = f.ds
    code = str(_py(ds["backend"].values[ib]))
    h = str(_py(ds["spec_hash"].values[ib, iv, i])) if "spec_hash" in ds else ""
    for r in runs:
        label = str(r.attrs.get("backend_label") or r.attrs.get("backend", ""))
        if r.probes is not None and h and str(r.attrs.get("spec_hash", "")) == h \
                and label == code:
            return r.probes
    name = str(_py(ds["run_file"].values[ib, iv, i])) if "run_file" in ds else ""
    if not name:
        return None
    given = Path(name)
    for cand in (given, f.path.parent / given, f.path.parent / given.name):
        if cand.is_file():
            try:
                tree = storage.open_result(cand)
            except Exception:  # noqa: BLE001 - a moved or foreign file: not this one
                continue
            if isinstance(tree, xr.DataTree) and "probes" in tree.children:
                return tree["probes"].to_dataset(inherit=False).load()
    return None


def _code_probe_figures(flats: list[_Flat], runs: list[_Run], b: _Builder) -> list:
    """Several codes' probe series on one axis against theory: for each comparison with
    two or more backends, each variant at its finest dp that two or more codes ran ok."""
    blocks: list = []
    made = 0
    for f in flats:
        ds = f.ds
        if f.kind != "comparison" or ds.sizes.get("backend", 1) < 2 or "status" not in ds:
            continue
        ds = ds.transpose("backend", "variant", "dp", ...)
        f = _Flat(f.id, f.path, f.kind, ds)
        for iv in range(ds.sizes["variant"]):
            variant = str(_py(ds["variant"].values[iv]))
            for i in reversed(range(ds.sizes["dp"])):  # finest first
                ok = [ib for ib in range(ds.sizes["backend"])
                      if str(_py(ds["status"].values[ib, iv, i])) == "ok"]
                found = [(ib, _probes_for(f, ib, iv, i, runs)) for ib in ok]
                found = [(ib, pr) for ib, pr in found if pr is not None and "time" in pr.dims]
                if len(found) < 2:
                    continue
                if made >= _MAX_CODE_FIGURES:
                    b.notes.append(f"{f.id}: more than {_MAX_CODE_FIGURES} figures of codes "
                                   "side by side; the rest left out")
                    return blocks
                made += 1
                blocks.append(_code_probe_figure(f, variant, iv, i, found, b))
                break
    return [x for x in blocks if x]


def _code_probe_figure(f: _Flat, variant: str, iv: int, i: int, found, b: _Builder):
    ds = f.ds
    dp = _f(ds["dp"].values[i])
    first = found[0][1]
    t = np.asarray(first["time"].values, float)
    panels = []
    for name in ("u", "w", "eta"):
        lines = [figs.ProbeLine(str(_py(ds["backend"].values[ib])),
                                np.asarray(pr["time"].values, float),
                                np.asarray(pr[name].values[:, 0], float))
                 for ib, pr in found if name in pr]
        if len(lines) < 2:
            continue
        ref = (np.asarray(first[f"{name}_ref"].values[:, 0], float)
               if f"{name}_ref" in first else None)
        head = "probe 0"
        if "probe_x" in first.coords and "probe_z" in first.coords:
            head += (f" (x = {_f(first['probe_x'].values[0]):g} m, "
                     f"z = {_f(first['probe_z'].values[0]):g} m)")
        panels.append({"label": _PROBE_UNITS.get(name, name), "columns": [(head, lines, ref)]})
    if not panels:
        return None
    a0, a1 = _f(_py(first.attrs.get("window_start"))), _f(_py(first.attrs.get("window_end")))
    window = (a0, a1) if math.isfinite(a0) and math.isfinite(a1) and a1 > a0 else None
    norms = [str(v) for v in ds.data_vars if str(v).startswith("probe_l1_")
             and "dp" in ds[v].dims]
    parts = []
    for ib, _ in found:
        code = str(_py(ds["backend"].values[ib]))
        vals = [f"L1 {n.removeprefix('probe_l1_')} = {_num(ds[n].values[ib, iv, i], '.3g')}"
                for n in norms]
        for n in norms:
            if f"code_diff_{n}" in ds and math.isfinite(_f(ds[f"code_diff_{n}"].values[ib, iv, i])):
                vals.append(f"diff {n.removeprefix('probe_l1_')} = "
                            f"{_num(ds[f'code_diff_{n}'].values[ib, iv, i], '.3g')}")
        parts.append(f"{code}: {', '.join(vals)}" if vals else code)
    title = f"{f.id}: {f.attrs.get('case', '')} · {variant} · dp = {dp:g}, codes side by side"
    cap = (f"{title}; theory dashed" + (f", settled window {window[0]:g}-{window[1]:g} s"
                                        if window else "") + ". " + "; ".join(parts) + ".")
    return b.figure(f"codes-{f.id}-{variant}-{dp:g}", cap,
                    lambda t=t, panels=panels, window=window, title=title:
                    figs.probe_series(title, t, panels, window), wide=True)


def _section_probes(runs: list[_Run], b: _Builder, flats: list[_Flat] = ()
                    ) -> _Section | None:
    def usable(r: _Run) -> bool:
        pr = r.probes
        return (pr is not None and "time" in pr.dims and pr.sizes["time"] > 0
                and any(v in pr for v in ("u", "w", "eta")))

    reps = _representatives(runs, usable)
    codes = _code_probe_figures(list(flats), runs, b)
    if not reps and not codes:
        return None
    blocks: list = []
    if codes:
        blocks.append(_Text(
            "Codes side by side: the probe series of each backend of a comparison on one "
            "axis against theory (dashed), each variant at its finest resolution that two or "
            "more codes ran; the caption gives each code's L1 against theory and its "
            "difference from the reference code (the first listed backend)."))
        blocks.extend(codes)
    if reps:
        blocks.append(_Text(
            "Probe time series of the simulation (solid) against theory (dashed); the shaded "
            "band is the settled window over which the probe norms are taken. One run per "
            "case, scheme, variant and backend (the finest)."))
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
            if k.startswith(("probe_l1_", "amplitude_ratio_", "phase_lag_", "probe_slow_rms_u",
                             "probe_reflection", "probe_incident_ratio")) and k not in keys:
                keys.append(k)
    if keys:
        rows = [[r.id, r.label, *(_num(r.attrs.get(k), ".4g") for k in keys)]
                for r in runs if any(k in r.attrs for k in keys)]
        blocks.append(_Table(["id", "run", *keys], rows,
                             caption="Probe norms over the settled window"))
    return _Section("probes", "Probe time series", blocks)

