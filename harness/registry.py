"""Backend plugin registry.

A backend is a :class:`Backend` (subclass or instance) registered under the
entry-point group ``sph_harness.backends``, so a separately installed package
can add one::

    [project.entry-points."sph_harness.backends"]
    mysolver = "mypkg.backend:MySolverBackend"

Discovery merges the built-in backends of :data:`BUILTIN_BACKENDS` (each listed
only when its dependency is importable) with the installed entry points. The
result is cached; :func:`refresh` forgets it (after installing a plugin in a
running process, or in tests). A plugin that fails to load, or that is not a
Backend, is reported with a :class:`RuntimeWarning` and skipped; the others
still load.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import importlib.util
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Iterable, Mapping

from .errors import CapabilityError, UnknownBackendError
from .plugins import merge

if TYPE_CHECKING:  # pragma: no cover
    import xarray

__all__ = [
    "BUILTIN_BACKENDS",
    "ENTRY_POINT_GROUP",
    "Backend",
    "BackendInfo",
    "Capabilities",
    "describe_backends",
    "get_backend",
    "list_backends",
    "refresh",
]

ENTRY_POINT_GROUP = "sph_harness.backends"

#: Built-in backends: name -> (module, attribute, dependency that must be importable).
BUILTIN_BACKENDS: dict[str, tuple[str, str, str]] = {
    "numba": ("backends.numba_ref", "NumbaBackend", "numba"),
    "numba_parallel": ("backends.numba_parallel", "NumbaParallelBackend", "numba"),
    "cuda": ("backends.cuda", "CudaBackend", "numba"),
    "dualsphysics": ("backends.dualsphysics", "DualSPHysicsBackend", "xarray"),
}


def _frozen(value: Any) -> frozenset[str]:
    if isinstance(value, str):
        return frozenset({value})
    return frozenset(value)


@dataclass(frozen=True)
class Capabilities:
    """What a backend supports. Any iterable of names is accepted and frozen."""

    cases: frozenset[str] = frozenset()
    schemes: frozenset[str] = frozenset()
    boundaries: frozenset[str] = frozenset()  # "periodic", "dynamic", "piston", ...
    precisions: frozenset[str] = frozenset({"float64"})
    devices: frozenset[str] = frozenset({"cpu"})

    def __post_init__(self) -> None:
        for f in ("cases", "schemes", "boundaries", "precisions", "devices"):
            object.__setattr__(self, f, _frozen(getattr(self, f)))


def _listing(names: Iterable[str]) -> str:
    names = sorted(names)
    return ", ".join(names) if names else "(none)"


class Backend:
    """Base class of a solver backend.

    Subclasses set the class-level metadata and implement :meth:`run`. The
    harness calls :meth:`check` before any work and :meth:`run` with a fully
    built problem; a backend returns the result schema of ``docs/backends.md`` and does
    no file I/O unless it wraps an external program.
    """

    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    description: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = Capabilities()
    #: whether run() honours ``problem.resume`` and ``problem.checkpoint``
    #: (:mod:`harness.checkpoint`); the harness neither saves nor resumes otherwise
    resumable: ClassVar[bool] = False

    def available(self) -> tuple[bool, str]:
        """``(True, "")`` when usable here, else ``(False, reason)``."""
        return True, ""

    def run(self, problem: Any) -> "xarray.Dataset":
        """Run one simulation and return its Dataset. Abstract."""
        raise NotImplementedError(
            f"backend '{self.name or type(self).__name__}' does not implement run()"
        )

    def check(self, spec: Any) -> None:
        """Refuse, with one clear line, a spec this backend cannot run.

        Checks ``spec.case`` and ``spec.scheme`` against the declared
        capabilities, and ``spec.scheme_params["precision"]`` /
        ``["device"]`` when those keys exist.
        """
        caps = self.capabilities
        who = f"backend '{self.name or type(self).__name__}'"
        if spec.case not in caps.cases:
            raise CapabilityError(
                f"{who} does not support case '{spec.case}'; supported cases: "
                f"{_listing(caps.cases)}"
            )
        if spec.scheme not in caps.schemes:
            raise CapabilityError(
                f"{who} does not support scheme '{spec.scheme}'; supported schemes: "
                f"{_listing(caps.schemes)}"
            )
        params: Mapping[str, Any] = getattr(spec, "scheme_params", None) or {}
        for key, allowed in (("precision", caps.precisions), ("device", caps.devices)):
            if key in params:
                value = params.get(key)
                if value not in allowed:
                    raise CapabilityError(
                        f"{who} does not support {key} '{value}'; supported {key}s: "
                        f"{_listing(allowed)}"
                    )

    def __repr__(self) -> str:
        return f"<{type(self).__name__} name={self.name!r} version={self.version!r}>"


@dataclass(frozen=True)
class BackendInfo:
    """One line of the ``sph-harness backends`` listing."""

    name: str
    version: str
    available: bool
    reason: str
    capabilities: Capabilities = field(default_factory=Capabilities)
    description: str = ""


# --------------------------------------------------------------------------
# discovery
# --------------------------------------------------------------------------

def _warn(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def _dependency_importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # missing parent package, bad name
        return False


def _load_builtin(module: str, attr: str) -> Any:
    return getattr(importlib.import_module(module), attr)


def _candidates(
    entrypoints: Iterable[importlib.metadata.EntryPoint],
    builtins: Mapping[str, tuple[str, str, str]],
) -> list[tuple[str, str, Any]]:
    """Load every candidate; return (name, where, loaded object) in order."""
    found: list[tuple[str, str, Any]] = []
    for name, (module, attr, dependency) in builtins.items():
        if not _dependency_importable(dependency):
            continue
        where = f"{module}:{attr}"
        try:
            found.append((name, where, _load_builtin(module, attr)))
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the rest
            _warn(f"built-in backend '{name}' ({where}) failed to load: "
                  f"{type(exc).__name__}: {exc}")
    for ep in sorted(entrypoints, key=lambda e: (e.name, e.value)):
        try:
            found.append((ep.name, ep.value, ep.load()))
        except Exception as exc:  # noqa: BLE001
            _warn(f"backend plugin '{ep.name}' ({ep.value}) failed to load: "
                  f"{type(exc).__name__}: {exc}")
    return found


def _instantiate(name: str, where: str, obj: Any) -> Backend | None:
    if isinstance(obj, type) and issubclass(obj, Backend):
        try:
            backend = obj()
        except Exception as exc:  # noqa: BLE001
            _warn(f"backend plugin '{name}' ({where}) could not be created: "
                  f"{type(exc).__name__}: {exc}")
            return None
        if not backend.name:
            backend.name = name  # an instance attribute; the class is untouched
    elif isinstance(obj, Backend):
        backend = obj  # a plugin's own instance is never modified
    else:
        _warn(f"backend plugin '{name}' ({where}) is not a harness.registry.Backend "
              f"subclass or instance (got {type(obj).__name__}); skipped")
        return None
    if backend.name and backend.name != name:
        _warn(f"backend plugin '{name}' ({where}) declares name '{backend.name}'; "
              f"it is registered as '{name}'")
    return backend


def _build(
    entrypoints: Iterable[importlib.metadata.EntryPoint],
    builtins: Mapping[str, tuple[str, str, str]] | None = None,
) -> dict[str, Backend]:
    """Build the name -> backend map from entry points and built-ins.

    Built-ins come first; a name met again keeps its first object, silently
    when the second points to the same object (the package's own entry point
    for a built-in, or a package found twice on the path), with a warning when
    it points to a different one.
    """
    if builtins is None:
        builtins = BUILTIN_BACKENDS
    return merge(_candidates(entrypoints, builtins), _instantiate, "backend", _warn)


def _entry_points() -> tuple[importlib.metadata.EntryPoint, ...]:
    return tuple(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))


@functools.lru_cache(maxsize=1)
def _cached_backends() -> dict[str, Backend]:
    return _build(_entry_points(), BUILTIN_BACKENDS)


def list_backends() -> dict[str, Backend]:
    """Installed backends by name (cached; see :func:`refresh`)."""
    return dict(_cached_backends())


def refresh() -> None:
    """Forget the cached discovery; the next call looks again."""
    _cached_backends.cache_clear()


def get_backend(name: str) -> Backend:
    """The backend called ``name``; :class:`UnknownBackendError` if none is."""
    backends = list_backends()
    try:
        return backends[name]
    except KeyError:
        raise UnknownBackendError(
            f"unknown backend '{name}'; installed: {_listing(backends)}"
        ) from None


def describe_backends() -> list[BackendInfo]:
    """One :class:`BackendInfo` per installed backend, sorted by name."""
    infos = []
    for name, backend in list_backends().items():
        try:
            ok, reason = backend.available()
            ok, reason = bool(ok), str(reason)
        except Exception as exc:  # noqa: BLE001 - a listing must not crash
            ok, reason = False, f"available() raised {type(exc).__name__}: {exc}"
        infos.append(BackendInfo(
            name=name,
            version=str(backend.version),
            available=ok,
            reason=reason,
            capabilities=backend.capabilities,
            description=backend.description,
        ))
    return infos
