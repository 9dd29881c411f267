"""``numba_parallel``: the reference's equations on all cores.

The same compiled Python source as the reference (``backends.numba_ref``), built a
second time with ``parallel=True`` (:mod:`backends.numba_ref.compile`): every outer
particle loop is a ``prange``, every loop body gathers from neighbours and writes
only its own particle (no write races, no atomics). Particles are kept sorted by
cell (:mod:`.solver`). float64 by default, float32 with ``--set precision=float32``;
the thread count from ``--set threads=N`` (0: ``NUMBA_NUM_THREADS``, all cores).
"""

from __future__ import annotations

import os

import xarray as xr

from backends.numba_ref import NumbaBackend
from harness.registry import Capabilities

# GNU OpenMP (numba's usual threading layer here) spin-waits at the end of every
# parallel region; on a machine with more runnable threads than cores (a shared one)
# each of the ~40 regions of a step then waits out a scheduler time slice, and two
# threads run several times slower than one. Sleeping threads avoid that; set
# OMP_WAIT_POLICY=active (before the first run) on a dedicated machine to spin.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")


class NumbaParallelBackend(NumbaBackend):
    name = "numba_parallel"
    description = ("multi-threaded numba (prange over particles, gather-only), particles "
                   "sorted by cell; float64 or float32")
    capabilities = Capabilities(
        cases=NumbaBackend.capabilities.cases,
        schemes=NumbaBackend.capabilities.schemes,
        boundaries=NumbaBackend.capabilities.boundaries,
        precisions=frozenset({"float64", "float32"}),
        devices=frozenset({"cpu"}),
    )

    def run(self, problem) -> xr.Dataset:
        import numba
        import numpy as np

        from .solver import SortedSimulation

        sp = problem.spec.scheme_params
        threads = int(sp.get("threads", 0)) or numba.config.NUMBA_NUM_THREADS
        threads = min(threads, numba.config.NUMBA_NUM_THREADS)
        dtype = np.float32 if sp.get("precision", "float64") == "float32" else np.float64
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            sim = SortedSimulation(problem, problem.progress,
                                   sort_every=int(sp.get("sort_every", 10)), dtype=dtype)
            ds = sim.run()
        finally:
            numba.set_num_threads(before)
        ds.attrs.update(threads=threads, threading_layer=_layer(), sorts=sim.sorts,
                        precision=str(np.dtype(dtype)))
        return ds


def _layer() -> str:
    import numba

    try:
        return str(numba.threading_layer())
    except ValueError:  # no parallel region has run yet
        return ""
