"""Performance study: throughput, phase times, peak memory and cost exponent.

``sph-harness perf CASE --backends numba,numba_parallel,dualsphysics --sizes 0.04,0.02
--threads 1,2`` runs each backend x thread count x scheme x size for ``--steps`` time
steps (``max_steps``, the ordinary variable time step) and measures

* ``throughput`` -- particle-steps per second, N x steps / ``solver_time``. For an
  in-process backend ``solver_time`` is the wall time of the backend's ``run``
  (setup of the arrays, the time loop and the Dataset it returns; not the case's
  particle generation), the same definition as a run file's. For an external
  engine (a backend whose result carries ``engine_simulation_runtime``, e.g.
  ``dualsphysics``) N and the steps are the engine's own (its particles, the step
  count of its log) and ``solver_time`` is the engine's own solver time from its
  log; the start-up (``time_startup``: case generation, e.g. GenCase, and the
  solver process's start and load, the solver's wall time less its simulation
  time) and the file conversion (``time_conversion``: writing the engine's input,
  reading its output back into the result Dataset) are reported beside it, and
  ``throughput_wall`` = N x steps / the whole run's wall time includes them
  (``timing_source`` says which clock the throughput is from);
* ``time_per_step`` = ``solver_time`` / steps and its split into the phases the
  backend reports in its run attributes (``time_neighbours``: cell lists and
  neighbour table with its kernel values; ``time_renormalisation``: B of eq. (4),
  kernel sums, Laplacian weights and velocity gradients; ``time_forces``: equation
  of state, wall pressure and the interaction loop; ``time_integration``:
  predictor, corrector, shifting, boundaries), per step; ``time_other`` is the rest
  (time-step control, checks, snapshots, Python overhead). A backend that reports
  no phases (an external engine) gets NaN;
* ``peak_memory`` -- the peak of the memory allocated through Python and numpy
  during a run (``tracemalloc``, started just before ``run``: the particle
  state, neighbour table, scratch arrays and the returned Dataset), taken from one
  more run of each point of :data:`MEMORY_STEPS` steps after its timed ones: the
  timed runs are not traced, because tracing every numpy allocation slowed the
  harness's own loops by 15-20 % (a flume step at dp 0.04; an external engine's
  solver, in its own process, not at all). It leaves out
  temporaries allocated inside compiled code (numba's own allocator, e.g. the
  counting sort's 3 N integers), device memory and a child process's memory (an
  external engine's). ``max_rss`` is the process's resident-set high-water mark
  (``resource.getrusage``) after the run, which only grows, for orientation;
* ``cpu_time`` -- the process CPU time of the run (all threads; not a child
  process's) and ``load_1min`` the 1-minute load average before it, because a
  shared machine's wall times are only as good as its idleness;
* ``threads`` -- the threads the backend used (its ``threads`` or
  ``engine_threads`` attribute, else 1), along ``threads_requested``: each value
  of ``--threads`` is given to every backend as the scheme parameter ``threads``
  (``numba_parallel``'s thread count, ``dualsphysics``'s ``-ompthreads``; the
  single-threaded ``numba`` ignores it). A thread count a backend does not honour
  (it used as many threads as at an earlier count) is timed once: the later
  points are ``skipped`` with the reason;
* ``host_compute_scaling``, ``host_stream_scaling``, ``host_stream_bandwidth`` -- the
  host's state when the point's kept run was made (:mod:`harness.hostprobe`, measured
  before every round on ``probe threads`` threads: the largest count asked, at least 2,
  at most numba's): how a compute-bound and a streaming loop scale from one thread to
  those, and the bytes per second the streaming one moves on one thread. On a shared
  machine the bandwidth drops while neighbours take memory bandwidth, which no load
  average shows (the compute ratio drops where the cores themselves are busy); a
  speed-up measured then is the host's, not the code's;
* ``time_first_step`` and ``time_per_step_steady`` -- from the time loop's own clock
  (an in-process backend's ``loop_wall_time``, ``first_step_wall_time``, ``loop_steps``;
  NaN for an external engine): the first step, which pays once per run for the
  neighbour table's allocation, the first cell search and the first touch of the
  arrays' memory, and the loop's time per step after it, what a long run's time per
  step tends to. On a virtual machine whose host maps guest memory in lazily, memory
  the guest has not used lately is slow to touch the first time (this project's
  machine: about 1 GB/s against 20 GB/s for memory used before), so the first step of a
  large run can cost tens of steps, and more so the larger the run;
* the cost exponent a of time per step ~ N^a per backend, thread count and scheme
  (:func:`harness.metrics.cost_exponent`; ``cost_exponent_steady`` of
  ``time_per_step_steady``), the speed-up over the first backend at the same thread
  count and ``thread_speedup`` over the first thread count.

Steps and end time. Every backend is given ``max_steps`` = ``--steps`` and an end
time ``t_end`` = :data:`T_END_STEPS` x steps x ``dt_bound``, ``dt_bound`` = CFL h / c0
(or ``dt_fixed``; :meth:`harness.problem.Problem.dt_bound`), an upper bound of the time
step of every scheme here, so the run ends by its step count, not by its end time; a
backend that did not honour ``max_steps`` would still end within that short simulated
time, and its throughput is from the steps it reports. The ``dualsphysics`` backend
passes ``max_steps`` to the solver as ``-nsteps:N``, and the short end time keeps its
motion file and its PART files (every t_end / 50 = steps x dt_bound, so none inside the
timed steps) small.

Before the timed runs each backend, thread count and scheme runs two steps at the
smallest size (numba compiles or loads its cache then). ``--repeat R`` keeps the
fastest of R runs, made in R rounds over every scheme, size, thread count and
backend (backends innermost), so that the speed-up compares runs made seconds
apart. A backend x scheme that the backend's ``check`` refuses is left out (status
``refused``, listed once). The result is a netCDF file of kind ``perf`` (dims
backend x threads_requested x scheme x size) that ``sph-harness report`` reads, and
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

from . import hostprobe, metrics, registry, storage
from .cases import get_case
from .cli_types import SetAction, assignment, comma_list, positive_int
from .errors import HarnessError, SpecError
from .registry import get_backend
from .resolve import make_spec
from .spec import RunSpec

PHASES = ("neighbours", "renormalisation", "forces", "integration")
DEFAULT_OUT = Path("reports") / "perf"
#: the end time of a timed run, in steps of the time-step bound CFL h / c0 (see the module)
T_END_STEPS = 50
#: the attribute that marks an external engine's result and holds its own solver time
ENGINE_SOLVER_TIME = "engine_simulation_runtime"
#: steps of the traced run that measures a point's peak memory (the arrays, the neighbour
#: table and the Dataset are all allocated by the end of the first step)
MEMORY_STEPS = 2
#: statuses of points that were not timed on purpose (not failures)
NOT_TIMED = ("skipped", "refused")


@dataclass
class PerfResult:
    dataset: xr.Dataset
    path: Path | None
    table: str
    figures: list[Path] = field(default_factory=list)
    #: points left out: refused by a backend's check, or a thread count it ignores
    notes: list[str] = field(default_factory=list)


def parse_sizes(text: str | Sequence[Any]) -> tuple[str, list[float]]:
    """``"64,128"`` -> ("nx", [64, 128]); ``"0.04,0.02"`` -> ("dp", [0.04, 0.02])."""
    items = [s.strip() for s in text.split(",")] if isinstance(text, str) else list(text)
    values = [float(v) for v in items if str(v).strip()]
    if not values:
        raise SpecError("--sizes needs at least one value")
    if all(float(v).is_integer() and v >= 4 for v in values):
        return "nx", [int(v) for v in values]
    return "dp", values


def parse_window(text: str | Sequence[float] | None) -> tuple[float, float] | None:
    """``"0.5:0.7"`` -> (0.5, 0.7): the simulated times that bound the timed steps of
    ``--window`` (0 <= T0 < T1, finite); None stays None."""
    if text is None:
        return None
    items = text.split(":") if isinstance(text, str) else list(text)
    try:
        t0, t1 = (float(str(v).strip()) for v in items)
    except ValueError:
        raise SpecError(f"--window: {text!r} is not T0:T1, two simulated times in "
                        "seconds (e.g. 0.5:0.7)") from None
    if not (math.isfinite(t0) and math.isfinite(t1) and 0.0 <= t0 < t1):
        raise SpecError(f"--window: {text!r} needs 0 <= T0 < T1 (finite seconds of "
                        "simulated time)")
    return t0, t1


def _spec(case: str, scheme: str, key: str, size, steps: int, params: Mapping[str, Any],
          seed: int, window: tuple[float, float] | None = None) -> RunSpec:
    """The timed spec: ``max_steps`` = steps and t_end = T_END_STEPS x steps x dt_bound;
    with ``window`` = (T0, T1), the run from rest to t_end = T1 with snapshots at 0, T0
    and T1 (no ``max_steps``), timed between the last two."""
    # the loops a long run uses: specialised (a timed run is too short for "auto")
    if window is not None:
        t0, t1 = window
        over = {"specialise": "on", **params}
        return make_spec(case, scheme, t_end=t1, output_times=sorted({0.0, t0, t1}),
                         probe_interval=t1, overrides=over, seed=seed, **{key: size})
    over = {"specialise": "on", **params, "max_steps": steps}
    probe = make_spec(case, scheme, t_end=1.0, output_times=[0.0], probe_interval=1.0,
                      overrides=over, seed=seed, **{key: size})
    t_end = T_END_STEPS * steps * get_case(case).build(probe).dt_bound()
    return make_spec(case, scheme, t_end=t_end, output_times=[0.0], probe_interval=t_end,
                     overrides=over, seed=seed, **{key: size})


def _threads_used(a: Mapping[str, Any]) -> float:
    for k in ("threads", "engine_threads"):
        if k in a:
            try:
                return float(a[k])
            except (TypeError, ValueError):
                pass
    return 1.0


#: run attributes a perf point keeps as text, with their long names: settings that move a
#: timing, so a perf file says which each point ran with
RECORDED_TEXT = {
    # numba_parallel's (spinning or sleeping threads: up to 1.6x apart on two threads)
    "omp_wait_policy": "OpenMP wait policy of the run's threads (active: spinning, "
                       "passive: sleeping between parallel regions)",
    # the numba backends' (gather or staged lanes: 1.14-1.26x apart on the standard scheme)
    "pair_loop": "the interaction loop of the run (gather: one loop, a branch per pair; "
                 "lanes: each row staged, the pairs in vector registers)",
}


def _time_one(backend: str, spec: RunSpec, traced: bool = False,
              window: tuple[float, float] | None = None) -> dict[str, float]:
    """One run of ``spec``; with ``traced``, under ``tracemalloc`` for its peak memory
    (``peak_memory``, else NaN): tracing slows the run, so a timed run is not traced.
    With ``window`` the timed steps are those between the snapshots at T0 and T1
    (:func:`window_timing`)."""
    be = get_backend(backend)
    ok, why = be.available()
    if not ok:
        raise HarnessError(f"backend '{backend}' is not available here: {why}")
    be.check(spec)
    problem = get_case(spec.case).build(spec)
    load = os.getloadavg()[0]
    peak = math.nan
    if traced:
        tracemalloc.start()
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        ds = be.run(problem)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if traced:
            _, peak = tracemalloc.get_traced_memory()
    finally:
        if traced:
            tracemalloc.stop()
    a = ds.attrs
    steps = int(a.get("steps", 0))
    n = float(a.get("n_particles", problem.n))  # an external engine's own particles
    external = ENGINE_SOLVER_TIME in a
    out = {"n_particles": n, "harness_n_particles": float(problem.n), "steps": steps,
           "wall_time": wall, "cpu_time": cpu, "peak_memory": float(peak),
           "max_rss": float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0,
           "load_1min": load, "status": str(a.get("status", "ok")),
           "threads": _threads_used(a), "external": external,
           **{k: str(a.get(k, "")) for k in RECORDED_TEXT}}
    if external:
        solver = float(a[ENGINE_SOLVER_TIME])
        gencase = float(a.get("engine_gencase_wall_time", 0.0) or 0.0)
        solver_wall = float(a.get("engine_solver_wall_time", solver))
        out["time_startup"] = gencase + max(solver_wall - solver, 0.0)
        out["time_conversion"] = max(wall - gencase - solver_wall, 0.0)
    else:
        solver = wall
        out["time_startup"] = out["time_conversion"] = math.nan
    out["solver_time"] = solver
    per = steps if steps else math.nan
    out["time_per_step"] = solver / per
    out["throughput"] = n * steps / solver if solver > 0 else math.nan
    out["throughput_wall"] = n * steps / wall if wall > 0 else math.nan
    out.update(_phase_split({ph: float(a[f"time_{ph}"]) if a.get(f"time_{ph}") is not None
                             else math.nan for ph in PHASES}, per, out["time_per_step"]))
    out["time_first_step"] = _attr_number(a, "first_step_wall_time")
    out["time_per_step_steady"] = steady_time_per_step(a)
    if window is not None:
        out.update(window_timing(ds, window, n))
    return out


def window_timing(ds: xr.Dataset, window: tuple[float, float], n: float) -> dict[str, Any]:
    """The figures of the steps between the snapshots at T0 and T1 of a run, from the
    clock its backend records at each snapshot (``snapshot_wall_time``,
    ``snapshot_steps``, and an in-process backend's ``snapshot_phase_*``; see
    :class:`backends.driver.LoopTimes`): ``steps``, ``solver_time``, ``time_per_step``
    (= ``time_per_step_steady``), ``throughput`` and the phases per step. NaN where the
    run did not reach T1 or records no such clock (``window_note`` says which)."""
    nan = math.nan
    out: dict[str, Any] = {"steps": 0, "solver_time": nan, "time_per_step": nan,
                           "time_per_step_steady": nan, "throughput": nan,
                           "time_other": nan, **{f"time_{ph}": nan for ph in PHASES}}
    a = ds.attrs
    if "snapshot_wall_time" not in a or "snapshot_steps" not in a:
        out["window_note"] = "the backend records no clock at its snapshots"
        return out
    times = np.atleast_1d(np.asarray(ds["snapshot_time"].values, float))
    clock = np.atleast_1d(np.asarray(a["snapshot_wall_time"], float))
    steps = np.atleast_1d(np.asarray(a["snapshot_steps"], float))
    if not (clock.size == steps.size == times.size):
        out["window_note"] = "the clock's entries do not match the snapshots"
        return out
    tol = 1e-9 * max(1.0, window[1])
    ends = []
    for t in window:
        k = np.nonzero(np.abs(times - t) <= tol)[0]
        ends.append(int(k[0]) if k.size else -1)
    if min(ends) < 0:
        out["window_note"] = (f"the run has no snapshot at t = "
                              f"{window[0] if ends[0] < 0 else window[1]:g} s")
        return out
    i0, i1 = ends
    span, taken = clock[i1] - clock[i0], steps[i1] - steps[i0]
    if not (math.isfinite(span) and span > 0 and taken > 0 and steps[i0] >= 0):
        out["window_note"] = "the clock at the window's ends is not known"
        return out
    out.update(steps=int(taken), solver_time=float(span), time_per_step=float(span / taken),
               time_per_step_steady=float(span / taken), throughput=float(n * taken / span))
    sums = {}
    for ph in PHASES:
        v = np.atleast_1d(np.asarray(a.get(f"snapshot_phase_{ph}", [nan] * times.size), float))
        sums[ph] = float(v[i1] - v[i0]) if v.size == times.size else nan
    out.update(_phase_split(sums, taken, out["time_per_step"]))
    return out


def _phase_split(seconds: Mapping[str, float], steps: float,
                 time_per_step: float) -> dict[str, float]:
    """``time_<phase>`` per step from each phase's seconds over ``steps`` steps, and
    ``time_other``, the rest of ``time_per_step`` (NaN where a phase is unknown)."""
    out = {f"time_{ph}": seconds[ph] / steps for ph in PHASES}
    out["time_other"] = time_per_step - sum(out.values())
    return out


def _attr_number(attrs, key: str) -> float:
    try:
        return float(attrs.get(key, math.nan))
    except (TypeError, ValueError):
        return math.nan


def steady_time_per_step(attrs) -> float:
    """A run's time per step after its first step, from the time loop's own clock (the
    attributes of :class:`backends.driver.LoopTimes`): what a long run's time per step
    tends to. NaN where the run records no loop times or took a single step."""
    loop = _attr_number(attrs, "loop_wall_time")
    first = _attr_number(attrs, "first_step_wall_time")
    later = _attr_number(attrs, "loop_steps") - 1.0
    return (loop - first) / later if later > 0 else math.nan


def _thread_counts(threads, params: dict) -> list[int]:
    if threads is None:
        return [int(float(params.get("threads", 0) or 0))]
    if "threads" in params:
        raise SpecError("give the thread counts once: --threads or --set threads, not both")
    items = threads.split(",") if isinstance(threads, str) else list(threads)
    out: list[int] = []
    for t in items:
        if str(t).strip() == "":
            continue
        try:
            v = int(str(t).strip())
        except ValueError:
            v = -1
        if v < 0:
            raise SpecError(f"--threads: {t!r} is not a thread count (an integer >= 0; "
                            "0: the backend's default)")
        if v in out:
            raise SpecError(f"--threads: {v} is given twice")
        out.append(v)
    if not out:
        raise SpecError("--threads needs at least one thread count")
    return out


#: what perf keeps of the host probe with each point: (units, long name)
HOST_VARIABLES = {
    "host_compute_scaling": ("1", "the host's speed-up of a compute-bound loop from one "
                                  "thread to the probe's threads"),
    "host_stream_scaling": ("1", "the host's speed-up of a streaming loop from one thread "
                                 "to the probe's threads"),
    "host_stream_bandwidth": ("bytes s-1", "bytes per second the streaming loop moved on "
                                           "one thread"),
}


def _probe_threads(counts: Sequence[int]) -> int:
    """The host probe's thread count: the largest count asked, at least 2 (a one-thread
    study still learns whether a second core would scale), at most numba's."""
    import numba

    return max(1, min(max(2, *counts), int(numba.config.NUMBA_NUM_THREADS)))


def perf(case: str, backends: str | Sequence[str], sizes: str | Sequence[Any], *,
         schemes: str | Sequence[str] = ("standard",), steps: int | None = None,
         window: str | Sequence[float] | None = None,
         params: Mapping[str, Any] | None = None, repeat: int = 1, seed: int = 0,
         threads: str | Sequence[int] | None = None,
         out: str | Path | None = DEFAULT_OUT, plots: bool = True,
         progress=None) -> PerfResult:
    """Time every backend x thread count x scheme x size (see the module); write the
    perf file. ``steps`` (default 30) steps from rest, or, with ``window`` = (T0, T1) or
    ``"T0:T1"``, the steps between simulated times T0 and T1 of a run from rest to T1."""
    names = registry.canonical_labels(backends)
    schemes = [s.strip() for s in (schemes.split(",") if isinstance(schemes, str) else schemes)
               if s.strip()]
    if not names or not schemes:
        raise SpecError("give at least one backend and one scheme")
    key, values = parse_sizes(sizes)
    values = sorted(values, reverse=(key == "dp"))  # smallest problem first
    window = parse_window(window)
    if window is not None and steps is not None:
        raise SpecError("give --steps or --window, not both: a window times the steps "
                        "between its two times")
    steps = 30 if steps is None else steps
    if int(steps) < 1 or int(repeat) < 1:
        raise SpecError("--steps and --repeat must be positive integers")
    params = dict(params or {})
    counts = _thread_counts(threads, params)

    def with_threads(t: int) -> dict:
        return {**params, "threads": t} if threads is not None else params

    specs = {(s, v, t): _spec(case, s, key, v, int(steps), with_threads(t), seed, window)
             for s in schemes for v in values for t in counts}
    memory_specs = {(s, v, t): _spec(case, s, key, v, min(MEMORY_STEPS, int(steps)),
                                     with_threads(t), seed)
                    for s in schemes for v in values for t in counts}
    # refuse before any work: a backend x scheme its check refuses is left out, listed
    refused: dict[tuple[str, str], str] = {}
    first_error = None
    for b in names:
        be = get_backend(b)
        ok, why = be.available()
        if not ok:
            raise HarnessError(f"backend '{b}' is not available here: {why}")
        for (s, v, t), sp in specs.items():
            if (b, s) in refused:
                continue
            try:
                be.check(sp)
            except HarnessError as exc:
                refused[(b, s)] = " ".join(str(exc).split())
                first_error = first_error or exc
    if len(refused) == len(names) * len(schemes):
        raise first_error
    notes = [f"{b} does not run {s}: {why}" for (b, s), why in refused.items()]

    nb, nt, ns, nv = len(names), len(counts), len(schemes), len(values)
    shape = (nb, nt, ns, nv)
    num = {k: np.full(shape, np.nan) for k in (
        "throughput", "throughput_wall", "time_per_step", *(f"time_{p}" for p in PHASES),
        "time_other", "time_first_step", "time_per_step_steady", "solver_time",
        "time_startup", "time_conversion", "peak_memory",
        "max_rss", "n_particles", "harness_n_particles", "steps", "wall_time", "cpu_time",
        "load_1min", "threads", *HOST_VARIABLES)}
    status = np.full(shape, "", dtype=object)
    reason = np.full(shape, "", dtype=object)
    source = np.full(shape, "", dtype=object)
    recorded = {k: np.full(shape, "", dtype=object) for k in RECORDED_TEXT}
    for (b, s), why in refused.items():
        status[names.index(b), :, schemes.index(s), :] = "refused"
        reason[names.index(b), :, schemes.index(s), :] = why
    # compile or load numba's cache outside the timed runs; find the thread counts a
    # backend does not honour (it uses as many threads as at an earlier count)
    same_as: dict[tuple[int, int, int], int] = {}  # a skipped count -> the one timed
    for ib, b in enumerate(names):
        for isch, s in enumerate(schemes):
            if (b, s) in refused:
                continue
            seen: dict[float, int] = {}
            for it, t in enumerate(counts):
                w = _time_one(b, _spec(case, s, key, values[0], 2, with_threads(t), seed))
                used = w["threads"]
                if used in seen:
                    status[ib, it, isch, :] = "skipped"
                    reason[ib, it, isch, :] = (
                        f"{b} used {used:g} thread(s) when asked for {t}, as when asked for "
                        f"{counts[seen[used]]}: timed once")
                    notes.append(f"{b} {s} threads={t}: {reason[ib, it, isch, 0]}")
                    same_as[(ib, it, isch)] = seen[used]
                else:
                    seen[used] = it
    # repeat rounds outermost and the backends innermost, so that a shared machine's
    # drift (measured here: +-30 % over minutes) falls on every backend alike and the
    # speed-ups compare runs made seconds apart
    best: dict[tuple[int, int, int, int], dict[str, float]] = {}
    probe_threads = _probe_threads(counts)
    hosts: list[hostprobe.HostState] = []
    for rnd in range(int(repeat)):
        hosts.append(hostprobe.measure(probe_threads))
        for isch, s in enumerate(schemes):
            for iv, v in enumerate(values):
                for it, t in enumerate(counts):
                    for ib, b in enumerate(names):
                        idx = (ib, it, isch, iv)
                        if status[idx] in NOT_TIMED:
                            continue
                        r = _time_one(b, specs[(s, v, t)], window=window)
                        host = hosts[rnd]
                        r.update(host_compute_scaling=host.compute_ratio,
                                 host_stream_scaling=host.stream_ratio,
                                 host_stream_bandwidth=host.stream_bandwidth)
                        top = best.get(idx)
                        if top is None or _faster(r, top, window is not None):
                            best[idx] = top = r
                        if rnd == int(repeat) - 1:  # the point is final: store and report it
                            top["peak_memory"] = _time_one(
                                b, memory_specs[(s, v, t)], traced=True)["peak_memory"]
                            for k in num:
                                num[k][idx] = top[k]
                            status[idx] = top["status"]
                            if top.get("window_note"):
                                reason[idx] = f"window: {top['window_note']}"
                            source[idx] = "engine log" if top["external"] else "harness"
                            for k in RECORDED_TEXT:
                                recorded[k][idx] = top[k]
                            if progress is not None:
                                progress(b, s, v, {**top, "threads_requested": t})

    expo, expo_se = _exponents(num["n_particles"], num["time_per_step"], status)
    expo_steady, expo_steady_se = _exponents(num["n_particles"], num["time_per_step_steady"],
                                             status)
    # the reference of the speed-ups: where a count was timed once, its time stands for it
    tps = num["time_per_step"].copy()
    for (ib, it, isch), it0 in same_as.items():
        tps[ib, it, isch] = tps[ib, it0, isch]
    speedup = tps[:1] / num["time_per_step"]
    thread_speedup = tps[:, :1] / num["time_per_step"]

    dims = ("backend", "threads_requested", "scheme", "size")
    meta = {
        "throughput": ("s-1", "throughput in particle-steps per second: N x steps / "
                              "solver_time"),
        "throughput_wall": ("s-1", "N x steps / wall time of the backend's whole run "
                                   "(with an external engine's start-up and conversion)"),
        "time_per_step": ("s", "solver_time per time step"),
        "solver_time": ("s", "the time the throughput is over: the wall time of the "
                             "backend's run, or an external engine's own solver time"),
        "time_startup": ("s", "external engine: case generation and the solver process's "
                              "start and load (per run, not per step)"),
        "time_conversion": ("s", "external engine: writing its input and reading its output "
                                 "into the result (per run, not per step)"),
        "time_neighbours": ("s", "per step: cell lists and neighbour table with kernel values"),
        "time_renormalisation": ("s", "per step: B matrix of eq. (4), kernel sums, Laplacian "
                                      "weights, velocity gradient"),
        "time_forces": ("s", "per step: equation of state, wall pressure, interactions"),
        "time_integration": ("s", "per step: predictor, corrector, shifting, boundaries"),
        "time_other": ("s", "per step: the rest (time step, checks, snapshots, Python)"),
        "time_first_step": ("s", "the time loop's first step (per run: the neighbour table's "
                                 "allocation, the first cell search, first touch of memory)"),
        "time_per_step_steady": ("s", "the time loop's wall time after its first step, per "
                                      "step (what a long run's time per step tends to)"),
        "peak_memory": ("bytes", f"tracemalloc peak of Python/numpy allocations during a "
                                 f"{MEMORY_STEPS}-step run of the point (not a timed run)"),
        "max_rss": ("bytes", "process resident-set high-water mark after the run"),
        "n_particles": ("1", "particles (an external engine's own)"),
        "harness_n_particles": ("1", "particles of the harness's problem"),
        "steps": ("1", "time steps timed (an external engine's, from its log)"),
        "wall_time": ("s", "wall time of the backend's run"),
        "cpu_time": ("s", "process CPU time of the run, all threads"),
        "load_1min": ("1", "1-minute load average before the run"),
        "threads": ("1", "threads the backend used"),
        **{k: (units, f"{text} (host probe of the round of the kept run, on "
                      f"{probe_threads} threads)")
           for k, (units, text) in HOST_VARIABLES.items()},
    }
    data = {k: (dims, v, {"units": meta[k][0], "long_name": meta[k][1]}) for k, v in num.items()}
    data["status"] = (dims, status.astype(str), {
        "long_name": "ok, diverged; skipped: a thread count the backend does not honour; "
                     "refused: the backend's check refused the scheme"})
    data["reason"] = (dims, reason.astype(str))
    data["timing_source"] = (dims, source.astype(str), {
        "long_name": "harness: the backend's run timed in this process; engine log: the "
                     "external engine's own steps and solver time"})
    for k, long_name in RECORDED_TEXT.items():
        data[k] = (dims, recorded[k].astype(str),
                   {"long_name": f"{long_name}; empty where the backend records none"})
    data["speedup"] = (dims, speedup, {"units": "1", "long_name":
                                       f"time per step of {names[0]} / time per step"})
    data["thread_speedup"] = (dims, thread_speedup, {
        "units": "1", "long_name": f"time per step at {counts[0]} threads requested / time "
                                   "per step"})
    data["cost_exponent"] = (dims[:3], expo, {
        "units": "1", "long_name": "a of time per step ~ N^a (least squares in log-log)"})
    data["cost_exponent_stderr"] = (dims[:3], expo_se, {"units": "1"})
    data["cost_exponent_steady"] = (dims[:3], expo_steady, {
        "units": "1", "long_name": "a of time_per_step_steady ~ N^a (the steps after the "
                                   "first; least squares in log-log)"})
    data["cost_exponent_steady_stderr"] = (dims[:3], expo_steady_se, {"units": "1"})
    size_attrs = {"long_name": "particles per side" if key == "nx" else "particle spacing",
                  "units": "1" if key == "nx" else "m"}
    ds = xr.Dataset(data, coords={
        "backend": np.array(names).astype(str),
        "threads_requested": ("threads_requested", np.asarray(counts, np.int64), {
            "long_name": "threads asked of every backend (scheme parameter threads; 0: the "
                         "backend's default)"}),
        "scheme": np.array(schemes).astype(str),
        "size": ("size", np.asarray(values, float), size_attrs)})
    ds.attrs.update({
        "title": f"sph-harness perf: {case}", "case": case, "size_kind": key,
        "steps_requested": 0 if window is not None else int(steps), "repeat": int(repeat),
        "cpu_count": os.cpu_count() or 0,
        "host_probe_threads": int(probe_threads),
        "host_probe_method": "harness.hostprobe: median of alternating one- and "
                             f"{probe_threads}-thread calls of a compute loop "
                             f"({hostprobe.PROBE_SIZE} float64 x {hostprobe.PROBE_ITERATIONS} "
                             f"iterations) and of a streaming loop over "
                             f"{hostprobe.STREAM_BYTES} bytes, before every round",
        "t_end_rule": (f"t_end = {T_END_STEPS} x steps x CFL h / c0 (or dt_fixed); every "
                       "backend is given max_steps = steps") if window is None else (
            f"window: every backend runs from rest to t_end = {window[1]:g} s with "
            f"snapshots at 0, {window[0]:g} and {window[1]:g} s; steps, times and "
            "throughput are those of the steps between the last two (each backend's own "
            "clock at its snapshots)"),
        **({"timing_window": [float(window[0]), float(window[1])]} if window else {}),
        "memory_method": f"tracemalloc peak during one more, untimed run of each point "
                         f"of {MEMORY_STEPS} steps (Python/numpy allocations; not "
                         "numba-internal temporaries, not a child process); the timed runs "
                         "are not traced; max_rss: getrusage ru_maxrss",
        "timing_note": "wall times on a possibly shared machine; see load_1min and cpu_time; "
                       "an external engine's throughput is from its own log "
                       "(timing_source)",
        "notes": "\n".join(notes),
        "params_json": str({k: v for k, v in sorted(params.items())}),
        # attribute names of letters, digits and underscores (CF 2.3): 0.04 -> 0p04
        **{f"spec_hash_{s}_{f'{v:g}'.replace('.', 'p').replace('-', 'm')}_t{t}":
           sp.content_hash() for (s, v, t), sp in specs.items()},
    })
    table = format_table(ds)
    path, figures = None, []
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        tag = "_".join(storage.safe_name(b) for b in names)
        thr = "" if threads is None else "_threads" + "-".join(str(t) for t in counts)
        stem = f"perf_{case}_{tag}_{key}{'-'.join(f'{v:g}' for v in values)}{thr}"
        path = storage.write_result(ds, out / f"{stem}.nc", "perf")
        if plots:
            figures = write_plots(ds, out, stem)
    return PerfResult(ds, path, table, figures, notes)


def _faster(r: Mapping[str, Any], top: Mapping[str, Any], windowed: bool) -> bool:
    """Whether run ``r`` beats the kept one: by wall time, or with a window by its time
    per step there (a run whose window could not be timed never beats one that was)."""
    if not windowed:
        return r["wall_time"] < top["wall_time"]
    a, b = r["time_per_step"], top["time_per_step"]
    return math.isfinite(a) and (not math.isfinite(b) or a < b)


def _exponents(n: np.ndarray, tps: np.ndarray, status: np.ndarray):
    """The cost exponent and its standard error of every backend x threads x scheme:
    time per step ``tps`` ~ N^a over the sizes that ran ``ok`` (NaN with fewer than two)."""
    expo = np.full(n.shape[:3], np.nan)
    se = np.full(n.shape[:3], np.nan)
    for idx in np.ndindex(*n.shape[:3]):
        good = np.isfinite(tps[idx]) & (tps[idx] > 0) & (status[idx] == "ok")
        if np.unique(n[idx][good]).size >= 2:
            try:
                fit = metrics.cost_exponent(n[idx][good], tps[idx][good])
            except ValueError:
                continue
            expo[idx], se[idx] = fit.order, fit.stderr
    return expo, se


def _ms(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v * 1e3:.2f}"


def _s(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.2f}"


def format_table(ds: xr.Dataset) -> str:
    key = ds.attrs.get("size_kind", "size")
    header = ["backend", "thr", "scheme", key, "N", "steps", "pst/s", "ms/step", "nbr", "B",
              "forces", "integ", "other", "1st ms", "start s", "conv s", "timing", "peak MB",
              "speed-up", "load", "host x", "GB/s"]
    rows = []
    for b in ds["backend"].values:
        for t in ds["threads_requested"].values:
            for s in ds["scheme"].values:
                for v in ds["size"].values:
                    r = ds.sel(backend=b, threads_requested=t, scheme=s, size=v)
                    st = str(r["status"].values)
                    used = float(r["threads"])
                    thr = f"{int(t)}" + (f"/{used:g}" if math.isfinite(used) and used != t
                                         else "")
                    if st in NOT_TIMED:
                        rows.append([str(b), thr, str(s), f"{v:g}", *(["-"] * 15), st,
                                     "-", "-"])
                        continue
                    rows.append([str(b), thr, str(s), f"{v:g}", f"{int(r['n_particles'])}",
                                 f"{int(r['steps'])}", f"{float(r['throughput']):.3g}",
                                 _ms(float(r["time_per_step"])),
                                 *(_ms(float(r[f"time_{p}"])) for p in PHASES),
                                 _ms(float(r["time_other"])),
                                 _ms(float(r["time_first_step"]) if "time_first_step" in r
                                     else math.nan), _s(float(r["time_startup"])),
                                 _s(float(r["time_conversion"])),
                                 "engine" if str(r["timing_source"].values) == "engine log"
                                 else "run",
                                 f"{float(r['peak_memory']) / 1e6:.1f}",
                                 f"{float(r['speedup']):.2f}", f"{float(r['load_1min']):.2f}",
                                 *_host_cells(r)])
    widths = [max(len(h), *(len(c[i]) for c in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    lines.append("thr: threads requested[/used]; timing: run = the backend's run timed here, "
                 "engine = the external engine's own step count and solver time (start s: "
                 "its start-up, conv s: file conversion, per run); 1st ms: the time loop's "
                 "first step (counted in ms/step too); host x: the host's "
                 "own speed-up of a compute / a streaming loop on "
                 f"{ds.attrs.get('host_probe_threads', '-')} threads, GB/s: its one-thread "
                 "streaming bandwidth, both measured before the round of the kept run "
                 "(harness.hostprobe; low values: neighbours on the host took memory "
                 "bandwidth)")
    for b in ds["backend"].values:
        for t in ds["threads_requested"].values:
            for s in ds["scheme"].values:
                sel = dict(backend=b, threads_requested=t, scheme=s)
                txt = _exponent_text(ds, "cost_exponent", sel)
                if "cost_exponent_steady" in ds:  # files from before it have none
                    steady = _exponent_text(ds, "cost_exponent_steady", sel)
                    txt += f"; after the first step {steady}"
                lines.append(f"cost exponent a (time per step ~ N^a), {b} / {int(t)} "
                             f"threads / {s}: {txt}")
    win = np.atleast_1d(ds.attrs.get("timing_window", []))
    if win.size == 2:
        lines.append(f"timed over the window t = {float(win[0]):g} .. {float(win[1]):g} s of "
                     "a run from rest: steps, pst/s and the phases are of the steps between "
                     "those two snapshots (each backend's own clock)")
    for note in str(ds.attrs.get("notes", "")).splitlines():
        if note.strip():
            lines.append(f"left out: {note}")
    return "\n".join(lines)


def _exponent_text(ds: xr.Dataset, name: str, sel: dict) -> str:
    a = float(ds[name].sel(**sel))
    se = float(ds[f"{name}_stderr"].sel(**sel))
    return "-" if not math.isfinite(a) else f"{a:.3f}" + (
        f" +- {se:.3f}" if math.isfinite(se) else "")


def _host_cells(r: xr.Dataset) -> tuple[str, str]:
    """The table's host-probe cells of one point ("-" in a file from before the probe)."""
    return hostprobe.cells(*(float(r[k]) if k in r else math.nan for k in HOST_VARIABLES))


def _with_threads(ds: xr.Dataset) -> xr.Dataset:
    """A perf Dataset with the ``threads_requested`` dimension (a file from before it
    gets it with the one value 0)."""
    if "threads_requested" in ds.dims:
        return ds
    out = ds.expand_dims(threads_requested=np.array([0], np.int64)).transpose(
        "backend", "threads_requested", ...)
    out.attrs = dict(ds.attrs)
    return out


def write_plots(ds: xr.Dataset, out: Path, stem: str) -> list[Path]:
    """Throughput against N, and the phase split of the time per step."""
    from matplotlib.figure import Figure

    from . import figures as figs

    ds = _with_threads(ds)
    many = ds.sizes["threads_requested"] > 1
    files = []
    series = []
    for b in ds["backend"].values:
        for t in ds["threads_requested"].values:
            for s in ds["scheme"].values:
                r = ds.sel(backend=b, threads_requested=t, scheme=s)
                ok = np.isfinite(r["throughput"].values) & (r["status"].values == "ok")
                if ok.any():
                    name = f"{b} · {int(t)} thr · {s}" if many else f"{b} · {s}"
                    series.append(figs.ThroughputSeries(
                        name, r["n_particles"].values[ok], r["throughput"].values[ok],
                        float(r["cost_exponent"])))
    if series:
        fig = figs.throughput(f"{ds.attrs.get('case', '')}: throughput", series)
        p = out / f"{stem}_throughput.png"
        storage.write_bytes_atomic(p, figs.to_png(fig))
        files.append(p)

    labels, parts = [], {ph: [] for ph in (*PHASES, "other")}
    for b in ds["backend"].values:
        for t in ds["threads_requested"].values:
            for s in ds["scheme"].values:
                for v in ds["size"].values:
                    r = ds.sel(backend=b, threads_requested=t, scheme=s, size=v)
                    if str(r["status"].values) in NOT_TIMED:
                        continue
                    labels.append(f"{b}\n{s}" + (f" {int(t)} thr" if many else "")
                                  + f"\nN={int(r['n_particles'])}")
                    known = 0.0
                    for ph in PHASES:
                        parts[ph].append(float(r[f"time_{ph}"]) * 1e3)
                        known += np.nan_to_num(float(r[f"time_{ph}"]))
                    rest = float(r["time_other"])
                    if not math.isfinite(rest):  # no phases (an external engine): all other
                        rest = float(r["time_per_step"]) - known
                    parts["other"].append(max(rest, 0.0) * 1e3)
    if not labels:
        return files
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
                   help="comma-separated backend labels (name or name:key=value); the first "
                        "is the speed-up reference")
    p.add_argument("--sizes", required=True, metavar="S1,S2,...",
                   help="resolutions: integers are nx (particles per side), decimals dp (m)")
    p.add_argument("--schemes", default="standard", metavar="standard[,corrected]")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="time steps per run, from rest (30)")
    p.add_argument("--window", default=None, metavar="T0:T1",
                   help="time the steps between simulated times T0 and T1 (s) of a run from "
                        "rest to T1, instead of --steps from rest: a developed flow")
    p.add_argument("--threads", type=comma_list(str), default=None, metavar="T1,T2,...",
                   help="thread counts given to every backend (scheme parameter threads; 0: "
                        "the backend's default); a count a backend ignores is timed once")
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
            how = ("engine log" if r.get("external") else "run")
            print(f"  {b} {s} {v:g} threads={r['threads_requested']} (used {r['threads']:g}): "
                  f"N={r['n_particles']:.0f} {r['throughput']:.3g} pst/s from the {how} "
                  f"({r['status']}, load {r['load_1min']:.2f})", file=sys.stderr, flush=True)

    res = perf(args.case, args.backends, args.sizes, schemes=args.schemes, steps=args.steps,
               window=args.window, params=dict(args.params), repeat=args.repeat, seed=args.seed,
               threads=args.threads, out=args.out, plots=not args.no_plots, progress=note)
    stream = sys.stderr if args.json else sys.stdout
    print(res.table, file=stream)
    print(f"perf file: {res.path}", file=stream)
    for f in res.figures:
        print(f"figure: {f}", file=stream)
    ds = res.dataset
    bad = int((~np.isin(ds["status"].values, ("ok",) + NOT_TIMED)).sum())
    if args.json:
        def clean(v):
            return None if not math.isfinite(v) else float(v)

        def at(k, **sel):
            return clean(float(ds[k].sel(**sel)))

        def exponents(name):
            """keys backend/scheme, or backend/threads/scheme with several thread counts"""
            return {(f"{b}/{int(t)}/{s}" if ds.sizes["threads_requested"] > 1
                     else f"{b}/{s}"): at(name, backend=b, threads_requested=t, scheme=s)
                    for b in ds["backend"].values for t in ds["threads_requested"].values
                    for s in ds["scheme"].values}
        print(json.dumps({
            "file": str(res.path), "figures": [str(f) for f in res.figures],
            "window": [float(v) for v in np.atleast_1d(ds.attrs.get("timing_window", []))]
            or None,
            "notes": res.notes,
            "points": [{"backend": str(b), "threads_requested": int(t), "scheme": str(s),
                        "size": float(v),
                        "status": str(ds["status"].sel(backend=b, threads_requested=t,
                                                       scheme=s, size=v).values),
                        "timing_source": str(ds["timing_source"].sel(
                            backend=b, threads_requested=t, scheme=s, size=v).values),
                        **{k: at(k, backend=b, threads_requested=t, scheme=s, size=v)
                           for k in ("n_particles", "steps", "threads", "throughput",
                                     "throughput_wall", "time_per_step", "time_startup",
                                     "time_conversion", "time_first_step",
                                     "time_per_step_steady", "speedup", "peak_memory")}}
                       for b in ds["backend"].values
                       for t in ds["threads_requested"].values for s in ds["scheme"].values
                       for v in ds["size"].values],
            "cost_exponent": exponents("cost_exponent"),
            "cost_exponent_steady": exponents("cost_exponent_steady"),
        }))
    return 1 if bad else 0
