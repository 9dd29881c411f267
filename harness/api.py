"""Python API: the command line's operations for notebooks and scripts.

>>> import harness
>>> tree = harness.run("taylor_green", scheme="corrected", nx=32, t_end=0.5)
>>> study = harness.verify("taylor_green", scheme="standard", nx=[16, 32, 64], t_end=0.5)
>>> float(study["order"].sel(metric="l1_speed"))
>>> cmp = harness.compare("taylor_green", "SS,case4", nx=[16, 32, 64], t_end=0.5, out="cmp")
>>> cmp.dataset["l1_u"].sel(variant="case4")

Many runs go through an executor (:mod:`harness.executor`): pass
``executor=harness.executor.ProcessPoolExecutor(2)`` (or ``DaskExecutor("local")``)
to ``verify`` / ``compare``; finished runs under ``out`` are loaded, not rerun
(``cache=False`` reruns them, ``cache="only"`` runs none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import xarray as xr

from . import comparison
from .cases import get_case
from .comparison import CompareResult
from .errors import SpecError
from .runner import check_window_for, run_spec
from .study import StudyResult, run_study
from .sweep import spec_sweep

__all__ = ["compare", "run", "verify", "verify_result"]


def run(case: str, scheme: str | None = None, *, backend: str = "numba", nx: int | None = None,
        dp: float | None = None, t_end: float | None = None, variant: str | None = None,
        params: dict[str, Any] | None = None, out: str | Path | None = None, seed: int = 0,
        n_snapshots: int | None = None, output_times: Sequence[float] | None = None,
        ) -> xr.DataTree:
    """Run one simulation and return its run tree (root: snapshots, norms, attrs;
    child ``probes`` where the case has probes). Writes the run file under ``out``."""
    (spec,) = spec_sweep(case, scheme, variant, nx=nx, dp=dp, t_end=t_end, params=params,
                     seed=seed, n_snapshots=n_snapshots, output_times=output_times)
    return run_spec(spec, backend, out).tree


def verify(case: str, scheme: str | None = None, *, backend: str = "numba",
           nx: Sequence[int] | None = None, dp: Sequence[float] | None = None,
           t_end: float | None = None, variant: str | None = None,
           params: dict[str, Any] | None = None, out: str | Path | None = None,
           seed: int = 0, executor=None, cache: bool | str = True, window=None) -> xr.Dataset:
    """Run a convergence study and return the study Dataset (norms per ``dp``, fitted
    orders per ``metric``). Writes the run and study files under ``out``; runs already
    finished there (same spec, backend and versions) are loaded, not rerun.
    ``window`` = (start, end) takes the probe norms over that window of the stored
    series instead of each run's own (nothing is rerun for it)."""
    return verify_result(case, scheme, backend=backend, nx=nx, dp=dp, t_end=t_end,
                         variant=variant, params=params, out=out, seed=seed,
                         executor=executor, cache=cache, window=window).dataset


def verify_result(case, scheme=None, *, backend="numba", nx=None, dp=None, t_end=None,
                  variant=None, params=None, out=None, seed=0, progress_factory=None,
                  on_run=None, executor=None, cache: bool | str = True,
                  source: str = "", window=None) -> StudyResult:
    specs = spec_sweep(case, scheme, variant, nx=nx, dp=dp, t_end=t_end, params=params, seed=seed)
    if len(specs) < 2:
        raise SpecError("a convergence study needs at least two resolutions")
    window = check_window_for(specs, window)
    norms = get_case(case).study_norms()
    return run_study(specs, backend, norms, out, on_run=on_run,
                     progress_factory=progress_factory, executor=executor, cache=cache,
                     source=source, window=window)


def compare(case: str, variants: str | Sequence[str] = "table3", **kwargs) -> CompareResult:
    """Compare scheme variants (``"table3"``, ``"SS,case4"``, ...) at several resolutions;
    see :func:`harness.comparison.compare`. Returns a
    :class:`~harness.comparison.CompareResult` (``.dataset``, ``.markdown``, ``.csv``,
    ``.figures``)."""
    return comparison.compare(case, variants, **kwargs)
