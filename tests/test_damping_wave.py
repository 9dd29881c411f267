"""``damping_form = wave``: the damping zone damps the velocity about each particle's
period mean, so a slow flow (the start-up long wave, the return current) passes it."""

from __future__ import annotations

import numpy as np
import pytest

from backends.driver import Record
from backends.numba_ref import boundaries, solver
from harness.cases import get_case
from harness.errors import CapabilityError
from harness.registry import get_backend
from harness.resolve import make_spec
from harness.problem import FLUID, WALL

X0, X1, LAM, PERIOD, DT = 10.0, 14.0, 10.0, 2.0, 1e-3


def _zone_particles():
    x = np.array([9.0, 11.0, 12.0, 13.9, 12.0])   # one outside, three inside, one wall
    kind = np.array([FLUID, FLUID, FLUID, FLUID, WALL], np.int8)
    return x, kind


def test_a_steady_flow_through_the_zone_is_kept_and_the_velocity_form_damps_it():
    x, kind = _zone_particles()
    u = np.full(5, 0.03)
    w = np.full(5, -0.01)
    um, wm = u.copy(), w.copy()          # the means have settled on the flow
    boundaries.damp_wave(DT, x, u, w, kind, X0, X1, LAM, PERIOD, um, wm)
    np.testing.assert_array_equal(u, 0.03)
    np.testing.assert_array_equal(w, -0.01)
    uv, wv = np.full(5, 0.03), np.full(5, -0.01)
    boundaries.damp(DT, x, uv, wv, kind, X0, X1, LAM)
    inside = (x > X0) & (kind == FLUID)
    assert (uv[inside] < 0.03).all() and (uv[~inside] == 0.03).all()


def test_the_part_about_the_mean_is_damped_by_eq21s_factor():
    x, kind = _zone_particles()
    u = np.array([0.2, 0.2, -0.1, 0.3, 0.2])
    w = np.array([0.1, -0.2, 0.05, 0.0, 0.1])
    um = np.array([0.01, 0.02, -0.03, 0.0, 0.5])
    wm = np.zeros(5)
    u0, w0, um0 = u.copy(), w.copy(), um.copy()
    boundaries.damp_wave(DT, x, u, w, kind, X0, X1, LAM, PERIOD, um, wm)
    r = DT / PERIOD
    s = np.clip((x - X0) / (X1 - X0), 0.0, 1.0)
    f = np.maximum(0.0, 1.0 - DT * LAM * s * s)
    fluid = kind == FLUID
    um_new = um0 + r * (u0 - um0)
    np.testing.assert_allclose(um[fluid], um_new[fluid], rtol=1e-15)
    np.testing.assert_allclose(u[fluid], (um_new + f * (u0 - um_new))[fluid], rtol=1e-14)
    assert u[0] == u0[0] and w[0] == w0[0]               # outside the zone: undamped
    assert u[4] == u0[4] and um[4] == um0[4]             # a wall particle: untouched


def test_the_mean_follows_a_slow_flow_and_ignores_an_oscillation():
    """Driven by u = U + A sin(omega t) outside the zone, the running mean settles near U,
    within the ripple an exponential average of time constant T leaves of the
    oscillation, A / sqrt(1 + (omega T)^2)."""
    x = np.array([5.0])
    kind = np.array([FLUID], np.int8)
    um, wm = np.zeros(1), np.zeros(1)
    big_u, amp, om = 0.02, 0.3, 2 * np.pi / PERIOD
    for n in range(int(12 * PERIOD / DT)):
        u = np.array([big_u + amp * np.sin(om * n * DT)])
        boundaries.damp_wave(DT, x, u, np.zeros(1), kind, X0, X1, LAM, PERIOD, um, wm)
    ripple = amp / np.hypot(1.0, om * PERIOD)             # first-order low pass at omega
    assert abs(um[0] - big_u) <= 1.05 * ripple
    assert ripple < 0.5 * amp


def _tiny(t_end=0.2, **over):
    return make_spec("wavemaker", "corrected", dp=0.1, t_end=t_end, variant="case4",
                     overrides={"flume_length": 2.0, "probe_x": 1.0,
                                "damping_form": "wave", **over})


def test_the_means_are_state_a_checkpoint_carries():
    pb = get_case("wavemaker").build(_tiny())
    first = solver.Simulation(pb)
    for _ in range(10):
        first.step(1.0)
    assert np.abs(first.damp_u_mean).max() > 0
    state = first.save_state(Record(), 0.0)
    assert {"damping_u_mean", "damping_w_mean"} <= set(state.fields)
    again = solver.Simulation(pb)
    again.restore(state)
    np.testing.assert_array_equal(again.damp_u_mean, first.damp_u_mean)
    for _ in range(5):
        first.step(1.0)
        again.step(1.0)
    for k in ("x", "z", "u", "w", "rho"):
        np.testing.assert_array_equal(getattr(again, k), getattr(first, k), err_msg=k)
    plain = solver.Simulation(get_case("wavemaker").build(_tiny(damping_form="velocity")))
    assert "damping_u_mean" not in plain.save_state(Record(), 0.0).fields


def test_numba_parallel_runs_it_as_the_reference_does():
    """The means are per-particle arrays: numba_parallel's re-sort by cell must carry them
    (it permutes every per-particle array of the simulation), else the two part."""
    from backends.numba_parallel.solver import SortedSimulation

    pb = get_case("wavemaker").build(_tiny())
    ref = solver.Simulation(pb)
    par = SortedSimulation(pb, sort_every=3)
    for _ in range(30):
        ref.step(1.0)
        par.step(1.0)
    assert par.sorts > 1
    np.testing.assert_allclose(par.in_problem_order(par.u), ref.in_problem_order(ref.u),
                               rtol=0, atol=1e-10)
    np.testing.assert_allclose(par.in_problem_order(par.damp_u_mean),
                               ref.in_problem_order(ref.damp_u_mean), rtol=0, atol=1e-10)


def test_the_default_keeps_every_spec_hash():
    a = make_spec("wavemaker", "corrected", dp=0.1, t_end=0.2, variant="case4")
    b = make_spec("wavemaker", "corrected", dp=0.1, t_end=0.2, variant="case4",
                  overrides={"damping_form": "velocity"})
    c = make_spec("wavemaker", "corrected", dp=0.1, t_end=0.2, variant="case4",
                  overrides={"damping_form": "wave"})
    assert a.content_hash() == b.content_hash() != c.content_hash()
    assert "damping_form" not in a.to_json()


@pytest.mark.parametrize("name", ["cuda", "dualsphysics"])  # pysph has no wavemaker
def test_other_backends_refuse_it(name):
    be = get_backend(name)
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=0.2,
                     overrides={"flume_length": 2.0, "probe_x": 1.0, "damping_form": "wave"})
    with pytest.raises(CapabilityError, match="damping_form"):
        be.check(spec)
