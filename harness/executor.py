"""Executors: one way to run many runs, with a cache that resumes interrupted sweeps.

Every study (``verify``), comparison (``compare``) and nightly suite hands its runs
to :func:`run_many`, which

1. validates every run before any work (backend known and available, the options its
   label gives, capabilities, the case can build the particles): bad input is a :class:`~harness.errors.HarnessError`
   and nothing has run;
2. looks each run up in the cache (:mod:`harness.runcache`: run keys, index, run
   files) and loads the finished ones instead of running them again;
3. hands the missing ones to an :class:`Executor` and yields their results as they
   complete, each already written (atomically) to its run file.

Executors
    :class:`InProcessExecutor` (the default: one run after the other in this
    process, with progress bars), :class:`ProcessPoolExecutor` (``--jobs N``: a
    local pool of N worker processes started with the ``spawn`` method, so it is
    safe with numba and threads), :class:`DaskExecutor` (``--dask ADDRESS`` or
    ``--dask local``: a Dask distributed cluster; install ``sph-harness[dask]``).
    :func:`make_executor` picks one from the command-line options.

Cache and resume
    An interrupted sweep restarts with the runs it has and reruns only the missing
    ones; a changed parameter (another spec hash) or backend version reruns only
    what changed; a ``failed`` run (a backend error, a worker that died) is recorded
    in its file and retried by the next sweep. ``cache=False`` (``--no-cache``)
    reruns everything; ``cache="only"`` (``--cached-only``) runs nothing: it loads
    what is stored and, when a run is missing, raises
    :class:`~harness.errors.MissingRunsError` naming the missing runs (to check that
    a folder holds a sweep without starting hours of runs by mistake; ``compare``
    instead tabulates the stored part of a sweep still going and lists the rest, and
    raises only when none is stored: :func:`missing_runs`). Each run is computed
    under a lock on its key (:class:`~harness.runcache.RunLock`), so two sweeps into
    one folder never compute the same run: the second waits and loads the result.

Running on a Slurm cluster (dask-jobqueue)
    Start a scheduler with workers from Slurm jobs and point ``--dask`` at it; the
    run folder (``--out``) must be on a file system that the workers share, and the
    workers must have the same sph-harness and backend versions installed (a
    worker whose versions differ records its run as ``failed`` and says so)::

        # pip install 'sph-harness[dask]' dask-jobqueue     (on the login node)
        from dask_jobqueue import SLURMCluster
        cluster = SLURMCluster(queue="compute", cores=1, processes=1, memory="4GB",
                               walltime="04:00:00", job_extra_directives=["--exclusive"])
        cluster.scale(jobs=32)          # 32 Slurm jobs, one single-threaded worker each
        print(cluster.scheduler_address)   # tcp://10.0.0.5:8786

        $ sph-harness compare wavemaker --variants table3 --dp 0.04,0.02,0.01 \\
              --dask tcp://10.0.0.5:8786 --out /scratch/$USER/table3

    or from Python: ``harness.compare(..., executor=DaskExecutor(cluster))``.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import sys
import time
import traceback
from concurrent import futures as _cf
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence

from .cases import get_case
from .errors import HarnessError, MissingRunsError, SpecError
from .registry import canonical_label, get_backend
from .runcache import (COMPLETE_STATUSES, INDEX_DIR, RunKey, RunLock, Task, as_task,
                       failed_result, find_cached, is_stored, run_key, source_fingerprint,
                       store_run, write_index)
from .runner import RunResult, run_spec

__all__ = [
    "COMPLETE_STATUSES",
    "DaskExecutor",
    "Executor",
    "INDEX_DIR",
    "InProcessExecutor",
    "ProcessPoolExecutor",
    "RunKey",
    "Task",
    "execute_task",
    "find_cached",
    "iter_runs",
    "make_executor",
    "missing_runs",
    "run_key",
    "run_many",
    "source_fingerprint",
    "validate",
]


# --------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------

def execute_task(task: Task, out_dir: str | None = None,
                 progress: Callable[[float, int], None] | None = None) -> RunResult:
    """Run one task (in this process) and store it: what every executor's worker calls.

    With ``out_dir`` the run's key is locked first (:class:`~harness.runcache.RunLock`):
    when another process (a second sweep into the same folder) is computing the same
    run, this one waits for it and loads its result instead of computing it again.
    A backend error is already recorded by :func:`~harness.runner.run_spec`; any
    other error of this run (and a worker whose versions differ from the key) is
    recorded as ``failed`` here, so one bad run never stops the others.
    """
    task = task.keyed()
    if out_dir is None:
        return _run_task(task, None, progress)
    claim = _claim(task, out_dir, wait=True)
    return _finish(task, out_dir, claim, lambda: progress)


def _claim(task: Task, out_dir, wait: bool) -> tuple[RunLock, float | None] | None:
    """Lock ``task``'s key under ``out_dir``: (the lock, when waiting for it began or
    None); None when another process holds it and ``wait`` is false."""
    lock = RunLock(out_dir, task.key)
    if lock.acquire():
        return lock, None
    if not wait:
        return None
    since = time.time()
    holder = lock.holder()
    print(f"sph-harness: {task.spec.case} dp={task.spec.dp:g} on {task.backend} is running "
          f"elsewhere ({holder or 'another process'}); waiting for its result",
          file=sys.stderr, flush=True)
    lock.acquire(blocking=True)
    return lock, since


def _finish(task: Task, out_dir, claim, progress) -> RunResult:
    """With the key locked: the result another process just stored, else the run."""
    lock, waited_since = claim
    try:
        after = task.stored_after
        if waited_since is not None:
            after = waited_since if after is None else min(after, waited_since)
        if after is not None:
            res = find_cached(task, out_dir)
            if res is not None and (after <= 0 or _stored_since(res.path, after)):
                return res
        return _run_task(task, out_dir, progress())
    finally:
        lock.release()


def _stored_since(path, since: float) -> bool:
    try:  # written atomically: its mtime is when the whole file was there (a coarse
        # file-system clock can only make it look older: then it is run again)
        return Path(path).stat().st_mtime >= since
    except OSError:
        return False


def _run_task(task: Task, out_dir: str | None,
              progress: Callable[[float, int], None] | None) -> RunResult:
    key = task.key
    try:
        mine = run_key(task.spec, task.backend, key.source)
        if (mine.backend_version, mine.harness_version) != (key.backend_version,
                                                            key.harness_version):
            raise HarnessError(
                f"worker environment differs from the submitter's: backend "
                f"{task.backend} {mine.backend_version} / harness {mine.harness_version} "
                f"here, {key.backend_version} / {key.harness_version} expected")
        ckpt = (None if out_dir is None
                else Path(out_dir) / "checkpoints" / f"{key.id}.ckpt.nc")
        res = run_spec(task.spec, task.backend, None, progress=progress, checkpoint_path=ckpt)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
        return failed_result(task, reason, out_dir, traceback.format_exc())
    res.tree.attrs["run_key"] = key.id
    res.tree.attrs["source_fingerprint"] = key.source
    res.tree.attrs["computed_by"] = f"{socket.gethostname()} {os.getpid()}"
    if out_dir is not None:
        out = Path(out_dir)
        res.path = store_run(res.tree, task, out)
        write_index(out, key, res.path, res.status, res.reason, res.norms)
    return res


# --------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------

class Executor(Protocol):
    """Runs tasks and yields their results in the order they complete."""

    def map(self, tasks: Iterable[Task], out_dir=None,
            progress_factory=None) -> Iterator[RunResult]: ...

    def close(self) -> None: ...


class _Closing:
    """Context-manager support shared by the executors: ``with`` closes them."""

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InProcessExecutor(_Closing):
    """One run after the other in this process (the default; shows progress bars)."""

    name = "in-process"

    def map(self, tasks, out_dir=None, progress_factory=None):
        out = None if out_dir is None else str(out_dir)
        later = []  # runs another process is computing: first do the others
        for task in tasks:
            task = task.keyed()
            if out is None:
                yield self._one(task, None, None, progress_factory)
                continue
            claim = _claim(task, out, wait=False)
            if claim is None:
                later.append(task)
            else:
                yield self._one(task, out, claim, progress_factory)
        for task in later:
            yield self._one(task, out, _claim(task, out, wait=True), progress_factory)

    @staticmethod
    def _one(task, out, claim, progress_factory):
        bars = []

        def progress():
            if progress_factory:
                bars.append(progress_factory(task.spec))
                return bars[-1]
            return None
        try:
            if claim is None:
                return _run_task(task, None, progress())
            return _finish(task, out, claim, progress)
        finally:
            for bar in bars:
                if bar is not None and hasattr(bar, "close"):
                    bar.close()



#: in a pool worker: whether a run is in progress (what SIGTERM then does)
_IN_RUN = False
#: in a pool worker: a SIGTERM already stopped the run (further ones are ignored)
_STOPPING = False


def _worker_init() -> None:  # pragma: no cover - runs in the worker processes
    import signal

    # Ctrl-C goes to the whole process group: let the parent decide, the workers
    # finish or are terminated by the pool's shutdown.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_sigterm)


def _worker_sigterm(signum, frame):  # pragma: no cover - runs in the worker processes
    """SIGTERM (the pool's shutdown after the parent was stopped, or a scheduler):
    a run in progress stops like Ctrl-C, so its loop saves its checkpoint
    (:mod:`harness.checkpoint`) and the next sweep continues it; an idle worker
    just ends."""
    import signal

    global _STOPPING
    if _STOPPING:  # a stop is under way: a second SIGTERM must not cut its save
        return
    if _IN_RUN:  # once (the run's loop also holds further signals while it saves)
        _STOPPING = True
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)


def _pool_task(task: Task, out_dir: str | None) -> RunResult:  # pragma: no cover - worker
    """:func:`execute_task` in a pool worker, marked as in progress for SIGTERM."""
    global _IN_RUN
    _IN_RUN = True
    try:
        return execute_task(task, out_dir)
    except KeyboardInterrupt:
        # stopped by SIGTERM, and the run has saved its checkpoint: end this worker
        # now (it ignores further SIGTERMs, so the pool could not stop it otherwise)
        os._exit(143)
    finally:
        _IN_RUN = False


class ProcessPoolExecutor(_Closing):
    """A local pool of ``jobs`` worker processes (spawn start method)."""

    def __init__(self, jobs: int):
        if int(jobs) < 1:
            raise HarnessError(f"'jobs' = {jobs!r} must be a positive integer")
        self.jobs = int(jobs)
        self.name = f"process pool ({self.jobs} workers)"

    def map(self, tasks, out_dir=None, progress_factory=None):
        import multiprocessing

        tasks = list(tasks)
        if not tasks:
            return
        out = None if out_dir is None else str(out_dir)
        pool = _cf.ProcessPoolExecutor(max_workers=min(self.jobs, len(tasks)),
                                       mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_worker_init)
        ok = False
        try:
            pending = {pool.submit(_pool_task, t, out): t for t in tasks}
            for fut in _cf.as_completed(pending):
                task = pending[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker: record, go on
                    res = failed_result(task, f"worker failed: {type(exc).__name__}: {exc}",
                                        out_dir)
                yield res
            ok = True
        finally:
            if not ok:  # interrupted: stop the workers now, do not wait for their runs
                for proc in list(getattr(pool, "_processes", {}).values()):
                    try:
                        proc.terminate()
                    except Exception:  # noqa: BLE001
                        pass
            pool.shutdown(wait=True, cancel_futures=True)



class DaskExecutor(_Closing):
    """Runs on a Dask distributed cluster.

    ``address`` is a scheduler address (``tcp://host:8786``), ``"local"`` (a
    :class:`distributed.LocalCluster` of ``n_workers`` single-threaded worker
    processes, started here and closed by :meth:`close`), or an existing
    ``distributed.Client`` or cluster object (e.g. a dask-jobqueue ``SLURMCluster``).
    """

    def __init__(self, address: Any = "local", n_workers: int | None = None):
        try:
            import distributed
        except ImportError:
            raise HarnessError("--dask needs dask and distributed: "
                               "pip install 'sph-harness[dask]'") from None
        self._owned: list[Any] = []
        if isinstance(address, distributed.Client):
            self.client = address
        elif isinstance(address, str) and address == "local":
            cluster = distributed.LocalCluster(
                n_workers=n_workers or max(1, os.cpu_count() or 1), threads_per_worker=1,
                processes=True, dashboard_address=None)
            self.client = distributed.Client(cluster)
            self._owned = [self.client, cluster]
        elif isinstance(address, str):
            try:
                self.client = distributed.Client(address, timeout="30s")
            except Exception as exc:  # noqa: BLE001
                raise HarnessError(f"cannot connect to the Dask scheduler at {address!r}: "
                                   f"{type(exc).__name__}: {exc}".splitlines()[0]) from None
            self._owned = [self.client]
        else:  # a cluster object (LocalCluster, SLURMCluster, ...)
            self.client = distributed.Client(address)
            self._owned = [self.client]
        self.name = f"dask ({self.client.scheduler.address})"

    def map(self, tasks, out_dir=None, progress_factory=None):
        import uuid

        import distributed

        tasks = list(tasks)
        if not tasks:
            return
        out = None if out_dir is None else str(out_dir)
        futs = {}
        for t in tasks:
            f = self.client.submit(execute_task, t, out, pure=False,
                                   key=f"sph-run-{t.key.id if t.key else ''}-{uuid.uuid4().hex[:8]}")
            futs[f] = t
        done = False
        try:
            for fut in distributed.as_completed(list(futs)):
                task = futs[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker: record, go on
                    res = failed_result(task, f"dask task failed: {type(exc).__name__}: {exc}",
                                        out_dir)
                fut.release()
                yield res
            done = True
        finally:
            if not done:
                self.client.cancel(list(futs))

    def close(self) -> None:
        for obj in self._owned:
            try:
                obj.close()
            except Exception:  # noqa: BLE001
                pass
        self._owned = []



def make_executor(jobs: int | None = None, dask: str | None = None) -> Executor:
    """The executor the command-line options ``--jobs`` / ``--dask`` ask for."""
    if dask:
        return DaskExecutor(dask, n_workers=jobs if jobs and jobs > 1 else None)
    if jobs is not None and int(jobs) > 1:
        return ProcessPoolExecutor(int(jobs))
    if jobs is not None and int(jobs) < 1:
        raise HarnessError(f"'--jobs' = {jobs} must be a positive integer")
    return InProcessExecutor()


# --------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------

def validate(tasks: Sequence[Task], build: bool = True) -> None:
    """Refuse bad input before any work: backend known and available, capabilities,
    and (``build``) that the case can build the particles of every spec."""
    checked: set[str] = set()
    for t in tasks:
        be = get_backend(t.backend)
        if t.backend not in checked:
            ok, why = be.available()
            if not ok:
                raise HarnessError(f"backend '{t.backend}' is not available here: {why}")
            checked.add(t.backend)
        be.check(t.spec)
    if not build:
        return
    built: set[str] = set()
    for t in tasks:
        h = t.spec.content_hash()
        if h not in built:
            get_case(t.spec.case).build(t.spec)  # raises SpecError for an impossible state
            built.add(h)


def iter_runs(tasks: Iterable, out_dir=None, *, executor: Executor | None = None,
              cache: bool | str = True, source: str = "", progress_factory=None,
              on_run: Callable[[RunResult], None] | None = None) -> Iterator[RunResult]:
    """Yield one result per distinct task: cached ones first, then as they complete.

    ``tasks`` are :class:`Task` objects or ``(spec, backend)`` pairs. Without an
    ``out_dir`` nothing is cached or written. ``cache`` is True (load what is stored,
    run the rest), False (run everything) or ``"only"`` (run nothing; a missing run
    raises :class:`~harness.errors.MissingRunsError`). Every task is validated before the
    first result is yielded (the runs to do also by building their particles).
    """
    keyed: list[Task] = []
    seen: set[str] = set()
    for t in tasks:
        t = as_task(t).keyed(source)
        if t.key.id not in seen:
            seen.add(t.key.id)
            keyed.append(t)
    validate(keyed, build=False)
    if cache not in (True, False, "only"):
        raise SpecError(f"cache must be True, False or 'only', got {cache!r}")
    cached, todo = [], []
    for t in keyed:
        looked = time.time()
        res = find_cached(t, out_dir) if (cache and out_dir is not None) else None
        if res is not None:
            cached.append(res)
        else:  # one that a concurrent sweep stores meanwhile is reused (RunLock)
            todo.append(dataclasses.replace(t, stored_after=0.0 if cache else looked))
    if cache == "only" and todo:
        raise MissingRunsError(todo, len(keyed), out_dir)
    validate(todo)
    for res in cached:
        if on_run:
            on_run(res)
        yield res
    if not todo:
        return
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    ex = executor or InProcessExecutor()
    for res in ex.map(todo, out_dir, progress_factory):
        if on_run:
            on_run(res)
        yield res


def missing_runs(tasks: Iterable, out_dir=None, source: str = "") -> list[Task]:
    """The distinct tasks with no finished run stored under ``out_dir`` (all of them
    without one), told from the files' attributes: nothing is loaded or run."""
    out, seen = [], set()
    for t in tasks:
        t = as_task(t).keyed(source)
        if t.key.id in seen:
            continue
        seen.add(t.key.id)
        if out_dir is None or not is_stored(t, out_dir):
            out.append(t)
    return out


def run_many(tasks: Iterable, out_dir=None, *, executor: Executor | None = None,
             cache: bool | str = True, source: str = "", progress_factory=None,
             on_run: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run (or load) every task; the results in the order of ``tasks``."""
    tasks = [as_task(t) for t in tasks]
    by_key: dict[tuple[str, str], RunResult] = {}
    for res in iter_runs(tasks, out_dir, executor=executor, cache=cache, source=source,
                         progress_factory=progress_factory, on_run=on_run):
        by_key[(res.spec.content_hash(), canonical_label(res.backend))] = res
    # a task's label may be spelt otherwise (options in another order): canonical form
    return [by_key[(t.spec.content_hash(), canonical_label(t.backend))] for t in tasks]
