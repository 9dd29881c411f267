"""The run cache: what identifies a run's result, and where a finished run is found.

A run is identified by its :class:`RunKey`: the spec's content hash
(:meth:`~harness.spec.RunSpec.content_hash`), the backend label (its name, and the
options a label gives, in canonical form: :func:`harness.registry.canonical_label`;
``numba`` alone for the reference) and version, and the harness version (plus, for
nightly suites, a fingerprint of the code that produces a run's result,
:func:`source_fingerprint`). The run file records all of them in its
attributes (``spec_hash``, ``backend`` (the name), ``backend_label``,
``backend_options``, ``backend_version``, ``harness_version``, ``run_key``,
``source_fingerprint``), and a small JSON index entry per key
(``<out>/.sph-index/<key>.json``, written atomically, one file per key so concurrent
writers never collide) points to the file. A run counts as done only when its file
opens as an sph-harness run whose attributes match the key and whose status is
``ok`` or ``diverged`` (:func:`find_cached`) -- never because a file or folder
exists. A ``failed`` run is recorded in its file but never replaces a completed
run's file (it goes to ``..._failed.nc`` beside it). A run being computed holds a
lock on its key (:class:`RunLock`) so a concurrent sweep waits for it. The executors that fill the
cache are in :mod:`harness.executor`.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import importlib.util
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from . import storage
from .atomic import write_text_atomic
from .errors import HarnessError
from .provenance import collect, dist_version
from .registry import canonical_label, get_backend, resolve_options
from .runner import RunResult, final_norms
from .spec import RunSpec

__all__ = [
    "COMPLETE_STATUSES",
    "INDEX_DIR",
    "LOCK_DIR",
    "RESULT_SOURCES",
    "RunKey",
    "RunLock",
    "Task",
    "as_task",
    "expected_path",
    "failed_path",
    "failed_result",
    "find_cached",
    "harness_version",
    "index_path",
    "result_source_files",
    "run_key",
    "source_fingerprint",
    "store_run",
    "write_index",
]

#: statuses of a finished run that the cache keeps (a diverged run is a result);
#: ``failed`` runs are recorded but retried by the next sweep.
COMPLETE_STATUSES = ("ok", "diverged")
INDEX_DIR = ".sph-index"
#: lock files, one per run key: who is computing that run now (:class:`RunLock`)
LOCK_DIR = ".sph-locks"


# --------------------------------------------------------------------------
# run keys
# --------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def harness_version() -> str:
    return dist_version("sph-harness", "0+unknown")


@dataclass(frozen=True)
class RunKey:
    """What identifies one run's result: spec, backend and code versions."""

    spec_hash: str
    #: the backend label in canonical form (``numba``; ``dualsphysics:piston=wavegen``)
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
        # a file written before backend labels has no backend_label: its backend name
        label = get("backend_label") or get("backend")
        if get("spec_hash") != self.spec_hash or label != self.backend:
            return False
        if get("backend_version") != self.backend_version:
            return False
        if get("harness_version") != self.harness_version:
            return False
        return not self.source or get("source_fingerprint") == self.source


def run_key(spec: RunSpec, backend: str, source: str = "") -> RunKey:
    """The key of ``spec`` on the backend ``backend`` names (a label: a name, or
    ``name:key=value:...``; refused, one line, when unknown or its options are bad)."""
    be = get_backend(backend)
    return RunKey(spec.content_hash(), canonical_label(backend), str(be.version),
                  harness_version(), source)


#: The code whose change can change a run's result, the input of
#: :func:`source_fingerprint`: paths from the folder that holds the top-level
#: packages; one ending in "/" stands for every ``*.py`` under that folder. Whatever
#: is not listed (the command line, the API, executors and cache, studies,
#: comparisons, nightly, report, figures, provenance, ...) only orchestrates or
#: presents results: a change to it leaves cached nightly runs valid. A module added
#: to ``harness`` must be classified (tests/test_executor.py checks it).
RESULT_SOURCES: tuple[str, ...] = (
    "backends/",
    "references/",
    "harness/cases/",
    "harness/checkpoint.py",
    "harness/data/variants.toml",
    "harness/metrics.py",
    "harness/params.py",
    "harness/problem.py",
    "harness/resolve.py",
    "harness/runner.py",
    "harness/schemes.py",
    "harness/spec.py",
    "harness/storage.py",
    "harness/variants.py",
)


def _package_dir(name: str) -> Path:
    """The folder of the top-level package ``name`` (found, not imported)."""
    if name == "harness":
        return Path(__file__).resolve().parent
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise HarnessError(f"cannot locate the package '{name}' for the source fingerprint")
    return Path(list(spec.submodule_search_locations)[0]).resolve()


def result_source_files(sources=None) -> list[tuple[str, Path]]:
    """``(name, file)`` of every existing file that :data:`RESULT_SOURCES` (or
    ``sources``) lists, sorted by name (``harness/spec.py``, ``backends/...``)."""
    files: dict[str, Path] = {}
    for entry in RESULT_SOURCES if sources is None else sources:
        top, _, rest = entry.partition("/")
        root = _package_dir(top)
        target = root / rest if rest else root
        if entry.endswith("/"):
            found = sorted(target.rglob("*.py")) if target.is_dir() else []
        else:
            found = [target] if target.is_file() else []
        for f in found:
            files[f.relative_to(root.parent).as_posix()] = f
    return sorted(files.items())


def source_fingerprint(sources=None) -> str:
    """SHA-256 (16 hex digits) of the names and contents of the files that produce a
    run's result (:data:`RESULT_SOURCES`). It changes whenever that code changes,
    even without a version bump; nightly suites key their runs by it."""
    h = hashlib.sha256()
    for name, f in result_source_files(sources):
        h.update(name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One run to do: a spec on a backend, with its cache key (filled in by run_many)."""

    spec: RunSpec
    #: a backend label: a name, or ``name:key=value:...`` with the backend's options
    backend: str = "numba"
    key: RunKey | None = None
    #: reuse a stored result of this key written after this Unix time (0: any) rather
    #: than compute it (set by :func:`harness.executor.iter_runs`: a concurrent sweep's
    #: result); None: only one that another process computed while this one waited
    #: for the run's :class:`RunLock`
    stored_after: float | None = None

    def keyed(self, source: str = "") -> "Task":
        if self.key is not None:
            return self
        return Task(self.spec, self.backend, run_key(self.spec, self.backend, source),
                    self.stored_after)


def as_task(t) -> Task:
    """A :class:`Task`, or a ``(spec, backend)`` pair made one."""
    if isinstance(t, Task):
        return t
    spec, backend = t
    return Task(spec, backend)


# --------------------------------------------------------------------------
# the index and the run files
# --------------------------------------------------------------------------

def index_path(out_dir: Path, key: RunKey) -> Path:
    """The index entry of ``key`` under ``out_dir``."""
    return Path(out_dir) / INDEX_DIR / f"{key.id}.json"


def write_index(out_dir: Path, key: RunKey, path: Path, status: str, reason: str,
                norms: dict[str, float]) -> None:
    """Point the index entry of ``key`` at the run file ``path`` (atomically)."""
    try:
        rel = os.path.relpath(path, out_dir)
    except ValueError:
        rel = str(path)
    entry = {
        "key": key.id, **key.as_dict(), "path": rel, "status": status, "reason": reason,
        "written": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        "norms": {k: (v if math.isfinite(v) else None) for k, v in norms.items()},
    }
    write_text_atomic(index_path(out_dir, key), json.dumps(entry, indent=1, sort_keys=True))


def peek_attrs(path: Path) -> dict[str, Any] | None:
    """The global attributes of a netCDF file, or None when it cannot be read."""
    try:
        import netCDF4

        with netCDF4.Dataset(path, mode="r") as nc:
            return {name: nc.getncattr(name) for name in nc.ncattrs()}
    except Exception:  # noqa: BLE001 - missing, truncated, not netCDF: not a cached run
        return None


def is_complete(attrs: dict[str, Any] | None, key: RunKey) -> bool:
    """Whether a file's attributes are those of a finished run of ``key``."""
    return (attrs is not None and str(attrs.get(storage.KIND_ATTR, "")) == "run"
            and str(attrs.get("status", "")) in COMPLETE_STATUSES and key.matches(attrs))


def expected_path(out_dir, spec: RunSpec, backend: str) -> Path:
    """The usual run file of ``spec`` on ``backend`` (a label) under ``out_dir``."""
    return storage.run_path(out_dir, spec.case, spec.scheme, spec.dp, canonical_label(backend),
                            spec.content_hash())


def failed_path(path: Path) -> Path:
    """Where a failed run goes when ``path`` holds a completed one."""
    return path.with_name(path.stem + "_failed.nc")


def _candidates(task: Task, out_dir: Path) -> tuple[RunKey, dict | None, list[Path]]:
    """(the key, its index entry or None, the files that may hold the run: the one the
    index names, then the run's usual file name)."""
    key = task.key or run_key(task.spec, task.backend)
    candidates = []
    try:
        entry = json.loads(index_path(out_dir, key).read_text(encoding="utf-8"))
        if entry.get("key") == key.id and entry.get("path"):
            candidates.append(out_dir / entry["path"])
    except (OSError, ValueError):
        entry = None
    default = expected_path(out_dir, task.spec, task.backend)
    if default not in candidates:
        candidates.append(default)
    return key, entry, candidates


def is_stored(task: Task, out_dir) -> bool:
    """Whether :func:`find_cached` would find a finished run of ``task``, from the
    files' attributes only (nothing is loaded)."""
    key, _, candidates = _candidates(task, Path(out_dir))
    return any(is_complete(a, key) and str(a.get("spec_json", "")) == task.spec.to_json()
               for a in (peek_attrs(p) for p in candidates))


def find_cached(task: Task, out_dir) -> RunResult | None:
    """The finished run of ``task`` stored under ``out_dir``, loaded; None when absent.

    Looks at the file the index names, then at the run's usual file name; a file
    counts only when its attributes match the key and its status is complete.
    """
    out_dir = Path(out_dir)
    key, entry, candidates = _candidates(task, out_dir)
    for path in candidates:
        if not is_complete(peek_attrs(path), key):
            continue
        try:
            tree = storage.open_result(path, "run")
        except HarnessError:
            continue
        if str(tree.attrs.get("spec_json", "")) != task.spec.to_json():
            continue  # a hash collision or a hand-edited file: not this run
        res = RunResult(task.spec, key.backend, tree, path, str(tree.attrs["status"]),
                        str(tree.attrs.get("reason", "")), final_norms(tree), cached=True)
        if entry is None or candidates.index(path) != 0:
            try:  # repair the index (the process died between the two writes)
                write_index(out_dir, key, path, res.status, res.reason, res.norms)
            except OSError:
                pass
        return res
    return None


class RunLock:
    """An exclusive lock on one run key under a run folder, so two sweeps into the same
    ``--out`` never compute the same run at once.

    ``<out>/.sph-locks/<key>.lock`` is locked with ``fcntl.flock``: the lock belongs to
    the open file, so a holder that crashes or is killed releases it at once (the
    file itself stays, empty of meaning; it is never deleted, which would race with
    a waiter). The holder writes ``host pid`` into it for the waiter's message. Where
    there is no ``fcntl`` (Windows) the lock is a no-op.
    """

    def __init__(self, out_dir, key: RunKey):
        self.path = Path(out_dir) / LOCK_DIR / f"{key.id}.lock"
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self, blocking: bool = False) -> bool:
        """Take the lock; False when another process holds it (``blocking``: wait for
        it; a Ctrl-C while waiting raises KeyboardInterrupt as usual)."""
        if self._fd is not None:
            return True
        try:
            import fcntl
        except ImportError:  # pragma: no cover - no flock here: no locking
            self._fd = -1
            return True
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return False
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{_host()} {os.getpid()}\n".encode(), 0)
        except OSError:
            pass
        return True

    def holder(self) -> str:
        """``host pid`` of the process that holds (or last held) the lock, or ""."""
        try:
            return self.path.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError):
            return ""

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None or fd < 0:
            return
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> "RunLock":
        self.acquire(blocking=True)
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _host() -> str:
    import socket

    try:
        return socket.gethostname() or "unknown"
    except OSError:
        return "unknown"


def store_run(tree: xr.DataTree, task: Task, out_dir: Path) -> Path:
    """Write a finished run; a failed one never replaces a completed run's file."""
    path = expected_path(out_dir, task.spec, task.backend)
    status = str(tree.attrs.get("status", ""))
    if status not in COMPLETE_STATUSES:
        attrs = peek_attrs(path) if path.exists() else None
        if attrs is not None and str(attrs.get("status", "")) in COMPLETE_STATUSES:
            path = failed_path(path)
    storage.write_run(tree, path)
    return path


def failed_result(task: Task, reason: str, out_dir=None, tb: str = "") -> RunResult:
    """A ``failed`` run for a task whose run raised or whose worker died; written
    under ``out_dir`` when given (never over a completed run)."""
    spec = task.spec
    key = task.key or run_key(spec, task.backend)
    label = key.backend
    attrs = {
        "title": f"sph-harness run: {spec.case} / {spec.scheme} on {label}",
        "case": spec.case, "scheme": spec.scheme, "variant": spec.variant, "dp": spec.dp,
        "t_end": spec.t_end, "seed": spec.seed, "backend": label.split(":", 1)[0],
        "backend_label": label, "backend_options": _options_json(label, spec),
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
        path = store_run(tree, task, out_dir)
        write_index(out_dir, key, path, "failed", attrs["reason"], {})
    return RunResult(spec, label, tree, path, "failed", attrs["reason"], {})


def _options_json(label: str, spec: RunSpec) -> str:
    """The options of ``label`` for ``spec`` as JSON; "" when they cannot be told here
    (a worker whose backend is missing: the failure's reason says why)."""
    try:
        return json.dumps(resolve_options(label, spec)[1], sort_keys=True)
    except Exception:  # noqa: BLE001 - recording a failure must not fail
        return ""
