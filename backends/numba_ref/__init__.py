"""``numba``: the reference WCSPH backend (2-D, float64, cell-linked lists).

Readable first: every function is one equation of the paper or one step of its
Table 2; hot loops are compiled with numba (``cache=True``). It registers itself
through the ``sph_harness.backends`` entry point like any third-party backend.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

import xarray as xr

from backends.sph.capabilities import refuse_standard_shifting
from harness.registry import Backend, Capabilities

try:
    _VERSION = version("sph-harness")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    _VERSION = "0+unknown"


class NumbaBackend(Backend):
    name = "numba"
    version = _VERSION
    description = "reference: numba-compiled, float64, single thread, cell-linked lists"
    resumable = True
    capabilities = Capabilities(
        cases=frozenset({"taylor_green", "wavemaker"}),
        schemes=frozenset({"standard", "corrected"}),
        boundaries=frozenset({"periodic", "dynamic", "piston", "free_surface"}),
        precisions=frozenset({"float64"}),
        devices=frozenset({"cpu"}),
    )

    def check(self, spec) -> None:
        super().check(spec)
        refuse_standard_shifting(self.name, spec)

    def run(self, problem) -> xr.Dataset:
        from .solver import simulate

        return simulate(problem, progress=problem.progress)
