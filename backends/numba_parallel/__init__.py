"""``numba_parallel``: the reference's equations on all cores.

The same compiled Python source as the reference (``backends.numba_ref``), built a
second time with ``parallel=True`` (:mod:`backends.numba_ref.compile`): every outer
particle loop is a ``prange`` (the streaming ones, such as the predictor, only where the
threads spin between parallel regions: :func:`threads_spin`), every loop body gathers
from neighbours and writes only its own particle (no write races, no atomics); the
specialised interaction is a ``prange`` over particle ranges, each the serially compiled
specialised loop (:func:`backends.numba_ref.compile.ranges` says why). Particles are
kept sorted by cell (:mod:`.solver`). float64 by default, float32 with ``--set precision=float32``;
the thread count from ``--set threads=N`` (0: ``NUMBA_NUM_THREADS``, all cores).
"""

from __future__ import annotations

import os

import xarray as xr

from backends.numba_ref import NumbaBackend
from harness.registry import Capabilities
from harness.schemes import EXECUTION_DEFAULTS


def choose_wait_policy(load: float, cpus: int, threads: int) -> str:
    """OMP_WAIT_POLICY for GNU OpenMP (numba's usual threading layer here).

    A step has ~40 short parallel regions. Between them libgomp's worker threads
    either spin (its default, ``active``-like) or sleep (``passive``). Measured on a
    2-core machine, Taylor-Green nx = 128, 2 threads: idle, spinning runs a step in
    9.3-10.7 ms and sleeping in 12.0-13.3 ms (each region then waits for a thread to
    wake); with two other solver processes running, spinning takes 44 ms and
    sleeping 28 ms (a spinning thread holds a core another process needs). So spin
    where the threads fit beside the recent load, sleep where they do not.
    """
    return "active" if load + threads <= cpus + 0.25 else "passive"


def running_in_loadavg(text: str) -> int:
    """The number of tasks running or runnable now: the ``R`` of the fourth field
    ``R/T`` of ``/proc/loadavg`` (``"1.95 1.90 2.12 3/127 19806"`` -> 3)."""
    return int(text.split()[3].split("/")[0])


def others_running_now(samples: int = 5, interval: float = 0.01) -> float | None:
    """Tasks other than this one running or runnable now: the median of a few reads of
    ``/proc/loadavg`` (:func:`running_in_loadavg`), less the reader; ``None`` where the
    file is missing (not Linux).

    The 1-minute load average lags: right after two solver processes stop it still reads
    ~2 for a minute or more, and the policy chosen from it on the then idle 2-core machine
    was ``passive``, where ``active`` ran numba_parallel's two threads 1.0-1.6x faster
    (``docs/performance.md``). The count of running tasks says what the cores hold now."""
    import statistics
    import time

    counts = []
    for k in range(samples):
        try:
            with open("/proc/loadavg", encoding="ascii") as f:
                counts.append(running_in_loadavg(f.read()))
        except (OSError, ValueError, IndexError):
            return None
        if k + 1 < samples:
            time.sleep(interval)
    return max(0.0, statistics.median(counts) - 1.0)


#: GOMP_SPINCOUNT set with an ``active`` policy (unless given): libgomp's own figure is
#: about 1e5 spins per ms, so idle threads spin ~30 ms, far longer than the gaps between a
#: step's parallel regions (under a millisecond), then sleep. ``active`` alone means 3e10
#: spins, about five minutes: measured, after numba_parallel's points of a ``perf`` run the
#: idle worker thread kept spinning while DualSPHysics ran as a child process, which then
#: took 3x longer on two threads than on one (``docs/performance.md``)
ACTIVE_SPIN_COUNT = 3_000_000


def threads_spin(env=os.environ) -> bool:
    """Whether the threads spin between parallel regions: every wait policy but
    ``passive`` (numba's other threading layers do not read it). numba_parallel runs its
    streaming loops (``@hot(streaming=True)``) on all threads only where they spin
    (:func:`backends.numba_ref.compile.parallel_kernels`)."""
    return env.get("OMP_WAIT_POLICY", "").strip().lower() != "passive"


def bounded_spin(env) -> dict:
    """The variables to add to ``env`` so that an ``active`` wait policy spins for a
    bounded time (:data:`ACTIVE_SPIN_COUNT`): ``{"GOMP_SPINCOUNT": ...}`` where the
    policy is active and no spin count is given, else nothing."""
    if env.get("OMP_WAIT_POLICY", "").strip().lower() != "active":
        return {}
    if "GOMP_SPINCOUNT" in env:
        return {}
    return {"GOMP_SPINCOUNT": str(ACTIVE_SPIN_COUNT)}


def _set_wait_policy() -> None:
    """Choose the policy once, at import, before any parallel region has run (libgomp
    reads it when it starts), from the tasks running now (:func:`others_running_now`;
    the 1-minute load average where that is not available); an OMP_WAIT_POLICY already
    set is left alone. An ``active`` policy, chosen or given, spins for a bounded time
    (:func:`bounded_spin`) unless GOMP_SPINCOUNT is set."""
    if "OMP_WAIT_POLICY" not in os.environ:
        import numba

        load = others_running_now()
        if load is None:
            try:
                load = os.getloadavg()[0]
            except OSError:
                load = 0.0
        cpus = os.cpu_count() or 1
        os.environ["OMP_WAIT_POLICY"] = choose_wait_policy(
            load, cpus, min(cpus, numba.config.NUMBA_NUM_THREADS))
    os.environ.update(bounded_spin(os.environ))


_set_wait_policy()


class NumbaParallelBackend(NumbaBackend):
    name = "numba_parallel"
    description = ("multi-threaded numba (prange over particles, gather-only), particles "
                   "sorted by cell; float64 or float32")
    capabilities = Capabilities(
        cases=NumbaBackend.capabilities.cases,
        schemes=NumbaBackend.capabilities.schemes,
        boundaries=NumbaBackend.capabilities.boundaries,
        precisions=frozenset({"float64", "float32"}),
        devices=frozenset({"cpu"}),
    )

    def run(self, problem) -> xr.Dataset:
        import numba
        import numpy as np

        from .solver import SortedSimulation

        sp = problem.spec.scheme_params
        threads = int(sp.get("threads", 0)) or numba.config.NUMBA_NUM_THREADS
        threads = min(threads, numba.config.NUMBA_NUM_THREADS)
        dtype = np.float32 if sp.get("precision", "float64") == "float32" else np.float64
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            every = int(sp.get("sort_every", EXECUTION_DEFAULTS["sort_every"]))
            sim = SortedSimulation(problem, problem.progress, sort_every=every, dtype=dtype)
            ds = sim.run()
        finally:
            numba.set_num_threads(before)
        ds.attrs.update(threads=threads, threading_layer=_layer(), sorts=sim.sorts,
                        omp_wait_policy=os.environ.get("OMP_WAIT_POLICY", ""),
                        gomp_spincount=os.environ.get("GOMP_SPINCOUNT", ""),
                        precision=str(np.dtype(dtype)))
        return ds


def _layer() -> str:
    import numba

    try:
        return str(numba.threading_layer())
    except ValueError:  # no parallel region has run yet
        return ""
