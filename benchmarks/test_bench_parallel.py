"""One symplectic time step of each CPU backend, both cases and both schemes.

``numba`` is the reference's ``Simulation``; ``numba_parallel`` is
``SortedSimulation`` on all ``NUMBA_NUM_THREADS`` threads, re-sorting by cell every 10
steps as in a run; both in float64 and with float32 fields, and both with the fast-math
loops (``fastmath=on``, the default) and the exact ones (``off``). Throughput
(N / median step time) and the thread count go to ``extra_info``.

Run:  python -m pytest benchmarks -m benchmark --benchmark-autosave
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from backends.numba_parallel.solver import SortedSimulation
from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.resolve import make_spec

pytestmark = pytest.mark.benchmark

PROBLEMS = {
    "taylor_green": ({"nx": 64}, {}),
    "wavemaker": ({"dp": 0.04}, {}),
}


def _simulation(backend: str, case: str, scheme: str, dtype=np.float64, fastmath="on"):
    res, over = PROBLEMS[case]
    spec = make_spec(case, scheme, t_end=100.0,
                     overrides={"specialise": "on", "fastmath": fastmath, **over}, **res)
    pb = get_case(case).build(spec)
    sim = (Simulation(pb, dtype=dtype) if backend == "numba"
           else SortedSimulation(pb, dtype=dtype))
    sim.step(100.0)  # compile (or load the cache) outside the timed region
    return sim


@pytest.mark.parametrize("fastmath", ["on", "off"])
@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("scheme", ["standard", "corrected"])
@pytest.mark.parametrize("case", sorted(PROBLEMS))
@pytest.mark.parametrize("backend", ["numba", "numba_parallel"])
def test_step(benchmark, backend, case, scheme, precision, fastmath):
    sim = _simulation(backend, case, scheme, np.float32 if precision == "float32" else np.float64,
                      fastmath)
    threads = 1 if backend == "numba" else numba.get_num_threads()
    benchmark.extra_info.update(backend=backend, case=case, scheme=scheme, precision=precision,
                                fastmath=fastmath, flavour=sim.k.flavour,
                                particles=sim.pb.n, threads=threads)
    benchmark(sim.step, 100.0)
    if benchmark.stats:  # None under --benchmark-disable
        benchmark.extra_info["particle_steps_per_s"] = sim.pb.n / benchmark.stats.stats.median


@pytest.mark.parametrize("phase", ["search", "table"])
@pytest.mark.parametrize("backend", ["numba", "numba_parallel"])
def test_neighbours(benchmark, backend, phase):
    """``search``: the cell search of the Verlet candidates (done when a particle has
    moved half the skin); ``table``: the exact table and kernel values made from them
    (done at every force evaluation of the corrected scheme)."""
    from backends.numba_ref.neighbours import make_grid

    sim = _simulation(backend, "taylor_green", "corrected")
    tab = sim.table
    benchmark.extra_info.update(backend=backend, particles=sim.pb.n, phase=phase,
                                candidates=int(tab.ccount.sum()), pairs=int(tab.count.sum()))
    if phase == "search":
        grid = make_grid(sim.pb.domain, tab.radius + tab.skin, sim.x, sim.z)
        benchmark(tab._search, sim.x, sim.z, grid)
    else:
        benchmark(tab.update, sim.x, sim.z, sim.pb.domain)
