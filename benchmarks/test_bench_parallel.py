"""One symplectic time step of each CPU backend, both cases and both schemes.

``numba`` is the reference's ``Simulation``; ``numba_parallel`` is
``SortedSimulation`` on all ``NUMBA_NUM_THREADS`` threads (float64, and float32 for
the standard scheme), re-sorting by cell every 10 steps as in a run. Throughput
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


def _simulation(backend: str, case: str, scheme: str, dtype=np.float64):
    res, over = PROBLEMS[case]
    spec = make_spec(case, scheme, t_end=100.0, overrides=over, **res)
    pb = get_case(case).build(spec)
    sim = Simulation(pb) if backend == "numba" else SortedSimulation(pb, dtype=dtype)
    sim.step(100.0)  # compile (or load the cache) outside the timed region
    return sim


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("scheme", ["standard", "corrected"])
@pytest.mark.parametrize("case", sorted(PROBLEMS))
@pytest.mark.parametrize("backend", ["numba", "numba_parallel"])
def test_step(benchmark, backend, case, scheme, precision):
    if precision == "float32" and (backend == "numba" or scheme == "corrected"):
        pytest.skip("float32: numba_parallel, standard scheme only")
    sim = _simulation(backend, case, scheme, np.float32 if precision == "float32" else np.float64)
    threads = 1 if backend == "numba" else numba.get_num_threads()
    benchmark.extra_info.update(backend=backend, case=case, scheme=scheme, precision=precision,
                                particles=sim.pb.n, threads=threads)
    benchmark(sim.step, 100.0)
    benchmark.extra_info["particle_steps_per_s"] = sim.pb.n / benchmark.stats.stats.median


@pytest.mark.parametrize("backend", ["numba", "numba_parallel"])
def test_neighbour_table(benchmark, backend):
    from backends.numba_ref.neighbours import make_grid

    sim = _simulation(backend, "taylor_green", "standard")
    grid = make_grid(sim.pb.domain, sim.radius, sim.x, sim.z)
    benchmark.extra_info.update(backend=backend, particles=sim.pb.n)
    benchmark(sim.table.update, sim.x, sim.z, sim.radius, grid)
