"""Cell-linked-list neighbour search against the O(N^2) reference."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref.neighbours import NeighbourTable, make_grid
from harness.problem import Domain
from tests.helpers import brute_force_pairs


def _search(domain, x, z, radius, stride=32):
    grid = make_grid(domain, radius, x, z)
    tab = NeighbourTable(x.size, stride=stride)
    tab.update(x, z, radius, grid)
    return grid, tab


def _reference(x, z, radius, lx=None, lz=None):
    """Neighbour dicts {j: (dx, dz)} by brute force with minimum image where periodic."""
    sets = brute_force_pairs(x, z, radius, lx, lz)
    out = []
    for i, js in enumerate(sets):
        d = {}
        for j in js:
            dx = x[i] - x[j]
            dz = z[i] - z[j]
            if lx:
                dx -= lx * np.round(dx / lx)
            if lz:
                dz -= lz * np.round(dz / lz)
            d[j] = (dx, dz)
        out.append(d)
    return out


def _assert_same(tab, ref):
    assert tab.count.size == len(ref)
    for i, expect in enumerate(ref):
        c = int(tab.count[i])
        js = tab.nbr[i, :c].tolist()
        assert len(set(js)) == c, f"particle {i}: duplicate neighbours {js}"
        assert i not in js
        assert set(js) == set(expect), f"particle {i}"
        for k, j in enumerate(js):
            # the same subtraction (x_i - x_j, minus L round(.)) in both: equal to round-off
            assert tab.dx[i, k] == pytest.approx(expect[j][0], abs=1e-14)
            assert tab.dz[i, k] == pytest.approx(expect[j][1], abs=1e-14)


def _cloud(rng, n, lo=0.0, hi=1.0, edge_fraction=0.4, edge=0.05):
    """Uniform particles, a share of them within `edge` of the box sides, some exactly on 0."""
    x = rng.uniform(lo, hi, n)
    z = rng.uniform(lo, hi, n)
    m = int(edge_fraction * n)
    side = rng.integers(0, 4, m)
    t = rng.uniform(0.0, edge, m)
    x[:m] = np.where(side == 0, lo + t, np.where(side == 1, hi - t, x[:m]))
    z[:m] = np.where(side == 2, lo + t, np.where(side == 3, hi - t, z[:m]))
    x[m] = lo
    z[m + 1] = lo
    return x, z


@pytest.mark.parametrize("seed", [0, 1])
def test_open_box_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    x, z = _cloud(rng, 400)
    # a few particles outside the nominal box: the grid must extend over them
    x[-3:] = [-0.2, 1.3, 0.5]
    z[-3:] = [0.5, -0.1, 1.25]
    radius = 0.09
    dom = Domain(0.0, 1.0, 0.0, 1.0)
    _, tab = _search(dom, x, z, radius)
    ref = _reference(x, z, radius)
    assert sum(len(r) for r in ref) > 4 * x.size  # a dense enough test
    _assert_same(tab, ref)


@pytest.mark.parametrize("px,pz", [(True, False), (False, True), (True, True)],
                         ids=["periodic-x", "periodic-z", "periodic-xz"])
@pytest.mark.parametrize("radius", [0.09, 0.3], ids=["many-cells", "three-cells"])
def test_periodic_wrap_matches_brute_force(px, pz, radius):
    rng = np.random.default_rng(3)
    lx, lz = 1.0, 1.4
    x, z = _cloud(rng, 300, edge_fraction=0.5)
    x *= lx
    z *= lz
    dom = Domain(0.0, lx, 0.0, lz, periodic_x=px, periodic_z=pz)
    grid, tab = _search(dom, x, z, radius)
    if px:
        assert grid.ncx >= 3 and grid.cx >= radius
    ref = _reference(x, z, radius, lx if px else None, lz if pz else None)
    _assert_same(tab, ref)
    # the wrap is really exercised: some pairs are across the periodic boundary
    crossing = 0
    for i in range(x.size):
        c = tab.count[i]
        j = tab.nbr[i, :c]
        if px:
            crossing += int(np.sum(np.abs(x[i] - x[j]) > 0.5 * lx))
        if pz:
            crossing += int(np.sum(np.abs(z[i] - z[j]) > 0.5 * lz))
    assert crossing > 20


def test_non_periodic_axis_does_not_wrap():
    # two particles near opposite x sides are NOT neighbours without periodic_x
    x = np.array([0.01, 0.99, 0.5])
    z = np.array([0.5, 0.5, 0.5])
    _, tab = _search(Domain(0.0, 1.0, 0.0, 1.0), x, z, 0.1)
    assert tab.count.tolist() == [0, 0, 0]
    _, tab = _search(Domain(0.0, 1.0, 0.0, 1.0, periodic_x=True), x, z, 0.1)
    assert tab.count.tolist() == [1, 1, 0]
    assert tab.dx[0, 0] == pytest.approx(0.02, abs=1e-14)  # minimum image x_0 - x_1 + L
    assert tab.dx[1, 0] == pytest.approx(-0.02, abs=1e-14)


def test_stride_grows_when_a_cluster_overflows_it():
    rng = np.random.default_rng(5)
    radius = 0.1
    # 60 particles inside a disc of radius 0.04: each sees the 59 others (> stride 8)
    r = 0.04 * np.sqrt(rng.uniform(0, 1, 60))
    a = rng.uniform(0, 2 * np.pi, 60)
    xc, zc = 0.5 + r * np.cos(a), 0.5 + r * np.sin(a)
    xs, zs = rng.uniform(0, 1, 100), rng.uniform(0, 1, 100)
    x, z = np.concatenate([xc, xs]), np.concatenate([zc, zs])
    dom = Domain(0.0, 1.0, 0.0, 1.0, periodic_x=True, periodic_z=True)
    grid, tab = _search(dom, x, z, radius, stride=8)
    assert tab.stride >= 59
    assert tab.nbr.shape == tab.dx.shape == tab.dz.shape == (x.size, tab.stride)
    assert tab.count[:60].min() >= 59
    _assert_same(tab, _reference(x, z, radius, 1.0, 1.0))
    # a second update with the grown table keeps its stride and still matches
    stride = tab.stride
    tab.update(x, z, radius, grid)
    assert tab.stride == stride
    _assert_same(tab, _reference(x, z, radius, 1.0, 1.0))


def test_a_too_wide_first_stride_is_trimmed_to_the_largest_count():
    rng = np.random.default_rng(3)
    x, z = rng.uniform(0, 1, 300), rng.uniform(0, 1, 300)
    dom = Domain(0.0, 1.0, 0.0, 1.0, periodic_x=True, periodic_z=True)
    grid, tab = _search(dom, x, z, 0.1, stride=64)
    assert tab.stride == int(tab.count.max()) < 64
    assert tab.nbr.shape == tab.dx.shape == tab.dz.shape == (x.size, tab.stride)
    assert tab.nbr.flags.c_contiguous and tab.dx.flags.c_contiguous
    _assert_same(tab, _reference(x, z, 0.1, 1.0, 1.0))
    # later updates (denser or not) grow it where they must
    x2, z2 = (x + rng.normal(0, 0.02, x.size)) % 1.0, (z + rng.normal(0, 0.02, z.size)) % 1.0
    tab.update(x2, z2, 0.1, make_grid(dom, 0.1, x2, z2))
    assert tab.stride >= int(tab.count.max())
    _assert_same(tab, _reference(x2, z2, 0.1, 1.0, 1.0))


def test_table_is_reusable_after_particles_move():
    rng = np.random.default_rng(11)
    x, z = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
    dom = Domain(0.0, 1.0, 0.0, 1.0, periodic_x=True, periodic_z=True)
    grid, tab = _search(dom, x, z, 0.12)
    x2 = (x + rng.normal(0, 0.05, x.size)) % 1.0
    z2 = (z + rng.normal(0, 0.05, z.size)) % 1.0
    tab.update(x2, z2, 0.12, make_grid(dom, 0.12, x2, z2))
    _assert_same(tab, _reference(x2, z2, 0.12, 1.0, 1.0))


@pytest.mark.parametrize("px,pz,axis_len", [(True, False, 1.0), (False, True, 0.5)])
def test_periodic_length_below_three_cells_is_refused(px, pz, axis_len):
    # radius 0.2: 1.0 / 0.2 = 5 cells in x is fine, 0.5 / 0.2 = 2.5 -> 2 cells in z is not
    x = np.array([0.1, 0.2])
    z = np.array([0.1, 0.2])
    dom = Domain(0.0, 1.0, 0.0, 0.5, periodic_x=px, periodic_z=pz)
    radius = 0.2 if pz else 0.4
    with pytest.raises(ValueError, match="at least 3 cells") as exc:
        make_grid(dom, radius, x, z)
    assert f"periodic length {axis_len:g} " in str(exc.value)
    # the same geometry without periodicity on that axis builds a grid
    make_grid(Domain(0.0, 1.0, 0.0, 0.5), radius, x, z)
