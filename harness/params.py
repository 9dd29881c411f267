"""Typed parameter definitions: name, default, unit, allowed range, one-line doc.

Every case and scheme parameter is declared once as a :class:`Param`; the run
specification validates against these declarations, ``sph-harness params`` prints
them, and ``--set NAME=VALUE`` parses through them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

from .errors import SpecError


@dataclass(frozen=True)
class Param:
    """One documented, range-checked parameter.

    ``kind`` is ``"float"``, ``"int"``, ``"bool"`` or ``"choice"``. Numeric bounds
    are inclusive unless ``lo_open``/``hi_open`` is set.
    """

    name: str
    default: Any
    unit: str
    doc: str
    kind: str = "float"
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()

    def range_text(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if (self.lo_open or self.lo is None) else "["
        right = ")" if (self.hi_open or self.hi is None) else "]"
        return f"{left}{lo}, {hi}{right}"

    def parse(self, text: str) -> Any:
        """Convert a command-line string to this parameter's type (then validate)."""
        text = text.strip()
        try:
            if self.kind == "float":
                value: Any = float(text)
            elif self.kind == "int":
                value = int(text)
            elif self.kind == "bool":
                low = text.lower()
                if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                    raise ValueError(text)
                value = low in ("1", "true", "yes", "on")
            else:
                value = text
        except ValueError:
            raise SpecError(
                f"parameter '{self.name}': cannot read {text!r} as {self.kind}; "
                f"allowed {self.range_text()}"
            ) from None
        return self.validate(value)

    def validate(self, value: Any) -> Any:
        """Return ``value`` coerced to this type, or raise a one-line SpecError."""
        where = f"parameter '{self.name}'"
        if self.kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise SpecError(f"{where} = {value!r}: allowed {self.range_text()}")
            return value
        if self.kind == "bool":
            if not isinstance(value, (bool, int)):
                raise SpecError(f"{where} = {value!r}: allowed {self.range_text()}")
            return bool(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{where} = {value!r}: must be a number in {self.range_text()}")
        if self.kind == "int":
            if int(value) != value:
                raise SpecError(f"{where} = {value!r}: must be an integer in {self.range_text()}")
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise SpecError(f"{where} = {value!r}: must be finite, in {self.range_text()}")
        bad = False
        if self.lo is not None:
            bad |= value < self.lo or (self.lo_open and value == self.lo)
        if self.hi is not None:
            bad |= value > self.hi or (self.hi_open and value == self.hi)
        if bad:
            raise SpecError(f"{where} = {value!r} is out of range; allowed {self.range_text()}")
        return value


def table(params: Iterable[Param]) -> dict[str, Param]:
    """Index parameters by name, refusing duplicates."""
    out: dict[str, Param] = {}
    for p in params:
        if p.name in out:
            raise ValueError(f"duplicate parameter {p.name}")
        out[p.name] = p
    return out


def resolve(
    declared: dict[str, Param], overrides: dict[str, Any], defaults: dict[str, Any] | None = None,
    what: str = "parameter",
) -> dict[str, Any]:
    """Merge ``defaults`` (overriding declared defaults) and ``overrides``; validate all.

    Unknown names raise a SpecError that lists the known ones.
    """
    unknown = sorted(set(overrides) - set(declared))
    if unknown:
        raise SpecError(
            f"unknown {what} {', '.join(map(repr, unknown))}; known: {', '.join(sorted(declared))}"
        )
    values = {name: p.default for name, p in declared.items()}
    values.update(defaults or {})
    values.update(overrides)
    return {name: declared[name].validate(values[name]) for name in declared}
