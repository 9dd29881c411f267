"""The report's bookkeeping sections: overview of the inputs, run status, and
provenance and parameters."""

from __future__ import annotations

import itertools
import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .. import storage
from .formatting import _display, _f, _int, _num, _py, _status_of, _text
from .loading import _Flat, _Run
from .render import _Details, _Section, _Table, _Text

_PROVENANCE_KEYS = ("harness_version", "git_commit", "git_dirty", "host", "platform", "python",
                    "cpu_model", "n_cpus")
#: attributes that are results or bookkeeping, not parameters of a run
_NOT_PARAMETERS = {
    "title", "Conventions", storage.KIND_ATTR, storage.SCHEMA_ATTR, "spec_json",
    "spec_json_coarsest", "traceback", "start_time", "end_time", "status", "reason", "steps",
    "wall_time", "throughput", "throughput_units", "t_reached", "diverged_time", "dt_min",
    "dt_max", "probe_window_samples", "free_surface_particles_mean", "run_key",
    "source_fingerprint", "cached", "history", "date_created", "segments", "n_segments",
    "computed_by",
}
_RESULT_PREFIXES = ("time_", "probe_l1_", "amplitude_ratio_", "phase_lag_", "probe_mean_",
                    "version_")
_FIRST_PARAMETERS = ("case", "scheme", "variant", "backend", "backend_version", "dp", "nx", "h",
                     "nu", "c0_used", "t_end", "seed", "n_particles", "n_fluid", "n_wall",
                     "n_piston", "spec_hash")



def _section_overview(runs, flats, benches, history, notes_missing) -> _Section:
    paths = [r.path for r in runs] + [f.path for f in flats] + [p for p, _ in benches]
    try:
        common = Path(os.path.commonpath([str(p.absolute().parent) for p in paths]))
    except ValueError:
        common = None

    def shown(p: Path) -> str:
        if common is not None and common != Path(common.anchor):
            try:
                return str(p.absolute().relative_to(common))
            except ValueError:
                pass
        return _display(p)

    rows = []
    for r in runs:
        a = r.attrs
        rows.append([r.id, "run", shown(r.path), r.label, _status_of(a.get("status"))])
    for f in flats:
        st = ""
        if "status" in f.ds:
            vals = [str(v) for v in np.asarray(f.ds["status"].values).ravel()]
            counts = {s: vals.count(s) for s in dict.fromkeys(vals)}
            st = ", ".join(f"{n} {s}" for s, n in counts.items())
        rows.append([f.id, f.kind, shown(f.path), f.label, st or "–"])
    for p, data in benches:
        rows.append(["B", "benchmark", shown(p), f"pytest-benchmark, "
                     f"{len(data['benchmarks'])} benchmarks", "–"])
    under = (f" (files under {_display(common)})" if common is not None
             and common != Path(common.anchor) else "")
    blocks: list = [_Table(["id", "kind", "file", "what", "status"], rows,
                           caption="Inputs" + under, status_col=4)]
    counts = defaultdict(int)
    for r in runs:
        counts[_status_of(r.attrs.get("status"))] += 1
    if runs:
        blocks.insert(0, _Text(f"{len(runs)} run file(s): " + ", ".join(
            f"{n} {s}" for s, n in sorted(counts.items())) + f"; {len(flats)} study, "
            "comparison or perf file(s)."))
    if history is not None:
        blocks.append(_Text(f"Nightly history: {history['night'].nunique()} night(s), "
                            f"{history['metric'].nunique()} metric(s)."))
    if notes_missing:
        blocks.append(_Text("Not in these inputs: " + "; ".join(notes_missing) + "."))
    return _Section("overview", "Overview", blocks)


def _section_status(runs: list[_Run], flats: list[_Flat]) -> _Section | None:
    header = ["id", "case", "scheme", "variant", "backend", "dp", "particles", "steps",
              "t reached [s]", "status", "reason"]
    rows = []
    have = {(str(r.attrs.get("spec_hash", "")),
             str(r.attrs.get("backend_label") or r.attrs.get("backend", ""))) for r in runs}
    for r in runs:
        a = r.attrs
        rows.append([r.id, _text(a.get("case", "")), _text(a.get("scheme", "")),
                     _text(a.get("variant", "")) or "–", _text(a.get("backend", "")),
                     _num(a.get("dp"), ".4g"), _int(a.get("n_particles")), _int(a.get("steps")),
                     f"{_num(a.get('t_reached', r.last_time), '.4g')} / {_num(a.get('t_end'), '.4g')}",
                     _status_of(a.get("status")), _text(a.get("reason", "")) or "–"])
    for f in flats:
        ds = f.ds
        if "status" not in ds or "dp" not in ds["status"].dims:
            continue
        a = f.attrs
        st = ds["status"]
        other = [d for d in st.dims if d != "dp"]
        for combo in itertools.product(*(range(ds.sizes[d]) for d in other)):
            sel = dict(zip(other, combo))
            tag = ", ".join(str(_py(ds[d].values[i])) if d in ds.coords else f"{d} {i}"
                            for d, i in sel.items() if d != "backend")  # its own column
            for i in range(ds.sizes["dp"]):
                pt = {**sel, "dp": i}

                def get(name, default=""):
                    if name not in ds:
                        return default
                    v = ds[name]
                    return _py(v.isel({k: j for k, j in pt.items() if k in v.dims}).values)

                if str(get("status")) == "refused":
                    continue  # the backend's check refused it: not a run
                backend = str(get("backend") or a.get("backend", ""))
                key = (str(get("spec_hash")), backend)
                if key[0] and key in have:
                    continue
                rows.append([f.id, _text(a.get("case", "")),
                             _text(get("scheme") or a.get("scheme", "")) or "–",
                             tag or _text(a.get("variant", "")) or "–",
                             _text(backend), _num(ds["dp"].values[i], ".4g"),
                             _int(get("n_particles", math.nan)), _int(get("steps", math.nan)),
                             "–", _status_of(get("status")), _text(get("reason")) or "–"])
    if not rows:
        return None
    bad = [r for r in rows if r[9] != "ok"]
    text = (f"{len(rows)} run(s); all ok." if not bad else
            f"{len(rows)} run(s); {len(bad)} not ok (diverged runs keep the snapshots they "
            "completed; failed runs record the error).")
    return _Section("status", "Run status", [_Text(text), _Table(header, rows, status_col=9)])


def _parameters(attrs: dict) -> dict[str, Any]:
    out = {}
    for k, v in attrs.items():
        if k in _NOT_PARAMETERS or k in _PROVENANCE_KEYS or k.startswith(_RESULT_PREFIXES):
            continue
        out[k] = v
    return out


def _param_order(keys: Iterable[str]) -> list[str]:
    keys = list(dict.fromkeys(keys))
    first = [k for k in _FIRST_PARAMETERS if k in keys]
    case = sorted(k for k in keys if k.startswith("case_"))
    scheme = sorted(k for k in keys if k.startswith("scheme_"))
    rest = sorted(k for k in keys if k not in first and k not in case and k not in scheme)
    return first + case + scheme + rest


def _section_provenance(runs: list[_Run], flats: list[_Flat]) -> _Section:
    items = [(r.id, r.path, "run", r.attrs) for r in runs] + \
            [(f.id, f.path, f.kind, f.attrs) for f in flats]
    envs: dict[tuple, list[str]] = {}
    files = []
    for rid, path, kind, a in items:
        commit = str(a.get("git_commit", "") or "")
        commit = (commit[:12] if commit else "not a git checkout") + (
            " (dirty)" if commit and int(_f(a.get("git_dirty", 0)) or 0) else "")
        pkgs = ", ".join(f"{k[len('version_'):]} {v}" for k, v in a.items()
                         if k.startswith("version_"))
        backend = a.get("backend", "")
        if a.get("backend_version"):
            backend = f"{backend} {a['backend_version']}"
        cpu = _text(a.get("cpu_model", "–"))
        if a.get("n_cpus"):
            cpu += f" ({_int(a['n_cpus'])} CPUs)"
        env = (_text(a.get("harness_version", "–")), commit, _text(a.get("host", "–")), cpu,
               _text(a.get("python", "–")), _text(a.get("platform", "–"), 80),
               _text(backend) or "–", pkgs or "–")
        envs.setdefault(env, []).append(rid)
        files.append([rid, kind, path.name, _text(a.get("start_time", "–")),
                      _text(a.get("end_time", "–")), _text(a.get("spec_hash", "–"))])
    rows = [[", ".join(ids), *env] for env, ids in envs.items()]
    blocks: list = [
        _Table(["inputs", "harness", "git commit", "host", "cpu", "python", "platform",
                "backend", "packages"], rows,
               caption="Where and with what the inputs were produced (one row per environment)"),
        _Table(["id", "kind", "file", "started", "ended", "spec hash"], files,
               caption="Input files")]
    by_case: dict[str, list[tuple[str, dict]]] = defaultdict(list)
    for rid, _, _, a in items:
        by_case[str(a.get("case", "?"))].append((rid, _parameters(a)))
    for case, params in by_case.items():
        keys = _param_order(k for _, p in params for k in p)
        if not keys:
            continue
        differ = {k for k in keys if len({_text(p.get(k, "–")) for _, p in params}) > 1}
        hl = {i for i, k in enumerate(keys) if k in differ}
        tables = []
        for c in range(0, len(params), 6):
            cols = params[c:c + 6]
            body = [[k, *(_text(p.get(k, "–"), 80) for _, p in cols)] for k in keys]
            tables.append(_Table(["parameter", *(rid for rid, _ in cols)], body, highlight=hl))
        if differ and len(params) > 1:
            dk = [k for k in keys if k in differ]
            body = [[k, *(_text(p.get(k, "–"), 80) for _, p in params[:12])] for k in dk]
            blocks.append(_Table(["parameter", *(rid for rid, _ in params[:12])], body,
                                 caption=f"{case}: parameters that differ between its "
                                 f"{len(params)} inputs"
                                 + (" (first 12 shown)" if len(params) > 12 else "")))
        blocks.append(_Details(f"{case}: every parameter of each input ({len(keys)} "
                               f"parameters; {len(differ)} differ, highlighted)", tables))
    return _Section("provenance", "Provenance and parameters", blocks)

