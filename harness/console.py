"""Plain-text output of the command line: right-aligned tables and number cells."""

from __future__ import annotations

import math
from typing import Any, Sequence, TextIO

__all__ = ["fmt", "print_table"]


def fmt(v: Any, spec: str = ".3e") -> str:
    """``v`` formatted with ``spec``; ``nan`` for None or a non-finite number, and a
    value that is not a number as its ``str``."""
    try:
        return "nan" if v is None or not math.isfinite(float(v)) else format(float(v), spec)
    except (TypeError, ValueError):
        return str(v)


def print_table(rows: Sequence[Sequence[str]], header: Sequence[str], stream: TextIO) -> None:
    """Print ``header`` and ``rows`` (cells already strings) right-aligned in columns."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.rjust(w) for h, w in zip(header, widths)), file=stream)
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)), file=stream)
