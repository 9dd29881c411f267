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

Options. A backend declares its own options (:attr:`Backend.options`, each a
:class:`~harness.params.Param`: an executable's folder, threads, a GPU id) apart from
the scheme's numerical parameters, and is chosen with them by a label
``name:key=value:key=value`` (:mod:`harness.backend_choice`). :func:`get_backend`
takes a label; :func:`resolve_options` gives the backend and every option's value
(typed, defaults filled), which reaches its ``run`` as ``problem.backend_options``;
:func:`canonical_label` writes a label in the one form that identifies a run (run
key, run file name). An option a label leaves out takes the backend's fallback
(:meth:`Backend.option_fallbacks`, e.g. an environment variable), then its default.
"""

from __future__ import annotations

import copy
import functools
import importlib
import importlib.metadata
import importlib.util
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Iterable, Mapping

from .backend_choice import parse as parse_label
from .backend_choice import parse_list
from .errors import CapabilityError, SpecError, UnknownBackendError
from .params import Param
from .plugins import merge

if TYPE_CHECKING:  # pragma: no cover
    import xarray

__all__ = [
    "BUILTIN_BACKENDS",
    "ENTRY_POINT_GROUP",
    "Backend",
    "BackendInfo",
    "Capabilities",
    "TextParam",
    "canonical_label",
    "canonical_labels",
    "describe_backends",
    "format_option",
    "get_backend",
    "list_backends",
    "refresh",
    "resolve_options",
]

ENTRY_POINT_GROUP = "sph_harness.backends"

#: Built-in backends: name -> (module, attribute, dependency that must be importable).
BUILTIN_BACKENDS: dict[str, tuple[str, str, str]] = {
    "numba": ("backends.numba_ref", "NumbaBackend", "numba"),
    "numba_parallel": ("backends.numba_parallel", "NumbaParallelBackend", "numba"),
    "cuda": ("backends.cuda", "CudaBackend", "numba"),
    "dualsphysics": ("backends.dualsphysics", "DualSPHysicsBackend", "xarray"),
    "pysph": ("backends.pysph", "PySPHBackend", "xarray"),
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


@dataclass(frozen=True)
class TextParam(Param):
    """A backend option whose value is free text (a folder, a name): any string; the
    empty string (the usual default) means "not set". In a label it may not hold
    ``,``, ``:`` or ``=`` (:mod:`harness.backend_choice`)."""

    kind: str = "text"

    def range_text(self) -> str:
        return "any text"

    def parse(self, text: str) -> Any:
        return self.validate(text.strip())

    def validate(self, value: Any) -> Any:
        if not isinstance(value, str):
            raise SpecError(f"parameter '{self.name}' = {value!r}: must be text")
        return value


def format_option(value: Any) -> str:
    """An option's typed value as a label writes it: ``true``/``false``, ``4``, ``0.001``
    (``repr`` of a float), text as it is."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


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
    #: the backend's own options (not the scheme's numerical parameters), given in a
    #: label ``name:key=value``; their values reach run() as ``problem.backend_options``
    options: ClassVar[tuple[Param, ...]] = ()
    #: the options a label gave this instance (typed; set by :meth:`configured`)
    _label_options: dict[str, Any] | None = None

    # -- options ----------------------------------------------------------------
    def option_fallbacks(self, spec: Any = None) -> Mapping[str, Any]:
        """Values for the options a label leaves out, before the declared defaults
        (typed, or text that the option's Param parses): e.g. environment variables.
        ``spec`` is the run's spec where there is one. The base class has none."""
        return {}

    def check_options(self, given: Mapping[str, Any], where: str = "") -> dict[str, Any]:
        """``given`` (option name -> text or value) converted and range-checked by the
        declared Params; an unknown name or a bad value is a one-line SpecError that
        names the declared options or the allowed range (``where`` prefixes it)."""
        who = f"backend '{self.name or type(self).__name__}'"
        where = f"{where}: " if where else ""
        declared = {p.name: p for p in self.options}
        unknown = sorted(set(given) - set(declared))
        if unknown:
            names = ", ".join(repr(k) for k in unknown)
            have = (f"its options: {', '.join(declared)}" if declared
                    else "it declares no options")
            raise SpecError(f"{where}{who} has no option {names}; {have}")
        out: dict[str, Any] = {}
        for key, value in given.items():
            p = declared[key]
            try:
                out[key] = p.parse(value) if isinstance(value, str) else p.validate(value)
            except SpecError as exc:  # the Param's own message, said of the option
                text, head = str(exc), f"parameter '{key}'"
                if text.startswith(head):
                    text = text[len(head):]
                raise SpecError(f"{where}{who} option '{key}'{text}") from None
        return out

    def option_values(self, spec: Any = None) -> dict[str, Any]:
        """Every declared option's value for a run of ``spec``: the label's (this
        instance's, :meth:`configured`), else the fallback, else the default."""
        values = {p.name: p.default for p in self.options}
        fallback = dict(self.option_fallbacks(spec) or {})
        if fallback:
            values.update(self.check_options(fallback))
        values.update(self._label_options or {})
        return values

    def configured(self, label_options: Mapping[str, Any]) -> "Backend":
        """A copy of this backend chosen with the options of a label (checked); the
        registered instance is left as it is."""
        typed = self.check_options(dict(label_options))
        new = copy.copy(self)
        new._label_options = {**(self._label_options or {}), **typed}
        return new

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
    #: the backend's declared options (:attr:`Backend.options`)
    options: tuple[Param, ...] = ()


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


def _lookup(name: str) -> Backend:
    backends = list_backends()
    try:
        return backends[name]
    except KeyError:
        raise UnknownBackendError(
            f"unknown backend '{name}'; installed: {_listing(backends)}"
        ) from None


def get_backend(label: str) -> Backend:
    """The backend a label names: ``name`` gives the registered instance,
    ``name:key=value:...`` a copy of it chosen with those options
    (:meth:`Backend.configured`). :class:`UnknownBackendError` for an unknown name, a
    one-line :class:`SpecError` for a malformed label, an option the backend does not
    declare (naming those it does) or a value its Param refuses."""
    choice = parse_label(label)
    be = _lookup(choice.name)
    if not choice.options:
        return be
    try:
        return be.configured(choice.option_dict())
    except SpecError as exc:
        raise SpecError(f"backend label '{choice.label}': {exc}") from None


def resolve_options(label: str, spec: Any = None) -> tuple[Backend, dict[str, Any]]:
    """The backend a label names and every option's value for a run of ``spec``
    (typed; the label's, else the backend's fallback, else the default; an empty dict
    for a backend without options): what the runner hands to ``run`` as
    ``problem.backend_options``."""
    be = get_backend(label)
    try:
        return be, be.option_values(spec)
    except SpecError as exc:
        raise SpecError(f"backend '{be.name}': {exc}") from None


def canonical_label(label: str) -> str:
    """The one spelling of a label that identifies a run: the name alone when no
    option is given (``numba``), else the name and the given options, sorted by key,
    each value written from its typed form (``threads=04`` and ``threads=4`` are one
    run). Options left out are not written, so a label does not change when a
    backend gains an option."""
    choice = parse_label(label)
    if not choice.options:
        return choice.name
    be = get_backend(choice.label)
    given = be._label_options or {}
    return ":".join([choice.name] + [f"{k}={format_option(given[k])}" for k in sorted(given)])


def canonical_labels(backends: str | Iterable[str]) -> list[str]:
    """Backend labels in canonical form (:func:`canonical_label`), in order, each once:
    from a comma-separated string (``"numba,pysph:scheme=edac"``) or a sequence of
    labels. A bad name, option or value is refused here, before any work."""
    text = backends if isinstance(backends, str) else ",".join(str(b) for b in backends)
    out: list[str] = []
    for choice in parse_list(text):
        label = canonical_label(choice.label)
        if label not in out:
            out.append(label)
    return out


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
            options=tuple(backend.options),
        ))
    return infos
