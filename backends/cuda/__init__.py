"""``cuda``: the reference's equations as numba-cuda device kernels.

One thread per particle, gather loops only (no write to another particle), cell
lists built on the device by a counting sort on the cell key, float32 or float64.
Both cases: Taylor-Green (doubly periodic, all fluid) and the wavemaker (a
non-periodic box with gravity, dynamic boundary particles for the standard scheme,
the piston, and for the corrected scheme the include mask of Table 2, eq. (18) on
the walls and the free surface of eq. (19); the damping zone and the probes), each
as the reference does it (``backends/numba_ref/solver.py``): in float64 the results
agree with the reference to round-off (bit for bit under the simulator).

Modules: :mod:`.cells` (cell lists, neighbour table), :mod:`.physics` (eq. (4),
(7)-(11), (16)-(17)), :mod:`.walls` (Table 2 steps 5-6, eqs. (18)-(21)),
:mod:`.integrate` (symplectic step, reductions), :mod:`.solver` (state and step),
:mod:`.device`; the time loop, probes and checkpoints are :mod:`backends.driver`'s.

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

from backends.sph.capabilities import (refuse_damping_wave, refuse_shift_density,
                                        refuse_standard_shifting)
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
    resumable = True  # checkpoints and resume: backends.driver.TimeLoop
    description = ("numba-cuda device kernels, one thread per particle, cell lists sorted on "
                   "the device; float32 or float64; Taylor-Green and the wavemaker")
    capabilities = Capabilities(
        cases=frozenset({"taylor_green", "wavemaker"}),
        schemes=frozenset({"standard", "corrected"}),
        boundaries=frozenset({"periodic", "dynamic", "piston", "free_surface"}),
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
        super().check(spec)
        refuse_standard_shifting(self.name, spec)
        refuse_shift_density(self.name, spec)
        refuse_damping_wave(self.name, spec)

    def precision_of(self, spec) -> str:
        params = getattr(spec, "scheme_params", None) or {}
        return str(params.get("precision", self.precision))

    def run(self, problem) -> xr.Dataset:
        from .solver import simulate

        return simulate(problem, self.precision_of(problem.spec), progress=problem.progress)
