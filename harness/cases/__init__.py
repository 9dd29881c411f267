"""Verification cases, by name, found like the backends: as plugins.

A case is a :class:`~harness.cases.base.Case` (subclass or instance) registered under
the entry-point group ``sph_harness.cases``, so a separately installed package can
add one::

    [project.entry-points."sph_harness.cases"]
    dam_break = "mypkg.cases:DamBreakCase"

Discovery merges the built-in cases (:data:`BUILTIN_CASES`) with the installed entry
points; the result is cached and :func:`refresh` forgets it. A plugin that fails to
load, or that is not a Case, is reported with a :class:`RuntimeWarning` and skipped.
:func:`get_case` answers an unknown name with the installed ones.
"""

from __future__ import annotations

import functools
import importlib.metadata
import warnings
from typing import Any, Iterable

from ..errors import SpecError
from ..plugins import merge
from .base import Case
from .taylor_green import TaylorGreenCase
from .wavemaker import WavemakerCase

__all__ = ["BUILTIN_CASES", "ENTRY_POINT_GROUP", "Case", "get_case", "list_cases",
           "refresh"]

ENTRY_POINT_GROUP = "sph_harness.cases"

#: The cases that ship with the harness (their entry points in pyproject.toml name the
#: same classes, so an installed copy adds nothing twice).
BUILTIN_CASES: dict[str, type[Case]] = {
    TaylorGreenCase.name: TaylorGreenCase,
    WavemakerCase.name: WavemakerCase,
}


def _warn(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=4)


def _instantiate(name: str, where: str, obj: Any) -> Case | None:
    if isinstance(obj, type) and issubclass(obj, Case):
        try:
            case = obj()
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the rest
            _warn(f"case plugin '{name}' ({where}) could not be created: "
                  f"{type(exc).__name__}: {exc}")
            return None
        if not getattr(case, "name", ""):
            case.name = name  # an instance attribute; the class is untouched
    elif isinstance(obj, Case):
        case = obj  # a plugin's own instance is never modified
        if not getattr(case, "name", ""):
            _warn(f"case plugin '{name}' ({where}) is an instance without a name; skipped")
            return None
    else:
        _warn(f"case plugin '{name}' ({where}) is not a harness.cases.Case subclass or "
              f"instance (got {type(obj).__name__}); skipped")
        return None
    if case.name != name:
        _warn(f"case plugin '{name}' ({where}) declares name '{case.name}'; "
              f"it is registered as '{name}'")
    return case


def _build(entrypoints: Iterable[importlib.metadata.EntryPoint],
           builtins: dict[str, Any]) -> dict[str, Case]:
    """Name -> case from the built-ins, then the entry points (sorted by name).

    A name met again keeps its first object, silently when both name the same
    object (the package's own entry point for a built-in), with a warning otherwise.
    """
    candidates = [
        (name, f"{obj.__module__}:{getattr(obj, '__qualname__', type(obj).__name__)}", obj)
        for name, obj in builtins.items()]
    for ep in sorted(entrypoints, key=lambda e: (e.name, e.value)):
        try:
            candidates.append((ep.name, ep.value, ep.load()))
        except Exception as exc:  # noqa: BLE001
            _warn(f"case plugin '{ep.name}' ({ep.value}) failed to load: "
                  f"{type(exc).__name__}: {exc}")
    return merge(candidates, _instantiate, "case", _warn)


def _entry_points() -> tuple[importlib.metadata.EntryPoint, ...]:
    return tuple(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))


@functools.lru_cache(maxsize=1)
def _cached_cases() -> dict[str, Case]:
    return _build(_entry_points(), BUILTIN_CASES)


def list_cases() -> dict[str, Case]:
    """Installed cases by name (cached; see :func:`refresh`)."""
    return dict(_cached_cases())


def refresh() -> None:
    """Forget the cached discovery; the next call looks again."""
    _cached_cases.cache_clear()


def get_case(name: str) -> Case:
    """The case called ``name``; a one-line :class:`SpecError` listing the installed
    ones if none is."""
    cases = _cached_cases()
    if name not in cases:
        raise SpecError(f"unknown case '{name}'; known: {', '.join(cases)}")
    return cases[name]


def __getattr__(name: str) -> Any:
    # ``CASES``: the installed cases, as the fixed dict of earlier versions was named
    if name == "CASES":
        return list_cases()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
