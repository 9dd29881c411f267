"""The nightly suite file: its schema, read and validated into a :class:`Suite`.

Suite file (TOML)::

    [suite]
    name = "smoke"                 # default: the file's stem
    description = "..."
    backend = "numba"              # default backend of the entries
    l1_tolerance = 0.10            # vs baseline: an L1 may grow by at most 10 %
    order_tolerance = 0.2          # vs baseline: an order may drop by at most 0.2
    max_slowdown = 2.0             # vs baseline: baseline throughput / tonight's <= 2
    throughput_same_host_only = true   # gate the slowdown only against a baseline
                                       # measured on this host (default true)

    [[study]]                      # a convergence study (like `sph-harness verify`)
    name = "tg_standard"           # unique; letters, digits, '_', '-', '.'
    case = "taylor_green"
    scheme = "standard"            # and/or variant = "SS"
    nx = [16, 32, 64]              # or dp = [...]: at least two resolutions
    t_end = 0.2
    params = { perturbation = 0.0 }    # any case or scheme parameter (as --set)
    seed = 0
    norms = ["l1_speed", "l1_u"]   # default: the case's norms
    max_l1 = { l1_speed = 0.05 }   # largest allowed L1 at the finest resolution
    min_order = { l1_speed = 0.8 } # smallest allowed fitted order
    # backend, max_slowdown, l1_tolerance, order_tolerance override [suite]

    [[comparison]]                 # a scheme-variant comparison (like `sph-harness compare`)
    name = "tg_table3"
    case = "taylor_green"
    variants = "table3"            # or ["SS", "case4", "corrected"]
    nx = [16, 32, 64]              # or dp; one resolution is allowed (no orders then)
    t_end = 0.2
    max_l1 = { l1_u = 0.05 }       # per variant, at the finest resolution
    min_order = { l1_u = 0.5 }     # per variant
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..cases import get_case
from ..comparison import build_specs, resolve_variants
from ..errors import HarnessError
from ..runner import check_norms_setup
from ..sweep import spec_sweep

__all__ = ["Entry", "Suite", "SuiteError", "load_suite"]


class SuiteError(HarnessError):
    """A suite file that cannot be read or has unknown keys or bad values."""


SUITE_KEYS = {"name": str, "description": str, "backend": str, "l1_tolerance": float,
              "order_tolerance": float, "max_slowdown": float,
              "throughput_same_host_only": bool}
COMMON_ENTRY_KEYS = {"name": str, "case": str, "nx": list, "dp": list, "t_end": float,
                     "params": dict, "seed": int, "backend": str, "norms": list,
                     "max_l1": dict, "min_order": dict, "max_slowdown": float,
                     "l1_tolerance": float, "order_tolerance": float}
STUDY_KEYS = {**COMMON_ENTRY_KEYS, "scheme": str, "variant": str}
COMPARISON_KEYS = {**COMMON_ENTRY_KEYS, "variants": (str, list)}
TOP_KEYS = ("suite", "study", "comparison")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")

DEFAULT_L1_TOLERANCE = 0.10
DEFAULT_ORDER_TOLERANCE = 0.2


@dataclass
class Entry:
    kind: str  # "study" | "comparison"
    name: str
    case: str
    backend: str
    labels: list[str]  # study: one label (variant or scheme); comparison: the variants
    specs: dict[str, list]  # label -> specs (one per resolution)
    norms: list[str]
    max_l1: dict[str, float]
    min_order: dict[str, float]
    max_slowdown: float | None
    l1_tolerance: float
    order_tolerance: float


@dataclass
class Suite:
    path: Path
    name: str
    description: str
    entries: list[Entry]
    same_host_only: bool = True


# --------------------------------------------------------------------------
# reading a suite
# --------------------------------------------------------------------------

def _type_ok(value, kind) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    for k in kinds:
        if k is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if k is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if k not in (float, int) and isinstance(value, k):
            return True
    return False


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {str: "a string", float: "a number", int: "an integer", list: "a list",
             dict: "a table", bool: "true or false"}
    return " or ".join(names[k] for k in kinds)


def _check_table(where: str, table: dict, allowed: dict, path: Path) -> None:
    for key, value in table.items():
        if key not in allowed:
            raise SuiteError(f"{path}: unknown key '{key}' in {where}; "
                             f"allowed: {', '.join(allowed)}")
        if not _type_ok(value, allowed[key]):
            raise SuiteError(f"{path}: '{key}' in {where} must be {_type_name(allowed[key])}, "
                             f"got {value!r}")


def _thresholds(path, where, table, key, norms) -> dict[str, float]:
    """``max_l1`` (finite, >= 0) or ``min_order`` (any finite number) per norm."""
    out = {}
    for norm, v in (table.get(key) or {}).items():
        if norm not in norms:
            raise SuiteError(f"{path}: {key}.{norm} in {where}: unknown norm '{norm}'; "
                             f"known: {', '.join(norms)}")
        if not _type_ok(v, float) or not math.isfinite(float(v)):
            raise SuiteError(f"{path}: {key}.{norm} in {where} must be a finite number, "
                             f"got {v!r}")
        if key == "max_l1" and float(v) < 0.0:
            raise SuiteError(f"{path}: {key}.{norm} in {where} must be >= 0, got {v!r}")
        out[norm] = float(v)
    return out


def _nonnegative(path, where, key, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise SuiteError(f"{path}: '{key}' in {where} must be a finite number >= 0, "
                         f"got {value!r}")
    return v


def _positive(path, where, key, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise SuiteError(f"{path}: '{key}' in {where} must be a positive number, got {value!r}")
    return v


def load_suite(path: str | os.PathLike) -> Suite:
    """Read and validate a suite file; builds (and so validates) every run spec."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SuiteError(f"{path}: no such suite file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SuiteError(f"{path}: cannot read the suite file ({exc})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: invalid TOML: {' '.join(str(exc).split())}") from None
    for key in raw:
        if key not in TOP_KEYS:
            raise SuiteError(f"{path}: unknown key '{key}' at the top level; "
                             f"allowed: [suite], [[study]], [[comparison]]")
    head = raw.get("suite", {})
    if not isinstance(head, dict):
        raise SuiteError(f"{path}: 'suite' must be a table ([suite])")
    _check_table("[suite]", head, SUITE_KEYS, path)
    defaults = {
        "backend": head.get("backend", "numba"),
        "l1_tolerance": _nonnegative(path, "[suite]", "l1_tolerance",
                                     head.get("l1_tolerance", DEFAULT_L1_TOLERANCE)),
        "order_tolerance": _nonnegative(path, "[suite]", "order_tolerance",
                                        head.get("order_tolerance", DEFAULT_ORDER_TOLERANCE)),
        "max_slowdown": head.get("max_slowdown"),
    }
    if defaults["max_slowdown"] is not None:
        _positive(path, "[suite]", "max_slowdown", defaults["max_slowdown"])
    entries: list[Entry] = []
    names: set[str] = set()
    for kind, allowed in (("study", STUDY_KEYS), ("comparison", COMPARISON_KEYS)):
        items = raw.get(kind, [])
        if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
            raise SuiteError(f"{path}: '{kind}' must be an array of tables ([[{kind}]])")
        for i, t in enumerate(items):
            label = t.get("name", f"#{i + 1}")
            where = f"[[{kind}]] '{label}'"
            _check_table(where, t, allowed, path)
            for req in ("name", "case"):
                if req not in t:
                    raise SuiteError(f"{path}: {where} needs '{req}'")
            name = t["name"]
            if not _NAME.match(name):
                raise SuiteError(f"{path}: name {name!r} in {where} may hold only letters, "
                                 "digits, '_', '-' and '.'")
            if name in names:
                raise SuiteError(f"{path}: two entries are named '{name}'")
            names.add(name)
            if ("nx" in t) == ("dp" in t):
                raise SuiteError(f"{path}: {where} needs exactly one of 'nx' and 'dp'")
            try:
                case = get_case(t["case"])
                norms = list(t.get("norms") or case.norms)
                bad = [n for n in norms if n not in case.study_norms()]
                if bad:
                    raise SuiteError(f"{path}: unknown norm '{bad[0]}' in {where}; "
                                     f"known: {', '.join(case.study_norms())}")
                res = {"nx": t.get("nx"), "dp": t.get("dp"), "t_end": t.get("t_end"),
                       "params": t.get("params") or {}, "seed": t.get("seed", 0)}
                if kind == "study":
                    if len(res["nx"] or res["dp"]) < 2:
                        raise SuiteError(f"{path}: {where} needs at least two resolutions")
                    lab = t.get("variant") or t.get("scheme") or "standard"
                    specs = {lab: spec_sweep(t["case"], t.get("scheme"), t.get("variant"),
                                             nx=res["nx"], dp=res["dp"], t_end=res["t_end"],
                                             params=res["params"], seed=res["seed"])}
                    labels = [lab]
                else:
                    if "variants" not in t:
                        raise SuiteError(f"{path}: {where} needs 'variants'")
                    labels = resolve_variants(t["variants"])
                    specs = build_specs(t["case"], labels, nx=res["nx"], dp=res["dp"],
                                        t_end=res["t_end"], params=res["params"],
                                        seed=res["seed"])
                for lab in labels:  # norms the runs could not take: refuse before running
                    for spec in specs[lab]:
                        check_norms_setup(spec)
            except SuiteError:
                raise
            except HarnessError as exc:
                raise SuiteError(f"{path}: {where}: {exc}") from None
            ms = t.get("max_slowdown", defaults["max_slowdown"])
            entries.append(Entry(
                kind=kind, name=name, case=t["case"], backend=t.get("backend",
                                                                    defaults["backend"]),
                labels=labels, specs=specs, norms=norms,
                max_l1=_thresholds(path, where, t, "max_l1", norms),
                min_order=_thresholds(path, where, t, "min_order", norms),
                max_slowdown=None if ms is None else _positive(path, where, "max_slowdown", ms),
                l1_tolerance=_nonnegative(path, where, "l1_tolerance",
                                          t.get("l1_tolerance", defaults["l1_tolerance"])),
                order_tolerance=_nonnegative(path, where, "order_tolerance",
                                             t.get("order_tolerance",
                                                   defaults["order_tolerance"])),
            ))
    if not entries:
        raise SuiteError(f"{path}: the suite has no [[study]] or [[comparison]] entries")
    return Suite(path, head.get("name", path.stem), head.get("description", ""), entries,
                 bool(head.get("throughput_same_host_only", True)))
