"""Executors: one way to run many runs, with a cache that resumes interrupted sweeps.

Every study (``verify``), comparison (``compare``) and nightly suite hands its runs
to :func:`run_many`, which

1. validates every run before any work (backend known and available, capabilities,
   the case can build the particles): bad input is a :class:`~harness.errors.HarnessError`
   and nothing has run;
2. looks each run up in the cache (below) and loads the finished ones instead of
   running them again;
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
    A run is identified by its :class:`RunKey`: the spec's content hash
    (:meth:`~harness.spec.RunSpec.content_hash`), the backend's name and version and
    the harness version (plus, for nightly suites, a fingerprint of the solver's
    source code, :func:`source_fingerprint`). The run file records all of them in
    its attributes (``spec_hash``, ``backend``, ``backend_version``,
    ``harness_version``, ``run_key``, ``source_fingerprint``), and a small JSON
    index entry per key (``<out>/.sph-index/<key>.json``, written atomically, one
    file per key so concurrent writers never collide) points to the file. A run
    counts as done only when its file opens as an sph-harness run whose attributes
    match the key and whose status is ``ok`` or ``diverged`` -- never because a
    file or folder exists. So an interrupted sweep restarts with the runs it has
    and reruns only the missing ones; a changed parameter (another spec hash) or
    backend version reruns only what changed; a ``failed`` run (a backend error, a
    worker that died) is recorded in its file and retried by the next sweep, and it
    never replaces a completed run's file (it goes to ``..._failed.nc`` beside it).
    ``cache=False`` (``--no-cache``) reruns everything; ``cache="only"``
    (``--cached-only``) runs nothing: it loads what is stored and, when a run is
    missing, raises :class:`~harness.errors.MissingRunsError` naming the missing runs
    (to build a table of the finished runs of a sweep still going, or to check that a
    folder holds a sweep, without starting hours of runs by mistake).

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

import datetime as _dt
import functools
import hashlib
import json
import math
import os
import traceback
from concurrent import futures as _cf
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence

import numpy as np
import xarray as xr

from . import storage
from .errors import HarnessError, MissingRunsError, SpecError
from .runner import RunResult, final_norms, run_spec
from .spec import RunSpec

__all__ = [
    "COMPLETE_STATUSES",
    "DaskExecutor",
    "Executor",
    "InProcessExecutor",
    "ProcessPoolExecutor",
    "RunKey",
    "Task",
    "find_cached",
    "iter_runs",
    "make_executor",
    "run_key",
    "run_many",
    "source_fingerprint",
]

#: statuses of a finished run that the cache keeps (a diverged run is a result);
#: ``failed`` runs are recorded but retried by the next sweep.
COMPLETE_STATUSES = ("ok", "diverged")
INDEX_DIR = ".sph-index"


# --------------------------------------------------------------------------
# run keys
# --------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def harness_version() -> str:
    from .provenance import _dist_version

    return _dist_version("sph-harness", "0+unknown")


@dataclass(frozen=True)
class RunKey:
    """What identifies one run's result: spec, backend and code versions."""

    spec_hash: str
    backend: str
    backend_version: str
    harness_version: str
    #: optional fingerprint of the solver source (nightly suites); "" = not part of the key
    source: str = ""

    @property
    def id(self) -> str:
        text = json.dumps([self.spec_hash, self.backend, self.backend_version,
                           self.harness_version, self.source])
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    def as_dict(self) -> dict[str, str]:
        return {"spec_hash": self.spec_hash, "backend": self.backend,
                "backend_version": self.backend_version,
                "harness_version": self.harness_version, "source": self.source}

    def matches(self, attrs: dict[str, Any]) -> bool:
        """Whether a run file's attributes belong to this key."""
        def get(name):
            v = attrs.get(name, "")
            return v.decode() if isinstance(v, bytes) else str(v)
        if get("spec_hash") != self.spec_hash or get("backend") != self.backend:
            return False
        if get("backend_version") != self.backend_version:
            return False
        if get("harness_version") != self.harness_version:
            return False
        return not self.source or get("source_fingerprint") == self.source


def run_key(spec: RunSpec, backend: str, source: str = "") -> RunKey:
    from .registry import get_backend

    be = get_backend(backend)
    return RunKey(spec.content_hash(), backend, str(be.version), harness_version(), source)


#: harness modules that only orchestrate or present results (a change to them does
#: not change a run's result, so it does not invalidate the nightly cache)
PRESENTATION_MODULES = frozenset({"api.py", "cli.py", "comparison.py", "executor.py",
                                  "figures.py", "nightly.py", "report.py", "study.py"})


def source_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the Python sources that produce a run's result:
    ``backends``, ``references`` and ``harness`` except the modules that only
    orchestrate or present (:data:`PRESENTATION_MODULES`). It changes whenever that
    code changes, even without a version bump; nightly suites key their runs by it."""
    import backends
    import references

    import harness

    h = hashlib.sha256()
    for pkg in (harness, backends, references):
        root = Path(pkg.__file__).resolve().parent
        for f in sorted(root.rglob("*.py")):
            rel = f.relative_to(root)
            if pkg is harness and str(rel) in PRESENTATION_MODULES:
                continue
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(b"\0")
            h.update(f.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One run to do: a spec on a backend, with its cache key (filled in by run_many)."""

    spec: RunSpec
    backend: str = "numba"
    key: RunKey | None = None

    def keyed(self, source: str = "") -> "Task":
        if self.key is not None:
            return self
        return Task(self.spec, self.backend, run_key(self.spec, self.backend, source))


def _as_task(t) -> Task:
    if isinstance(t, Task):
        return t
    spec, backend = t
    return Task(spec, backend)


# --------------------------------------------------------------------------
# the index and the run files
# --------------------------------------------------------------------------

def _write_text_atomic(path: Path, text: str) -> None:
    storage.write_bytes_atomic(path, text)


def _index_path(out_dir: Path, key: RunKey) -> Path:
    return Path(out_dir) / INDEX_DIR / f"{key.id}.json"


def _write_index(out_dir: Path, key: RunKey, path: Path, status: str, reason: str,
                 norms: dict[str, float]) -> None:
    try:
        rel = os.path.relpath(path, out_dir)
    except ValueError:
        rel = str(path)
    entry = {
        "key": key.id, **key.as_dict(), "path": rel, "status": status, "reason": reason,
        "written": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        "norms": {k: (v if math.isfinite(v) else None) for k, v in norms.items()},
    }
    _write_text_atomic(_index_path(out_dir, key), json.dumps(entry, indent=1, sort_keys=True))


def _peek_attrs(path: Path) -> dict[str, Any] | None:
    """The global attributes of a netCDF file, or None when it cannot be read."""
    try:
        import netCDF4

        with netCDF4.Dataset(path, mode="r") as nc:
            return {name: nc.getncattr(name) for name in nc.ncattrs()}
    except Exception:  # noqa: BLE001 - missing, truncated, not netCDF: not a cached run
        return None


def _complete(attrs: dict[str, Any] | None, key: RunKey) -> bool:
    return (attrs is not None and str(attrs.get(storage.KIND_ATTR, "")) == "run"
            and str(attrs.get("status", "")) in COMPLETE_STATUSES and key.matches(attrs))


def expected_path(out_dir, spec: RunSpec, backend: str) -> Path:
    return storage.run_path(out_dir, spec.case, spec.scheme, spec.dp, backend,
                            spec.content_hash())


def failed_path(path: Path) -> Path:
    return path.with_name(path.stem + "_failed.nc")


def find_cached(task: Task, out_dir) -> RunResult | None:
    """The finished run of ``task`` stored under ``out_dir``, loaded; None when absent.

    Looks at the file the index names, then at the run's usual file name; a file
    counts only when its attributes match the key and its status is complete.
    """
    out_dir = Path(out_dir)
    key = task.key or run_key(task.spec, task.backend)
    candidates = []
    ipath = _index_path(out_dir, key)
    try:
        entry = json.loads(ipath.read_text(encoding="utf-8"))
        if entry.get("key") == key.id and entry.get("path"):
            candidates.append(out_dir / entry["path"])
    except (OSError, ValueError):
        entry = None
    default = expected_path(out_dir, task.spec, task.backend)
    if default not in candidates:
        candidates.append(default)
    for path in candidates:
        if not _complete(_peek_attrs(path), key):
            continue
        try:
            tree = storage.open_result(path, "run")
        except HarnessError:
            continue
        if str(tree.attrs.get("spec_json", "")) != task.spec.to_json():
            continue  # a hash collision or a hand-edited file: not this run
        res = RunResult(task.spec, task.backend, tree, path, str(tree.attrs["status"]),
                        str(tree.attrs.get("reason", "")), final_norms(tree), cached=True)
        if entry is None or candidates.index(path) != 0:
            try:  # repair the index (the process died between the two writes)
                _write_index(out_dir, key, path, res.status, res.reason, res.norms)
            except OSError:
                pass
        return res
    return None


def _store(tree: xr.DataTree, task: Task, out_dir: Path) -> Path:
    """Write a finished run; a failed one never replaces a completed run's file."""
    path = expected_path(out_dir, task.spec, task.backend)
    status = str(tree.attrs.get("status", ""))
    if status not in COMPLETE_STATUSES:
        attrs = _peek_attrs(path) if path.exists() else None
        if attrs is not None and str(attrs.get("status", "")) in COMPLETE_STATUSES:
            path = failed_path(path)
    storage.write_run(tree, path)
    return path


def failed_result(task: Task, reason: str, out_dir=None, tb: str = "") -> RunResult:
    """A ``failed`` run for a task whose run raised or whose worker died; written
    under ``out_dir`` when given (never over a completed run)."""
    from .provenance import collect

    spec = task.spec
    key = task.key or run_key(spec, task.backend)
    attrs = {
        "title": f"sph-harness run: {spec.case} / {spec.scheme} on {task.backend}",
        "case": spec.case, "scheme": spec.scheme, "variant": spec.variant, "dp": spec.dp,
        "t_end": spec.t_end, "seed": spec.seed, "backend": task.backend,
        "backend_version": key.backend_version, "status": "failed",
        "reason": " ".join(str(reason).split())[:2000], "traceback": tb[-4000:],
        "spec_hash": spec.content_hash(), "spec_json": spec.to_json(),
        "end_time": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        **collect().as_attrs(),
        "run_key": key.id, "source_fingerprint": key.source,
    }
    ds = xr.Dataset(coords={"snapshot_time": np.zeros(0)}, attrs=attrs)
    tree = xr.DataTree(ds)
    path = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        path = _store(tree, task, out_dir)
        _write_index(out_dir, key, path, "failed", attrs["reason"], {})
    return RunResult(spec, task.backend, tree, path, "failed", attrs["reason"], {})


def execute_task(task: Task, out_dir: str | None = None,
                 progress: Callable[[float, int], None] | None = None) -> RunResult:
    """Run one task (in this process) and store it: what every executor's worker calls.

    A backend error is already recorded by :func:`~harness.runner.run_spec`; any
    other error of this run (and a worker whose versions differ from the key) is
    recorded as ``failed`` here, so one bad run never stops the others.
    """
    task = task.keyed()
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
    if out_dir is not None:
        out = Path(out_dir)
        res.path = _store(res.tree, task, out)
        _write_index(out, key, res.path, res.status, res.reason, res.norms)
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
        for task in tasks:
            progress = progress_factory(task.spec) if progress_factory else None
            try:
                yield execute_task(task, None if out_dir is None else str(out_dir), progress)
            finally:
                if progress is not None and hasattr(progress, "close"):
                    progress.close()



#: in a pool worker: whether a run is in progress (what SIGTERM then does)
_IN_RUN = False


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

    if _IN_RUN:  # once: a second SIGTERM must not cut the checkpoint being written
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
    from .cases import get_case
    from .registry import get_backend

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
        t = _as_task(t).keyed(source)
        if t.key.id not in seen:
            seen.add(t.key.id)
            keyed.append(t)
    validate(keyed, build=False)
    if cache not in (True, False, "only"):
        raise SpecError(f"cache must be True, False or 'only', got {cache!r}")
    cached, todo = [], []
    for t in keyed:
        res = find_cached(t, out_dir) if (cache and out_dir is not None) else None
        (cached if res is not None else todo).append(res if res is not None else t)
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


def run_many(tasks: Iterable, out_dir=None, *, executor: Executor | None = None,
             cache: bool | str = True, source: str = "", progress_factory=None,
             on_run: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run (or load) every task; the results in the order of ``tasks``."""
    tasks = [_as_task(t) for t in tasks]
    by_key: dict[tuple[str, str], RunResult] = {}
    for res in iter_runs(tasks, out_dir, executor=executor, cache=cache, source=source,
                         progress_factory=progress_factory, on_run=on_run):
        by_key[(res.spec.content_hash(), res.backend)] = res
    return [by_key[(t.spec.content_hash(), t.backend)] for t in tasks]
