"""Checkpoints: the state of a run part-way, so a long run survives its process.

A wavemaker run at dp = 0.02 to t = 15 s takes hours on one core. A run that is
killed (a session that ends, a node that is reclaimed, Ctrl-C) must not lose those
hours, and a run that finished at t = 10 s must be extendable to t = 15 s without
redoing the first ten seconds. A :class:`RunState` holds everything a backend's time
loop needs to continue exactly where it stopped:

* the particle fields x, z, u, w, rho (problem order, float64) and the time t;
* the step count, the smallest and largest step so far, the phase timers;
* every snapshot and every probe sample already taken, so the finished run file is
  the same as that of an uninterrupted run.

The in-process backends save and restore it in one place, the time loop of
:mod:`backends.driver`. Their symplectic step carries nothing else from one step to
the next (the neighbour table, B, the free-surface flags and the wall pressure are
recomputed from the fields at each force evaluation; the piston follows its law of
motion in t), so a run resumed from a checkpoint is bit-identical to the
uninterrupted run on the ``numba`` backend and on ``cuda`` (tested under numba's
CUDA simulator, float64 and float32), and agrees to round-off on ``numba_parallel``
(whose cell sort restarts with the resumed run). A run extended
from a finished run file is bit-identical to a straight run when the first run's end
time is also a time the straight run stops at (a snapshot or a probe sample time:
steps are shortened to land on those); the wavemaker samples its probes every
0.01 s, so extending t = 10 s to 15 s is exact.

Files are netCDF DataTrees of kind ``checkpoint`` (:mod:`harness.storage`), written
atomically: the root holds the fields and the attributes, the groups ``snapshots``
and ``probes`` what was taken so far. A finished run file is a valid place to resume
from too (:func:`state_from_run`): its last snapshot is the state at its end.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import xarray as xr

from . import storage
from .errors import HarnessError
from .spec import RunSpec

FIELDS = ("x", "z", "u", "w", "rho")
#: per-particle state beyond the fields that a backend may hand a checkpoint
#: (``extra_fields()`` of :class:`backends.driver.TimeLoop`): the free-surface flags,
#: which their hysteresis (scheme parameter ``fs_det_release``) carries from one force
#: evaluation to the next, and the damping zone's period means of u and w
#: (``damping_form = wave``); absent from a finished run file, so a run resumed from one
#: detects the free surface afresh at its first evaluation and starts its means at zero
EXTRA_FIELDS = ("free_surface", "damping_u_mean", "damping_w_mean")
SNAPSHOT_FIELDS = ("x", "z", "u", "w", "p", "rho")
PROBE_FIELDS = ("probe_u", "probe_w", "probe_eta", "probe_flag")
#: spec fields that may differ between a run and the run it resumes: how long it
#: runs and what is stored or measured, never the physics or the numerics
EXTENDABLE = frozenset({"t_end", "output_times"})
EXTENDABLE_PARAMS = frozenset({"window_start", "window_end", "max_steps"})


class CheckpointError(HarnessError):
    """A checkpoint that cannot be used for this run (one line naming why)."""


@dataclass
class RunState:
    """Where a run stands: fields at time t plus everything recorded so far."""

    t: float
    steps: int
    fields: dict[str, np.ndarray]
    snapshot_times: list[float] = field(default_factory=list)
    snapshots: list[dict[str, np.ndarray]] = field(default_factory=list)
    probe_times: list[float] = field(default_factory=list)
    probe_samples: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    dt_min: float = math.inf
    dt_max: float = 0.0
    phase_times: dict[str, float] = field(default_factory=dict)
    #: the boundary statistics, and the backend's own counters (``TimeLoop.counters``)
    stats: dict[str, int] = field(default_factory=dict)
    #: wall seconds spent on this run before the current process took it up
    wall_time: float = 0.0
    #: where this state was read from (empty for a state made in memory)
    source: str = ""
    #: the earlier pieces of this run, each ``{"t_start", "t_end", "wall_time", "host",
    #: "started", "ended"}`` (:func:`segment`), oldest first
    segments: list[dict] = field(default_factory=list)


def segment(t_start: float, t_end: float, wall_time: float, host: str = "",
            started: str = "", ended: str = "") -> dict:
    """One piece of a run done by one process: simulated times, wall seconds, host and
    UTC start/end (ISO strings)."""
    return {"t_start": float(t_start), "t_end": float(t_end), "wall_time": float(wall_time),
            "host": str(host), "started": str(started), "ended": str(ended)}


def _segments_of(value) -> list[dict]:
    """The ``segments`` attribute (a JSON list) as a list of dicts; [] when absent."""
    if value is None or value == "":
        return []
    try:
        out = json.loads(value) if isinstance(value, str) else list(value)
    except (TypeError, ValueError):
        return []
    return [dict(d) for d in out if isinstance(d, dict)]


@dataclass
class Checkpointer:
    """What a backend's time loop calls: ``save(state)`` every ``every`` wall seconds."""

    save: Callable[[RunState], None]
    every: float = 600.0


# --------------------------------------------------------------------------
# saving through repeated Ctrl-C
# --------------------------------------------------------------------------

class StopGuard:
    """While a run steps (``with StopGuard() as guard``): a SIGINT or SIGTERM goes to the
    handler that was in place (Ctrl-C raises KeyboardInterrupt, the command line's
    SIGTERM :class:`harness.cli.Terminated`, an ignored signal stays ignored), but
    from that first stop request, and during every :meth:`holding` block (a periodic
    save), further SIGINTs and SIGTERMs are only recorded, so a storm of Ctrl-Cs
    cannot cut the checkpoint being written. The handlers in place before are put
    back on exit. Outside the main thread (where Python runs no signal handlers) it
    does nothing."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.active = threading.current_thread() is threading.main_thread()
        self.previous: dict[int, object] = {}
        self.pending: list[int] = []
        self.stopping = False  # a stop request was delivered: record from now on
        self._hold = 0

    def __enter__(self) -> "StopGuard":
        if self.active:
            for name in self.SIGNALS:
                num = getattr(signal, name, None)
                if num is None:
                    continue
                try:
                    self.previous[num] = signal.getsignal(num)
                    signal.signal(num, self._handler)
                except (ValueError, OSError):  # not settable here: leave it alone
                    self.previous.pop(num, None)
        return self

    def __exit__(self, *exc) -> None:
        for num, handler in self.previous.items():
            try:
                signal.signal(num, handler if handler is not None else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        self.previous = {}

    def _handler(self, signum, frame):
        if self.stopping or self._hold:
            self.pending.append(signum)
            return
        self._deliver(signum, frame)

    def _deliver(self, signum, frame):
        prev = self.previous.get(signum, signal.SIG_DFL)
        if prev in (signal.SIG_IGN, None):
            return
        if prev == signal.SIG_DFL:  # the default action (end the process), as without us
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        self.stopping = True
        prev(signum, frame)  # raises KeyboardInterrupt (or Terminated) as a rule
        self.stopping = False  # a handler that returned asked for no stop

    class _Holding:
        def __init__(self, guard):
            self.guard = guard

        def __enter__(self):
            self.guard._hold += 1

        def __exit__(self, *exc):
            self.guard._hold -= 1

    def holding(self) -> "StopGuard._Holding":
        """A block (a checkpoint save) that SIGINT/SIGTERM do not interrupt: a signal
        that comes meanwhile is delivered by :meth:`deliver_pending` afterwards."""
        return StopGuard._Holding(self)

    def deliver_pending(self) -> None:
        """Hand the first signal recorded during a :meth:`holding` block to its handler
        (after a periodic save: Ctrl-C pressed while it was written stops the run)."""
        if self.pending and not self.stopping:
            signum = self.pending[0]
            self.pending.clear()
            self._deliver(signum, None)


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------

def to_tree(state: RunState, spec: RunSpec, backend: str, backend_version: str) -> xr.DataTree:
    n = state.fields["x"].size
    root = xr.Dataset({k: (("particle",), np.asarray(state.fields[k], float)) for k in FIELDS},
                      coords={"particle": np.arange(n)})
    for k in EXTRA_FIELDS:
        if k in state.fields:
            root[k] = (("particle",), np.asarray(state.fields[k], float))
    root.attrs = {
        "title": f"sph-harness checkpoint: {spec.case} / {spec.scheme} on {backend}",
        "t": float(state.t), "steps": int(state.steps),
        "dt_min": float(state.dt_min) if state.steps else math.nan,
        "dt_max": float(state.dt_max) if state.steps else math.nan,
        "wall_time": float(state.wall_time),
        "phase_times": json.dumps(state.phase_times), "stats": json.dumps(state.stats),
        "spec_json": spec.to_json(), "spec_hash": spec.content_hash(),
        "backend": backend, "backend_version": backend_version,
        "segments": json.dumps(state.segments),
    }
    snaps = xr.Dataset(
        {k: (("snapshot_time", "particle"),
             np.stack([s[k] for s in state.snapshots]) if state.snapshots else np.zeros((0, n)))
         for k in SNAPSHOT_FIELDS},
        coords={"snapshot_time": np.asarray(state.snapshot_times, float)})
    npr = state.probe_samples[0][0].size if state.probe_samples else 0
    probes = xr.Dataset(
        {k: (("time", "probe"), np.stack([s[i] for s in state.probe_samples]) if npr
             else np.zeros((0, 0), np.int8 if i == 3 else float))
         for i, k in enumerate(PROBE_FIELDS)},
        coords={"time": np.asarray(state.probe_times, float)})
    return xr.DataTree(root, children={"snapshots": xr.DataTree(snaps),
                                       "probes": xr.DataTree(probes)})


def write(path: str | Path, state: RunState, spec: RunSpec, backend: str,
          backend_version: str) -> Path:
    """Write ``state`` atomically as a checkpoint file at ``path``."""
    return storage.write_result(to_tree(state, spec, backend, backend_version), path,
                                "checkpoint")


def path_for(run_file: str | Path) -> Path:
    """The checkpoint that belongs to a run file: ``<name>.ckpt.nc`` beside it."""
    p = Path(run_file)
    return p.with_name(p.name[:-3] + ".ckpt.nc" if p.name.endswith(".nc") else p.name + ".ckpt.nc")


# --------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------

@dataclass
class Stored:
    """A state read from a file, with the spec and backend that produced it."""

    state: RunState
    spec: RunSpec
    backend: str
    backend_version: str
    status: str = "ok"


def read(path: str | Path) -> Stored:
    """A checkpoint file or a finished run file, as a state to resume from."""
    tree = storage.open_result(path)
    kind = tree.attrs.get(storage.KIND_ATTR)
    if kind == "run":
        return state_from_run(tree, str(path))
    if kind != "checkpoint" or not isinstance(tree, xr.DataTree):
        raise CheckpointError(f"{path}: is a {kind} file; resume needs a run or checkpoint file")
    a = tree.attrs
    try:
        root = tree.to_dataset()
        fields = {k: np.asarray(root[k].values, float) for k in FIELDS}
        fields.update({k: np.asarray(root[k].values, float) for k in EXTRA_FIELDS if k in root})
        snaps = tree["snapshots"].to_dataset()
        probes = tree["probes"].to_dataset()
        st = RunState(
            t=float(a["t"]), steps=int(a["steps"]), fields=fields,
            snapshot_times=[float(v) for v in snaps["snapshot_time"].values],
            snapshots=[{k: np.asarray(snaps[k].values[i], float) for k in SNAPSHOT_FIELDS}
                       for i in range(snaps.sizes.get("snapshot_time", 0))],
            probe_times=[float(v) for v in probes["time"].values],
            probe_samples=[tuple(np.asarray(probes[k].values[i]) for k in PROBE_FIELDS)
                           for i in range(probes.sizes.get("time", 0))],
            dt_min=float(a["dt_min"]) if int(a["steps"]) else math.inf,
            dt_max=float(a["dt_max"]) if int(a["steps"]) else 0.0,
            phase_times=json.loads(a["phase_times"]), stats=json.loads(a["stats"]),
            wall_time=float(a["wall_time"]), source=str(path),
            segments=_segments_of(a.get("segments")))
        spec = RunSpec.from_json(a["spec_json"])
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: incomplete checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else exc})") from None
    return Stored(st, spec, str(a.get("backend_label") or a.get("backend", "")), str(a.get("backend_version", "")))


def state_from_run(tree: xr.DataTree, source: str = "") -> Stored:
    """The state at the end of a finished run file (its last snapshot)."""
    a = tree.attrs
    status = str(a.get("status", ""))
    if status != "ok":
        raise CheckpointError(f"{source}: run status is {status!r}; only a run that finished "
                              "('ok') can be extended")
    root = tree.to_dataset()
    nsnap = root.sizes.get("snapshot_time", 0)
    t_reached = float(a.get("t_reached", a.get("t_end", math.nan)))
    if not nsnap or abs(float(root["snapshot_time"].values[-1]) - t_reached) > 1e-9 * max(
            1.0, t_reached):
        raise CheckpointError(f"{source}: the run file has no snapshot at its end "
                              f"(t = {t_reached:g} s) to resume from")
    try:
        spec = RunSpec.from_json(a["spec_json"])
    except (KeyError, ValueError, TypeError):
        raise CheckpointError(f"{source}: the run file has no readable spec_json") from None
    fields = {k: np.asarray(root[k].values[-1], float) for k in FIELDS}
    snaps = [{k: np.asarray(root[k].values[i], float) for k in SNAPSHOT_FIELDS}
             for i in range(nsnap)]
    probe_times, samples = [], []
    if "probes" in tree.children:
        pr = tree["probes"].to_dataset()
        names = {"probe_u": "u", "probe_w": "w", "probe_eta": "eta", "probe_flag": "flag"}
        npr = pr.sizes.get("probe", 0)
        cols = []
        for k, name in names.items():
            if name in pr:
                cols.append(np.asarray(pr[name].values))
            else:
                cols.append(np.full((pr.sizes["time"], npr), 0 if k == "probe_flag" else np.nan))
        probe_times = [float(v) for v in pr["time"].values]
        samples = [tuple(c[i] for c in cols) for i in range(len(probe_times))]
    phase = {k[len("time_"):]: float(v) for k, v in a.items()
             if k.startswith("time_") and k[len("time_"):] in (
                 "neighbours", "renormalisation", "forces", "integration")}
    steps = int(a.get("steps", 0))
    st = RunState(t=t_reached, steps=steps, fields=fields,
                  snapshot_times=[float(v) for v in root["snapshot_time"].values],
                  snapshots=snaps, probe_times=probe_times, probe_samples=samples,
                  dt_min=float(a.get("dt_min", math.inf)) if steps else math.inf,
                  dt_max=float(a.get("dt_max", 0.0)) if steps else 0.0,
                  phase_times=phase, wall_time=float(a.get("wall_time_total",
                                                           a.get("wall_time", 0.0))),
                  source=source, segments=_segments_of(a.get("segments")) or [segment(
                      0.0, t_reached, float(a.get("wall_time_total", a.get("wall_time", 0.0))),
                      str(a.get("host", "")), str(a.get("start_time", "")),
                      str(a.get("end_time", "")))])
    return Stored(st, spec, str(a.get("backend_label") or a.get("backend", "")), str(a.get("backend_version", "")), status)


# --------------------------------------------------------------------------
# may this state continue that run?
# --------------------------------------------------------------------------

def check_resumable(stored: Stored, spec: RunSpec, backend: str, backend_version: str,
                    source: str) -> RunState:
    """The stored state if ``spec`` on ``backend`` may continue it, else a one-line error.

    Everything that changes the physics or the numerics must be equal; only the end
    time, the snapshot times and the error-norm window may differ, and the new end
    time may not lie before the stored state.
    """
    if stored.backend != backend:
        raise CheckpointError(f"{source}: written by backend '{stored.backend}', "
                              f"cannot resume on '{backend}'")
    if stored.backend_version != backend_version:
        raise CheckpointError(f"{source}: written by {backend} {stored.backend_version}, "
                              f"this is {backend_version}")
    old, new = stored.spec.to_dict(), spec.to_dict()
    diff = []
    for k in sorted(set(old) | set(new)):
        if k in EXTENDABLE:
            continue
        if k in ("case_params", "scheme_params"):
            a, b = old.get(k, {}), new.get(k, {})
            diff += [f"{n} ({a.get(n)!r} there, {b.get(n)!r} here)" for n in sorted(set(a) | set(b))
                     if n not in EXTENDABLE_PARAMS and a.get(n) != b.get(n)]
        elif old.get(k) != new.get(k):
            diff.append(f"{k} ({old.get(k)!r} there, {new.get(k)!r} here)")
    if diff:
        raise CheckpointError(f"{source}: cannot resume, the run differs in "
                              + "; ".join(diff[:4]) + (" ..." if len(diff) > 4 else ""))
    st = stored.state
    if st.t > spec.t_end * (1 + 1e-12):
        raise CheckpointError(f"{source}: the stored state is at t = {st.t:g} s, after "
                              f"this run's t_end = {spec.t_end:g} s")
    # snapshots stored at times this run does not ask for are kept (they are results)
    return st
