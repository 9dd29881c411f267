"""Run specifications of a resolution sweep: one :class:`~harness.spec.RunSpec` per
resolution, the same case, scheme or variant and parameters otherwise.

:func:`spec_sweep` is how the API (``run``, ``verify``), the comparisons and the
nightly suites turn their arguments into specs.
"""

from __future__ import annotations

from typing import Any, Sequence

from .errors import SpecError
from .resolve import make_spec
from .spec import RunSpec

__all__ = ["spec_sweep"]


def spec_sweep(case: str, scheme: str | None, variant: str | None, *, nx=None, dp=None,
               t_end: float | None = None, params: dict[str, Any] | None = None,
               seed: int = 0, n_snapshots: int | None = None,
               output_times: Sequence[float] | None = None) -> list[RunSpec]:
    """One spec per value of ``nx`` or of ``dp`` (a number or a sequence; at most one
    of the two; neither gives one spec at the case's default resolution).

    ``scheme`` None takes the variant's scheme (or ``standard``); ``params`` are
    overrides of case or scheme parameters as :func:`~harness.resolve.make_spec` takes
    them.
    """
    if nx is not None and dp is not None:
        raise SpecError("give either 'nx' or 'dp', not both")
    values = nx if nx is not None else dp
    key = "nx" if nx is not None else "dp"
    if values is None:
        values = [None]
    elif not isinstance(values, (list, tuple)):
        values = [values]
    seen = set()
    for v in values:
        if v is None:
            continue
        try:
            k = float(v)
        except (TypeError, ValueError):
            continue  # make_spec names the bad value
        if k in seen:
            raise SpecError(f"resolution '{key}' = {v!r} is given twice in "
                            f"{', '.join(f'{x!r}' for x in values)}; each resolution once")
        seen.add(k)
    out = []
    for v in values:
        kw = {key: v} if v is not None else {}
        out.append(make_spec(case, scheme or "auto", t_end=t_end, overrides=params or {},
                             variant=variant, seed=seed, n_snapshots=n_snapshots,
                             output_times=output_times, **kw))
    dps = [s.dp for s in out]
    for i, d in enumerate(dps):
        if d in dps[:i]:
            raise SpecError(f"resolutions {values[dps.index(d)]!r} and {values[i]!r} of "
                            f"'{key}' give the same dp = {d:g}; each resolution once")
    return out
