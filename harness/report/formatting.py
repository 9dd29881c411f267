"""Small helpers of the report: plain Python values from NetCDF attributes and
variables, and the short text forms of numbers, durations, slugs and paths."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

def _py(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.item() if v.size == 1 else v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return v


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _num(v: Any, spec: str = ".3g") -> str:
    x = _f(v)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    return format(x, spec)


def _int(v: Any) -> str:
    x = _f(v)
    return str(int(round(x))) if math.isfinite(x) else "–"


def _text(v: Any, limit: int = 160) -> str:
    v = _py(v)
    if isinstance(v, float):
        s = _num(v, ".6g")
    elif isinstance(v, (list, tuple)):
        s = ", ".join(_text(e, 40) for e in v)
    else:
        s = " ".join(str(v).split())
    return s if len(s) <= limit else s[: limit - 1] + "…"


def _duration(seconds: Any) -> str:
    x = _f(seconds)
    if not math.isfinite(x):
        return "–"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if abs(x) >= scale or unit == "ns":
            return f"{x / scale:.4g} {unit}"
    return f"{x:.3g} s"


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()
    return s[:60] or "figure"


def _display(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _status_of(v: Any) -> str:
    s = str(_py(v) if v is not None else "").strip()
    return s or "unknown"
