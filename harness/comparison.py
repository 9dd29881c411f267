"""Scheme-variant comparison: every variant at every resolution, one Dataset, table, figures.

:func:`compare` runs each variant (a named preset of :mod:`harness.variants`, e.g.
the paper's Table 3 with ``"table3"``, or a bare scheme name ``standard`` /
``corrected`` for that scheme's defaults) at each resolution through the executor
(:mod:`harness.executor`: cached, resumable, in-process or on a pool / Dask) and
writes, under ``out``:

``comparison_<case>_<backend>_<key>.nc``
    the comparison Dataset (``storage.write_result(kind="comparison")``): dimensions
    ``variant`` x ``dp`` for the norms and run figures (status, steps, wall time,
    throughput, run file), ``variant`` x ``metric`` for the fitted order of each
    norm with its standard error, 95 % interval and three-grid GCI (as a study),
    and the scheme and every scheme parameter of each variant as coordinates along
    ``variant``;
``... .md`` / ``... .csv``
    the table: L1 of each norm at each dp and the fitted order with its interval,
    per variant (Markdown: one section per norm; CSV: one row per variant and norm);
``..._<norm>.png``
    the paper's Figs. 3-4: log-log L1 against dp, one line per variant, with a
    reference line of slope one.

``key`` is a hash of the run specs, so different sweeps never overwrite each other.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from . import storage
from .atomic import write_text_atomic
from .cases import get_case
from .errors import SpecError
from .executor import run_many
from .provenance import collect
from .runner import VARIABLE_META, RunResult, check_window, check_window_for, rescored
from .schemes import SCHEMES
from .spec import RunSpec
from .study import RUN_FIELDS, fit_dataset
from .sweep import spec_sweep
from .variants import TABLE3, get_variant
from .variants import variants as presets

__all__ = ["CompareResult", "compare", "comparison_dataset", "resolve_variants",
           "comparison_table", "plot_comparison"]

SCHEME_LABELS = ("standard", "corrected")


@dataclass
class CompareResult:
    dataset: xr.Dataset
    path: Path | None
    runs: list[RunResult]
    markdown: Path | None = None
    csv: Path | None = None
    figures: list[Path] = field(default_factory=list)
    table: str = ""


def resolve_variants(variants: str | Sequence[str]) -> list[str]:
    """Variant labels from ``"table3"``, a comma-separated string or a sequence.

    A label is a preset name (``case1`` .. ``case11``, ``SS``, ``SSnew``) or a scheme
    name (``standard``, ``corrected``: that scheme with the case's defaults).
    """
    if isinstance(variants, str):
        items = [v.strip() for v in variants.split(",") if v.strip()]
    else:
        items = [str(v).strip() for v in variants]
    out: list[str] = []
    for item in items:
        names = list(TABLE3) if item.lower() == "table3" else [item]
        for n in names:
            if n not in presets() and n not in SCHEME_LABELS:
                raise SpecError(f"unknown variant '{n}'; known: table3, "
                                f"{', '.join(SCHEME_LABELS)}, {', '.join(presets())}")
            if n not in out:
                out.append(n)
    if not out:
        raise SpecError("'variants' is empty; give names (e.g. case4,SS) or table3")
    return out


def variant_specs(case: str, label: str, *, nx=None, dp=None, t_end=None,
                  params: dict[str, Any] | None = None, seed: int = 0) -> list[RunSpec]:
    if label in SCHEME_LABELS:
        return spec_sweep(case, label, None, nx=nx, dp=dp, t_end=t_end, params=params,
                          seed=seed)
    return spec_sweep(case, None, label, nx=nx, dp=dp, t_end=t_end, params=params, seed=seed)


def _coord_values(values: list[Any]) -> np.ndarray:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return np.array([-1 if v is None else int(v) for v in values], dtype=np.int64)
    if present and all(isinstance(v, (int, float, np.integer, np.floating))
                       and not isinstance(v, (bool, np.bool_)) for v in present):
        return np.array([math.nan if v is None else float(v) for v in values])
    return np.array(["" if v is None else str(v) for v in values]).astype(str)


def comparison_dataset(labels: Sequence[str], runs: dict[str, list[RunResult]],
                       norm_names: Sequence[str]) -> xr.Dataset:
    """The ``variant`` x ``dp`` Dataset of finished runs (``runs[label]``: one per dp)."""
    labels = list(labels)
    ordered = {lab: sorted(runs[lab], key=lambda r: -r.spec.dp) for lab in labels}
    dps = [r.spec.dp for r in ordered[labels[0]]]
    for lab in labels:
        got = [r.spec.dp for r in ordered[lab]]
        if len(got) != len(dps) or not np.allclose(got, dps, rtol=1e-12, atol=0):
            raise SpecError(f"variant '{lab}' has resolutions {got}, not {dps}")
    dp = np.array(dps, float)
    nd = len(dp)

    def grid(fn, dtype=float):
        return np.array([[fn(r) for r in ordered[lab]] for lab in labels], dtype=dtype)

    data: dict[str, Any] = {}
    for f in RUN_FIELDS:
        if f == "nx":
            continue
        data[f] = (("variant", "dp"), grid(lambda r, f=f: float(r.attrs.get(f, math.nan))))
    for f in ("status", "reason"):
        data[f] = (("variant", "dp"), grid(lambda r, f=f: getattr(r, f), object).astype(str))
    data["run_file"] = (("variant", "dp"), grid(lambda r: str(r.path or ""), object).astype(str))
    data["spec_hash"] = (("variant", "dp"),
                         grid(lambda r: r.spec.content_hash(), object).astype(str))
    data["cached"] = (("variant", "dp"), grid(lambda r: int(r.cached), np.int64))
    for n in norm_names:
        data[n] = (("variant", "dp"), grid(lambda r, n=n: float(r.norms.get(n, math.nan))))
    ds = xr.Dataset(data, coords={"variant": np.array(labels).astype(str), "dp": dp})
    ds["dp"].attrs.update(units="m", long_name="initial particle spacing")
    nx = [ordered[labels[0]][i].attrs.get("nx") for i in range(nd)]
    if all(v is not None for v in nx):
        ds = ds.assign_coords(nx=("dp", np.array([int(v) for v in nx])))
        ds["nx"].attrs["long_name"] = "particles per side"
    ds["throughput"].attrs.update(units="s-1",
                                  long_name="throughput in particle-steps per second")
    ds["wall_time"].attrs.update(units="s", long_name="wall time of the run")
    ds["cached"].attrs["long_name"] = "1 when loaded from the run cache instead of run"
    for n in norm_names:
        if n in VARIABLE_META:
            ds[n].attrs.update(units=VARIABLE_META[n][0], long_name=VARIABLE_META[n][1])

    fits = []
    for lab in labels:
        rs = ordered[lab]
        ok = np.array([r.status == "ok" for r in rs])
        norms = {n: np.array([r.norms.get(n, math.nan) for r in rs]) for n in norm_names}
        fits.append(fit_dataset(dp, norms, ok))
    fit = xr.concat(fits, dim="variant").assign_coords(variant=ds["variant"].values)
    ds = xr.merge([ds, fit])

    # the scheme and every scheme parameter of each variant, as coordinates along variant
    first = [ordered[lab][0].spec for lab in labels]
    coords: dict[str, Any] = {"scheme": ("variant", np.array([s.scheme for s in first]).astype(str))}
    docs = [presets()[lab].doc if lab in presets() else f"{lab} scheme, case defaults"
            for lab in labels]
    coords["variant_doc"] = ("variant", np.array(docs).astype(str))
    names: list[str] = []
    for s in first:
        names += [k for k in s.scheme_params if k not in names]
    taken = set(ds.variables) | set(coords)
    param_names = []
    for k in names:
        cname = k if k not in taken else f"param_{k}"
        coords[cname] = ("variant", _coord_values([s.scheme_params.get(k) for s in first]))
        param_names.append(cname)
    ds = ds.assign_coords(coords)
    for cname in param_names:
        ds[cname].attrs["long_name"] = f"scheme parameter {cname.removeprefix('param_')}"
    spec = first[0]
    ds.attrs.update({
        "title": f"sph-harness scheme-variant comparison: {spec.case}",
        "case": spec.case, "backend": ordered[labels[0]][0].backend, "t_end": spec.t_end,
        "variants": ",".join(labels), "norms": ",".join(norm_names),
        "scheme_parameters": ",".join(param_names),
        **{f"case_{k}": v for k, v in spec.case_params.items()},
        **collect().as_attrs(),
    })
    return ds


def _missing(v) -> bool:
    return (isinstance(v, float) and not math.isfinite(v)) or v == "" or v == -1


def _varying_params(ds: xr.Dataset) -> list[str]:
    """Scheme parameters that differ between the variants and that all of them have."""
    names = [n for n in str(ds.attrs.get("scheme_parameters", "")).split(",") if n]
    out = []
    for n in names:
        vals = ds[n].values.tolist()
        if any(_missing(v) for v in vals):
            continue
        if len({repr(v) for v in vals}) > 1:
            out.append(n)
    return out


def _cell(v, fmt=".3e") -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "nan" if not math.isfinite(f) else format(f, fmt)


def _param_cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(float(v)) else f"{float(v):g}"
    return str(v)


def comparison_frame(ds: xr.Dataset) -> pd.DataFrame:
    """One row per variant and norm: parameters, L1 at each dp, fitted order with CI."""
    params = _varying_params(ds)
    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    rows = []
    for v in ds["variant"].values:
        sub = ds.sel(variant=v)
        for n in norms:
            row = {"variant": str(v), "scheme": str(sub["scheme"].values)}
            for p in params:
                row[p] = sub[p].values.item()
            row["metric"] = n
            for i, d in enumerate(ds["dp"].values):
                st = str(sub["status"].values[i])
                row[f"dp={d:g}"] = float(sub[n].values[i]) if st == "ok" else st
            f = sub.sel(metric=n)
            for k in ("order", "order_stderr", "order_ci_low", "order_ci_high"):
                row[k] = float(f[k])
            rows.append(row)
    return pd.DataFrame(rows)


def comparison_table(ds: xr.Dataset) -> str:
    """The Markdown table: one section per norm, one row per variant."""
    params = _varying_params(ds)
    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    dps = [f"{d:g}" for d in ds["dp"].values]
    lines = [f"# Scheme-variant comparison: {ds.attrs.get('case', '')} "
             f"({ds.attrs.get('backend', '')}, t_end = {float(ds.attrs.get('t_end', math.nan)):g} s)",
             ""]
    for n in norms:
        long = VARIABLE_META.get(n, ("", n))[1]
        lines += [f"## {n}: {long}", ""]
        head = ["variant", "scheme", *params, *[f"L1 at dp={d}" for d in dps],
                "order", "± SE", "95 % CI"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] * (2 + len(params)) + ["---:"] * (len(dps) + 3)) + "|")
        for v in ds["variant"].values:
            sub = ds.sel(variant=v)
            cells = [str(v), str(sub["scheme"].values)]
            cells += [_param_cell(sub[p].values.item()) for p in params]
            for i in range(len(dps)):
                st = str(sub["status"].values[i])
                cells.append(_cell(sub[n].values[i]) if st == "ok" else st)
            f = sub.sel(metric=n)
            o, se = float(f["order"]), float(f["order_stderr"])
            lo, hi = float(f["order_ci_low"]), float(f["order_ci_high"])
            cells += [_cell(o, ".3f"), _cell(se, ".3f"),
                      "-" if not (math.isfinite(lo) and math.isfinite(hi))
                      else f"{lo:.3f} .. {hi:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_comparison(ds: xr.Dataset, out_dir, stem: str) -> list[Path]:
    """One PNG per norm: log-log L1 against dp, a line per variant, a slope-one guide."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    dp = ds["dp"].values
    labels = [str(v) for v in ds["variant"].values]
    markers = "os^vD<>pPXh*"
    paths = []
    for n in norms:
        fig = Figure(figsize=(7.5, 5.0), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        cmap = matplotlib.colormaps["tab20"]
        plotted = []
        for i, lab in enumerate(labels):
            sub = ds.sel(variant=lab)
            y = np.where(sub["status"].values == "ok", sub[n].values, np.nan)
            good = np.isfinite(y) & (y > 0)
            if not good.any():
                continue
            o = float(sub["order"].sel(metric=n))
            label = f"{lab} (order {o:.2f})" if math.isfinite(o) else lab
            ax.loglog(dp[good], y[good], marker=markers[i % len(markers)], ms=5, lw=1.3,
                      color=cmap(i % 20), label=label)
            plotted.append(y[good])
        if plotted:
            vals = np.concatenate(plotted)
            x0, x1 = float(dp.min()), float(dp.max())
            if x1 == x0:
                x0, x1 = x0 / 1.5, x1 * 1.5
            anchor = float(np.exp(np.mean(np.log(vals)))) * 0.5
            xm = math.sqrt(x0 * x1)
            xs = np.array([x0, x1])
            ax.loglog(xs, anchor * xs / xm, "k--", lw=1.0, label="slope 1")
        ax.set_xlabel("particle spacing dp (m)")
        ax.set_ylabel(f"L1 relative error, {n}")
        ax.set_title(f"{ds.attrs.get('case', '')}: {VARIABLE_META.get(n, ('', n))[1]}",
                     fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        if plotted:
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
        path = Path(out_dir) / f"{stem}_{n}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=110, format="png")
        storage.write_bytes_atomic(path, buf.getvalue(), fsync=False)
        paths.append(path)
    return paths


def comparison_stem(case: str, backend: str, hashes: Sequence[str]) -> str:
    key = hashlib.sha256("|".join(sorted(hashes)).encode()).hexdigest()[:12]
    return f"comparison_{case}_{backend}_{key}"


def _scheme_of(label: str) -> str:
    return label if label in SCHEME_LABELS else get_variant(label).scheme


def params_for(case: str, labels: Sequence[str], params: dict[str, Any] | None
               ) -> dict[str, dict[str, Any]]:
    """The overrides each variant gets: a parameter of one scheme only (e.g. the
    corrected scheme's free-surface thresholds ``fs_*``) goes to the variants of that
    scheme and is left out for the others; a name no variant knows is an error."""
    params = dict(params or {})
    case_names = set(get_case(case).params)
    out, used = {}, set()
    for lab in labels:
        known = case_names | set(SCHEMES[_scheme_of(lab)].params)
        out[lab] = {k: v for k, v in params.items() if k in known}
        used |= set(out[lab])
    unknown = sorted(set(params) - used)
    if unknown:
        known = sorted(case_names.union(*(SCHEMES[_scheme_of(lab)].params for lab in labels)))
        raise SpecError(f"unknown parameter '{unknown[0]}' for case '{case}' with the "
                        f"variants {', '.join(labels)}; known: {', '.join(known)}")
    return out


def build_specs(case: str, labels: Sequence[str], *, nx=None, dp=None, t_end=None,
                params=None, seed: int = 0) -> dict[str, list[RunSpec]]:
    if nx is None and dp is None:
        raise SpecError("give the resolutions: 'dp' (or 'nx') as one or more values")
    per = params_for(case, labels, params)
    return {lab: variant_specs(case, lab, nx=nx, dp=dp, t_end=t_end, params=per[lab],
                               seed=seed) for lab in labels}


def finish_comparison(case: str, labels: Sequence[str], runs: dict[str, list[RunResult]],
                      norm_names: Sequence[str], out=None, plots: bool = True,
                      window=None) -> CompareResult:
    """Dataset, file, tables and figures of finished runs (used by nightly too);
    ``window`` = (start, end) re-evaluates the probe norms over that window of the
    stored series (:func:`harness.runner.rescored`)."""
    window = check_window(window)
    runs = {lab: [rescored(r, window) for r in rs] for lab, rs in runs.items()}
    ds = comparison_dataset(labels, runs, norm_names)
    if window is not None:
        ds.attrs["norm_window"] = f"{window[0]:g},{window[1]:g}"
    all_runs = [r for lab in labels for r in runs[lab]]
    table = comparison_table(ds)
    res = CompareResult(ds, None, all_runs, table=table)
    if out is not None:
        out = Path(out)
        hashes = [r.spec.content_hash() for r in all_runs]
        if window is not None:
            hashes.append(f"window={window[0]!r},{window[1]!r}")
        stem = comparison_stem(case, str(ds.attrs["backend"]), hashes)
        res.path = storage.write_result(ds, out / f"{stem}.nc", kind="comparison")
        res.markdown = out / f"{stem}.md"
        write_text_atomic(res.markdown, table)
        res.csv = out / f"{stem}.csv"
        write_text_atomic(res.csv, comparison_frame(ds).to_csv(index=False))
        if plots:
            res.figures = plot_comparison(ds, out, stem)
    return res


def compare(case: str, variants: str | Sequence[str] = "table3", *, dp=None, nx=None,
            backend: str = "numba", t_end: float | None = None,
            params: dict[str, Any] | None = None, out=None, seed: int = 0,
            norms: Sequence[str] | None = None, executor=None, cache: bool | str = True,
            source: str = "", progress_factory=None,
            on_run: Callable[[RunResult], None] | None = None,
            plots: bool = True, window=None) -> CompareResult:
    """Run every variant at every resolution and compare them.

    >>> res = harness.compare("taylor_green", "SS,case4", nx=[16, 32, 64], t_end=0.2,
    ...                       out="reports/compare")
    >>> res.dataset["l1_u"].sel(variant="case4")      # L1 of u per dp
    >>> res.dataset["order"].sel(variant="SS", metric="l1_u")
    """
    labels = resolve_variants(variants)
    norm_names = list(norms) if norms else list(get_case(case).norms)
    unknown = [n for n in norm_names if n not in get_case(case).study_norms()]
    if unknown:
        raise SpecError(f"unknown norm '{unknown[0]}' for case '{case}'; "
                        f"known: {', '.join(get_case(case).study_norms())}")
    specs = build_specs(case, labels, nx=nx, dp=dp, t_end=t_end, params=params, seed=seed)
    window = check_window_for([s for lab in labels for s in specs[lab]], window)
    tasks = [(s, backend) for lab in labels for s in specs[lab]]
    results = run_many(tasks, out, executor=executor, cache=cache, source=source,
                       progress_factory=progress_factory, on_run=on_run)
    runs: dict[str, list[RunResult]] = {}
    i = 0
    for lab in labels:
        runs[lab] = results[i:i + len(specs[lab])]
        i += len(specs[lab])
    return finish_comparison(case, labels, runs, norm_names, out, plots, window=window)
