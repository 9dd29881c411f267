"""The hot loops with their switches compiled in (``Kernels.specialised``) give the generic
loops' numbers to the last bit, in both flavours, and come from the same source."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import compile as flavours
from backends.numba_ref import forces
from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.sweep import spec_sweep


def _flume(variant, kernels=None):
    (spec,) = spec_sweep("wavemaker", None, variant, dp=0.08, t_end=0.05)
    sim = Simulation(get_case("wavemaker").build(spec), kernels=kernels)
    for _ in range(8):  # a state with motion, free surface and piston in it
        sim.step(1.0)
    return sim


def _interact_args(sim):
    ev, tab = sim.ev, sim.table
    vol = sim.mass / sim.rho
    return (tab.pairs(), (tab.nbr, tab.dx, tab.dz, tab.count, tab.fk), sim.needs_table,
            sim.x, sim.z, (sim.mass, vol, sim.rho, sim.u, sim.w, ev.p), sim.kind,
            sim.moves, sim.include, sim.corrected, sim.corr, (sim.blending, sim.weight),
            ev.bmat, sim.force_params,
            (ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz), ev.ax, ev.az, ev.drho, ev.mu)


# the parallel flavour on the corrected flume only: its specialised interaction compiles
# for ~30 s on a cold cache, and the standard scheme's goes through the same source and
# the same parallel lowering as the corrected one's (the serial pair covers both schemes)
@pytest.mark.parametrize("variant,parallel", [("case4", False), ("SS", False), ("case4", True)])
def test_specialised_interaction_and_table_are_the_generic_ones_to_the_last_bit(variant,
                                                                                parallel):
    k = flavours.parallel_kernels() if parallel else flavours.reference_kernels()
    sim = _flume(variant, k)
    args = _interact_args(sim)
    outs = []
    for f in (k.interact, k.specialised("interact", forces.interact_flags(
            sim.needs_table, sim.corrected, sim.kernel, sim.force_params))):
        mu = f(*args)
        outs.append([mu] + [a.copy() for a in args[-4:]])
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    assert np.abs(outs[0][1]).max() > 0  # a real evaluation, not zeros
    tab = sim.table
    targs = (sim.x, sim.z, tab.radius, tab.lx, tab.lz, tab.px, tab.pz, tab.kernel, tab.h,
             tab.with_w, tab.cand, tab.ccount, tab.nbr, tab.dx, tab.dz, tab.wk, tab.fk,
             tab.count)
    outs = []
    for f in (k.compact_table,
              k.specialised("compact_table", (tab.px, tab.pz, tab.kernel, tab.with_w))):
        worst = f(*targs)
        outs.append([worst] + [a.copy() for a in targs[12:]])
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("parallel,fast", [(False, False), (False, True), (True, False)])
def test_specialised_moments_are_the_generic_ones_to_the_last_bit(parallel, fast):
    """To the last bit with the exact loops; to round-off with the fast-math ones."""
    from backends.numba_ref import operators

    k = flavours.parallel_kernels(fast) if parallel else flavours.reference_kernels(fast)
    sim = _flume("case4", k)
    tab, ev = sim.table, sim.ev
    vol = sim.mass / sim.rho
    # the corrected flume's switches, shifting without a surface, the gradients alone
    for sums, grads in ((operators.SUMS_SURFACE, True), (operators.SUMS_SHEPARD, False),
                        (operators.SUMS_NONE, True)):
        outs = []
        for f in (k.moments, k.specialised("moments", (sums, grads))):
            o = [np.zeros_like(a) for a in (ev.bmat, ev.det_a, ev.b_ok, ev.wsum, ev.cgx,
                                            ev.cgz, ev.gux, ev.guz, ev.gwx, ev.gwz)]
            f(tab.nbr, tab.dx, tab.dz, tab.count, sim.wk, sim.fk, vol, sim.include,
              sim.sp["min_det"], sim.self_w, sums, grads, sim.u, sim.w, *o)
            outs.append(o)
        for a, b in zip(*outs):
            if fast:  # each compilation may reassociate its sums its own way
                scale = max(float(np.abs(a).max()), 1e-300)
                assert float(np.abs(a - b).max()) <= 1e-12 * scale
            else:
                np.testing.assert_array_equal(a, b)
        assert np.abs(outs[0][0]).max() > 0  # B was formed: a real pass


def test_specialised_loops_are_compiled_once_per_flavour_and_flags_from_one_source():
    ref, par = flavours.reference_kernels(), flavours.parallel_kernels()
    flags = (True, True, 0, True, 0, 2, 0, False)
    a, b = ref.specialised("interact", flags), par.specialised("interact", flags)
    assert ref.specialised("interact", flags) is a  # made once
    assert a is not b and not a.targetoptions.get("parallel") and b.targetoptions["parallel"]
    # distinct qualified names keep the on-disk caches of flavours and flags apart
    names = {a.py_func.__qualname__, b.py_func.__qualname__,
             ref.specialised("interact", (False,) + flags[1:]).py_func.__qualname__}
    assert len(names) == 3
    with pytest.raises(KeyError):
        ref.specialised("predictor", (1,))
    with pytest.raises(ValueError, match="no hot function"):
        flavours.specialiser("not_a_hot_function")(lambda body, flags: None)


def test_auto_specialises_long_runs_only_and_on_off_are_obeyed():
    from backends.numba_ref.solver import SPECIALISE_WORK, specialise_loops

    def problem(**kw):
        (spec,) = spec_sweep("wavemaker", None, "case4", dp=0.08, **kw)
        return get_case("wavemaker").build(spec)

    long_run, short_run = problem(t_end=15.0), problem(t_end=0.5)
    assert specialise_loops(long_run, "auto") and not specialise_loops(short_run, "auto")
    assert specialise_loops(short_run, "on") and not specialise_loops(long_run, "off")
    # max_steps caps the steps counted
    (spec,) = spec_sweep("wavemaker", None, "case4", dp=0.08, t_end=15.0,
                         params={"max_steps": 10})
    assert not specialise_loops(get_case("wavemaker").build(spec), "auto")
    sp = long_run.spec.scheme_params
    steps = long_run.spec.t_end / (sp["cfl"] * long_run.h / long_run.c0)
    assert long_run.n * steps >= SPECIALISE_WORK > short_run.n * steps / 30.0
    with pytest.raises(ValueError, match="auto, on or off"):
        specialise_loops(short_run, "always")


def test_a_run_with_the_specialised_loops_is_the_generic_run_to_the_last_bit():
    import harness

    runs = {}
    for mode in ("off", "on"):  # the exact loops (fast-math reassociates per compilation)
        tree = harness.run("taylor_green", "standard", nx=16, t_end=0.05,
                           params={"specialise": mode, "fastmath": "off"})
        runs[mode] = tree
        assert tree.attrs["specialised_loops"] == (mode == "on")
    for v in ("x", "z", "u", "w", "rho", "p"):
        np.testing.assert_array_equal(runs["off"][v].values, runs["on"][v].values)


@pytest.mark.parametrize("loop,unit", [("interact", 1), ("interact_lanes", forces.LANE_BLOCK)])
def test_a_range_of_the_interaction_is_the_whole_loop_there_and_nothing_elsewhere(loop, unit):
    """``interact_range`` (``interact_lanes_range``, over blocks of LANE_BLOCK particles):
    the particles of the range get the whole loop's numbers to the last bit, every other
    particle is left as it was; the parallel flavour's specialised loops are made of
    such ranges, each run serially (``compile.ranges``)."""
    k = flavours.reference_kernels()
    sim = _flume("case4", k)
    args = _interact_args(sim)
    n = sim.pb.n
    mu_all = getattr(k, loop)(*args)
    whole = [a.copy() for a in args[-4:]]
    lo, hi = 1, 3 if unit > 1 else n // 3
    first, last = lo * unit, min(n, hi * unit)
    assert 0 < first < last < n
    outs = [np.full_like(a, -7.0) for a in whole]
    mu = getattr(k, loop + "_range")(*args[:-4], *outs, lo, hi)
    for got, ref in zip(outs, whole):
        np.testing.assert_array_equal(got[first:last], ref[first:last])
        assert (got[:first] == -7.0).all() and (got[last:] == -7.0).all()
    assert mu == whole[-1][first:last].max() and mu <= mu_all
    # the whole range is the whole loop
    outs = [np.zeros_like(a) for a in whole]
    full = n if unit == 1 else -(-n // unit)
    assert getattr(k, loop + "_range")(*args[:-4], *outs, 0, full) == mu_all
    for got, ref in zip(outs, whole):
        np.testing.assert_array_equal(got, ref)


def test_the_parallel_specialised_interaction_runs_serial_ranges():
    par = flavours.parallel_kernels()
    flags = (True, True, 0, True, 0, 2, 0, False)
    drv = par.specialised("interact", flags)
    assert drv.targetoptions["parallel"]
    # the driver calls the range loop, specialised with the same flags, not in parallel
    from numba.core.dispatcher import Dispatcher

    (serial,) = [c.cell_contents for c in drv.py_func.__closure__
                 if isinstance(c.cell_contents, Dispatcher)]
    assert "interact_range" in serial.py_func.__qualname__
    assert not serial.targetoptions.get("parallel")
    # as many ranges as RANGES_PER_THREAD x numba's thread count when the loop is made:
    # one compiled loop per thread count
    import numba

    def ranges_of(d):
        return dict(zip(d.py_func.__code__.co_freevars,
                        (c.cell_contents for c in d.py_func.__closure__)))["m"]

    assert ranges_of(drv) == flavours.RANGES_PER_THREAD * numba.get_num_threads()
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = par.specialised("interact", flags)
    finally:
        numba.set_num_threads(before)
    if before > 1:
        assert one is not drv
    assert ranges_of(one) == flavours.RANGES_PER_THREAD
    with pytest.raises(ValueError, match="no specialiser"):
        flavours.ranges("predictor", "interact_range")(lambda serial: None)
