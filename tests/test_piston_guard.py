"""Fast tests of the no-penetration guard (``wall_guard``) and of the check that ends a
run at the first fluid particle behind the piston or inside a wall (reference backend,
a 1 m flume at dp 0.1: 70 fluid particles; ``docs/free-surface.md``).

What they hold the code to: the guard's definition (a fluid particle behind a wall's
face goes back onto it and keeps no velocity into the wall, relative to the wall), the
first-layer bookkeeping it relies on (exact on the case's lattice), and the check's
tolerance (half a spacing behind the face, the centre line of the wall's first layer).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.driver import Diverged
from backends.numba_ref import boundaries
from backends.numba_ref.solver import Simulation
from backends.sph import equations
from harness.cases import get_case
from harness.problem import FLUID, PISTON, WALL
from harness.resolve import make_spec

CASE = get_case("wavemaker")
TINY = {"flume_length": 1.0, "probe_x": 0.5}


def _problem(scheme="corrected", ramp=1.0, **over):
    spec = make_spec("wavemaker", scheme, dp=0.1, t_end=0.2,
                     overrides={**TINY, "ramp_periods": ramp, **over})
    return CASE.build(spec)


def _first_column_top(pb):
    """The fluid particle of the first column (next to the piston) in the top row."""
    fl = np.flatnonzero(pb.kind == FLUID)
    col = fl[pb.x[fl] < pb.attrs["dx_fluid"]]
    return int(col[np.argmax(pb.z[col])])


def _pushed(pb):
    """The surface particle next to the piston, 0.005 m from its face, given 2 m/s
    towards the piston; its index."""
    i = _first_column_top(pb)
    pb.x[i] = 0.05 * pb.dp
    pb.u[i] = -2.0
    return i


def test_the_guard_puts_a_particle_back_on_the_face_without_its_velocity_into_the_wall():
    half = 0.05
    # boundary particle at the origin, normal +x (a piston's first layer), moving at 0.3
    nx, nz, uj, wj = 1.0, 0.0, 0.3, 0.0
    # 0.02 behind the face (x = half), moving into the wall and along it
    x, z, u, w = equations.wall_guard(0.03, 0.01, -0.5, 0.2, 0.0, 0.0, uj, wj, nx, nz, half)
    assert (x, z) == (pytest.approx(half), 0.01)
    assert u == pytest.approx(uj) and w == 0.2  # relative normal velocity 0, tangent kept
    # moving away from the wall faster than it: the velocity stays, the position is fixed
    x, z, u, w = equations.wall_guard(0.03, 0.01, 0.8, 0.0, 0.0, 0.0, uj, wj, nx, nz, half)
    assert x == pytest.approx(half) and u == 0.8
    # in front of the face, or beside the cell along the wall: untouched
    for xi, zi in ((half, 0.0), (0.07, 0.0), (0.03, 0.051)):
        assert equations.wall_guard(xi, zi, -0.5, 0.0, 0.0, 0.0, uj, wj, nx, nz, half) == \
            (xi, zi, -0.5, 0.0)
    # a slanted wall: the push is along its normal
    s = math.sqrt(0.5)
    x, z, _, _ = equations.wall_guard(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -s, s, half)
    dn, dt = equations.wall_offset(x, z, -s, s)
    assert dn == pytest.approx(half) and dt == pytest.approx(-0.01 * s)


def test_first_layer_is_the_wall_row_next_to_the_fluid():
    pb = _problem()
    nrm = pb.normal
    outer = boundaries.first_layer(pb.x, pb.z, pb.kind, np.ascontiguousarray(nrm[:, 0]),
                                   np.ascontiguousarray(nrm[:, 1]), pb.dp)
    dx, dz = pb.attrs["dx_fluid"], pb.attrs["dz_fluid"]
    piston = pb.kind == PISTON
    bed = (pb.kind == WALL) & (nrm[:, 1] == 1.0)
    right = (pb.kind == WALL) & (nrm[:, 0] == -1.0)
    face = (outer & boundaries.FACE) != 0
    assert np.all(face[piston] == (np.abs(pb.x[piston] + 0.5 * dx) < 1e-9))
    assert np.all(face[bed] == (np.abs(pb.z[bed] + 0.5 * dz) < 1e-9))
    assert np.all(face[right] == (np.abs(pb.x[right] - 1.0 - 0.5 * dx) < 1e-9))
    assert not outer[pb.kind == FLUID].any()
    # the upper faces: the top row of every piston column and of the far wall, no bed row
    top = (outer & boundaries.TOP) != 0
    for wall in (piston, right):
        for xc in np.unique(np.round(pb.x[wall], 9)):
            col = wall & (np.abs(pb.x - xc) < 1e-9)
            assert np.array_equal(top[col], pb.z[col] == pb.z[col].max())
    assert not top[bed & ~right & ~piston].any()


def test_the_top_guard_puts_a_particle_on_the_upper_face_and_leaves_the_side_face_alone():
    half = 0.05
    # top-row boundary particle at the origin, sinking with the piston at -0.1 m/s
    z, w = equations.top_guard(0.01, -0.02, -1.5, 0.0, 0.0, -0.1, half)
    assert z == pytest.approx(half) and w == -0.1  # on the face, no velocity into it
    z, w = equations.top_guard(0.01, 0.03, 0.4, 0.0, 0.0, -0.1, half)
    assert z == pytest.approx(half) and w == 0.4  # rising faster than the wall: kept
    # above the face, beside the column, or on its side face (|dx| = half): untouched
    for xi, zi in ((0.01, half), (0.01, 0.07), (0.06, 0.0), (half, 0.0), (-half, 0.0)):
        assert equations.top_guard(xi, zi, -1.0, 0.0, 0.0, 0.0, half) == (zi, -1.0)
    # the check: the upper half of a top-row particle's cell is on the face, not inside
    assert equations.on_wall_top(0.0, True) and equations.on_wall_top(0.04, True)
    assert not equations.on_wall_top(-0.01, True) and not equations.on_wall_top(0.04, False)


def _over_the_piston(pb, depth, speed):
    """A surface particle moved over the piston's second column, ``depth`` below its
    top face, falling at ``speed``; its index and the column's top-row z."""
    i = _first_column_top(pb)
    piston = np.flatnonzero(pb.kind == PISTON)
    cols = np.unique(np.round(pb.x[piston], 9))
    xc = cols[-2]  # the column behind the first layer
    ztop = pb.z[piston].max()
    pb.x[i], pb.z[i], pb.u[i], pb.w[i] = xc + 0.1 * pb.dp, ztop + 0.5 * pb.dp - depth, 0.0, -speed
    return i, ztop


def test_a_particle_falling_onto_the_piston_top_is_put_on_it():
    """A fluid particle thrown over the piston lands on its top (the failure of case3 at
    dp 0.08 before the guard had the upper face): with the guard it is put back on the
    face at every step and the run goes on; without, the check names it inside the
    piston once it is past the top row's centre."""
    pb = _problem(ramp=0.0, wall_guard="kinematic")
    i, ztop = _over_the_piston(pb, 0.2 * pb.dp, 6.0)
    sim = Simulation(pb)
    for _ in range(10):
        sim.step(1.0)
        sim.check(sim.t)
        assert sim.z[i] >= ztop + 0.5 * pb.dp - 1e-12
    assert sim.wall_guard_corrections >= 1
    pb = _problem(ramp=0.0, wall_guard="none")
    i, _ = _over_the_piston(pb, 0.2 * pb.dp, 6.0)
    ds = Simulation(pb).run()
    assert ds.attrs["status"] == "diverged"
    assert ds.attrs["reason"].startswith(f"fluid particle {i} is inside the piston")


def test_a_particle_pushed_against_the_moving_piston_at_the_surface_is_pushed_back():
    """The surface particle next to the piston, thrown at the advancing piston (no ramp:
    it moves at 0.27 m/s from the start): with the guard it never gets behind the face;
    where the guard caught it, it leaves the step on the face at the piston's speed, not
    into it."""
    pb = _problem(ramp=0.0, wall_guard="kinematic")
    i = _pushed(pb)
    sim = Simulation(pb)
    assert sim.sp["wall_guard"] == "kinematic"
    caught = 0
    for _ in range(40):
        sim.step(1.0)
        sim.check(sim.t)
        face, up = sim.piston.position(sim.t), sim.piston.velocity(sim.t)
        gap = sim.x[i] - face
        assert gap >= -1e-12
        if abs(gap) < 1e-12:  # put back on the face this step
            caught += 1
            assert sim.u[i] >= up - 1e-12
    assert caught >= 1
    assert sim.fs[i] == 1  # it is a free-surface particle (standard operators)
    # the corrections are counted (other particles may be caught too) and reported
    assert sim.wall_guard_corrections >= caught
    assert sim.extra_attrs()["wall_guard_corrections"] == sim.wall_guard_corrections


def test_without_the_guard_the_check_fires_at_the_first_particle_inside_the_piston():
    """The same push with wall_guard = none: the run ends as diverged within a few
    steps, at the particle that got more than half a spacing into the piston, not
    later when it leaves the box."""
    pb = _problem(ramp=0.0, wall_guard="none")
    i = _pushed(pb)
    ds = Simulation(pb).run()
    assert ds.attrs["status"] == "diverged"
    assert ds.attrs["reason"].startswith(f"fluid particle {i} is inside the piston")
    assert "wall_guard_corrections" not in ds.attrs  # no guard, no count
    t = ds.attrs["diverged_time"]
    x = ds["diverged_x"].values[i]
    face = pb.piston.position(t)
    # the first step past the first layer's centre line, half a spacing behind the face
    assert face - pb.dp < x < face - 0.5 * pb.dp
    assert t < 0.1


def _checked(pb, i, x, z):
    pb.x[i], pb.z[i] = x, z
    sim = Simulation(pb)
    sim.check(0.0)


def test_the_check_tolerates_half_a_spacing_and_names_the_wall_or_the_piston():
    pb = _problem()
    fl = np.flatnonzero(pb.kind == FLUID)
    i = int(fl[np.argmin(np.hypot(pb.x[fl] - 0.55, pb.z[fl]))])  # bottom row, mid-flume
    dz = pb.attrs["dz_fluid"]
    _checked(_problem(), i, 0.55, -0.3 * dz)  # behind the bed's face, before its first row
    with pytest.raises(Diverged, match=f"fluid particle {i} is inside the wall"):
        _checked(_problem(), i, 0.55, -0.6 * dz)
    with pytest.raises(Diverged, match=f"fluid particle {i} is inside the wall"):
        _checked(_problem(), i, 0.55, -1.5 * dz)  # in the bed's second row
    with pytest.raises(Diverged, match=f"fluid particle {i} is inside the piston"):
        _checked(_problem(), i, -0.7 * pb.dp, 0.3)
    with pytest.raises(Diverged, match=f"fluid particle {i} is behind the piston"):
        _checked(_problem(), i, -0.6, 0.3)  # behind its back face (four layers)
    # above the piston's top it is not behind it
    _checked(_problem(), i, -0.1, 1.2)
    # within half a spacing of the top face it is on the face; below the top row's
    # centre it is inside
    pb = _problem()
    ztop = pb.z[pb.kind == PISTON].max()
    _checked(_problem(), i, -0.15, ztop + 0.2 * pb.dp)
    with pytest.raises(Diverged, match=f"fluid particle {i} is inside the piston"):
        _checked(_problem(), i, -0.15, ztop - 0.2 * pb.dp)


def test_the_sorted_parallel_backend_guards_and_checks_like_the_reference():
    """numba_parallel renumbers its particles by cell (every step here): the guard's and
    the check's per-particle arrays follow, so it agrees with the reference."""
    from backends.numba_parallel.solver import SortedSimulation

    out = []
    for make in (Simulation, lambda p: SortedSimulation(p, sort_every=1)):
        pb = _problem(ramp=0.0, wall_guard="kinematic")
        i = _pushed(pb)
        sim = make(pb)
        for _ in range(12):
            sim.step(1.0)
            sim.check(sim.t)
        out.append((i, sim.in_problem_order(sim.x), sim.in_problem_order(sim.u)))
    (i, xa, ua), (_, xb, ub) = out
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-9)
    pb = _problem(ramp=0.0, wall_guard="none")
    i = _pushed(pb)
    ds = SortedSimulation(pb, sort_every=1).run()
    assert ds.attrs["reason"].startswith(f"fluid particle {i} is inside the piston")


def _lists_hold(sim, c, x, z):
    """Whether the boundary's cell lists ``c`` hold exactly the boundary particles of
    positions (x, z), each in its own cell, and near[] marks the cells next to them."""
    ncx, ncz, cell = c["ncx"], c["ncz"], c["cell"]
    bound = np.flatnonzero(sim.kind != FLUID)
    ix = np.clip(np.floor((x[bound] - c["x0"]) / cell).astype(int), 0, ncx - 1)
    iz = np.clip(np.floor((z[bound] - c["z0"]) / cell).astype(int), 0, ncz - 1)
    want = {int(i): int(k) for i, k in zip(bound, iz * ncx + ix)}
    got = {}
    for cc in np.flatnonzero(c["head"] >= 0):
        j = int(c["head"][cc])
        while j >= 0:
            got[j] = int(cc)
            j = int(sim.wall_next[j])
    near = np.zeros((ncz + 2, ncx + 2), bool)
    for oz in range(3):
        for ox in range(3):
            near[iz + oz, ix + ox] = True
    return got == want and np.array_equal(c["near"] == 1, near[1:-1, 1:-1].ravel())


def test_the_boundary_lists_follow_the_piston_and_a_renumbering():
    """bin_boundary rebuilds its lists only where a boundary particle changed cell (or
    the particles were renumbered): after the piston moved 3.5 cells, and after
    numba_parallel's re-sort, they hold every boundary particle in its own cell; a call
    with nothing moved leaves them as they are."""
    from backends.numba_parallel.solver import SortedSimulation

    pb = _problem(ramp=0.0)
    sim = SortedSimulation(pb, sort_every=0)
    c = sim.bin_walls(sim.x, sim.z)
    assert _lists_hold(sim, c, sim.x, sim.z)
    assert not sim.k.bin_boundary(sim.x, sim.z, sim.kind, c["x0"], c["z0"], c["cell"],
                                  c["ncx"], c["ncz"], c["head"], sim.wall_next, c["near"],
                                  sim.wall_binned)
    before = c["near"].copy()
    sim.x[sim.piston_mask] += 3.5 * pb.dp
    c = sim.bin_walls(sim.x, sim.z)
    assert not np.array_equal(c["near"], before)
    assert _lists_hold(sim, c, sim.x, sim.z)
    sim.sort_by_cell()
    assert not _lists_hold(sim, c, sim.x, sim.z)  # the old lists, in the old numbering
    c = sim.bin_walls(sim.x, sim.z)
    assert _lists_hold(sim, c, sim.x, sim.z)


def test_the_near_cells_are_those_within_one_cell_of_a_boundary_particle():
    """bin_boundary's near[c] (the guard and the check skip a fluid particle whose cell
    has it 0) is 1 exactly where c or one of its eight neighbours holds a boundary
    particle of the linked lists, on a flume whose piston has moved."""
    pb = _problem(ramp=0.0)
    sim = Simulation(pb)
    for _ in range(5):
        sim.step(1.0)
    c = sim.bin_walls(sim.x, sim.z)
    ncx, ncz = c["ncx"], c["ncz"]
    occupied = (c["head"] >= 0).reshape(ncz, ncx)
    dilated = np.zeros((ncz + 2, ncx + 2), bool)
    for oz in range(3):
        for ox in range(3):
            dilated[oz:oz + ncz, ox:ox + ncx] |= occupied
    expect = dilated[1:-1, 1:-1].ravel()
    assert occupied.any() and not expect.all()
    np.testing.assert_array_equal(c["near"] == 1, expect)
    # and every boundary particle sits in an occupied cell of the lists
    bound = np.flatnonzero(sim.kind != FLUID)
    listed = set()
    for head in c["head"][c["head"] >= 0]:
        j = int(head)
        while j >= 0:
            listed.add(j)
            j = int(sim.wall_next[j])
    assert listed == set(bound.tolist())
