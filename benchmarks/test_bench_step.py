"""One symplectic time step of the reference backend on fixed problems.

Each benchmark times ``Simulation.step`` (two force evaluations: the Verlet list's
check and, when due, its cell search; the neighbour table with kernel values for the
corrected scheme; its B matrix; the interactions; the integration).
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
    # the loops a long run uses (a 1 s spec is below specialise=auto's threshold)
    spec = make_spec("taylor_green", scheme, nx=nx, t_end=1.0, overrides={"specialise": "on"})
    sim = Simulation(get_case("taylor_green").build(spec))
    sim.step(1.0)  # compile (or load the cache) outside the timed region
    return sim


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
@pytest.mark.parametrize("nx", [64])
def test_taylor_green_step(benchmark, scheme, nx):
    sim = _simulation(scheme, nx)
    benchmark.extra_info.update(case="taylor_green", scheme=scheme, nx=nx, particles=sim.pb.n)
    benchmark(sim.step, 1.0)
    if benchmark.stats:  # None under --benchmark-disable
        benchmark.extra_info["particle_steps_per_s"] = sim.pb.n / benchmark.stats.stats.median


@pytest.mark.parametrize("nx", [64])
def test_neighbour_search(benchmark, nx):
    """The cell search of the Verlet candidates (radius + skin)."""
    from backends.numba_ref.neighbours import make_grid

    sim = _simulation("corrected", nx)
    tab = sim.table
    grid = make_grid(sim.pb.domain, tab.radius + tab.skin, sim.x, sim.z)
    benchmark.extra_info.update(particles=sim.pb.n, candidates=int(tab.ccount.sum()))
    benchmark(tab._search, sim.x, sim.z, grid)


@pytest.mark.parametrize("nx", [64])
def test_neighbour_table(benchmark, nx):
    """The exact table with W_ij, F_ij from the candidates (every corrected evaluation)."""
    sim = _simulation("corrected", nx)
    benchmark.extra_info.update(particles=sim.pb.n, pairs=int(sim.table.count.sum()))
    benchmark(sim.table.update, sim.x, sim.z, sim.pb.domain)


@pytest.mark.parametrize("nx", [64])
def test_renormalisation(benchmark, nx):
    from backends.numba_ref import operators

    sim = _simulation("corrected", nx)
    t, ev = sim.table, sim.ev
    volume = sim.mass / sim.rho
    benchmark.extra_info.update(particles=sim.pb.n)
    benchmark(operators.renormalisation, t.nbr, t.dx, t.dz, t.count, sim.fk, volume,
              sim.include, sim.sp["min_det"], ev.bmat, ev.det_a, ev.b_ok)
