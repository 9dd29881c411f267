"""Resolving a run specification from a case, a scheme and overrides.

:func:`make_spec` looks the case up (:func:`harness.cases.get_case`), the scheme
(:data:`harness.schemes.SCHEMES`) and a variant preset (:mod:`harness.variants`),
fills every default, validates every field and returns a :class:`~harness.spec.RunSpec`;
something wrong is a one-line :class:`~harness.errors.SpecError` naming the field and
its allowed range. :func:`all_params` lists what ``sph-harness params`` prints.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from .cases import get_case
from .errors import SpecError
from .params import resolve
from .schemes import SCHEMES
from .spec import RunSpec
from .variants import get_variant

__all__ = ["all_params", "make_spec"]


def _integer(name: str, value: Any, lo: int, hi: int) -> int:
    """An integer field in [lo, hi], or a one-line SpecError naming it."""
    ok = not isinstance(value, bool)
    try:
        ok = ok and math.isfinite(float(value)) and int(value) == float(value)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or not (lo <= int(value) <= hi):
        raise SpecError(f"'{name}' = {value!r} is out of range; allowed an integer in [{lo}, {hi}]")
    return int(value)


def _positive(name: str, value: Any, hi: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"'{name}' = {value!r} must be a positive number") from None
    if not math.isfinite(v) or v <= 0 or (hi is not None and v > hi):
        rng = f"(0, {hi:g}]" if hi is not None else "(0, inf)"
        raise SpecError(f"'{name}' = {value!r} is out of range; allowed {rng}")
    return v


def make_spec(
    case: str,
    scheme: str = "standard",
    *,
    dp: float | None = None,
    nx: int | None = None,
    t_end: float | None = None,
    output_times: tuple[float, ...] | list[float] | None = None,
    n_snapshots: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    variant: str | None = None,
    seed: int = 0,
    probe_interval: float | None = None,
) -> RunSpec:
    """Resolve and validate a full run specification.

    ``overrides`` maps any case or scheme parameter name to a value (already typed,
    or a string as given to ``--set``). ``variant`` names a preset of scheme
    parameters (see :mod:`harness.variants`); explicit overrides win over it.
    Exactly one of ``dp`` and ``nx`` may be given; with neither the case's
    default resolution is used.
    """
    case_def = get_case(case)
    if variant:
        preset = get_variant(variant)
        if scheme in (None, "", "auto"):
            scheme = preset.scheme
        elif scheme != preset.scheme:
            raise SpecError(
                f"variant '{variant}' belongs to scheme '{preset.scheme}', not '{scheme}'"
            )
        preset_params = dict(preset.params)
    else:
        preset_params = {}
        if scheme in (None, "", "auto"):
            scheme = "standard"
    if scheme not in SCHEMES:
        raise SpecError(f"unknown scheme '{scheme}'; known: {', '.join(SCHEMES)}")
    scheme_def = SCHEMES[scheme]

    overrides = dict(overrides or {})
    case_over, scheme_over = {}, {}
    for name, value in overrides.items():
        if name in case_def.params:
            target, p = case_over, case_def.params[name]
        elif name in scheme_def.params:
            target, p = scheme_over, scheme_def.params[name]
        else:
            known = sorted(set(case_def.params) | set(scheme_def.params))
            raise SpecError(
                f"unknown parameter '{name}' for case '{case}' with scheme '{scheme}'; "
                f"known: {', '.join(known)}"
            )
        target[name] = p.parse(value) if isinstance(value, str) else p.validate(value)

    case_params = resolve(case_def.params, case_over, what=f"{case} parameter")
    scheme_defaults = {
        k: v for k, v in case_def.scheme_defaults.items() if k in scheme_def.params
    }
    scheme_defaults.update(preset_params)
    scheme_params = resolve(scheme_def.params, scheme_over, scheme_defaults,
                            what=f"{scheme} parameter")
    if scheme_params["c0"] == 0.0:
        scheme_params["c0"] = float(case_def.default_c0(case_params))

    if dp is not None and nx is not None:
        raise SpecError("give either 'dp' or 'nx', not both")
    if nx is not None:
        dp = case_def.dp_from_nx(case_params, _integer("nx", nx, 4, 4096))
    if dp is None:
        dp = case_def.default_dp(case_params)
    dp = _positive("dp", dp)
    case_def.check_resolution(case_params, dp)

    t_end = case_def.default_t_end(case_params) if t_end is None else t_end
    t_end = _positive("t_end", t_end, hi=1e4)

    if output_times is None:
        n = 2 if n_snapshots is None else _integer("n_snapshots", n_snapshots, 1, 1000)
        output_times = [t_end * i / (n - 1) for i in range(n)] if n > 1 else [t_end]
    times = []
    for t in output_times:
        try:
            tv = float(t)
        except (TypeError, ValueError):
            raise SpecError(f"'output_times' entry {t!r} is not a number") from None
        if not (0.0 <= tv <= t_end) or not math.isfinite(tv):
            raise SpecError(f"'output_times' entry {t!r} is out of range; allowed [0, t_end={t_end:g}]")
        times.append(round(tv, 12))
    times = tuple(sorted(set(times)))

    if probe_interval is None:
        probe_interval = 0.01
    probe_interval = _positive("probe_interval", probe_interval, hi=t_end)
    seed = _integer("seed", seed, 0, 2**63 - 1)

    spec = RunSpec(
        case=case,
        scheme=scheme,
        dp=dp,
        t_end=t_end,
        case_params=case_params,
        scheme_params=scheme_params,
        output_times=times,
        probe_interval=probe_interval,
        seed=int(seed),
        variant=variant or "",
    )
    case_def.check_size(spec)  # too big for this machine (max_memory_gib): refuse now
    return spec


def all_params(case: str, scheme: str | None = None) -> list[tuple[str, Any]]:
    """(owner, Param) for every parameter of a case and of the schemes (for ``params``).

    A scheme parameter shared by both schemes with the same default is listed once
    as ``scheme``; one whose default differs, or that only one scheme has, is listed
    per scheme (``scheme:corrected``) with that scheme's default.
    """
    case_def = get_case(case)
    rows: list[tuple[str, Any]] = [(f"case:{case}", p) for p in case_def.params.values()]
    names: list[str] = []
    for sdef in SCHEMES.values():
        names += [n for n in sdef.params if n not in names]
    for name in names:
        owners = [(s, d.params[name]) for s, d in SCHEMES.items()
                  if name in d.params and (not scheme or s == scheme)]
        if not owners:
            continue
        shared = len(owners) == len(SCHEMES) and len({repr(p.default) for _, p in owners}) == 1
        if shared:
            rows.append(("scheme", owners[0][1]))
        else:
            rows += [(f"scheme:{s}", p) for s, p in owners]
    return rows
