"""The Verlet list with a skin: the table it gives is the exact neighbour table at every
evaluation, and a run's numbers do not depend on the skin."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref.compile import reference_kernels
from backends.numba_ref.neighbours import PackedRows, VerletList, neighbour_skin
from backends.numba_ref.solver import Simulation
from backends.sph import equations, ids
from harness.cases import get_case
from harness.problem import Domain
from harness.resolve import make_spec
from tests.test_neighbours import _cloud, _reference

RADIUS = 0.08


def _verlet(n, skin, radius=RADIUS):
    return VerletList(n, radius, skin, reference_kernels(), ids.WENDLAND, radius / 2.0,
                      with_w=True, stride=16)


def _assert_exact(tab, x, z, ref, h):
    """The table holds exactly the brute-force pairs, in ascending j, with their dx, dz
    and kernel values."""
    for i, expect in enumerate(ref):
        c = int(tab.count[i])
        js = tab.nbr[i, :c].tolist()
        assert js == sorted(expect), f"particle {i}: {js} against {sorted(expect)}"
        for k, j in enumerate(js):
            assert tab.dx[i, k] == pytest.approx(expect[j][0], abs=1e-14)
            assert tab.dz[i, k] == pytest.approx(expect[j][1], abs=1e-14)
            # near the edge of the support W ~ (2 - q)^4: compare on the scale of W(0)
            r = np.hypot(expect[j][0], expect[j][1])
            w0 = equations.kernel_w(ids.WENDLAND, 0.0, h)
            f0 = equations.kernel_f(ids.WENDLAND, 0.0, h)
            assert tab.fk[i, k] == pytest.approx(equations.kernel_f(ids.WENDLAND, r, h),
                                                 abs=1e-12 * abs(f0))
            assert tab.wk[i, k] == pytest.approx(equations.kernel_w(ids.WENDLAND, r, h),
                                                 abs=1e-12 * w0)


@pytest.mark.parametrize("periodic", [False, True])
def test_table_stays_exact_while_particles_move_within_half_the_skin(periodic):
    rng = np.random.default_rng(3)
    n, skin = 600, 0.2 * RADIUS
    x, z = _cloud(rng, n)
    domain = Domain(0.0, 1.0, 0.0, 1.0, periodic, periodic)
    lx = lz = 1.0 if periodic else None
    tab = _verlet(n, skin)
    moves = 0
    for _ in range(12):
        tab.update(x, z, domain)
        _assert_exact(tab, x, z, _reference(x, z, RADIUS, lx, lz), RADIUS / 2.0)
        # each particle moves a random 0-0.3 of the skin: some updates are within half
        # the skin of the last search (no search), others are not (a search)
        step = rng.uniform(0.0, 0.3 * skin, n)
        angle = rng.uniform(0.0, 2 * np.pi, n)
        x = x + step * np.cos(angle)
        z = z + step * np.sin(angle)
        if periodic:
            x %= 1.0
            z %= 1.0
        else:
            x = np.clip(x, 0.0, 1.0)
            z = np.clip(z, 0.0, 1.0)
        moves += 1
    assert 1 < tab.builds < moves, "the list was searched at every move, or never again"
    assert tab.evaluations == moves


def test_widths_are_counted_not_guessed():
    """With no width given, the first search and the first table each make their rows
    once, exactly as wide as the largest count, and hold exactly the pairs; a denser
    cloud later widens them."""
    rng = np.random.default_rng(8)
    n, skin = 500, 0.2 * RADIUS
    x, z = _cloud(rng, n)
    domain = Domain(0.0, 1.0, 0.0, 1.0, False, False)
    tab = VerletList(n, RADIUS, skin, reference_kernels(), ids.WENDLAND, RADIUS / 2.0,
                     with_w=True)
    assert tab.cand.shape == (n, 0) and tab.nbr.shape == (n, 0)  # nothing before a search
    tab.update(x, z, domain)
    assert tab.cand.shape[1] == int(tab.ccount.max())
    assert tab.stride == int(tab.count.max())
    for name in ("nbr", "dx", "dz", "wk", "fk"):
        assert getattr(tab, name).shape == (n, tab.stride), name
    _assert_exact(tab, x, z, _reference(x, z, RADIUS, None, None), RADIUS / 2.0)
    # squeeze the cloud to half its size: every particle has ~4x the neighbours
    first = tab.stride
    x2, z2 = 0.25 + 0.5 * x, 0.25 + 0.5 * z
    tab.update(x2, z2, domain)
    assert tab.stride == int(tab.count.max()) > first
    assert tab.cand.shape[1] == int(tab.ccount.max())
    _assert_exact(tab, x2, z2, _reference(x2, z2, RADIUS, None, None), RADIUS / 2.0)


def test_packed_rows_lie_end_to_end_and_widen_in_their_spare_columns():
    """Row i + 1 starts right where row i's last slot ends (no slots between a row's
    width and the next row); a width within the spare margin is viewed again in the same
    memory, a wider one gets new memory; narrowing keeps every row's first slots."""
    rows = PackedRows(5, {"a": np.int32, "b": np.float64}, margin=2)
    rows.fit(3)
    for name, itemsize in (("a", 4), ("b", 8)):
        arr = getattr(rows, name)
        assert arr.shape == (5, 3) and arr.flags.c_contiguous
        assert arr.strides == (3 * itemsize, itemsize)
    rows.b[:] = np.arange(15.0).reshape(5, 3)
    buf = rows.b.base
    rows.fit(5)  # 3 + margin 2: the same buffer
    assert rows.b.shape == (5, 5) and np.shares_memory(rows.b, buf)
    rows.fit(6)  # past the spare columns: a new buffer of 6 + 2 columns
    assert rows.b.shape == (5, 6) and not np.shares_memory(rows.b, buf)
    rows.b[:] = np.arange(30.0).reshape(5, 6)
    rows.tighten(4)  # 6 <= 4 + 2 margin: left as it is
    assert rows.width == 6
    rows.tighten(1)  # 6 > 1 + 4: narrowed to 1, the first slot of each row kept
    assert rows.b.shape == (5, 1) and rows.b.flags.c_contiguous
    assert rows.b[:, 0].tolist() == [0.0, 6.0, 12.0, 18.0, 24.0]


def test_a_runs_table_rows_are_as_wide_as_its_largest_neighbour_count():
    """After a few steps of a flume the neighbour table and the candidate rows carry no
    unused slots beyond the largest count (within the 2 margin a width may keep)."""
    spec = make_spec("wavemaker", "corrected", dp=0.1, t_end=1.0,
                     overrides={"flume_length": 3.0, "probe_x": 1.5})
    sim = Simulation(get_case("wavemaker").build(spec))
    for _ in range(5):
        sim.step(1.0)
    tab = sim.table
    assert tab.stride == int(tab.count.max())
    assert int(tab.ccount.max()) <= tab.cand.shape[1] <= int(tab.ccount.max()) + 2 * tab.margin


def test_a_move_past_half_the_skin_forces_a_search():
    rng = np.random.default_rng(4)
    x, z = _cloud(rng, 300)
    domain = Domain(0.0, 1.0, 0.0, 1.0)
    tab = _verlet(x.size, 0.1 * RADIUS)
    tab.update(x, z, domain)
    x2 = x.copy()
    x2[17] += 0.049 * RADIUS  # under half the skin: no search
    tab.update(x2, z, domain)
    assert tab.builds == 1
    x2[17] += 0.002 * RADIUS  # now past it
    tab.update(x2, z, domain)
    assert tab.builds == 2


def test_renumbering_follows_the_particles_without_a_search():
    rng = np.random.default_rng(5)
    x, z = _cloud(rng, 400)
    domain = Domain(0.0, 1.0, 0.0, 1.0, True, True)
    tab = _verlet(x.size, 0.2 * RADIUS)
    tab.update(x, z, domain)
    perm = rng.permutation(x.size)
    tab.renumber(perm)
    xp, zp = x[perm], z[perm]
    tab.update(xp, zp, domain)
    assert tab.builds == 1
    _assert_exact(tab, xp, zp, _reference(xp, zp, RADIUS, 1.0, 1.0), RADIUS / 2.0)


def test_skin_is_cut_to_keep_three_cells_on_a_short_periodic_axis():
    spec = make_spec("taylor_green", "standard", nx=8, t_end=0.01)
    pb = get_case("taylor_green").build(spec)
    radius = 0.3
    assert neighbour_skin(pb, radius, 0.5) == pytest.approx(pb.domain.lx / 3 - radius,
                                                            rel=1e-6)
    assert neighbour_skin(pb, radius, 0.0) == 0.0
    with pytest.raises(ValueError, match="neighbour_skin"):
        neighbour_skin(pb, radius, -0.1)


def _final_state(case, scheme, skin, **res):
    kw = {"variant": "case4"} if case == "wavemaker" and scheme == "corrected" else {}
    spec = make_spec(case, scheme, t_end=10.0, overrides={"neighbour_skin": skin}, **res,
                     **kw)
    sim = Simulation(get_case(case).build(spec))
    for _ in range(25):
        sim.step(1e9)
    return sim, np.stack([sim.x, sim.z, sim.u, sim.w, sim.rho])


@pytest.mark.parametrize("case,scheme,res", [
    ("taylor_green", "standard", {"nx": 24}),
    ("taylor_green", "corrected", {"nx": 24}),
    ("wavemaker", "corrected", {"dp": 0.1}),
])
def test_results_do_not_depend_on_the_skin(case, scheme, res):
    """Searching at every evaluation (skin 0) and rarely (a wide skin) give the same
    bits: each table is exact and in ascending j either way."""
    a, sa = _final_state(case, scheme, 0.0, **res)
    b, sb = _final_state(case, scheme, 0.5, **res)
    assert a.table.builds == 50  # two force evaluations per step, a search at each
    assert b.table.builds < a.table.builds
    np.testing.assert_array_equal(sa, sb)
