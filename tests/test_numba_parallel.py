"""The numba_parallel backend: registration, one source with the reference, sorting."""

from __future__ import annotations

import os

import numba
import numpy as np
import pytest

from backends.numba_parallel.solver import SortedSimulation
from backends.numba_ref import compile as flavours
from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.registry import get_backend, list_backends
from harness.resolve import make_spec
from harness.runner import run_spec

TINY_FLUME = {"flume_length": 2.0, "probe_x": 1.0}


def test_registered_with_float32_and_available():
    be = get_backend("numba_parallel")
    assert "numba_parallel" in list_backends()
    assert be.available()[0]
    assert {"float32", "float64"} <= be.capabilities.precisions
    assert be.capabilities.cases == get_backend("numba").capabilities.cases


def test_both_flavours_come_from_the_same_python_source():
    ref, par = flavours.reference_kernels(), flavours.parallel_kernels()
    names = {n for n in vars(ref) if n != "flavour" and not n.startswith("_")}
    assert names == {n for n in vars(par) if n != "flavour" and not n.startswith("_")}
    assert {"build_table", "interact", "renormalisation", "predictor"} <= names
    assert {"wrap"} <= flavours._SERIAL
    streaming = {"predictor", "corrector", "max_acceleration", "state_health",
                 "max_displacement", "particle_volume", "bin_boundary", "clamp_density",
                 "damp", "damp_wave", "surface_operators"}
    assert streaming <= flavours._STREAMING and not streaming & flavours._SERIAL
    assert not {"build_table", "interact", "renormalisation"} & flavours._SERIAL
    for n in names:
        a, b = getattr(ref, n), getattr(par, n)
        assert a.py_func.__code__ is b.py_func.__code__, n
        assert not a.targetoptions.get("parallel"), n
        # only the streaming loops marked @hot(serial=True) stay on one thread
        assert bool(b.targetoptions.get("parallel")) == (n not in flavours._SERIAL), n
        # distinct names keep numba's on-disk caches of the two flavours apart
        assert a.py_func.__qualname__ != b.py_func.__qualname__


def test_streaming_loops_are_threaded_only_where_the_threads_spin():
    """With sleeping threads (OMP_WAIT_POLICY=passive) the streaming loops run on one
    thread, under names of their own (numba's disk cache keeps the two compiles apart);
    every other loop is the spinning flavour's, under its name."""
    from backends.numba_parallel import threads_spin

    assert threads_spin({"OMP_WAIT_POLICY": "active"}) and threads_spin({})
    assert not threads_spin({"OMP_WAIT_POLICY": " PASSIVE "})
    spin, sleep = flavours.parallel_kernels(), flavours.parallel_kernels(spinning=False)
    assert spin is not sleep and spin.flavour == sleep.flavour
    for n in flavours._SOURCES:
        a, b = getattr(spin, n), getattr(sleep, n)
        if n in flavours._STREAMING:
            assert a.targetoptions.get("parallel") and not b.targetoptions.get("parallel"), n
            assert a.py_func.__qualname__ != b.py_func.__qualname__, n
        else:
            assert a.targetoptions.get("parallel") == b.targetoptions.get("parallel"), n
            assert a.py_func.__qualname__ == b.py_func.__qualname__, n


def test_unsorted_parallel_flavour_is_bit_identical_to_the_reference():
    # the exact loops: fast-math lets each compilation reassociate in its own way
    spec = make_spec("taylor_green", "corrected", nx=16, t_end=1.0,
                     overrides={"fastmath": "off"})
    pb = get_case("taylor_green").build(spec)
    a = Simulation(pb)
    assert a.k.flavour == "serial"
    b = Simulation(pb, kernels=flavours.parallel_kernels())
    for _ in range(10):
        a.step(1.0)
        b.step(1.0)
    for f in ("x", "z", "u", "w", "rho"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_sorting_permutes_every_field_and_outputs_in_problem_order(scheme):
    spec = make_spec("wavemaker", scheme, dp=0.1, t_end=1.0, overrides=TINY_FLUME)
    pb = get_case("wavemaker").build(spec)
    sim = SortedSimulation(pb, sort_every=1)
    # scramble first, so the sort has real work to do
    rng = np.random.default_rng(1)
    perm = rng.permutation(pb.n)
    full_x0 = np.zeros(pb.n)
    full_x0[sim.piston_mask] = sim.piston_x0
    for name in ("x", "z", "u", "w", "rho", "mass", "kind", "moves", "bound", "piston_mask",
                 "index"):
        setattr(sim, name, getattr(sim, name)[perm])
    if hasattr(sim, "normal_x"):
        sim.normal_x, sim.normal_z = sim.normal_x[perm], sim.normal_z[perm]
    sim.piston_x0 = full_x0[perm][sim.piston_mask]
    sim.sort_by_cell()
    assert sorted(sim.index.tolist()) == list(range(pb.n))
    snap = sim.snapshot()
    np.testing.assert_array_equal(snap["x"], pb.x)
    np.testing.assert_array_equal(snap["z"], pb.z)
    np.testing.assert_array_equal(sim.in_problem_order(sim.kind), pb.kind)
    np.testing.assert_array_equal(sim.in_problem_order(sim.mass), pb.mass)
    # piston offsets follow the piston particles' new order
    np.testing.assert_allclose(sim.x[sim.piston_mask] - sim.piston_x0, sim.piston.position(0.0),
                               atol=1e-12)
    # and the piston's indices with them: the prescribed state lands on the piston only
    x = sim.x.copy()
    sim.boundary_state(x, sim.u.copy(), sim.rho.copy(), 0.4)
    np.testing.assert_allclose(x[sim.piston_mask] - sim.piston_x0, sim.piston.position(0.4),
                               atol=1e-12)
    np.testing.assert_array_equal(x[~sim.piston_mask], sim.x[~sim.piston_mask])
    np.testing.assert_array_equal(sim.bound_at, np.flatnonzero(sim.kind != 0))
    # cell order: the cell index never decreases along the new numbering
    from backends.numba_ref.neighbours import bin_particles, make_grid

    g = make_grid(pb.domain, sim.radius, sim.x, sim.z)
    cell, _, _ = bin_particles(sim.x, sim.z, g.x0, g.z0, g.cx, g.cz, g.ncx, g.ncz)
    assert (np.diff(cell) >= 0).all()


def test_run_reports_threads_sorts_and_precision():
    spec = make_spec("taylor_green", nx=16, t_end=1.0,
                     overrides={"max_steps": 12, "threads": 1, "sort_every": 5,
                                "precision": "float32"})
    res = run_spec(spec, "numba_parallel")
    assert res.status == "ok"
    a = res.attrs
    assert a["threads"] == 1 and a["sorts"] == 3 and a["precision"] == "float32"
    assert res.tree["x"].dtype == np.float64  # stored in float64 whatever the precision
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS  # restored


def test_wait_policy_spins_only_where_the_threads_fit_beside_the_load():
    from backends.numba_parallel import choose_wait_policy

    assert choose_wait_policy(0.1, cpus=2, threads=2) == "active"
    assert choose_wait_policy(1.0, cpus=2, threads=2) == "passive"  # one other job
    assert choose_wait_policy(1.0, cpus=4, threads=2) == "active"
    assert choose_wait_policy(3.5, cpus=4, threads=2) == "passive"


def test_an_active_policy_spins_for_a_bounded_time_unless_told():
    from backends.numba_parallel import ACTIVE_SPIN_COUNT, bounded_spin

    assert bounded_spin({"OMP_WAIT_POLICY": "active"}) == {
        "GOMP_SPINCOUNT": str(ACTIVE_SPIN_COUNT)}
    assert bounded_spin({"OMP_WAIT_POLICY": "ACTIVE"}) == {
        "GOMP_SPINCOUNT": str(ACTIVE_SPIN_COUNT)}
    assert bounded_spin({"OMP_WAIT_POLICY": "passive"}) == {}
    assert bounded_spin({}) == {}
    assert bounded_spin({"OMP_WAIT_POLICY": "active", "GOMP_SPINCOUNT": "infinite"}) == {}
    # this process: whatever the policy, an active one came with its bound (or the user's)
    if os.environ.get("OMP_WAIT_POLICY", "").lower() == "active":
        assert "GOMP_SPINCOUNT" in os.environ


def test_the_load_is_read_from_the_tasks_running_now():
    from backends.numba_parallel import others_running_now, running_in_loadavg

    assert running_in_loadavg("1.95 1.90 2.12 3/127 19806") == 3
    assert running_in_loadavg("0.00 0.01 0.05 1/89 4242\n") == 1
    with pytest.raises((ValueError, IndexError)):
        running_in_loadavg("not a loadavg line")
    now = others_running_now(samples=3, interval=0.001)
    if os.path.exists("/proc/loadavg"):
        assert now is not None and now >= 0.0  # this reader is not counted
    else:
        assert now is None
