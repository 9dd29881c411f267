"""Comparison: every backend x variant at every resolution, one Dataset, table, figures.

:func:`compare` runs each variant (a named preset of :mod:`harness.variants`, e.g.
the paper's Table 3 with ``"table3"``, or a bare scheme name ``standard`` /
``corrected`` for that scheme's defaults) on each backend (a label, ``name`` or
``name:key=value``, :mod:`harness.backend_choice`) at each resolution through the
executor (:mod:`harness.executor`: cached, resumable, in-process or on a pool /
Dask) and writes, under ``out``:

``comparison_<case>_<backends>_<key>.nc``
    the comparison Dataset (``storage.write_result(kind="comparison")``): dimensions
    ``backend`` x ``variant`` x ``dp`` for the norms and run figures (status, steps,
    wall time, throughput, run file), ``backend`` x ``variant`` x ``metric`` for the
    fitted order of each norm with its standard error, 95 % interval and three-grid
    GCI (as a study), and the scheme and every scheme parameter of each variant as
    coordinates along ``variant``. With two or more backends, ``code_diff_<norm>``
    on ``backend`` x ``variant`` x ``dp`` is each code's difference from the first
    listed backend that ran the point (:func:`code_differences`; NaN for that one),
    ``code_diff_reference`` (``variant`` x ``dp``) names it;
``... .md`` / ``... .csv``
    the table: L1 of each norm at each dp (and the code-to-code difference) and the
    fitted order with its interval, per backend and variant (Markdown: one section
    per norm; CSV: one row per backend, variant and norm);
``..._<norm>.png``
    the paper's Figs. 3-4: log-log L1 against dp, one line per (backend, variant),
    with a reference line of slope one.

A combination that a backend refuses in its ``check`` (a scheme it lacks, e.g.
``dualsphysics`` with ``corrected``) is left out of the sweep, not run and not a
failure: its points have status ``refused`` with the backend's reason, and the
refusals are listed once (:attr:`CompareResult.refused`, the table, the file's
``refused`` attribute). ``key`` is a hash of the runs (spec hashes, and with several
backends their labels), so different sweeps never overwrite each other.

A file written before the backend dimension (one backend, ``variant`` x ``dp``) is
read with :func:`with_backend_dim`, which adds it with length one.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from . import metrics, registry, storage
from .atomic import write_text_atomic
from .cases import get_case
from .errors import HarnessError, MissingRunsError, SpecError
from .executor import missing_runs, run_many
from .provenance import collect
from .registry import canonical_label, get_backend
from .runner import VARIABLE_META, RunResult, check_window, check_window_for, rescored
from .schemes import SCHEMES
from .spec import RunSpec
from .study import RUN_FIELDS, fit_dataset
from .sweep import spec_sweep
from .variants import TABLE3, get_variant
from .variants import variants as presets

__all__ = ["CompareResult", "code_differences", "compare", "comparison_dataset",
           "comparison_table", "plot_comparison", "resolve_backends", "resolve_variants",
           "with_backend_dim"]

SCHEME_LABELS = ("standard", "corrected")
#: the status of a point a backend refused in its check (not run, not a failure)
REFUSED = "refused"
#: the status of a point ``--cached-only`` found no stored run for (a sweep still going)
NOT_STORED = "not_stored"
#: the norms a code-to-code difference is defined for (see :func:`code_differences`)
CODE_DIFF_NORMS = ("probe_l1_u", "probe_l1_w", "probe_l1_eta", "l1_u", "l1_w", "l1_speed",
                   "l1_p")


@dataclass
class CompareResult:
    dataset: xr.Dataset
    path: Path | None
    runs: list[RunResult]
    markdown: Path | None = None
    csv: Path | None = None
    figures: list[Path] = field(default_factory=list)
    table: str = ""
    #: one line per (backend, variant) left out: "<backend> does not run <variant>: ..."
    refused: list[str] = field(default_factory=list)
    #: with ``cache="only"``: one line per run not stored yet ("<backend> <variant> dp=...")
    not_stored: list[str] = field(default_factory=list)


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


#: backend labels in canonical form, in order, each once (the registry's)
resolve_backends = registry.canonical_labels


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


# --------------------------------------------------------------------------
# code-to-code differences
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class CodeDiff:
    """:func:`code_differences` of one run against another: a value per norm (NaN
    where it is not defined), whether a probe series had to be interpolated onto the
    other's times, and why a norm has no value (empty when all have one)."""

    values: dict[str, float]
    interpolated: bool = False
    note: str = ""


def _window_of(spec: RunSpec, window) -> tuple[float, float] | None:
    if window is not None:
        return float(window[0]), float(window[1])
    p = spec.case_params
    if "window_start" in p and "window_end" in p:
        return float(p["window_start"]), float(p["window_end"])
    return None


def _probe_diff(first: RunResult, other: RunResult, name: str, window
                ) -> tuple[float, bool]:
    pa = first.tree["probes"].to_dataset()
    pb = other.tree["probes"].to_dataset()
    if name not in pa or name not in pb or f"{name}_ref" not in pa:
        return math.nan, False
    ta = np.asarray(pa["time"].values, float)
    tb = np.asarray(pb["time"].values, float)
    inside, b, interp = metrics.resample_onto(ta, tb, np.asarray(pb[name].values[:, 0], float))
    t = ta[inside]
    a = np.asarray(pa[name].values[:, 0], float)[inside]
    ref = np.asarray(pa[f"{name}_ref"].values[:, 0], float)[inside]
    sel = np.ones(t.shape, bool)
    if window is not None:  # the selection of the case's probe norms (wave_probes)
        sel = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    if not sel.any():
        return math.nan, interp
    return metrics.l1_difference(ref[sel], a[sel], b[sel]), interp


def _particle_diffs(first: RunResult, other: RunResult, names) -> tuple[dict, str]:
    ra, rb = first.tree.to_dataset(inherit=False), other.tree.to_dataset(inherit=False)
    out = {n: math.nan for n in names}
    need = ("x", "u", "w", "p", "u_ref", "w_ref", "p_ref", "kind")
    if not all(v in ra for v in need) or not all(v in rb for v in need[:4] + ("kind",)):
        return out, "no particle fields with references"
    if (ra.sizes.get("particle") != rb.sizes.get("particle")
            or not np.array_equal(ra["kind"].values, rb["kind"].values)
            or ra.sizes.get("snapshot_time", 0) == 0 or rb.sizes.get("snapshot_time", 0) == 0
            or abs(float(ra["snapshot_time"].values[-1])
                   - float(rb["snapshot_time"].values[-1])) > 1e-9):
        return out, ("the particle norms need the same particles at the same last snapshot "
                     "(the two codes have their own particles: compare through the probes)")
    fluid = ra["kind"].values == 0
    a = {v: np.asarray(ra[v].values[-1], float)[fluid] for v in ("u", "w", "p", "u_ref",
                                                                  "w_ref", "p_ref")}
    b = {v: np.asarray(rb[v].values[-1], float)[fluid] for v in ("u", "w", "p")}
    fns = {"l1_u": lambda: metrics.l1_difference(a["u_ref"], a["u"], b["u"]),
           "l1_w": lambda: metrics.l1_difference(a["w_ref"], a["w"], b["w"]),
           "l1_speed": lambda: metrics.l1_speed_difference(a["u_ref"], a["w_ref"], a["u"],
                                                           a["w"], b["u"], b["w"]),
           "l1_p": lambda: metrics.pressure_l1_difference(a["p_ref"], a["p"], b["p"])}
    for n in names:
        try:
            out[n] = float(fns[n]())
        except ValueError:
            pass
    return out, ""


def code_differences(first: RunResult, other: RunResult, norm_names: Sequence[str],
                     window=None) -> CodeDiff:
    """The code-to-code difference of ``other`` from ``first`` (two runs of one spec on
    two backends) for each norm, normalised as eq. (22) against theory.

    * ``probe_l1_<v>`` (v = u, w, eta): ``sum |v_other - v_first| / sum |v_ref|`` at
      the first probe over the settled window (``window``, else the spec's
      ``window_start``..``window_end``), on ``first``'s sample times; where the other
      run's probe times differ its series is interpolated linearly onto them
      (:func:`harness.metrics.resample_onto`; ``interpolated`` says so). ``v_ref`` is
      the reference at ``first``'s times: the denominator of ``first``'s own L1.
    * ``l1_u``, ``l1_w``, ``l1_speed``, ``l1_p``: the same over the fluid particles at
      the last snapshot (the form of each norm: vector difference for ``l1_speed``,
      means removed for ``l1_p``), when both runs have the same particles (in-process
      backends of one spec); NaN with a note otherwise.
    * other norms (``linf_peak``, the wave-band ``probe_l1_wave_*``): NaN.
    """
    values = {n: math.nan for n in norm_names}
    notes, interp = [], False
    probe = [n for n in norm_names if n.startswith("probe_l1_") and n in CODE_DIFF_NORMS]
    if probe:
        if "probes" in first.tree.children and "probes" in other.tree.children:
            win = _window_of(first.spec, window)
            for n in probe:
                try:
                    values[n], used = _probe_diff(first, other, n.removeprefix("probe_l1_"), win)
                    interp = interp or used
                except ValueError as exc:
                    notes.append(f"{n}: {exc}")
        else:
            notes.append("no probe series in both runs")
    part = [n for n in norm_names if not n.startswith("probe_") and n in CODE_DIFF_NORMS]
    if part:
        got, note = _particle_diffs(first, other, part)
        values.update(got)
        if note:
            notes.append(note)
    return CodeDiff(values, interp, "; ".join(notes))


# --------------------------------------------------------------------------
# the Dataset
# --------------------------------------------------------------------------

def with_backend_dim(ds: xr.Dataset) -> xr.Dataset:
    """A comparison Dataset with the ``backend`` dimension: as it is when it has one;
    a file written before it (one backend, ``variant`` x ``dp``) gets it with length
    one, labelled with its ``backend`` attribute, on every data variable."""
    if "backend" in ds.dims:
        return ds
    label = str(ds.attrs.get("backend", "") or "?")
    out = ds.expand_dims(backend=np.array([label]).astype(str))
    out.attrs = dict(ds.attrs)
    out.attrs.setdefault("backends", label)
    return out


def comparison_dataset(labels: Sequence[str], runs: Mapping, norm_names: Sequence[str], *,
                       backends: Sequence[str] | None = None,
                       specs: Mapping[str, Sequence[RunSpec]] | None = None,
                       refused: Mapping[tuple[str, str, int], str] | None = None,
                       window=None,
                       not_stored: Mapping[tuple[str, str, int], str] | None = None
                       ) -> xr.Dataset:
    """The comparison Dataset of finished runs.

    With ``backends``: ``runs[(backend, label)]`` is one entry per spec of
    ``specs[label]`` (a :class:`RunResult`, or None where the backend refused it,
    ``refused[(backend, label, i)]`` the reason), and the Dataset is ``backend`` x
    ``variant`` x ``dp`` (with the code-to-code differences when there are two or
    more backends, over ``window`` or each spec's own). A point in ``not_stored``
    (same keys; ``--cached-only`` found no run for it) is None too, with status
    :data:`NOT_STORED`: the finished part of a sweep still going. Without (the layout of one
    backend before the backend dimension, for callers written for it): ``runs[label]``
    is one finished run per dp, and the Dataset is ``variant`` x ``dp``.
    """
    labels = list(labels)
    legacy = backends is None
    refused = dict(refused or {})
    not_stored = dict(not_stored or {})
    if legacy:
        codes = [runs[labels[0]][0].backend]
        grid = {(codes[0], lab): list(runs[lab]) for lab in labels}
        if specs is None:
            specs = {lab: [r.spec for r in runs[lab]] for lab in labels}
    else:
        codes = list(backends)
        grid = {(c, lab): list(runs[(c, lab)]) for c in codes for lab in labels}
        if specs is None:
            raise SpecError("comparison_dataset: give the specs of each variant with backends")
    # each variant's specs coarse to fine, and its runs (None where refused) alike
    order_idx = {lab: sorted(range(len(specs[lab])), key=lambda i: -specs[lab][i].dp)
                 for lab in labels}
    ospecs = {lab: [specs[lab][i] for i in order_idx[lab]] for lab in labels}
    ordered = {k: [v[i] for i in order_idx[k[1]]] for k, v in grid.items()}
    dps = [s.dp for s in ospecs[labels[0]]]
    for lab in labels:
        got = [s.dp for s in ospecs[lab]]
        if len(got) != len(dps) or not np.allclose(got, dps, rtol=1e-12, atol=0):
            raise SpecError(f"variant '{lab}' has resolutions {got}, not {dps}")
    dp = np.array(dps, float)
    nd = len(dp)
    dims = ("backend", "variant", "dp")

    def reason_of(c, lab, i):  # i: the index in the sorted order
        key = (c, lab, order_idx[lab][i])
        return refused.get(key, not_stored.get(key, ""))

    def left_status(c, lab, i):
        return NOT_STORED if (c, lab, order_idx[lab][i]) in not_stored else REFUSED

    def grid3(fn, missing, dtype=float):
        out = []
        for c in codes:
            rows = []
            for lab in labels:
                rows.append([fn(r) if r is not None else missing(c, lab, i)
                             for i, r in enumerate(ordered[(c, lab)])])
            out.append(rows)
        return np.array(out, dtype=dtype)

    nan = lambda c, lab, i: math.nan  # noqa: E731
    data: dict[str, Any] = {}
    for f in RUN_FIELDS:
        if f == "nx":
            continue
        data[f] = (dims, grid3(lambda r, f=f: float(r.attrs.get(f, math.nan)), nan))
    data["status"] = (dims, grid3(lambda r: r.status, left_status, object).astype(str))
    data["reason"] = (dims, grid3(lambda r: r.reason, reason_of, object).astype(str))
    data["run_file"] = (dims, grid3(lambda r: str(r.path or ""), lambda *a: "",
                                    object).astype(str))
    data["spec_hash"] = (dims, np.array([[[s.content_hash() for s in ospecs[lab]]
                                          for lab in labels] for _ in codes]).astype(str))
    data["cached"] = (dims, grid3(lambda r: int(r.cached), lambda *a: 0, np.int64))
    for n in norm_names:
        data[n] = (dims, grid3(lambda r, n=n: float(r.norms.get(n, math.nan)), nan))
    ds = xr.Dataset(data, coords={"backend": np.array(codes).astype(str),
                                  "variant": np.array(labels).astype(str), "dp": dp})
    ds["backend"].attrs["long_name"] = "backend label (name[:key=value...])"
    ds["dp"].attrs.update(units="m", long_name="initial particle spacing")
    nx = [get_case(ospecs[labels[0]][i].case).nx_of(ospecs[labels[0]][i].case_params,
                                                     ospecs[labels[0]][i].dp)
          for i in range(nd)]
    if all(v is not None for v in nx):
        ds = ds.assign_coords(nx=("dp", np.array([int(v) for v in nx])))
        ds["nx"].attrs["long_name"] = "particles per side"
    ds["throughput"].attrs.update(units="s-1",
                                  long_name="throughput in particle-steps per second")
    ds["wall_time"].attrs.update(units="s", long_name="wall time of the run")
    ds["cached"].attrs["long_name"] = "1 when loaded from the run cache instead of run"
    ds["status"].attrs["long_name"] = (f"run status (ok, diverged, failed; {REFUSED}: the "
                                       f"backend's check refused it, not run; {NOT_STORED}: "
                                       "not stored yet, tabulated with --cached-only)")
    for n in norm_names:
        if n in VARIABLE_META:
            ds[n].attrs.update(units=VARIABLE_META[n][0], long_name=VARIABLE_META[n][1])

    fits = []
    for c in codes:
        per = []
        for lab in labels:
            rs = ordered[(c, lab)]
            ok = np.array([r is not None and r.status == "ok" for r in rs])
            norms = {n: np.array([r.norms.get(n, math.nan) if r is not None else math.nan
                                  for r in rs]) for n in norm_names}
            per.append(fit_dataset(dp, norms, ok))
        fits.append(xr.concat(per, dim="variant"))
    fit = xr.concat(fits, dim="backend").assign_coords(backend=ds["backend"].values,
                                                       variant=ds["variant"].values)
    ds = xr.merge([ds, fit])
    if len(codes) > 1:
        ds = _add_code_diffs(ds, codes, labels, ordered, norm_names, window)

    # the scheme and every scheme parameter of each variant, as coordinates along variant
    first = [ospecs[lab][0] for lab in labels]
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
    lines = refusal_lines(refused, specs)
    ds.attrs.update({
        "title": f"sph-harness comparison: {spec.case}",
        "case": spec.case, "backend": ",".join(codes), "backends": ",".join(codes),
        "t_end": spec.t_end, "variants": ",".join(labels), "norms": ",".join(norm_names),
        "scheme_parameters": ",".join(param_names), "refused": "\n".join(lines),
        "not_stored": "\n".join(not_stored_lines(not_stored, specs)),
        **{f"case_{k}": v for k, v in spec.case_params.items()},
        **collect().as_attrs(),
    })
    if legacy:
        ds = ds.isel(backend=0, drop=True)
        for n in [v for v in ds.data_vars if str(v).startswith("code_diff")]:
            ds = ds.drop_vars(n)
        ds.attrs.pop("backends", None)
        ds.attrs.pop("refused", None)
        ds.attrs.pop("not_stored", None)
        ds.attrs["title"] = f"sph-harness scheme-variant comparison: {spec.case}"
    return ds


def _add_code_diffs(ds, codes, labels, ordered, norm_names, window) -> xr.Dataset:
    names = [n for n in norm_names if n in CODE_DIFF_NORMS]
    nb, nv, nd = len(codes), len(labels), ds.sizes["dp"]
    vals = {n: np.full((nb, nv, nd), math.nan) for n in names}
    interp = np.full((nb, nv, nd), -1, np.int64)
    against = np.full((nv, nd), "", dtype=object)
    notes = []
    for iv, lab in enumerate(labels):
        for i in range(nd):
            done = [(ib, ordered[(c, lab)][i]) for ib, c in enumerate(codes)
                    if ordered[(c, lab)][i] is not None and ordered[(c, lab)][i].status == "ok"]
            if len(done) < 2:
                continue
            ib0, first = done[0]
            against[iv, i] = codes[ib0]
            for ib, run in done[1:]:
                d = code_differences(first, run, names, window)
                for n in names:
                    vals[n][ib, iv, i] = d.values[n]
                interp[ib, iv, i] = int(d.interpolated)
                if d.note:
                    notes.append(f"{codes[ib]} {lab} dp={float(ds['dp'].values[i]):g}: "
                                 f"{d.note}")
    dims = ("backend", "variant", "dp")
    for n in names:
        long = VARIABLE_META.get(n, ("", n))[1]
        ds[f"code_diff_{n}"] = (dims, vals[n], {
            "units": "1",
            "long_name": f"code-to-code difference of {n} from code_diff_reference "
                         f"(normalised as eq. (22) against theory; {long})"})
    ds["code_diff_interpolated"] = (dims, interp, {
        "long_name": "1: the probe series was interpolated onto the reference code's "
                     "sample times; 0: common samples; -1: no difference taken"})
    ds["code_diff_reference"] = (("variant", "dp"), against.astype(str), {
        "long_name": "the backend each code_diff_* is taken against: the first listed "
                     "backend that ran the point ok"})
    ds.attrs["code_diff_notes"] = "\n".join(dict.fromkeys(notes))
    return ds


def refusal_lines(refused: Mapping[tuple[str, str, int], str],
                  specs: Mapping[str, Sequence[RunSpec]] | None) -> list[str]:
    """One line per (backend, variant): ``"<backend> does not run <variant>: <why>"``
    (with the resolutions when only some of them were refused)."""
    by: dict[tuple[str, str], list[tuple[int, str]]] = {}
    for (c, lab, i), why in refused.items():
        by.setdefault((c, lab), []).append((i, why))
    out = []
    for (c, lab), items in by.items():
        whys = list(dict.fromkeys(w for _, w in items))
        where = ""
        if specs is not None and len(items) < len(specs[lab]):
            where = " at dp=" + ",".join(f"{specs[lab][i].dp:g}" for i, _ in sorted(items))
        out.append(f"{c} does not run {lab}{where}: {'; '.join(whys)}")
    return out


def not_stored_lines(not_stored: Mapping[tuple[str, str, int], str],
                     specs: Mapping[str, Sequence[RunSpec]] | None) -> list[str]:
    """One line per (backend, variant) with runs ``--cached-only`` did not find:
    ``"<backend> <variant> at dp=0.03,0.02"``."""
    by: dict[tuple[str, str], list[int]] = {}
    for (c, lab, i) in not_stored:
        by.setdefault((c, lab), []).append(i)
    out = []
    for (c, lab), idx in by.items():
        where = (" at dp=" + ",".join(f"{specs[lab][i].dp:g}" for i in sorted(idx))
                 if specs is not None else "")
        out.append(f"{c} {lab}{where}")
    return out


# --------------------------------------------------------------------------
# tables and figures
# --------------------------------------------------------------------------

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


def _pairs(ds: xr.Dataset) -> list[tuple[str, str]]:
    """(backend, variant) with at least one point that was not refused."""
    out = []
    for b in ds["backend"].values:
        for v in ds["variant"].values:
            st = ds["status"].sel(backend=b, variant=v).values
            if any(str(s) != REFUSED for s in st):
                out.append((str(b), str(v)))
    return out


def _refused_lines(ds: xr.Dataset) -> list[str]:
    return [line for line in str(ds.attrs.get("refused", "")).splitlines() if line.strip()]


def comparison_frame(ds: xr.Dataset) -> pd.DataFrame:
    """One row per backend, variant and norm: parameters, L1 at each dp (and the
    code-to-code difference at each dp), fitted order with CI. Refused pairs are left
    out."""
    ds = with_backend_dim(ds)
    params = _varying_params(ds)
    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    rows = []
    for b, v in _pairs(ds):
        sub = ds.sel(backend=b, variant=v)
        for n in norms:
            row = {"backend": b, "variant": v, "scheme": str(sub["scheme"].values)}
            for p in params:
                row[p] = sub[p].values.item()
            row["metric"] = n
            for i, d in enumerate(ds["dp"].values):
                st = str(sub["status"].values[i])
                row[f"dp={d:g}"] = float(sub[n].values[i]) if st == "ok" else st
            if f"code_diff_{n}" in ds:
                for i, d in enumerate(ds["dp"].values):
                    row[f"code_diff dp={d:g}"] = float(sub[f"code_diff_{n}"].values[i])
            f = sub.sel(metric=n)
            for k in ("order", "order_stderr", "order_ci_low", "order_ci_high"):
                row[k] = float(f[k])
            rows.append(row)
    return pd.DataFrame(rows)


def comparison_table(ds: xr.Dataset) -> str:
    """The Markdown table: one section per norm, one row per backend and variant (the
    backend column and the code-to-code differences when there are several)."""
    ds = with_backend_dim(ds)
    params = _varying_params(ds)
    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    dps = [f"{d:g}" for d in ds["dp"].values]
    codes = [str(b) for b in ds["backend"].values]
    multi = len(codes) > 1
    what = "Comparison" if multi else "Scheme-variant comparison"
    lines = [f"# {what}: {ds.attrs.get('case', '')} "
             f"({', '.join(codes)}, t_end = {float(ds.attrs.get('t_end', math.nan)):g} s)",
             ""]
    if "norm_window" in ds.attrs:
        lines += [f"Probe norms over {ds.attrs['norm_window'].replace(',', '-')} s.", ""]
    if any(f"code_diff_{n}" in ds for n in norms):
        lines += ["`diff at dp` is the code-to-code difference from the reference code of "
                  "that point (the first listed backend that ran it, marked `ref`): "
                  "sum |v_code - v_ref code| / sum |v_theory| over the same samples as "
                  "each code's own L1 against theory (eq. (22)); `interp.`: the series was "
                  "interpolated onto the reference code's sample times.", ""]
    for n in norms:
        long = VARIABLE_META.get(n, ("", n))[1]
        lines += [f"## {n}: {long}", ""]
        diff = f"code_diff_{n}" in ds
        head = (["backend"] if multi else []) + ["variant", "scheme", *params,
                                                 *[f"L1 at dp={d}" for d in dps]]
        if diff:
            head += [f"diff at dp={d}" for d in dps]
        head += ["order", "± SE", "95 % CI"]
        n_text = (1 if multi else 0) + 2 + len(params)
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] * n_text + ["---:"] * (len(head) - n_text)) + "|")
        for b, v in _pairs(ds):
            sub = ds.sel(backend=b, variant=v)
            cells = ([b] if multi else []) + [v, str(sub["scheme"].values)]
            cells += [_param_cell(sub[p].values.item()) for p in params]
            for i in range(len(dps)):
                st = str(sub["status"].values[i])
                cells.append(_cell(sub[n].values[i]) if st == "ok" else st)
            if diff:
                for i in range(len(dps)):
                    ref = str(ds["code_diff_reference"].sel(variant=v).values[i])
                    val = float(sub[f"code_diff_{n}"].values[i])
                    if ref == b:
                        cells.append("ref")
                    elif math.isfinite(val):
                        used = int(sub["code_diff_interpolated"].values[i]) == 1
                        cells.append(_cell(val) + (" interp." if used else ""))
                    else:
                        cells.append("-")
            f = sub.sel(metric=n)
            o, se = float(f["order"]), float(f["order_stderr"])
            lo, hi = float(f["order_ci_low"]), float(f["order_ci_high"])
            cells += [_cell(o, ".3f"), _cell(se, ".3f"),
                      "-" if not (math.isfinite(lo) and math.isfinite(hi))
                      else f"{lo:.3f} .. {hi:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    refused = _refused_lines(ds)
    if refused:
        lines += ["## Left out (refused by the backend's check; not run, not failures)", ""]
        lines += [f"- {r}" for r in refused] + [""]
    missing = [x for x in str(ds.attrs.get("not_stored", "")).splitlines() if x.strip()]
    if missing:
        n = int((ds["status"].values == NOT_STORED).sum())
        lines += [f"## Not stored yet ({n} of {ds['status'].size} runs; tabulated with "
                  "--cached-only, orders over the stored resolutions only)", ""]
        lines += [f"- {r}" for r in missing] + [""]
    return "\n".join(lines)


def _series_label(b: str, v: str, multi: bool) -> str:
    return f"{b} · {v}" if multi else v


def plot_comparison(ds: xr.Dataset, out_dir, stem: str) -> list[Path]:
    """One PNG per norm: log-log L1 against dp, a line per (backend, variant) (colour:
    the variant, marker and line style: the backend), a slope-one guide."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ds = with_backend_dim(ds)
    norms = [n for n in str(ds.attrs.get("norms", "")).split(",") if n]
    dp = ds["dp"].values
    codes = [str(b) for b in ds["backend"].values]
    labels = [str(v) for v in ds["variant"].values]
    multi = len(codes) > 1
    markers = "os^vD<>pPXh*"
    styles = ("-", "--", "-.", ":")
    paths = []
    for n in norms:
        fig = Figure(figsize=(7.5, 5.0), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        # distinct colours for up to ten variants (tab20 pairs a dark and a light one)
        cmap = matplotlib.colormaps["tab10" if len(labels) <= 10 else "tab20"]
        plotted = []
        for ib, b in enumerate(codes):
            for i, lab in enumerate(labels):
                sub = ds.sel(backend=b, variant=lab)
                y = np.where(sub["status"].values == "ok", sub[n].values, np.nan)
                good = np.isfinite(y) & (y > 0)
                if not good.any():
                    continue
                o = float(sub["order"].sel(metric=n))
                name = _series_label(b, lab, multi)
                label = f"{name} (order {o:.2f})" if math.isfinite(o) else name
                k = ib if multi else i
                ax.loglog(dp[good], y[good], marker=markers[k % len(markers)], ms=5, lw=1.3,
                          ls=styles[ib % len(styles)], color=cmap(i % cmap.N), label=label)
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


def comparison_stem(case: str, backend: str | Sequence[str], hashes: Sequence[str]) -> str:
    """``comparison_<case>_<backend[_backend...]>_<key>``: ``key`` hashes ``hashes``."""
    codes = [backend] if isinstance(backend, str) else list(backend)
    key = hashlib.sha256("|".join(sorted(hashes)).encode()).hexdigest()[:12]
    return f"comparison_{case}_{'_'.join(storage.safe_name(c) for c in codes)}_{key}"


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


def plan_runs(codes: Sequence[str], labels: Sequence[str],
              specs: Mapping[str, Sequence[RunSpec]]) -> dict[tuple[str, str, int], str]:
    """Ask each backend's ``check`` about every spec, before any work: the refused
    points ``(backend, variant, index) -> reason``. A backend that is unknown or not
    available here is bad input (:class:`HarnessError`), not a refusal."""
    refused = {}
    for c in codes:
        be = get_backend(c)
        ok, why = be.available()
        if not ok:
            raise HarnessError(f"backend '{c}' is not available here: {why}")
        for lab in labels:
            for i, spec in enumerate(specs[lab]):
                try:
                    be.check(spec)
                except HarnessError as exc:
                    refused[(c, lab, i)] = " ".join(str(exc).split())
    return refused


def finish_comparison(case: str, labels: Sequence[str], runs: Mapping,
                      norm_names: Sequence[str], out=None, plots: bool = True,
                      window=None, *, backends: Sequence[str] | None = None,
                      specs: Mapping[str, Sequence[RunSpec]] | None = None,
                      refused: Mapping[tuple[str, str, int], str] | None = None,
                      not_stored: Mapping[tuple[str, str, int], str] | None = None
                      ) -> CompareResult:
    """Dataset, file, tables and figures of finished runs (used by nightly too);
    ``window`` = (start, end) re-evaluates the probe norms over that window of the
    stored series (:func:`harness.runner.rescored`). ``runs``, ``backends``,
    ``specs`` and ``refused`` as :func:`comparison_dataset` takes them (without
    ``backends``: one backend, ``runs[label]``, the layout without the backend
    dimension)."""
    window = check_window(window)
    runs = {k: [None if r is None else rescored(r, window) for r in rs]
            for k, rs in runs.items()}
    ds = comparison_dataset(labels, runs, norm_names, backends=backends, specs=specs,
                            refused=refused, window=window, not_stored=not_stored)
    if window is not None:
        ds.attrs["norm_window"] = f"{window[0]:g},{window[1]:g}"
    keys = list(runs) if backends is None else [(c, lab) for c in backends for lab in labels]
    all_runs = [r for k in keys for r in runs[k] if r is not None]
    table = comparison_table(ds)
    lines = refusal_lines(refused or {}, specs)
    res = CompareResult(ds, None, all_runs, table=table, refused=lines,
                        not_stored=not_stored_lines(not_stored or {}, specs))
    if out is not None:
        out = Path(out)
        codes = list(backends) if backends is not None else [str(ds.attrs["backend"])]
        if len(codes) == 1:  # the key of a one-backend comparison, as before the axis
            hashes = [r.spec.content_hash() for r in all_runs]
        else:
            hashes = [f"{r.backend}|{r.spec.content_hash()}" for r in all_runs]
        if window is not None:
            hashes.append(f"window={window[0]!r},{window[1]!r}")
        # a partial table (--cached-only) is its own file, not the finished part's
        hashes += sorted(f"not_stored|{c}|{specs[lab][i].content_hash()}"
                         for c, lab, i in (not_stored or {}))
        stem = comparison_stem(case, codes, hashes)
        res.path = storage.write_result(ds, out / f"{stem}.nc", kind="comparison")
        res.markdown = out / f"{stem}.md"
        write_text_atomic(res.markdown, table)
        res.csv = out / f"{stem}.csv"
        write_text_atomic(res.csv, comparison_frame(ds).to_csv(index=False))
        if plots:
            res.figures = plot_comparison(ds, out, stem)
    return res


def compare(case: str, variants: str | Sequence[str] = "table3", *, dp=None, nx=None,
            backend: str = "numba", backends: str | Sequence[str] | None = None,
            t_end: float | None = None,
            params: dict[str, Any] | None = None, out=None, seed: int = 0,
            norms: Sequence[str] | None = None, executor=None, cache: bool | str = True,
            source: str = "", progress_factory=None,
            on_run: Callable[[RunResult], None] | None = None,
            plots: bool = True, window=None) -> CompareResult:
    """Run every variant on every backend at every resolution and compare them.

    ``backends`` (labels, comma-separated or a sequence) is the backend axis; without
    it the one ``backend``. Points a backend refuses in its ``check`` are left out and
    listed (:attr:`CompareResult.refused`).

    >>> res = harness.compare("taylor_green", "SS,case4", nx=[16, 32, 64], t_end=0.2,
    ...                       backends="numba,numba_parallel", out="reports/compare")
    >>> res.dataset["l1_u"].sel(backend="numba", variant="case4")   # L1 of u per dp
    >>> res.dataset["code_diff_l1_u"].sel(backend="numba_parallel")  # against numba
    >>> res.dataset["order"].sel(backend="numba", variant="SS", metric="l1_u")
    """
    labels = resolve_variants(variants)
    codes = resolve_backends(backends if backends is not None else backend)
    norm_names = list(norms) if norms else list(get_case(case).norms)
    unknown = [n for n in norm_names if n not in get_case(case).study_norms()]
    if unknown:
        raise SpecError(f"unknown norm '{unknown[0]}' for case '{case}'; "
                        f"known: {', '.join(get_case(case).study_norms())}")
    specs = build_specs(case, labels, nx=nx, dp=dp, t_end=t_end, params=params, seed=seed)
    window = check_window_for([s for lab in labels for s in specs[lab]], window)
    refused = plan_runs(codes, labels, specs)
    todo = [(c, lab, i) for c in codes for lab in labels for i in range(len(specs[lab]))
            if (c, lab, i) not in refused]
    if not todo:
        raise HarnessError("nothing to run: " + "; ".join(refusal_lines(refused, specs)))
    not_stored = {}
    if cache == "only":  # tabulate what is stored; list what is not (a sweep still going)
        todo, not_stored = _split_stored(todo, specs, out, source)
    results = run_many([(specs[lab][i], c) for c, lab, i in todo], out, executor=executor,
                       cache=cache, source=source, progress_factory=progress_factory,
                       on_run=on_run)
    got = dict(zip(todo, results))
    runs = {(c, lab): [got.get((c, lab, i)) for i in range(len(specs[lab]))]
            for c in codes for lab in labels}
    return finish_comparison(case, labels, runs, norm_names, out, plots, window=window,
                             backends=codes, specs=specs, refused=refused,
                             not_stored=not_stored)


def _split_stored(todo, specs, out, source):
    """(the points of ``todo`` stored under ``out``, {point: reason} of the others) for
    ``--cached-only``; when none is stored, the :class:`MissingRunsError` of them all."""
    def key(p):  # a run's identity, as run_many pairs results with tasks
        return specs[p[1]][p[2]].content_hash(), canonical_label(p[0])

    lost = missing_runs([(specs[lab][i], c) for c, lab, i in todo], out, source)
    gone = {(t.spec.content_hash(), canonical_label(t.backend)) for t in lost}
    where = f"not stored under {out} (--cached-only)"
    missing = {p: where for p in todo if key(p) in gone}
    if missing and len(missing) == len(todo):
        raise MissingRunsError(lost, len({key(p) for p in todo}), out)
    return [p for p in todo if p not in missing], missing
