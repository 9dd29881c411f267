"""Fourtakas's diffusion without the power arm where no pair of a run can reach it
(``ids.DDT_FOURTAKAS_SERIES``): the bound holds for every pair in the support, the
flume at the Table 3 resolutions gets it, and the interaction gives the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import compile as flavours
from backends.numba_ref import forces
from backends.numba_ref.solver import Simulation
from backends.sph import equations, ids
from harness.cases import get_case
from harness.sweep import spec_sweep


def test_the_reach_bounds_eps_of_every_pair_within_the_support():
    rng = np.random.default_rng(7)
    rho0, c0, gamma, radius = 1000.0, 50.9, 7.0, 0.098
    b_eos = equations.tait_coefficient(c0, rho0, gamma)
    for angle in rng.uniform(0.0, 2.0 * np.pi, 20):
        g = 9.81 * np.array([np.cos(angle), np.sin(angle)])
        reach = equations.series_reach(rho0, b_eos, float(np.hypot(*g)), radius)
        # pairs up to the support's edge, many along g where |eps| is largest
        r = radius * np.sqrt(rng.uniform(0.0, 1.0, 20000)) * (1.0 - 1e-12)
        phi = np.concatenate([rng.uniform(0.0, 2.0 * np.pi, 10000),
                              angle + rng.normal(0.0, 1e-6, 10000)])
        dx, dz = r * np.cos(phi), r * np.sin(phi)
        eps = np.abs(-rho0 * (g[0] * dx + g[1] * dz) / b_eos)
        assert eps.max() < reach
        assert eps.max() > 0.999 * reach / (1.0 + 1e-5)  # the bound is tight


def test_diffusion_form_takes_the_series_only_below_its_range():
    f = ids.DDT_FOURTAKAS
    assert ids.diffusion_form(f, 0.0, -9.81, 0.9 * ids.SERIES_EPS) == ids.DDT_FOURTAKAS_SERIES
    assert ids.diffusion_form(f, 0.0, -9.81, 1.1 * ids.SERIES_EPS) == f
    assert ids.diffusion_form(f, 0.0, -9.81) == f  # no bound given: the test per pair
    assert ids.diffusion_form(f, 0.0, 0.0, 0.0) == ids.DDT_MOLTENI
    assert ids.diffusion_form(ids.DDT_MOLTENI, 0.0, -9.81, 0.0) == ids.DDT_MOLTENI


def _flume(variant, dp, steps):
    (spec,) = spec_sweep("wavemaker", None, variant, dp=dp, t_end=1.0)
    sim = Simulation(get_case("wavemaker").build(spec),
                     kernels=flavours.reference_kernels(False))
    for _ in range(steps):
        sim.step(1.0)
    return sim


@pytest.mark.parametrize("variant,dp,code", [
    ("SS", 0.04, ids.DDT_FOURTAKAS_SERIES), ("case4", 0.04, ids.DDT_FOURTAKAS_SERIES),
    ("SS", 0.08, ids.DDT_FOURTAKAS), ("case4", 0.08, ids.DDT_FOURTAKAS)])
def test_the_flume_drops_the_power_where_its_support_cannot_reach_it(variant, dp, code):
    """dp 0.04 and finer: |eps| < 0.0026 over 2h; dp 0.08: up to 0.0052, past 0.005."""
    assert _flume(variant, dp, 0).force_params.diffusion == code


@pytest.mark.parametrize("variant", ["SS", "case4"])
def test_the_series_only_interaction_gives_the_bits_of_the_tested_one(variant):
    sim = _flume(variant, 0.04, 6)
    ev, tab = sim.ev, sim.table
    tab.update(sim.x, sim.z, sim.pb.domain, table=True)
    vol = sim.mass / sim.rho
    outs = []
    for code in (ids.DDT_FOURTAKAS, ids.DDT_FOURTAKAS_SERIES):
        prm = sim.force_params._replace(diffusion=code)
        res = [np.zeros(sim.x.size) for _ in range(4)]
        mu = sim.k.interact(
            tab.pairs(), (tab.nbr, tab.dx, tab.dz, tab.count, tab.fk), sim.needs_table,
            sim.x, sim.z, (sim.mass, vol, sim.rho, sim.u, sim.w, ev.p), sim.kind,
            sim.moves, sim.include, sim.corrected, sim.corr, (sim.blending, sim.weight),
            ev.bmat, prm, (ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz), *res)
        outs.append([mu] + res)
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    drho = outs[0][3]
    assert np.abs(drho).max() > 0.0  # a real evaluation, diffusion in it

