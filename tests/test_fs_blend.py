"""The continuous switch of the operators at the free surface (``fs_blend``): a particle
just above eq. (19)'s det A_i threshold takes a weighted mix of the corrected and the
standard operators' forces, the weight rising linearly from 0 at the threshold, so its
force does not jump when det A_i crosses it (``docs/free-surface.md``)."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import compile as flavours
from backends.numba_ref import forces
from backends.numba_ref.solver import Simulation
from backends.sph import equations
from backends.sph import pairs as pair_eqs
from harness.cases import get_case
from harness.sweep import spec_sweep


def test_the_weight_rises_from_zero_at_the_threshold_to_one_across_the_band():
    t, w = 0.65, 0.1
    assert equations.correction_weight(0.60, t, w) == 0.0
    assert equations.correction_weight(t, t, w) == 0.0
    assert equations.correction_weight(t + 1e-9, t, w) == pytest.approx(1e-8)  # continuous
    assert equations.correction_weight(0.70, t, w) == pytest.approx(0.5)
    assert equations.correction_weight(0.75, t, w) == pytest.approx(1.0)
    assert equations.correction_weight(0.76, t, w) == 1.0
    assert equations.correction_weight(0.95, t, w) == 1.0
    assert equations.correction_weight(0.30, t, 0.0) == 1.0  # no band: the plain switch


def test_the_blend_of_two_accumulations_is_their_weighted_mean_and_the_larger_mu():
    a, b = (1.0, 2.0, 3.0, 4.0, 0.5), (-1.0, 0.0, 1.0, 4.0, 0.7)
    assert pair_eqs.blend_sums(a, b, 1.0) == a[:4] + (0.7,)
    assert pair_eqs.blend_sums(a, b, 0.0) == b[:4] + (0.7,)
    assert pair_eqs.blend_sums(a, b, 0.25) == pytest.approx((-0.5, 0.5, 1.5, 4.0, 0.7))


def _flume(blend):
    (spec,) = spec_sweep("wavemaker", None, "case4", dp=0.08, t_end=0.05,
                         params={"fs_blend": blend})
    sim = Simulation(get_case("wavemaker").build(spec))
    for _ in range(8):  # a state with motion, free surface and piston in it
        sim.step(1.0)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    return sim


def _forces(sim, kernels, weight, corr=None, blending=True, specialised=False):
    ev, tab = sim.ev, sim.table
    vol = sim.mass / sim.rho
    out = [np.zeros_like(ev.ax) for _ in range(4)]
    f = (kernels.specialised("interact", forces.interact_flags(
        sim.needs_table, sim.corrected, sim.kernel, sim.force_params, blending))
        if specialised else kernels.interact)
    f(tab.pairs(), (tab.nbr, tab.dx, tab.dz, tab.count, tab.fk), sim.needs_table, sim.x,
      sim.z, (sim.mass, vol, sim.rho, sim.u, sim.w, ev.p), sim.kind, sim.moves, sim.include,
      sim.corrected, sim.corr if corr is None else corr, (blending, weight), ev.bmat,
      sim.force_params, (ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz), *out)
    return out


@pytest.mark.parametrize("specialised", [False, True])
def test_a_blended_particle_gets_the_weighted_forces_of_both_operators(specialised):
    # the reference flavour: numba_parallel compiles the same source (compile.py), and
    # its parallel build costs ~30-70 s here, too much for the default suite
    k = flavours.reference_kernels()
    sim = _flume(0.1)
    n = sim.x.size
    on = np.flatnonzero(sim.corr == 1)
    assert on.size > 0
    corrected = _forces(sim, k, np.ones(n), blending=False, specialised=specialised)
    standard = _forces(sim, k, np.ones(n), corr=np.zeros_like(sim.corr), blending=False,
                       specialised=specialised)
    # weight 1 everywhere: the corrected operators exactly; weight 0: the standard ones
    for a, b in zip(_forces(sim, k, np.ones(n), specialised=specialised), corrected):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(_forces(sim, k, np.zeros(n), specialised=specialised)[:3], standard[:3]):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
    weight = np.linspace(0.0, 1.0, n)
    mixed = _forces(sim, k, weight, specialised=specialised)
    for a, c, s in zip(mixed[:3], corrected[:3], standard[:3]):
        want = np.where(sim.corr == 1, weight * c + (1 - weight) * s, c)
        np.testing.assert_allclose(a, want, rtol=1e-12, atol=1e-12 * np.abs(c).max())
    # the two operators differ where the weight matters (else the test is empty)
    assert np.abs(corrected[0][on] - standard[0][on]).max() > 1e-3 * np.abs(standard[0]).max()


def test_the_solver_blends_the_particles_of_the_band_only():
    sim = _flume(0.3)  # a band wide enough that some fluid particles of this state lie in it
    det, corr, wt = sim.ev.det_a, sim.corr, sim.weight
    fluid = sim.kind == 0
    band = fluid & (corr == 1) & (det < sim.sp["fs_det_b"] + 0.3)
    assert band.any()
    np.testing.assert_allclose(wt[band], (det[band] - sim.sp["fs_det_b"]) / 0.3)
    # everything else as without the band: fluid and walls on their operators, weight 1
    assert np.all(wt[(corr == 1) & ~band] == 1.0) and np.all(wt[corr == 0] == 0.0)
    assert sim.blending and not _flume(0.0).blending


def test_the_default_band_is_in_the_hash_and_the_plain_switch_keeps_the_old_hash():
    """fs_blend = 0 (the plain switch) is left out of the spec's hash, so a run made
    before the parameter existed is found again with --set fs_blend=0; the default
    band is in it, so runs with and without it are never mixed up in the cache."""
    (default,) = spec_sweep("wavemaker", None, "case4", dp=0.08, t_end=0.05)
    (zero,) = spec_sweep("wavemaker", None, "case4", dp=0.08, t_end=0.05,
                         params={"fs_blend": 0.0})
    assert default.scheme_params["fs_blend"] == 0.1
    assert default.to_dict()["scheme_params"]["fs_blend"] == 0.1
    assert "fs_blend" not in zero.to_dict()["scheme_params"]
    assert default.content_hash() != zero.content_hash()
    # Taylor-Green has no free surface: the band is in its spec but blends nothing
    tg = Simulation(get_case("taylor_green").build(
        spec_sweep("taylor_green", "corrected", None, nx=16, t_end=0.01)[0]))
    assert not tg.blending

