"""``cuda``: the reference's equations as numba-cuda device kernels.

One thread per particle, gather loops only (no write to another particle), cell
lists built on the device by a counting sort on the cell key, float32 or float64.
Taylor-Green only (doubly periodic, all fluid): walls, the piston and the free
surface of the wavemaker are not implemented here.

Precision: ``scheme_params["precision"]`` when the spec has that key, else the
backend's own ``precision`` (constructor argument, default from the environment
variable ``SPH_CUDA_PRECISION``, else float64).

Without a GPU, ``NUMBA_ENABLE_CUDASIM=1`` (set before numba.cuda is first
imported) runs the same kernels in numba's CUDA simulator: correct, very slow,
for tests on tiny problems (tests/test_cuda_sim.py).
"""

from __future__ import annotations

import os
from importlib.metadata import PackageNotFoundError, version

import xarray as xr

from harness.errors import CapabilityError
from harness.registry import Backend, Capabilities

from .device import simulator_requested, status

try:
    _VERSION = version("sph-harness")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    _VERSION = "0+unknown"

PRECISIONS = ("float32", "float64")


class CudaBackend(Backend):
    name = "cuda"
    version = _VERSION
    description = ("numba-cuda device kernels, one thread per particle, cell lists sorted on "
                   "the device; float32 or float64; Taylor-Green only")
    capabilities = Capabilities(
        cases=frozenset({"taylor_green"}),
        schemes=frozenset({"standard", "corrected"}),
        boundaries=frozenset({"periodic"}),
        precisions=frozenset(PRECISIONS),
        devices=frozenset({"gpu"}),
    )

    def __init__(self, precision: str | None = None):
        precision = precision or os.environ.get("SPH_CUDA_PRECISION", "float64")
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, "
                             f"got {precision!r}")
        self.precision = precision
        if simulator_requested():
            self.description = self.description + " (here: the numba CUDA simulator)"

    def available(self) -> tuple[bool, str]:
        return status()

    def check(self, spec) -> None:
        if spec.case == "wavemaker":
            raise CapabilityError(
                "backend 'cuda' does not support case 'wavemaker': it has no walls, piston "
                "or free surface (dynamic boundaries, eq. (18), eq. (19)); supported cases: "
                "taylor_green")
        super().check(spec)

    def precision_of(self, spec) -> str:
        params = getattr(spec, "scheme_params", None) or {}
        return str(params.get("precision", self.precision))

    def run(self, problem) -> xr.Dataset:
        from .solver import simulate

        return simulate(problem, self.precision_of(problem.spec), progress=problem.progress)
