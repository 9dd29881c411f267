"""One symplectic time step of the reference backend on fixed problems.

Each benchmark times ``Simulation.step`` (two force evaluations: neighbour search,
kernel table, B matrix for the corrected scheme, interactions, integration).
Throughput in particle-steps per second is N / (median step time); it is reported
in ``extra_info`` so a saved JSON carries it.
"""

from __future__ import annotations

import pytest

from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.resolve import make_spec

pytestmark = pytest.mark.benchmark


def _simulation(scheme: str, nx: int) -> Simulation:
    spec = make_spec("taylor_green", scheme, nx=nx, t_end=1.0)
    sim = Simulation(get_case("taylor_green").build(spec))
    sim.step(1.0)  # compile (or load the cache) outside the timed region
    return sim


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
@pytest.mark.parametrize("nx", [64])
def test_taylor_green_step(benchmark, scheme, nx):
    sim = _simulation(scheme, nx)
    benchmark.extra_info.update(case="taylor_green", scheme=scheme, nx=nx, particles=sim.pb.n)
    benchmark(sim.step, 1.0)
    median = benchmark.stats.stats.median
    benchmark.extra_info["particle_steps_per_s"] = sim.pb.n / median


@pytest.mark.parametrize("nx", [64])
def test_neighbour_search(benchmark, nx):
    from backends.numba_ref.neighbours import make_grid

    sim = _simulation("standard", nx)
    grid = make_grid(sim.pb.domain, sim.radius, sim.x, sim.z)
    benchmark.extra_info.update(particles=sim.pb.n)
    benchmark(sim.table.update, sim.x, sim.z, sim.radius, grid)


@pytest.mark.parametrize("nx", [64])
def test_renormalisation(benchmark, nx):
    from backends.numba_ref import operators

    sim = _simulation("corrected", nx)
    t, ev = sim.table, sim.ev
    volume = sim.mass / sim.rho
    benchmark.extra_info.update(particles=sim.pb.n)
    benchmark(operators.renormalisation, t.nbr, t.dx, t.dz, t.count, sim.fk, volume,
              sim.include, sim.sp["min_det"], ev.bmat, ev.det_a, ev.b_ok)
