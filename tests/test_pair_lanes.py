"""The staged interaction loop (``pair_loop``, ``forces.interact_lanes``): when the solver
takes it, and that it computes what the gather loop computes, to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import compile as flavours
from backends.numba_ref.solver import Simulation, staged_pairs
from backends.sph import ids
from harness.registry import get_backend
from harness.cases import get_case
from harness.resolve import make_spec
from harness.sweep import spec_sweep


def test_auto_stages_the_fast_standard_interaction_without_the_power_in_reach():
    series, power = ids.DDT_FOURTAKAS_SERIES, ids.DDT_FOURTAKAS
    assert staged_pairs("auto", True, False, series)
    assert staged_pairs("auto", True, False, ids.DDT_MOLTENI)
    assert not staged_pairs("auto", True, False, power)  # a power call in every lane
    assert not staged_pairs("auto", True, True, series)  # the corrected scheme's table
    assert not staged_pairs("auto", False, False, series)  # the exact loops keep their order
    assert staged_pairs("lanes", False, True, power)
    assert not staged_pairs("gather", True, False, series)
    with pytest.raises(ValueError, match="pair_loop must be auto, gather or lanes"):
        staged_pairs("simd", True, False, series)


def _state(case, scheme, size, variant, fast, steps=6):
    if case == "wavemaker":
        (spec,) = spec_sweep("wavemaker", None, variant, dp=size, t_end=1.0)
    else:
        spec = make_spec(case, scheme, nx=size, t_end=1.0)
    sim = Simulation(get_case(case).build(spec), kernels=flavours.reference_kernels(fast))
    for _ in range(steps):
        sim.step(1.0)
    sim.table.update(sim.x, sim.z, sim.pb.domain, table=True)
    return sim


def _interact(sim, loop, stored):
    ev, tab = sim.ev, sim.table
    out = [np.zeros(sim.x.size) for _ in range(4)]
    mu = getattr(sim.k, loop)(
        tab.pairs(), (tab.nbr, tab.dx, tab.dz, tab.count, tab.fk), stored, sim.x, sim.z,
        (sim.mass, sim.mass / sim.rho, sim.rho, sim.u, sim.w, ev.p), sim.kind, sim.moves,
        sim.include, sim.corrected, sim.corr, (sim.blending, sim.weight), ev.bmat,
        sim.force_params, (ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz), *out)
    return [mu] + out


@pytest.mark.parametrize("case,scheme,size,variant", [
    ("wavemaker", None, 0.04, "SS"),      # walls, piston, candidates beyond the support
    ("wavemaker", None, 0.04, "case4"),   # corrected, the continuous switch's second pass
    ("taylor_green", "standard", 16, None),  # periodic: the minimum image when staging
])
@pytest.mark.parametrize("fast", [True, False])
def test_the_staged_loop_gives_the_gather_loops_numbers_to_round_off(case, scheme, size,
                                                                     variant, fast):
    sim = _state(case, scheme, size, variant, fast)
    if variant == "case4":
        assert sim.blending and np.any(sim.weight < 1.0)  # the second pass is exercised
    # from the Verlet candidates (with pairs beyond the support to drop) and from the table
    for stored in (False, True):
        ref = _interact(sim, "interact", stored)
        got = _interact(sim, "interact_lanes", stored)
        assert got[0] == pytest.approx(ref[0], rel=1e-12)  # max mu: one pair's value
        for a, b in zip(ref[1:], got[1:]):
            scale = float(np.max(np.abs(a)))
            assert scale > 0.0
            assert float(np.max(np.abs(a - b))) <= 1e-11 * scale


def test_a_run_records_the_loop_it_took_and_a_nan_still_diverges():
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.05)
    ds = get_backend("numba").run(get_case("taylor_green").build(spec))
    assert ds.attrs["status"] == "ok" and ds.attrs["pair_loop"] == "lanes"
    corrected = make_spec("taylor_green", "corrected", nx=16, t_end=0.05)
    assert get_backend("numba").run(get_case("taylor_green").build(corrected)).attrs[
        "pair_loop"] == "gather"
    gather = make_spec("taylor_green", "standard", nx=16, t_end=0.05,
                       overrides={"pair_loop": "gather"})
    assert get_backend("numba").run(get_case("taylor_green").build(gather)).attrs[
        "pair_loop"] == "gather"
    pb = get_case("taylor_green").build(spec)
    pb.rho[5] = np.nan  # a NaN neighbour is summed in a lane, not dropped
    bad = get_backend("numba").run(pb)
    assert bad.attrs["status"] == "diverged"
    # the default is hash-neutral: the runs stored before the parameter keep their keys
    assert make_spec("taylor_green", "standard", nx=16, t_end=0.05,
                     overrides={"pair_loop": "auto"}).content_hash() == spec.content_hash()
