"""The time loop of the in-process backends, written once.

:class:`TimeLoop` runs a solver from t = 0 (or from a checkpoint) to ``t_end``: steps
clamped onto the output times and the probe samples, ``max_steps``, periodic and
Ctrl-C checkpoints, the divergence checks and the time-step collapse, and the result
Dataset. A solver subclasses it and supplies its step and its state (see the class).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from harness.checkpoint import EXTRA_FIELDS, StopGuard
from harness.problem import FLAG_ETA_NONE, FLAG_VELOCITY_THIN, FLUID, Problem, add_diverged_state

#: the probe variables of a run's Dataset, on (time, probe)
PROBE_VARIABLES = ("probe_u", "probe_w", "probe_eta", "probe_flag")


class Diverged(Exception):
    """Raised by a solver's ``check`` (or the loop) to end the run as ``diverged``."""

    def __init__(self, time: float, reason: str):
        super().__init__(reason)
        self.time, self.reason = time, reason


# --------------------------------------------------------------------------
# probes
# --------------------------------------------------------------------------

def probes_on(pb: Problem) -> bool:
    """Whether ``pb`` asks for probe samples."""
    return pb.probe_interval > 0.0 and (pb.probes.size > 0 or pb.eta_probes.size > 0)


def probe_count(pb: Problem) -> int:
    return max(pb.probes.shape[0], pb.eta_probes.size)


def sample_probes(pb: Problem, kernel: int, h: float, x, z, u, w, rho, mass, kind):
    """(u, w, eta, flag) at the probes from host arrays (any one particle order): the
    Shepard-normalised velocity at ``pb.probes``, the free-surface elevation at
    ``pb.eta_probes``, NaN with a flag bit where there is none."""
    from backends.numba_ref import probes

    npr = probe_count(pb)
    pu = np.full(npr, np.nan)
    pw = np.full(npr, np.nan)
    eta = np.full(npr, np.nan)
    flag = np.zeros(npr, np.int8)
    if pb.probes.size:
        m = pb.probes.shape[0]
        su = np.empty(m)
        probes.probe_velocity(np.ascontiguousarray(pb.probes[:, 0]),
                              np.ascontiguousarray(pb.probes[:, 1]), x, z, u, w, mass, rho,
                              kind, kernel, h, pu[:m], pw[:m], su)
        flag[:m] |= np.where(np.isnan(pu[:m]), FLAG_VELOCITY_THIN, 0).astype(np.int8)
    if pb.eta_probes.size:
        m = pb.eta_probes.size
        # z is measured from the bed; start clear of the bed's own kernel deficit
        z_start = min(2.0 * h, 0.5 * pb.still_level)
        probes.probe_eta(np.ascontiguousarray(pb.eta_probes, dtype=float), x, z, mass, rho,
                         kind, kernel, h, z_start, pb.domain.zmax, 0.25 * pb.dp,
                         pb.still_level, eta[:m])
        flag[:m] |= np.where(np.isnan(eta[:m]), FLAG_ETA_NONE, 0).astype(np.int8)
    return pu, pw, eta, flag


def add_probes(ds: xr.Dataset, pb: Problem, samples, sample_times) -> None:
    """The samples as ``probe_u``, ``probe_w``, ``probe_eta``, ``probe_flag`` on
    (time, probe) of ``ds`` (velocity ones only with velocity probes, eta with eta
    probes)."""
    npr = probe_count(pb)
    ds.coords["time"] = np.asarray(sample_times, float)
    ds.coords["probe"] = np.arange(npr)
    for k, name in enumerate(PROBE_VARIABLES):
        if name == "probe_eta" and not pb.eta_probes.size:
            continue
        if name in ("probe_u", "probe_w") and not pb.probes.size:
            continue
        arr = (np.stack([s[k] for s in samples]) if samples
               else np.zeros((0, npr), np.int8 if k == 3 else float))
        ds[name] = (("time", "probe"), arr)


# --------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------

@dataclass
class Record:
    """What a run has taken so far: snapshots and probe samples, with their times."""

    snapshots: list[dict[str, np.ndarray]] = field(default_factory=list)
    snapshot_times: list[float] = field(default_factory=list)
    samples: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    sample_times: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class LoopTimes:
    """Wall seconds of this process's time loop (a resumed run's, since the resume): the
    whole loop, its first step (with the snapshot, probe and checks of that step), and
    the steps it took. The first step pays what a run pays once: the neighbour table's
    allocation, the first cell search, the first touch of the arrays' memory."""

    loop: float = math.nan
    first_step: float = math.nan
    steps: int = 0
    #: per snapshot, in the order of ``snapshot_time``: the loop's clock (seconds since
    #: it started) when the step reaching the snapshot time ended, before the snapshot
    #: was copied (0 for the snapshot at t = 0, taken just before the loop; NaN for one a
    #: resumed run inherited), the steps taken then (-1 inherited) and the phase sums
    #: then (:meth:`TimeLoop.phase_times`, seconds since the run's start; NaN inherited).
    #: The time between two snapshots is what the steps between them cost, whatever
    #: came before: ``harness.perf --window`` times a developed flow that way.
    snapshot_clock: tuple[float, ...] = ()
    snapshot_steps: tuple[int, ...] = ()
    snapshot_phases: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def attrs(self) -> dict:
        out = {"loop_wall_time": self.loop, "first_step_wall_time": self.first_step,
               "loop_steps": self.steps}
        if self.snapshot_clock:  # an empty array is no netCDF attribute
            out["snapshot_wall_time"] = list(self.snapshot_clock)
            out["snapshot_steps"] = list(self.snapshot_steps)
            for k, v in self.snapshot_phases.items():
                out[f"snapshot_phase_{k}"] = list(v)
        return out


class TimeLoop:
    """Base of an in-process solver; :meth:`run` is the loop.

    A subclass sets ``pb`` (the Problem), ``progress`` (None or a callable
    ``progress(t, steps)``), ``stats`` (dict of int: the boundary statistics
    ``wall_eq18``, ``wall_extrapolated``, ``free_surface``, ``evaluations``) and
    ``t``, ``steps``, ``dt_min``, ``dt_max``, ``dt_free`` (kept by its step), and
    supplies:

    * ``step(dt_limit) -> dt``: one step of at most ``dt_limit`` from ``self.t``;
      it advances ``t``, ``steps``, ``dt_min``, ``dt_max`` and sets ``dt_free``,
      the step stability would allow (for the collapse check);
    * ``check(t)``: raises :class:`Diverged` naming what went wrong;
    * ``snapshot()``: x, z, u, w, p, rho as new float64 arrays in the problem's order;
    * ``sample_probes()``: (u, w, eta, flag) at the probes (:func:`sample_probes`);
    * ``host_fields()`` / ``load_fields(fields)``: x, z, u, w, rho as float64 host
      arrays in the problem's order, the state a checkpoint holds;
    * ``phase_times()`` / ``load_phase_times(d)``: the wall seconds per phase;
    * optionally ``extra_fields()`` / ``load_extra_fields(d)``: further per-particle
      state a checkpoint must carry for a resumed run to go on as the straight one
      (the free-surface flags under their hysteresis, ``free_surface``), float64 arrays
      in the problem's order (names in :data:`harness.checkpoint.EXTRA_FIELDS`);
    * optionally ``extra_attrs()`` (more Dataset attributes) and ``counters``
      (names of further integer attributes a checkpoint carries, in ``stats``).
    """

    counters: tuple[str, ...] = ()
    #: the last run's loop times (:class:`LoopTimes`)
    loop_times: LoopTimes = LoopTimes()

    @property
    def probe_on(self) -> bool:
        return probes_on(self.pb)

    def extra_attrs(self) -> dict:
        return {}

    def extra_fields(self) -> dict[str, np.ndarray]:
        return {}

    def load_extra_fields(self, fields: dict[str, np.ndarray]) -> None:
        pass

    # -- checkpoints ----------------------------------------------------------
    def save_state(self, rec: Record, wall: float):
        """The run so far as a :class:`harness.checkpoint.RunState` (problem order)."""
        from harness.checkpoint import RunState

        stats = {**self.stats, **{k: int(getattr(self, k)) for k in self.counters}}
        return RunState(t=self.t, steps=self.steps,
                        fields={**self.host_fields(), **self.extra_fields()},
                        snapshot_times=list(rec.snapshot_times),
                        snapshots=list(rec.snapshots), probe_times=list(rec.sample_times),
                        probe_samples=list(rec.samples), dt_min=self.dt_min,
                        dt_max=self.dt_max, phase_times=dict(self.phase_times()),
                        stats=stats, wall_time=wall)

    def restore(self, st) -> Record:
        """Continue from a :class:`harness.checkpoint.RunState`; what it had taken."""
        self.load_fields({k: np.asarray(v, float) for k, v in st.fields.items()
                          if k not in EXTRA_FIELDS})
        self.load_extra_fields({k: np.asarray(v, float) for k, v in st.fields.items()
                                if k in EXTRA_FIELDS})
        self.t, self.steps = float(st.t), int(st.steps)
        self.dt_min, self.dt_max = st.dt_min, st.dt_max
        self.load_phase_times({k: float(st.phase_times.get(k, 0.0))
                               for k in self.phase_times()})
        self.stats.update({k: int(v) for k, v in st.stats.items() if k in self.stats})
        for k in self.counters:
            setattr(self, k, int(st.stats.get(k, 0)))
        return Record(list(st.snapshots), list(st.snapshot_times), list(st.probe_samples),
                      list(st.probe_times))

    # -- the whole run --------------------------------------------------------
    def run(self) -> xr.Dataset:
        pb = self.pb
        spec = pb.spec
        out_times = list(spec.output_times)
        rec = Record()
        self.t = t = 0.0
        eps = 1e-12 * max(1.0, spec.t_end)
        interval = pb.probe_interval
        probe_on = probes_on(pb)
        n_samples = int(math.floor(spec.t_end / interval + 1e-9)) + 1 if probe_on else 0
        k_sample = 0
        resume = pb.resume
        wall0, last_save = (resume.wall_time if resume is not None else 0.0), time.perf_counter()
        started = last_save
        if resume is not None:  # the state, snapshots and samples of the stopped run
            rec = self.restore(resume)
            t = self.t
            out_times = [v for v in out_times if v > t + eps]
            k_sample = len(rec.sample_times) if probe_on else 0
        else:
            if out_times and out_times[0] <= eps:
                rec.snapshots.append(self.snapshot())
                rec.snapshot_times.append(out_times.pop(0))
            if n_samples:
                rec.samples.append(self.sample_probes())
                rec.sample_times.append(0.0)
                k_sample = 1
        max_steps = int(spec.scheme_params.get("max_steps", 0))
        with StopGuard() as guard:
            return self._loop(guard, rec, t, out_times, k_sample, n_samples, eps, max_steps,
                              wall0, started, last_save)

    def _loop(self, guard, rec, t, out_times, k_sample, n_samples, eps, max_steps,
              wall0, started, last_save) -> xr.Dataset:
        """The step loop of :meth:`run`, under ``guard``: a Ctrl-C (or SIGTERM) stops it
        with a checkpoint save that further signals cannot interrupt."""
        pb = self.pb
        spec = pb.spec
        interval = pb.probe_interval
        probe_on = probes_on(pb)
        resume, ckpt = pb.resume, pb.checkpoint
        status, reason, t_fail = "ok", "", math.nan
        saved_steps = -1
        # the loop's wall time, and its first step's apart: the first step allocates the
        # neighbour table and makes the first cell search, a cost per run, not per step
        loop0, steps0, first = time.perf_counter(), self.steps, math.nan
        # the clock at each snapshot (LoopTimes): the ones taken before the loop are at
        # its start (t = 0) or inherited from a stopped run (unknown)
        inherited = resume is not None
        clock = [math.nan if inherited else 0.0] * len(rec.snapshot_times)
        steps_at = [-1 if inherited else self.steps] * len(rec.snapshot_times)
        phases = {k: [math.nan if inherited else float(v)] * len(rec.snapshot_times)
                  for k, v in self.phase_times().items()}

        def clock_in() -> None:
            clock.append(time.perf_counter() - loop0)
            steps_at.append(self.steps)
            for k, v in self.phase_times().items():
                phases.setdefault(k, [math.nan] * (len(clock) - 1)).append(float(v))
        try:
            while t < spec.t_end - eps:
                if max_steps and self.steps >= max_steps:
                    # stopped by max_steps: end with a snapshot of the state reached
                    if not rec.snapshot_times or rec.snapshot_times[-1] < t - eps:
                        clock_in()
                        rec.snapshots.append(self.snapshot())
                        rec.snapshot_times.append(t)
                    reason = f"stopped by max_steps = {max_steps} at t = {t:.6g} s"
                    break
                target = out_times[0] if out_times else spec.t_end
                if k_sample < n_samples:
                    # an output time within eps of a probe sample is the same instant:
                    # the step lands on the sample's value (k x interval, which can be
                    # an ulp off the decimal output time), so that the steps, and with
                    # them every result, do not depend on the output times asked for
                    t_sample = k_sample * interval
                    target = t_sample if abs(t_sample - target) <= eps else min(target, t_sample)
                dt = self.step(target - t)
                t = t + dt
                if abs(target - t) <= eps:
                    t = target
                self.t = t
                self.check(t)
                if self.progress is not None:
                    self.progress(t, self.steps)
                if out_times and t >= out_times[0] - eps:
                    clock_in()
                    rec.snapshots.append(self.snapshot())
                    rec.snapshot_times.append(out_times.pop(0))
                if k_sample < n_samples and t >= k_sample * interval - eps:
                    rec.samples.append(self.sample_probes())
                    rec.sample_times.append(k_sample * interval)
                    k_sample += 1
                # the stability limit, not the step actually taken: a step cut short
                # to land on a sample time can be arbitrarily small and is no collapse
                if self.dt_free < 1e-9 * spec.t_end and t < spec.t_end - eps:
                    raise Diverged(t, f"time step collapsed to {self.dt_free:.3g} s")
                if self.steps == steps0 + 1:
                    first = time.perf_counter() - loop0
                if ckpt is not None and time.perf_counter() - last_save >= ckpt.every:
                    now = time.perf_counter()
                    with guard.holding():  # a Ctrl-C now waits for the file
                        ckpt.save(self.save_state(rec, wall0 + now - started))
                        saved_steps = self.steps
                    last_save = time.perf_counter()
                    guard.deliver_pending()
        except Diverged as exc:
            status, reason, t_fail = "diverged", exc.reason, exc.time
            last = self.snapshot()  # the state the divergence was detected in
        except KeyboardInterrupt:  # keep what was done, then stop as asked
            # the guard records every further SIGINT/SIGTERM from the first one on,
            # so a storm of Ctrl-Cs cannot cut this save
            if ckpt is not None and saved_steps != self.steps:
                with guard.holding():
                    ckpt.save(self.save_state(rec, wall0 + time.perf_counter() - started))
            raise
        n_snap = len(rec.snapshot_times)  # a Ctrl-C between a clock and its snapshot
        self.loop_times = LoopTimes(time.perf_counter() - loop0, first, self.steps - steps0,
                                    tuple(clock[:n_snap]), tuple(steps_at[:n_snap]),
                                    {k: tuple(v[:n_snap]) for k, v in phases.items()})
        ds = self.dataset(rec, t, status, reason, t_fail)
        if status == "diverged":
            add_diverged_state(ds, last)
        if resume is not None:
            ds.attrs.update(resumed_from=resume.source, resumed_at=float(resume.t),
                            resumed_steps=int(resume.steps), wall_time_before=wall0)
        if probe_on:
            add_probes(ds, pb, rec.samples, rec.sample_times)
        return ds

    def dataset(self, rec: Record, t: float, status: str, reason: str,
                t_fail: float) -> xr.Dataset:
        """The snapshots on (snapshot_time, particle), ``kind``, and the run's attrs."""
        pb = self.pb
        n = pb.n
        data = {}
        for name in ("x", "z", "u", "w", "p", "rho"):
            arr = (np.stack([s[name] for s in rec.snapshots]) if rec.snapshots
                   else np.zeros((0, n)))
            data[name] = (("snapshot_time", "particle"), arr)
        data["kind"] = (("particle",), np.asarray(pb.kind).astype(np.int8))
        attrs = {
            "status": status,
            "reason": reason,
            "diverged_time": t_fail,
            "t_reached": t,
            "steps": self.steps,
            "dt_min": self.dt_min if self.steps else math.nan,
            "dt_max": self.dt_max if self.steps else math.nan,
            **{f"time_{k}": v for k, v in self.phase_times().items()},
            **self.loop_times.attrs(),
            **self.extra_attrs(),
        }
        ne = self.stats["evaluations"]
        if ne:
            nb = max(int(np.count_nonzero(np.asarray(pb.kind) != FLUID)), 1)
            attrs["wall_eq18_fraction"] = self.stats["wall_eq18"] / (ne * nb)
            attrs["wall_extrapolated_fraction"] = self.stats["wall_extrapolated"] / (ne * nb)
            attrs["free_surface_particles_mean"] = self.stats["free_surface"] / ne
        return xr.Dataset(
            data,
            coords={"snapshot_time": np.asarray(rec.snapshot_times, float),
                    "particle": np.arange(n)},
            attrs=attrs,
        )
