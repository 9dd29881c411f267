"""The merge rule shared by every plugin kind (backends, cases): the first object a
name meets wins."""

from __future__ import annotations

from typing import Any, Callable, Iterable


def merge(candidates: Iterable[tuple[str, str, Any]], instantiate: Callable[[str, str, Any], Any],
          label: str, warn: Callable[[str], None]) -> dict[str, Any]:
    """Name -> instance from ``(name, where, loaded object)`` candidates, in order.

    A name met again keeps its first object, silently when the later one is the same
    object (the package's own entry point for a built-in, a package found twice on the
    path), with a warning naming both otherwise. ``instantiate(name, where, obj)``
    returns the instance, or None to skip it (it warns itself). Sorted by name.
    """
    chosen: dict[str, tuple[str, Any]] = {}
    for name, where, obj in candidates:
        if name in chosen:
            first_where, first_obj = chosen[name]
            if obj is not first_obj:
                warn(f"{label} name '{name}' is provided by both {first_where} and "
                     f"{where}; using {first_where}")
            continue
        chosen[name] = (where, obj)
    out = {}
    for name, (where, obj) in chosen.items():
        inst = instantiate(name, where, obj)
        if inst is not None:
            out[name] = inst
    return dict(sorted(out.items()))
