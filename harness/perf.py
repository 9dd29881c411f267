"""Performance study: throughput, phase times, peak memory and cost exponent.

``sph-harness perf CASE --backends numba,numba_parallel --sizes 64,128,256`` runs
each backend x scheme x size for ``--steps`` time steps (``max_steps``, the
ordinary variable time step) and measures

* ``throughput`` -- particle-steps per second, N x steps / wall time of the
  backend's ``run`` (setup of the arrays, the time loop and the Dataset it returns;
  not the case's particle generation), the same definition as a run file's;
* ``time_per_step`` and its split into the phases the backend reports in its run
  attributes (``time_neighbours``: cell lists and neighbour table with its kernel
  values; ``time_renormalisation``: B of eq. (4), kernel sums, Laplacian weights
  and velocity gradients; ``time_forces``: equation of state, wall pressure and
  the interaction loop; ``time_integration``: predictor, corrector, shifting,
  boundaries), per step; ``time_other`` is the rest (time-step control, checks,
  snapshots, Python overhead). A backend that reports no phases gets NaN;
* ``peak_memory`` -- the peak of the memory allocated through Python and numpy
  during the run (``tracemalloc``, started just before ``run``: the particle
  state, neighbour table, scratch arrays and the returned Dataset). It leaves out
  temporaries allocated inside compiled code (numba's own allocator, e.g. the
  counting sort's 3 N integers) and device memory. ``max_rss`` is the process's
  resident-set high-water mark (``resource.getrusage``) after the run, which only
  grows, for orientation;
* ``cpu_time`` -- the process CPU time of the run (all threads) and ``load_1min``
  the 1-minute load average before it, because a shared machine's wall times are
  only as good as its idleness;
* the cost exponent a of time per step ~ N^a per backend and scheme
  (:func:`harness.metrics.cost_exponent`) and the speed-up over the first backend.

Before the timed runs each backend and scheme runs two steps at the smallest size
(numba compiles or loads its cache then). ``--repeat R`` keeps the fastest of R
runs, made in R rounds over every scheme, size and backend (backends innermost), so
that the speed-up compares runs made seconds apart. The result is a netCDF file of
kind ``perf`` (dims backend x scheme x size) that ``sph-harness report`` reads, and
PNG plots beside it.
"""

from __future__ import annotations

import math
import os
import resource
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from . import metrics, storage
from .cases import get_case
from .cli_types import SetAction, assignment, positive_int
from .errors import HarnessError, SpecError
from .registry import get_backend
from .resolve import make_spec
from .spec import RunSpec

PHASES = ("neighbours", "renormalisation", "forces", "integration")
DEFAULT_OUT = Path("reports") / "perf"


@dataclass
class PerfResult:
    dataset: xr.Dataset
    path: Path | None
    table: str
    figures: list[Path] = field(default_factory=list)


def parse_sizes(text: str | Sequence[Any]) -> tuple[str, list[float]]:
    """``"64,128"`` -> ("nx", [64, 128]); ``"0.04,0.02"`` -> ("dp", [0.04, 0.02])."""
    items = [s.strip() for s in text.split(",")] if isinstance(text, str) else list(text)
    values = [float(v) for v in items if str(v).strip()]
    if not values:
        raise SpecError("--sizes needs at least one value")
    if all(float(v).is_integer() and v >= 4 for v in values):
        return "nx", [int(v) for v in values]
    return "dp", values


def _spec(case: str, scheme: str, key: str, size, steps: int, params: Mapping[str, Any],
          seed: int) -> RunSpec:
    t_end = 1e4  # never reached: max_steps ends the run
    return make_spec(case, scheme, t_end=t_end, output_times=[0.0], probe_interval=t_end,
                     overrides={**params, "max_steps": steps}, seed=seed, **{key: size})


def _time_one(backend: str, spec: RunSpec) -> dict[str, float]:
    be = get_backend(backend)
    ok, why = be.available()
    if not ok:
        raise HarnessError(f"backend '{backend}' is not available here: {why}")
    be.check(spec)
    problem = get_case(spec.case).build(spec)
    load = os.getloadavg()[0]
    tracemalloc.start()
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        ds = be.run(problem)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    a = ds.attrs
    steps = int(a.get("steps", 0))
    out = {"n_particles": problem.n, "steps": steps, "wall_time": wall, "cpu_time": cpu,
           "peak_memory": float(peak),
           "max_rss": float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0,
           "load_1min": load, "status": str(a.get("status", "ok")),
           "threads": float(a.get("threads", 1))}
    per = steps if steps else math.nan
    out["time_per_step"] = wall / per
    out["throughput"] = problem.n * steps / wall if wall > 0 else math.nan
    known = 0.0
    for ph in PHASES:
        v = a.get(f"time_{ph}")
        out[f"time_{ph}"] = float(v) / per if v is not None else math.nan
        known += out[f"time_{ph}"]
    out["time_other"] = out["time_per_step"] - known
    return out


def perf(case: str, backends: str | Sequence[str], sizes: str | Sequence[Any], *,
         schemes: str | Sequence[str] = ("standard",), steps: int = 30,
         params: Mapping[str, Any] | None = None, repeat: int = 1, seed: int = 0,
         out: str | Path | None = DEFAULT_OUT, plots: bool = True,
         progress=None) -> PerfResult:
    """Time every backend x scheme x size (see the module); write the perf file."""
    names = [b.strip() for b in (backends.split(",") if isinstance(backends, str) else backends)
             if b.strip()]
    schemes = [s.strip() for s in (schemes.split(",") if isinstance(schemes, str) else schemes)
               if s.strip()]
    if not names or not schemes:
        raise SpecError("give at least one backend and one scheme")
    key, values = parse_sizes(sizes)
    values = sorted(values, reverse=(key == "dp"))  # smallest problem first
    if int(steps) < 1 or int(repeat) < 1:
        raise SpecError("--steps and --repeat must be positive integers")
    params = dict(params or {})
    specs = {(s, v): _spec(case, s, key, v, int(steps), params, seed)
             for s in schemes for v in values}
    for b in names:  # refuse before any work
        be = get_backend(b)
        for s in specs.values():
            be.check(s)

    shape = (len(names), len(schemes), len(values))
    num = {k: np.full(shape, np.nan) for k in (
        "throughput", "time_per_step", *(f"time_{p}" for p in PHASES), "time_other",
        "peak_memory", "max_rss", "n_particles", "steps", "wall_time", "cpu_time",
        "load_1min", "threads")}
    status = np.full(shape, "", dtype=object)
    for b in names:  # compile or load numba's cache outside the timed runs
        for s in schemes:
            _time_one(b, _spec(case, s, key, values[0], 2, params, seed))
    # repeat rounds outermost and the backends innermost, so that a shared machine's
    # drift (measured here: +-30 % over minutes) falls on every backend alike and the
    # speed-ups compare runs made seconds apart
    best: dict[tuple[int, int, int], dict[str, float]] = {}
    for rnd in range(int(repeat)):
        for isch, s in enumerate(schemes):
            for iv, v in enumerate(values):
                for ib, b in enumerate(names):
                    r = _time_one(b, specs[(s, v)])
                    top = best.get((ib, isch, iv))
                    if top is None or r["wall_time"] < top["wall_time"]:
                        best[(ib, isch, iv)] = top = r
                    if rnd == int(repeat) - 1:  # the point is final: store and report it
                        for k in num:
                            num[k][ib, isch, iv] = top[k]
                        status[ib, isch, iv] = top["status"]
                        if progress is not None:
                            progress(b, s, v, top)

    expo = np.full(shape[:2], np.nan)
    expo_se = np.full(shape[:2], np.nan)
    for ib in range(len(names)):
        for isch in range(len(schemes)):
            n, t = num["n_particles"][ib, isch], num["time_per_step"][ib, isch]
            good = np.isfinite(t) & (t > 0) & (status[ib, isch] == "ok")
            if np.unique(n[good]).size >= 2:
                try:
                    fit = metrics.cost_exponent(n[good], t[good])
                    expo[ib, isch], expo_se[ib, isch] = fit.order, fit.stderr
                except ValueError:
                    pass
    speedup = num["time_per_step"][:1] / num["time_per_step"]

    dims = ("backend", "scheme", "size")
    meta = {
        "throughput": ("s-1", "throughput in particle-steps per second: N x steps / wall "
                              "time of the backend's run"),
        "time_per_step": ("s", "wall time per time step"),
        "time_neighbours": ("s", "per step: cell lists and neighbour table with kernel values"),
        "time_renormalisation": ("s", "per step: B matrix of eq. (4), kernel sums, Laplacian "
                                      "weights, velocity gradient"),
        "time_forces": ("s", "per step: equation of state, wall pressure, interactions"),
        "time_integration": ("s", "per step: predictor, corrector, shifting, boundaries"),
        "time_other": ("s", "per step: the rest (time step, checks, snapshots, Python)"),
        "peak_memory": ("bytes", "tracemalloc peak of Python/numpy allocations during the run"),
        "max_rss": ("bytes", "process resident-set high-water mark after the run"),
        "n_particles": ("1", "particles"),
        "steps": ("1", "time steps timed"),
        "wall_time": ("s", "wall time of the backend's run"),
        "cpu_time": ("s", "process CPU time of the run, all threads"),
        "load_1min": ("1", "1-minute load average before the run"),
        "threads": ("1", "threads the backend used"),
    }
    data = {k: (dims, v, {"units": meta[k][0], "long_name": meta[k][1]}) for k, v in num.items()}
    data["status"] = (dims, status.astype(str))
    data["speedup"] = (dims, speedup, {"units": "1", "long_name":
                                       f"time per step of {names[0]} / time per step"})
    data["cost_exponent"] = (("backend", "scheme"), expo, {
        "units": "1", "long_name": "a of time per step ~ N^a (least squares in log-log)"})
    data["cost_exponent_stderr"] = (("backend", "scheme"), expo_se, {"units": "1"})
    size_attrs = {"long_name": "particles per side" if key == "nx" else "particle spacing",
                  "units": "1" if key == "nx" else "m"}
    ds = xr.Dataset(data, coords={
        "backend": np.array(names).astype(str), "scheme": np.array(schemes).astype(str),
        "size": ("size", np.asarray(values, float), size_attrs)})
    ds.attrs.update({
        "title": f"sph-harness perf: {case}", "case": case, "size_kind": key,
        "steps_requested": int(steps), "repeat": int(repeat), "cpu_count": os.cpu_count() or 0,
        "memory_method": "tracemalloc peak during the backend's run (Python/numpy "
                         "allocations; not numba-internal temporaries); max_rss: "
                         "getrusage ru_maxrss",
        "timing_note": "wall times on a possibly shared machine; see load_1min and cpu_time",
        "params_json": str({k: v for k, v in sorted(params.items())}),
        **{f"spec_hash_{s}_{v:g}": sp.content_hash() for (s, v), sp in specs.items()},
    })
    table = format_table(ds)
    path, figures = None, []
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        tag = "_".join(names)
        stem = f"perf_{case}_{tag}_{key}{'-'.join(f'{v:g}' for v in values)}"
        path = storage.write_result(ds, out / f"{stem}.nc", "perf")
        if plots:
            figures = write_plots(ds, out, stem)
    return PerfResult(ds, path, table, figures)


def format_table(ds: xr.Dataset) -> str:
    key = ds.attrs.get("size_kind", "size")
    header = ["backend", "scheme", key, "N", "steps", "pst/s", "ms/step", "nbr", "B",
              "forces", "integ", "other", "peak MB", "speed-up", "load"]
    rows = []
    for b in ds["backend"].values:
        for s in ds["scheme"].values:
            for v in ds["size"].values:
                r = ds.sel(backend=b, scheme=s, size=v)
                ms = lambda name: f"{float(r[name]) * 1e3:.2f}"  # noqa: E731
                rows.append([str(b), str(s), f"{v:g}", f"{int(r['n_particles'])}",
                             f"{int(r['steps'])}", f"{float(r['throughput']):.3g}",
                             ms("time_per_step"), *(ms(f"time_{p}") for p in PHASES),
                             ms("time_other"), f"{float(r['peak_memory']) / 1e6:.1f}",
                             f"{float(r['speedup']):.2f}", f"{float(r['load_1min']):.2f}"])
    widths = [max(len(h), *(len(c[i]) for c in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    for b in ds["backend"].values:
        for s in ds["scheme"].values:
            a = float(ds["cost_exponent"].sel(backend=b, scheme=s))
            se = float(ds["cost_exponent_stderr"].sel(backend=b, scheme=s))
            txt = "-" if not math.isfinite(a) else f"{a:.3f}" + (
                f" +- {se:.3f}" if math.isfinite(se) else "")
            lines.append(f"cost exponent a (time per step ~ N^a), {b} / {s}: {txt}")
    return "\n".join(lines)


def write_plots(ds: xr.Dataset, out: Path, stem: str) -> list[Path]:
    """Throughput against N, and the phase split of the time per step."""
    from matplotlib.figure import Figure

    from . import figures as figs

    files = []
    series = []
    for b in ds["backend"].values:
        for s in ds["scheme"].values:
            r = ds.sel(backend=b, scheme=s)
            ok = np.isfinite(r["throughput"].values)
            if ok.any():
                series.append(figs.ThroughputSeries(
                    f"{b} · {s}", r["n_particles"].values[ok], r["throughput"].values[ok],
                    float(r["cost_exponent"])))
    if series:
        fig = figs.throughput(f"{ds.attrs.get('case', '')}: throughput", series)
        p = out / f"{stem}_throughput.png"
        storage.write_bytes_atomic(p, figs.to_png(fig))
        files.append(p)

    labels, parts = [], {ph: [] for ph in (*PHASES, "other")}
    for b in ds["backend"].values:
        for s in ds["scheme"].values:
            for v in ds["size"].values:
                r = ds.sel(backend=b, scheme=s, size=v)
                labels.append(f"{b}\n{s}\nN={int(r['n_particles'])}")
                for ph in PHASES:
                    parts[ph].append(float(r[f"time_{ph}"]) * 1e3)
                parts["other"].append(max(float(r["time_other"]), 0.0) * 1e3)
    fig = Figure(figsize=(max(6.4, 0.75 * len(labels) + 2.0), 4.6), layout="constrained")
    ax = fig.add_subplot()
    bottom = np.zeros(len(labels))
    for ph, vals in parts.items():
        vals = np.nan_to_num(np.asarray(vals, float))
        ax.bar(np.arange(len(labels)), vals, bottom=bottom, label=ph)
        bottom += vals
    ax.set_xticks(np.arange(len(labels)), labels, fontsize=7)
    ax.set_yscale("log" if bottom.max() > 50 * max(bottom.min(), 1e-9) else "linear")
    ax.set_ylabel("ms per time step")
    ax.set_title(f"{ds.attrs.get('case', '')}: time per step by phase", fontsize=11)
    ax.legend(fontsize=8)
    p = out / f"{stem}_phases.png"
    storage.write_bytes_atomic(p, figs.to_png(fig))
    files.append(p)
    return files


# --------------------------------------------------------------------------
# command line (wired in harness.cli)
# --------------------------------------------------------------------------

def add_cli_arguments(p) -> None:
    p.add_argument("case", help="verification case")
    p.add_argument("--backends", default="numba", metavar="A,B",
                   help="comma-separated backends; the first is the speed-up reference")
    p.add_argument("--sizes", required=True, metavar="S1,S2,...",
                   help="resolutions: integers are nx (particles per side), decimals dp (m)")
    p.add_argument("--schemes", default="standard", metavar="standard[,corrected]")
    p.add_argument("--steps", type=positive_int, default=30, help="time steps per run (30)")
    p.add_argument("--repeat", type=positive_int, default=1,
                   help="runs per point, the fastest is kept (1)")
    p.add_argument("--set", dest="params", action=SetAction, type=assignment, default=[],
                   metavar="NAME=VALUE", help="override a case or scheme parameter (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder ({DEFAULT_OUT})")
    p.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no per-run notes")


def run_cli(args) -> int:
    import json

    def note(b, s, v, r):
        if not args.quiet:
            print(f"  {b} {s} {v:g}: N={r['n_particles']:.0f} {r['throughput']:.3g} pst/s "
                  f"({r['status']}, load {r['load_1min']:.2f})", file=sys.stderr, flush=True)

    res = perf(args.case, args.backends, args.sizes, schemes=args.schemes, steps=args.steps,
               params=dict(args.params), repeat=args.repeat, seed=args.seed, out=args.out,
               plots=not args.no_plots, progress=note)
    stream = sys.stderr if args.json else sys.stdout
    print(res.table, file=stream)
    print(f"perf file: {res.path}", file=stream)
    for f in res.figures:
        print(f"figure: {f}", file=stream)
    ds = res.dataset
    bad = int((ds["status"].values != "ok").sum())
    if args.json:
        def clean(v):
            return None if not math.isfinite(v) else float(v)
        print(json.dumps({
            "file": str(res.path), "figures": [str(f) for f in res.figures],
            "points": [{"backend": str(b), "scheme": str(s), "size": float(v),
                        **{k: clean(float(ds[k].sel(backend=b, scheme=s, size=v)))
                           for k in ("n_particles", "throughput", "time_per_step", "speedup",
                                     "peak_memory")}}
                       for b in ds["backend"].values for s in ds["scheme"].values
                       for v in ds["size"].values],
            "cost_exponent": {f"{b}/{s}": clean(float(ds["cost_exponent"].sel(backend=b,
                                                                               scheme=s)))
                              for b in ds["backend"].values for s in ds["scheme"].values},
        }))
    return 1 if bad else 0
