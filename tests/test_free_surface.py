"""The free-surface rule of the corrected scheme (eq. (19), Table 2 step 7) on still and
disordered flumes, and the literal reading's known failure (``docs/free-surface.md``).

The default rule is eq. (19)'s first criterion alone, det A_i <= 0.65; the literal
reading ANDs all four (``--variant case4_eq19``, or fs_kernel_sum=0.95, fs_grad_sum=0.13,
fs_norm_b=2). What the tests hold the code to: the partition Table 2 asks for (the
surface particles, and no other, on the standard operators), on lattices whose surface
row is known by construction.
"""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref.solver import Simulation
from backends.sph import equations
from harness.cases import get_case
from harness.problem import FLUID
from harness.resolve import make_spec

CASE = get_case("wavemaker")
SHORT = {"flume_length": 2.0, "probe_x": 1.0}
LITERAL = {"fs_kernel_sum": 0.95, "fs_grad_sum": 0.13, "fs_norm_b": 2.0}


def _spec(dp=0.04, **over):
    return make_spec("wavemaker", "corrected", dp=dp, t_end=1.0, overrides={**SHORT, **over})


def _evaluated(pb):
    sim = Simulation(pb)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho, 0.0)
    return sim


def _lattice(spec, disorder=0.0, seed=7):
    """The case's particles, the fluid moved by a seeded uniform fraction of dp, with
    the masks of the top row and of every other fluid particle (the lattice rows)."""
    pb = CASE.build(spec)
    fl = pb.kind == FLUID
    row = np.round(pb.z / pb.attrs["dz_fluid"] - 0.5).astype(int)
    top = fl & (row == pb.attrs["fluid_rows"] - 1)
    if disorder:
        rng = np.random.default_rng(seed)
        pb.x[fl] += rng.uniform(-disorder, disorder, fl.sum()) * spec.dp
        pb.z[fl] += rng.uniform(-disorder, disorder, fl.sum()) * spec.dp
    return pb, top, fl & ~top


def test_the_default_rule_is_the_determinant_criterion_alone():
    sp = _spec().scheme_params
    assert (sp["fs_det_b"], sp["fs_kernel_sum"], sp["fs_grad_sum"], sp["fs_norm_b"]) == \
        (0.65, 0.0, 0.0, 0.0)
    for name in ("case1", "case4", "case8", "case11"):
        sp = make_spec("wavemaker", "auto", variant=name).scheme_params
        assert sp["fs_kernel_sum"] == sp["fs_grad_sum"] == sp["fs_norm_b"] == 0.0
        assert sp["wall_guard"] == "kinematic"
        assert sp["fs_blend"] == 0.1  # the continuous switch of step 7
    sp = make_spec("wavemaker", "auto", variant="case4_eq19").scheme_params
    assert (sp["fs_kernel_sum"], sp["fs_grad_sum"], sp["fs_norm_b"], sp["wall_guard"],
            sp["fs_blend"]) == (0.95, 0.13, 2.0, "none", 0.0)  # literal: the plain switch


@pytest.mark.parametrize("disorder,seed", [(0.0, 0), (0.1, 7), (0.2, 7), (0.2, 11)])
def test_the_default_rule_flags_the_top_row_and_no_interior_particle(disorder, seed):
    pb, top, interior = _lattice(_spec(), disorder, seed)
    sim = _evaluated(pb)
    flagged = sim.fs == 1
    assert flagged[top].all()
    assert not flagged[interior].any()
    assert not flagged[pb.kind != FLUID].any()
    # Table 2 step 7: flagged particles on the standard operators, the rest corrected
    assert not sim.corr[flagged].any() and sim.corr[interior].all()


def test_zero_thresholds_leave_their_criterion_out():
    """A threshold of 0 drops its criterion: (0.65, 0, 0, 0) is det A_i <= 0.65 for any
    values of the other three; each positive threshold is ANDed."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        det, ws, gx, gz = rng.uniform(0, 1.2), rng.uniform(0.5, 1.2), *rng.normal(0, 3, 2)
        b = rng.uniform(-3, 3, 3)
        ok = bool(rng.integers(2))
        args = (det, ws, gx, gz, ok, b[0], b[1], b[2], 0.1)
        assert equations.free_surface_eq19(*args, (0.65, 0.0, 0.0, 0.0)) == (det <= 0.65)
        for k, t in ((1, 0.95), (2, 0.13), (3, 2.0)):
            lim = [0.65, 0.0, 0.0, 0.0]
            lim[k] = t
            alone = [ws < t, 0.1 * np.hypot(gx, gz) > t,
                     (not ok) or np.sqrt(b[0] ** 2 + 2 * b[1] ** 2 + b[2] ** 2) > t][k - 1]
            assert equations.free_surface_eq19(*args, tuple(lim)) == ((det <= 0.65) and alone)


def test_the_literal_reading_misses_a_surface_particle_squeezed_between_its_neighbours():
    """The literal reading's known failure (case4 diverges at 2.5 s at dp 0.066): a top-row
    particle whose two neighbours came within 0.7 dp of it has a Shepard sum above 0.95,
    so the four criteria ANDed leave it on the corrected operators with |B_i| ~ 2.5
    between two flagged neighbours; det A_i <= 0.65 flags it."""
    for over, flagged in ((LITERAL, False), ({}, True)):
        spec = _spec(**over)
        pb, top, _ = _lattice(spec)
        row = np.flatnonzero(top)
        row = row[np.argsort(pb.x[row])]
        left, mid, right = row[24:27]
        dx = pb.attrs["dx_fluid"]
        pb.x[left], pb.x[right] = pb.x[mid] - 0.7 * dx, pb.x[mid] + 0.7 * dx
        sim = _evaluated(pb)
        ev = sim.ev
        b = ev.bmat[mid]
        assert ev.det_a[mid] < 0.4 and ev.wsum[mid] > 1.0
        assert np.sqrt(b[0, 0] ** 2 + 2 * b[0, 1] ** 2 + b[1, 1] ** 2) > 2.4
        assert sim.fs[left] == sim.fs[right] == 1
        assert bool(sim.fs[mid] == 1) is flagged
        assert bool(sim.corr[mid] == 0) is flagged


def test_the_literal_reading_misses_part_of_a_disordered_top_row():
    """At 0.2 dp disorder the four criteria ANDed flag 84 % of the top row (the Shepard
    sum reaches 1.06 and |B_i|_F drops to 1.99 on it); the default flags all of it."""
    pb, top, interior = _lattice(_spec(**LITERAL), 0.2, 7)
    sim = _evaluated(pb)
    share = float(np.mean(sim.fs[top] == 1))
    assert 0.7 < share < 0.9
    assert not sim.fs[interior].any()


def test_the_printed_kernel_sum_threshold_with_the_other_three_flags_no_free_surface():
    """The paper's numbers as printed, 0.18 for the Shepard sum: nothing is flagged."""
    for disorder in (0.0, 0.2):
        pb, top, _ = _lattice(_spec(fs_kernel_sum=0.18, fs_grad_sum=0.13, fs_norm_b=2.0),
                              disorder)
        assert _evaluated(pb).fs.sum() == 0


@pytest.mark.nightly
def test_the_literal_reading_diverges_where_the_default_runs():
    """case4 at dp 0.066 (about 3 min of one core each): the literal reading's surface
    particle next to the piston blows up at 2.5 s; the default rule runs past it."""
    from harness.runner import run_spec

    for variant, status in (("case4_eq19", "diverged"), ("case4", "ok")):
        spec = make_spec("wavemaker", "auto", variant=variant, dp=0.066, t_end=3.0)
        res = run_spec(spec, "numba")
        assert res.status == status, (variant, res.reason)
        if status == "diverged":
            assert 2.4 < float(res.tree.attrs["diverged_time"]) < 3.0


def test_the_hysteresis_holds_a_flag_until_det_a_passes_the_release_value():
    """fs_det_release: a particle flagged at the previous evaluation keeps its flag while
    det A_i <= the release value; an unflagged one is flagged by eq. (19) alone; a release
    value <= fs_det_b is no hysteresis."""
    from backends.numba_ref import boundaries
    det = np.array([0.60, 0.70, 0.70, 0.79, 0.81, 0.90, 0.60])
    before = np.array([0, 0, 1, 1, 1, 1, 1], np.uint8)
    n = det.size
    kind = np.full(n, FLUID, np.int8)
    kind[-1] = 1  # a wall particle is never flagged
    bmat = np.tile(np.eye(2), (n, 1, 1))

    def flags(release):
        fs = before.copy()
        boundaries.free_surface_flags(kind, det, np.ones(n, np.uint8), bmat, np.ones(n),
                                      np.zeros(n), np.zeros(n), 0.1, 0.65, 0.0, 0.0, 0.0,
                                      release, fs)
        return fs.tolist()

    assert flags(0.80) == [1, 0, 1, 1, 0, 0, 0]
    assert flags(0.0) == flags(0.65) == [1, 0, 0, 0, 0, 0, 0]
