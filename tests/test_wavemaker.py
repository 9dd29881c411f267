"""Fast tests of the wavemaker case and the numba backend's walls, piston, free surface,
damping zone and probes (the long verification runs belong to nightly suites).

Each test states what it checks against: the references package (Madsen's paddle law,
second-order Stokes theory), an exact property of an operator (constants and linear
fields, hydrostatic extrapolation), or a tolerance justified in its docstring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from backends.numba_ref import boundaries, probes
from backends.numba_ref.solver import Simulation
from backends.sph.ids import WENDLAND, WP_EQ18, WP_EXTRAPOLATED, WP_NO_FLUID
from harness.cases import get_case
from harness.errors import SpecError
from harness.problem import FLUID, PISTON, WALL
from harness.resolve import make_spec
from harness.runner import run_spec
from references import paddle_position, paddle_velocity, ramp, wavenumber

CASE = get_case("wavemaker")
G, RHO0, D = 9.81, 1000.0, 0.66
#: a short still flume: the smallest set-up with every boundary of the real one
SHORT = {"flume_length": 2.0, "probe_x": 1.0}


def _spec(scheme="standard", dp=0.05, t_end=1.0, variant=None, **over):
    return make_spec("wavemaker", scheme, dp=dp, t_end=t_end, overrides={**SHORT, **over},
                     variant=variant)


def _rows(problem):
    """Row index of every particle on the fluid lattice (z = (j + 1/2) dz)."""
    return np.round(problem.z / problem.attrs["dz_fluid"] - 0.5).astype(int)


# --------------------------------------------------------------------------
# the case: geometry, initial state, parameters
# --------------------------------------------------------------------------

def test_default_case_is_the_papers_flume():
    spec = make_spec("wavemaker")
    p = spec.case_params
    assert (p["flume_length"], p["depth"], p["wave_height"], p["period"], p["wave_order"]) == \
        (15.5, 0.66, 0.15, 2.0, 2)
    assert (p["probe_x"], p["probe_z"]) == (6.0, 0.4)
    assert spec.dp == 0.04 and spec.t_end == 15.0
    assert spec.scheme_params["viscosity"] == "artificial"
    assert spec.scheme_params["ddt"] == "fourtakas"
    # c0 = coefsound sqrt(g d), coefsound 20 (DualSPHysics)
    assert spec.scheme_params["c0"] == pytest.approx(20.0 * math.sqrt(G * D))
    assert CASE.norms == ("probe_l1_u", "probe_l1_w")


@pytest.mark.parametrize("dp", [0.04, 0.03, 0.02])
def test_the_column_is_exactly_d_deep_and_hydrostatic(dp):
    spec = make_spec("wavemaker", dp=dp)
    pb = CASE.build(spec)
    fl = pb.kind == FLUID
    a = pb.attrs
    assert a["depth_filled"] == pytest.approx(D, rel=1e-14)
    assert a["fluid_rows"] * a["dz_fluid"] == pytest.approx(D, rel=1e-14)
    assert a["fluid_columns"] * a["dx_fluid"] == pytest.approx(15.5, rel=1e-14)
    # the top row sits half a row below the still-water level, the bottom half above the bed
    assert pb.z[fl].max() == pytest.approx(D - 0.5 * a["dz_fluid"], rel=1e-14)
    assert pb.z[fl].min() == pytest.approx(0.5 * a["dz_fluid"], rel=1e-14)
    # hydrostatic pressure and the density the EOS gives for it; mass = rho dx dz
    c0, gamma = spec.scheme_params["c0"], spec.scheme_params["gamma"]
    b = c0 * c0 * RHO0 / gamma
    p_eos = b * ((pb.rho / RHO0) ** gamma - 1.0)
    np.testing.assert_allclose(p_eos[fl], RHO0 * G * (D - pb.z[fl]), rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(pb.mass, pb.rho * a["dx_fluid"] * a["dz_fluid"], rtol=1e-14)
    assert a["stokes_valid"] == 1 and a["ursell"] == pytest.approx(10.68, abs=0.01)


def test_boundaries_cover_the_kernel_support_and_the_piston_travel():
    spec = make_spec("wavemaker")
    pb = CASE.build(spec)
    a = pb.attrs
    nl = a["boundary_layers_used"]
    assert nl >= math.ceil(2.0 * pb.h / spec.dp)
    bed = (pb.kind == WALL) & (pb.z < 0)
    piston = pb.kind == PISTON
    right = (pb.kind == WALL) & (pb.z > 0)
    # layers: the deepest bed row and the outermost wall columns are at least 2h away
    # from the boundary line
    assert -pb.z[bed].min() + 0.5 * a["dz_fluid"] >= 2.0 * pb.h
    assert -pb.x[piston].min() + 0.5 * a["dx_fluid"] >= 2.0 * pb.h
    assert pb.x[right].min() > 15.5 and pb.x[right].max() - 15.5 + 0.5 * a["dx_fluid"] >= 2 * pb.h
    # the bed runs under the piston at its leftmost position, and under the right wall
    travel = abs(a["paddle_amplitude_1"]) + abs(a["paddle_amplitude_2"])
    assert pb.x[bed].min() < pb.x[piston].min() - travel
    assert pb.x[bed].max() > pb.x[right].max() - 1e-12
    # walls and piston rise to d + 2H by default
    assert a["piston_height_used"] == pytest.approx(D + 2 * 0.15)
    assert pb.z[piston].max() >= D + 2 * 0.15 - a["dz_fluid"]
    # normals point into the fluid
    np.testing.assert_array_equal(pb.normal[piston], np.tile([1.0, 0.0], (piston.sum(), 1)))
    np.testing.assert_array_equal(pb.normal[right], np.tile([-1.0, 0.0], (right.sum(), 1)))
    assert np.all(pb.normal[bed][:, 1] > 0)
    assert np.all(pb.normal[pb.kind == FLUID] == 0)


def test_bad_parameters_name_the_field():
    with pytest.raises(SpecError, match="probe_x"):
        make_spec("wavemaker", overrides={"flume_length": 3.0})
    with pytest.raises(SpecError, match="probe_z"):
        make_spec("wavemaker", overrides={"probe_z": 0.7})
    with pytest.raises(SpecError, match="window_end"):
        make_spec("wavemaker", overrides={"window_start": 6.0, "window_end": 5.0})
    with pytest.raises(SpecError, match="wave_order"):
        make_spec("wavemaker", overrides={"wave_order": 3})
    with pytest.raises(SpecError, match="rows"):
        make_spec("wavemaker", dp=0.2)


# --------------------------------------------------------------------------
# piston and damping zone
# --------------------------------------------------------------------------

def test_piston_starts_at_rest_and_follows_madsen_after_the_ramp():
    spec = make_spec("wavemaker")
    pb = CASE.build(spec)
    motion = pb.piston
    t_ramp = 1 * 2.0  # default: one period, its end reaches the probe at the window start
    assert motion.ramp_time == t_ramp
    assert pb.attrs["group_velocity"] == pytest.approx(1.81, abs=0.01)
    assert pb.attrs["ramp_end_at_probe"] <= spec.case_params["window_start"] + 0.5
    x0, v0, _ = motion.state(0.0)
    assert x0 == 0.0 and v0 == 0.0
    # inside the ramp: the references package's ramped paddle law
    for t in np.linspace(0.0, t_ramp, 9):
        assert motion.position(t) == pytest.approx(
            float(paddle_position(t, 0.15, 2.0, D, 2, 0.0, t_ramp)), abs=1e-15)
        assert motion.velocity(t) == pytest.approx(
            float(paddle_velocity(t, 0.15, 2.0, D, 2, 0.0, t_ramp)), abs=1e-14)
    # after the ramp: Madsen's law itself, with the check values of docs/conventions.md
    k = wavenumber(2.0, D)
    omega = math.pi
    s0, a2 = 0.165832, 1.6419e-3
    for t in np.linspace(t_ramp, t_ramp + 4.0, 17):
        madsen = 0.5 * s0 * math.sin(omega * t) + a2 * math.sin(2 * omega * t)
        assert motion.position(t) == pytest.approx(madsen, abs=2e-6)
        dmadsen = omega * (0.5 * s0 * math.cos(omega * t) + 2 * a2 * math.cos(2 * omega * t))
        assert motion.velocity(t) == pytest.approx(dmadsen, abs=2e-5)
    assert k * D == pytest.approx(0.916712, abs=1e-6)
    # a central difference of the position gives the velocity and acceleration used
    t, e = 1.3, 1e-5
    assert (motion.position(t + e) - motion.position(t - e)) / (2 * e) == \
        pytest.approx(motion.velocity(t), rel=1e-8)
    assert (motion.velocity(t + e) - motion.velocity(t - e)) / (2 * e) == \
        pytest.approx(motion.acceleration(t), rel=1e-7)
    # first order: no second harmonic; still tank: no motion at all
    assert CASE.build(make_spec("wavemaker", overrides={"wave_order": 1})).piston.amplitudes[1] == 0
    still = CASE.build(make_spec("wavemaker", overrides={"piston_enabled": False})).piston
    assert still.state(3.7) == (0.0, 0.0, 0.0)


def _damping_factor(zone, x, dt):
    """The velocity multiplier max(0, 1 - dt lam s^2), s = clamp((x - x0)/(x1 - x0), 0, 1),
    of the zone at positions x, written out from the case's documented form."""
    s = np.clip((np.asarray(x, float) - zone.x0) / (zone.x1 - zone.x0), 0.0, 1.0)
    return np.maximum(0.0, 1.0 - dt * zone.lam * s * s)


def test_damping_factor_is_the_dualsphysics_form():
    spec = make_spec("wavemaker")
    zone = CASE.build(spec).damping
    wl = 2 * math.pi / wavenumber(2.0, D)
    assert zone.x1 == 15.5 and zone.x0 == pytest.approx(15.5 - wl) and zone.lam == 10.0
    dt = 2e-4
    x = np.array([0.0, zone.x0 - 1e-9, zone.x0, 0.5 * (zone.x0 + zone.x1), zone.x1, zone.x1 + 1])
    s = np.clip((x - zone.x0) / (zone.x1 - zone.x0), 0, 1)
    expect = 1.0 - dt * zone.lam * s * s  # numerator x - x0: strongest at the far wall
    np.testing.assert_allclose(_damping_factor(zone, x, dt), expect, rtol=0, atol=1e-15)
    assert _damping_factor(zone, zone.x0, dt) == 1.0
    assert _damping_factor(zone, zone.x1, dt) == 1.0 - dt * 10.0
    # the compiled update damps fluid only, never flips a velocity's sign
    kind = np.array([FLUID] * 6 + [PISTON], np.int8)
    xx = np.append(x, zone.x1)
    u, w = np.ones(7), -2.0 * np.ones(7)
    boundaries.damp(dt, xx, u, w, kind, zone.x0, zone.x1, zone.lam)
    np.testing.assert_allclose(u[:6], expect, atol=1e-15)
    np.testing.assert_allclose(w[:6], -2.0 * expect, atol=1e-15)
    assert u[6] == 1.0 and w[6] == -2.0
    u = np.ones(7)
    boundaries.damp(1.0, xx, u, w, kind, zone.x0, zone.x1, zone.lam)  # dt lam s^2 > 1
    assert u[4] == 0.0 and u[5] == 0.0 and np.all(u >= 0)


# --------------------------------------------------------------------------
# corrected scheme on walls and free surface (Table 2)
# --------------------------------------------------------------------------

def _evaluated(spec, perturb=0.0):
    pb = CASE.build(spec)
    if perturb:
        fl = pb.kind == FLUID
        rng = np.random.default_rng(7)
        pb.x[fl] += rng.uniform(-perturb, perturb, fl.sum()) * spec.dp
        pb.z[fl] += rng.uniform(-perturb, perturb, fl.sum()) * spec.dp
    sim = Simulation(pb)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho, 0.0)
    return pb, sim


@pytest.mark.parametrize("perturb", [0.0, 0.1])
def test_free_surface_criteria_flag_the_top_row_and_none_of_the_interior(perturb):
    """Eq. (19) with the scheme's defaults (det A_i <= 0.65 alone, coefh 0.85; the rule and
    the literal reading are tests/test_free_surface.py's)."""
    pb, sim = _evaluated(_spec("corrected", dp=0.04), perturb)
    fl = pb.kind == FLUID
    row = _rows(CASE.build(_spec("corrected", dp=0.04)))
    top = fl & (row == pb.attrs["fluid_rows"] - 1)
    interior = fl & (row < pb.attrs["fluid_rows"] - 1)
    flagged = sim.fs == 1
    assert flagged[top].mean() >= (1.0 if perturb == 0 else 0.95)
    assert not flagged[interior].any()
    assert not flagged[~fl].any()
    # flagged particles fall back to the standard eqs. (9) and (11)
    assert not sim.corr[flagged].any() and sim.corr[interior].all()


def test_the_papers_kernel_sum_threshold_flags_no_free_surface():
    """Why the literal reading (variant case4_eq19) takes 0.95: with 0.18 (the printed
    value) the Shepard sum of the top row (0.83-0.87) never passes, so nothing is
    flagged."""
    _, sim = _evaluated(_spec("corrected", dp=0.04, fs_kernel_sum=0.18))
    assert sim.fs.sum() == 0
    ev = sim.ev
    top = (sim.kind == FLUID) & (sim.z > D - 0.6 * CASE.build(_spec(dp=0.04)).attrs["dz_fluid"])
    assert 0.8 < ev.wsum[top].min() and ev.wsum[top].max() < 0.9
    # the other three criteria with the paper's numbers do separate the top row
    assert ev.det_a[top].max() <= 0.65
    assert (sim.h * np.hypot(ev.cgx, ev.cgz))[top].min() > 0.13


def test_wall_pressure_eq18_extrapolates_the_hydrostatic_field():
    """At rest eq. (18) must give the hydrostatic pressure of each wall particle's
    height. It is exact for a linear pressure whose gradient is rho (g - a); the case's
    hydrostatic field p = rho0 g (d - z) has gradient rho0 g while the EOS density
    exceeds rho0 by up to 2.5e-3 at the bed, so the extrapolation over at most 2 dz is
    off by up to 2.5e-3 * rho0 g * 2 dz: tolerance 5e-3 rho0 g dz (measured 2.4e-3)."""
    pb, sim = _evaluated(_spec("corrected", dp=0.05))
    wet = (sim.kind != FLUID) & (sim.wall_mode == WP_EQ18)
    extra = (sim.kind != FLUID) & (sim.wall_mode == WP_EXTRAPOLATED)
    # eq. (18) on the first layer of bed, piston and wall; the kernel-weighted fallback
    # in the corners and deeper layers, where the one-sided moment matrix degenerates
    assert wet.sum() >= 50 and extra.sum() > 0
    p_h = RHO0 * G * (D - sim.z)
    dz = pb.attrs["dz_fluid"]
    np.testing.assert_allclose(sim.ev.p[wet], p_h[wet], atol=5e-3 * RHO0 * G * dz)
    np.testing.assert_allclose(sim.ev.p[extra], p_h[extra], atol=5e-3 * RHO0 * G * dz)
    # the first bed layer below the fluid uses eq. (18) itself, not the fallback
    first = (sim.kind == WALL) & (_rows(pb) == -1) & (sim.x > 0.2) & (sim.x < 1.8)
    assert np.all(sim.wall_mode[first] == WP_EQ18)


def test_wall_pressure_eq18_is_exact_for_a_linear_field_with_piston_acceleration():
    """(1/rho) grad p . n = (g - a_wall) . n: a fluid pressure linear with gradient
    rho0 (g - a) (constant density) is reproduced at every wet piston particle."""
    pb, sim = _evaluated(_spec("corrected", dp=0.05))
    tab = sim.table
    a_piston = 1.7
    rho = np.full(pb.n, RHO0)
    p = RHO0 * ((0.0 - a_piston) * sim.x - G * sim.z) + 5000.0
    p_exact = p.copy()
    p[sim.kind != FLUID] = -1.0  # must be overwritten
    mode = np.zeros(pb.n, np.int8)
    boundaries.wall_pressure(tab.nbr, tab.dx, tab.dz, tab.count, sim.wk, sim.fk, pb.mass, rho,
                             sim.kind, sim.include, sim.normal_x, sim.normal_z, 0.0, -G, a_piston,
                             sim.h, RHO0, 0.05, 0.05, p, mode)
    piston = (sim.kind == PISTON) & (mode == WP_EQ18)
    assert piston.sum() >= 10
    np.testing.assert_allclose(p[piston], p_exact[piston], rtol=1e-11)
    # fixed walls do not feel the piston's acceleration: their value is that of a
    # field with gradient rho0 g, which this p is not along x; only check the bed's
    # normal direction is consistent for a purely vertical field
    p2 = RHO0 * (-G * sim.z) + 5000.0
    exact2 = p2.copy()
    boundaries.wall_pressure(tab.nbr, tab.dx, tab.dz, tab.count, sim.wk, sim.fk, pb.mass, rho,
                             sim.kind, sim.include, sim.normal_x, sim.normal_z, 0.0, -G, 0.0,
                             sim.h, RHO0, 0.05, 0.05, p2, mode)
    wet = (sim.kind != FLUID) & (mode != WP_NO_FLUID) & (mode != 0)
    np.testing.assert_allclose(p2[wet], exact2[wet], rtol=1e-10)


def test_shifting_is_off_at_the_free_surface_and_tangential_next_to_it():
    pb, sim = _evaluated(_spec("corrected", dp=0.05))
    tab, ev = sim.table, sim.ev
    rng = np.random.default_rng(5)
    gx, gz = rng.normal(size=pb.n), rng.normal(size=pb.n)
    cgx, cgz = ev.cgx.copy(), ev.cgz.copy()
    fl = sim.kind == FLUID
    cgx[fl & (sim.fs == 0)] = gx[fl & (sim.fs == 0)]
    cgz[fl & (sim.fs == 0)] = gz[fl & (sim.fs == 0)]
    sx, sz = np.empty(pb.n), np.empty(pb.n)
    boundaries.shifting_gradient(tab.nbr, tab.count, sim.kind, sim.fs, cgx, cgz, sx, sz)
    fs = sim.fs == 1
    assert fs.sum() == 40 and np.all(sx[fs] == 0) and np.all(sz[fs] == 0)
    near = np.zeros(pb.n, bool)
    for i in np.flatnonzero(fl & ~fs):
        near[i] = fs[tab.nbr[i, :tab.count[i]]].any()
    # a flat still surface (away from the corners): its particles' grad C is vertical,
    # so next to it only the horizontal component survives; the shift is never along
    # the local surface normal; further down grad C is untouched
    assert near.sum() >= 80
    flat = near & (sim.x > 0.3) & (sim.x < 1.7)
    np.testing.assert_allclose(sz[flat], 0.0, atol=1e-12)
    np.testing.assert_allclose(sx[flat], cgx[flat], rtol=1e-12)
    far = fl & ~fs & ~near
    np.testing.assert_array_equal(sx[far], cgx[far])
    np.testing.assert_array_equal(sz[far], cgz[far])


def test_shifting_gradient_sums_in_each_rows_order():
    """The surface normal's sums, made from the free-surface rows (a scatter), are the
    bits a gather over each particle's own row in its order gives: the table is
    symmetric and its rows ascend, which the scatter relies on."""
    pb, sim = _evaluated(_spec("corrected", dp=0.05))
    tab, ev = sim.table, sim.ev
    rows = [list(tab.nbr[i, :tab.count[i]]) for i in range(pb.n)]
    assert all(r == sorted(r) for r in rows)
    pairs = {(i, j) for i in range(pb.n) for j in rows[i]}
    assert all((j, i) in pairs for i, j in pairs)
    rng = np.random.default_rng(11)
    cgx = ev.cgx + 1e-3 * rng.normal(size=pb.n)  # sums whose order shows in the bits
    cgz = ev.cgz + 1e-3 * rng.normal(size=pb.n)
    sx, sz = np.empty(pb.n), np.empty(pb.n)
    boundaries.shifting_gradient(tab.nbr, tab.count, sim.kind, sim.fs, cgx, cgz, sx, sz)
    gx, gz = np.zeros(pb.n), np.zeros(pb.n)
    for i in np.flatnonzero((sim.kind == FLUID) & (sim.fs == 0)):
        nx = nz = 0.0
        for j in rows[i]:
            if sim.fs[j]:
                nx += float(cgx[j])
                nz += float(cgz[j])
        gx[i], gz[i] = float(cgx[i]), float(cgz[i])
        nn = math.sqrt(nx * nx + nz * nz)
        if nn > 0.0:
            nx, nz = nx / nn, nz / nn
            dot = gx[i] * nx + gz[i] * nz
            gx[i], gz[i] = gx[i] - dot * nx, gz[i] - dot * nz
    near = (sim.kind == FLUID) & (sim.fs == 0) & (gx != cgx)
    assert np.count_nonzero(near) > 50  # the projection acted there
    np.testing.assert_array_equal(sx, gx)
    np.testing.assert_array_equal(sz, gz)


def test_table2_steps_5_and_6_neighbourhood():
    """Step 5: bed particles behind the piston leave; step 6: piston particles above
    the free surface leave; the rest stays."""
    pb, sim = _evaluated(_spec("corrected", dp=0.05))
    inc = sim.include == 1
    piston = sim.kind == PISTON
    assert inc[sim.kind == FLUID].all()
    back = sim.x[piston].min() - 0.5 * 0.05
    bed = (sim.kind == WALL) & (sim.z < 0)
    assert not inc[bed & (sim.x < back)].any() and inc[bed & (sim.x >= back)].all()
    wet = piston & (sim.z < D) & (sim.x > -2 * sim.h + 0.5 * pb.attrs["dx_fluid"])
    assert inc[wet].all()
    assert not inc[piston & (sim.z > D + 0.5 * pb.attrs["dz_fluid"])].any()


# --------------------------------------------------------------------------
# probes
# --------------------------------------------------------------------------

def _lattice(n=40, dp=0.05):
    g = (np.arange(n) + 0.5) * dp
    xx, zz = np.meshgrid(g, g, indexing="ij")
    x, z = xx.ravel().copy(), zz.ravel().copy()
    return x, z, np.full(x.size, RHO0 * dp * dp), np.full(x.size, RHO0), np.zeros(x.size, np.int8)


def test_probe_interpolation_guarantees():
    """Shepard interpolation: exact for constants anywhere with full support; for a
    linear field exact at symmetric lattice points (a particle, a cell centre) and
    within |grad u| * 0.02 dp at a generic point of a full lattice (the first moment
    there is lattice aliasing, measured 0.009 dp); NaN with a thin support."""
    dp = 0.05
    h = 0.866025 * math.sqrt(2) * dp
    x, z, mass, rho, kind = _lattice(dp=dp)
    rng = np.random.default_rng(3)
    px, pz = rng.uniform(0.5, 1.5, 100), rng.uniform(0.5, 1.5, 100)
    ou, ow, s = np.empty(100), np.empty(100), np.empty(100)
    const = np.full(x.size, 1.7)
    probes.probe_velocity(px, pz, x, z, const, -const, mass, rho, kind, WENDLAND, h, ou, ow, s)
    np.testing.assert_allclose(ou, 1.7, rtol=1e-14)
    np.testing.assert_allclose(ow, -1.7, rtol=1e-14)
    lin = lambda a, b: 2.0 + 3.0 * a - 4.0 * b  # |grad| = 5
    probes.probe_velocity(px, pz, x, z, lin(x, z), lin(z, x), mass, rho, kind, WENDLAND, h,
                          ou, ow, s)
    assert np.abs(ou - lin(px, pz)).max() < 5.0 * 0.02 * dp
    sym_x, sym_z = np.array([1.025, 1.0, 0.525]), np.array([1.025, 1.0, 1.0])
    o3, w3, s3 = np.empty(3), np.empty(3), np.empty(3)
    probes.probe_velocity(sym_x, sym_z, x, z, lin(x, z), lin(z, x), mass, rho, kind, WENDLAND,
                          h, o3, w3, s3)
    np.testing.assert_allclose(o3, lin(sym_x, sym_z), rtol=0, atol=1e-13)
    np.testing.assert_allclose(w3, lin(sym_z, sym_x), rtol=0, atol=1e-13)
    # outside the fluid: NaN, never a silent zero; on a boundary line: the sum is ~1/2
    out = np.array([1.0]), np.array([2.0 + 0.6 * h])
    o1, w1, s1 = np.empty(1), np.empty(1), np.empty(1)
    probes.probe_velocity(*out, x, z, const, const, mass, rho, kind, WENDLAND, h, o1, w1, s1)
    assert np.isnan(o1[0]) and np.isnan(w1[0]) and s1[0] < 0.5
    # boundary particles never contribute
    probes.probe_velocity(px[:1], pz[:1], x, z, const, const, mass, rho,
                          np.full(x.size, WALL, np.int8), WENDLAND, h, o1, w1, s1)
    assert np.isnan(o1[0]) and s1[0] == 0.0


def test_eta_probe_finds_the_still_surface():
    """The kernel sum falls to 1/2 at the continuum surface (the top of the particles'
    cells); lattice aliasing moves that level by under 0.01 dp (measured 0.008 dp)."""
    dp = 0.05
    h = 0.866025 * math.sqrt(2) * dp
    x, z, mass, rho, kind = _lattice(dp=dp)  # fluid fills [0, 2] x [0, 2]
    ex = np.array([0.5, 0.51, 1.0125, 1.3])
    eta = np.empty(ex.size)
    probes.probe_eta(ex, x, z, mass, rho, kind, WENDLAND, h, 2 * h, 4.0, 0.25 * dp, 2.0, eta)
    assert np.abs(eta).max() < 0.01 * dp
    # a dry vertical gives NaN
    probes.probe_eta(np.array([5.0]), x, z, mass, rho, kind, WENDLAND, h, 2 * h, 4.0,
                     0.25 * dp, 2.0, eta[:1])
    assert np.isnan(eta[0])


def test_probe_norms_separate_amplitude_and_phase():
    spec = make_spec("wavemaker", t_end=15.0)
    t = np.arange(0.0, 15.0 + 1e-9, 0.01)
    wv_u = 0.2 * np.cos(math.pi * t)
    lag = 0.05
    ds = xr.Dataset({
        "u": (("time", "probe"), (0.8 * 0.2 * np.cos(math.pi * (t - lag)) - 0.017)[:, None]),
        "u_ref": (("time", "probe"), wv_u[:, None]),
        "w": (("time", "probe"), np.full((t.size, 1), np.nan)),
        "w_ref": (("time", "probe"), np.sin(math.pi * t)[:, None]),
    }, coords={"time": t, "probe": [0]})
    out = CASE.probe_norms(spec, ds)
    assert out["probe_window_samples"] == 1001  # 5 s .. 15 s inclusive, every 0.01 s
    assert out["amplitude_ratio_u"] == pytest.approx(0.8, rel=1e-9)
    assert out["phase_lag_u"] == pytest.approx(lag, rel=1e-9)
    assert out["probe_mean_u"] == pytest.approx(-0.017, rel=1e-9)
    assert 0.2 < out["probe_l1_u"] < 0.4
    assert math.isnan(out["probe_l1_w"]) and math.isnan(out["amplitude_ratio_w"])
    # the wave-band norm drops the constant -0.017 and keeps the amplitude and phase error
    sel = (t >= 5.0 - 1e-9) & (t <= 15.0 + 1e-9)
    wave_err = 0.8 * 0.2 * np.cos(math.pi * (t - lag)) - wv_u
    assert out["probe_l1_wave_u"] == pytest.approx(
        np.abs(wave_err[sel]).sum() / np.abs(wv_u[sel]).sum(), rel=1e-9)
    assert out["probe_l1_wave_u"] < out["probe_l1_u"]
    assert out["probe_slow_rms_u"] == pytest.approx(0.017, rel=1e-6)
    assert math.isnan(out["probe_l1_wave_w"])


def test_final_norms_recompute_probe_norms_of_an_older_file():
    """A run file written before a probe norm existed still reports it (from its probes)."""
    from harness.runner import final_norms

    spec = make_spec("wavemaker", t_end=15.0)
    t = np.arange(0.0, 15.0 + 1e-9, 0.01)
    ref = 0.2 * np.cos(math.pi * t)
    slow = -0.02 + 0.01 * np.sin(2 * math.pi * t / 12.0)  # return current + seiche
    probes = xr.Dataset({
        "u": (("time", "probe"), (ref + slow)[:, None]),
        "u_ref": (("time", "probe"), ref[:, None]),
        "w": (("time", "probe"), (0.9 * ref)[:, None]),
        "w_ref": (("time", "probe"), ref[:, None]),
    }, coords={"time": t, "probe": [0]})
    tree = xr.DataTree(xr.Dataset(attrs={"spec_json": spec.to_json(), "probe_l1_u": 0.5}),
                       children={"probes": xr.DataTree(probes)})
    norms = final_norms(tree)
    # recomputed from the series (sum |slow| / sum |ref| ~ 0.16), not the stored 0.5
    assert norms["probe_l1_u"] == pytest.approx(
        np.abs(slow[500:]).sum() / np.abs(ref[500:]).sum(), rel=1e-9)
    # what is left once the slow part is out: the seiche's curvature over one period
    assert norms["probe_l1_wave_u"] < 0.02 * norms["probe_l1_u"]
    assert norms["probe_l1_wave_w"] == pytest.approx(0.1, rel=1e-9)
    assert norms["probe_l1_w"] == pytest.approx(0.1, rel=1e-9)


# --------------------------------------------------------------------------
# whole runs
# --------------------------------------------------------------------------

def test_still_tank_standard_scheme_keeps_hydrostatic_pressure_for_one_second():
    """Still tank (piston off), standard scheme (DBC walls), dp = 0.05, 1 s.

    Tolerance: the standard pressure gradient on this lattice falls short of the
    hydrostatic one by the lattice moment factor (the column starts with a net
    acceleration of -0.38 m/s^2, 3.9 % of g), so the column compresses until its
    pressure is ~4 % above hydrostatic and oscillates acoustically about that: the mean
    |p - rho0 g (d - z)| over the fluid below the top 2h is bounded by about twice
    that defect over the mean depth, 4 % of rho0 g d (measured: at most 3.1 %).
    The assertion allows 6 %. Not asserted: the velocity noise of the standard scheme
    at alpha = 0.01 (neighbouring rows near the bed start sliding past each other after
    ~0.4 s, up to ~0.15 m/s), only that it stays bounded (< 0.3 m/s, 12 % of sqrt(g d)).
    """
    spec = make_spec("wavemaker", "standard", dp=0.05, t_end=1.0,
                     overrides={**SHORT, "piston_enabled": False},
                     output_times=[0.0, 0.25, 0.5, 0.75, 1.0])
    res = run_spec(spec)
    assert res.status == "ok", res.reason
    ds = res.dataset
    fl = ds["kind"].values == FLUID
    z0 = ds["z"].values[0][fl]
    deep = z0 < D - 2 * res.attrs["h"]
    for it in range(1, ds.sizes["snapshot_time"]):
        x, z, p = (ds[v].values[it][fl] for v in ("x", "z", "p"))
        dev = np.abs(p - RHO0 * G * (D - z))[deep].mean() / (RHO0 * G * D)
        assert dev < 0.06, (float(ds["snapshot_time"][it]), dev)
        # no particle lost: every fluid particle is still inside the flume
        assert x.min() > 0.0 and x.max() < 2.0 and z.min() > 0.0 and z.max() < D + 0.1
        assert np.hypot(ds["u"].values[it][fl], ds["w"].values[it][fl]).max() < 0.3
    assert res.attrs["n_fluid"] == fl.sum()


def test_still_tank_corrected_scheme_is_quiet():
    """The corrected scheme (eq. (18) walls, eq. (19) surface, case4) at rest: the
    wall pressure is the hydrostatic extrapolation, so the column barely moves
    (measured max |v| 3 mm/s over 1 s; asserted < 2 cm/s) and keeps its pressure
    within 1 % of rho0 g d on average."""
    spec = make_spec("wavemaker", "corrected", dp=0.05, t_end=0.5, variant="case4",
                     overrides={**SHORT, "piston_enabled": False},
                     output_times=[0.0, 0.5])
    res = run_spec(spec)
    assert res.status == "ok", res.reason
    ds = res.dataset
    fl = ds["kind"].values == FLUID
    z, p = ds["z"].values[-1][fl], ds["p"].values[-1][fl]
    assert np.abs(p - RHO0 * G * (D - z)).mean() < 0.01 * RHO0 * G * D
    assert np.hypot(ds["u"].values[-1][fl], ds["w"].values[-1][fl]).max() < 0.02
    assert res.attrs["free_surface_particles_mean"] >= 40 - 1e-9  # the top row (40 columns)


def test_a_particle_leaving_the_domain_is_a_recorded_failure():
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=0.05,
                     overrides={"flume_length": 1.5, "probe_x": 0.7})
    pb = CASE.build(spec)
    fl = np.flatnonzero(pb.kind == FLUID)
    i = fl[np.argmax(pb.z[fl])]
    pb.z[i] = pb.domain.zmax - 1e-3
    pb.w[i] = 5.0
    ds = Simulation(pb).run()
    assert ds.attrs["status"] == "diverged"
    assert f"fluid particle {i} left the domain" in ds.attrs["reason"]
    assert ds.attrs["diverged_time"] < 0.01
    assert np.isfinite(ds["x"].values).all()  # no NaN file
    # the state at the divergence shows the particle where it left the box
    assert ds["diverged_z"].values[i] > pb.domain.zmax
    assert ds["diverged_z"].values[i] > ds["z"].values[-1, i]


def test_cli_run_writes_probes_against_stokes(tmp_path, capsys):
    from harness.cli import main

    # a window inside the short run and a damping zone clear of the probe (else refused)
    rc = main(["run", "wavemaker", "--dp", "0.1", "--t-end", "0.3", "--set", "flume_length=3",
               "--set", "probe_x=1.5", "--set", "damping_length=1.2", "--set",
               "window_start=0", "--set", "window_end=0.3", "--out", str(tmp_path), "--quiet",
               "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    import json

    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["status"] == "ok"
    tree = xr.open_datatree(summary["run_file"], decode_times=False)
    pr = tree["probes"].to_dataset()
    for name in ("u", "w", "eta", "u_ref", "w_ref", "eta_ref"):
        assert pr[name].dims == ("time", "probe"), name
    np.testing.assert_allclose(pr["time"].values, np.arange(31) * 0.01, atol=1e-12)
    assert float(pr["probe_x"][0]) == 1.5 and float(pr["probe_z"][0]) == 0.4
    assert (pr["flag"].values == 0).all() and np.isfinite(pr["u"].values).all()
    # the reference is second-order Stokes theory at z_swl = 0.4 - d, theta = k x - omega t
    from references import StokesWave2

    u_ref, w_ref = StokesWave2(0.15, 2.0, D).velocity(1.5, 0.4 - D, pr["time"].values)
    np.testing.assert_allclose(pr["u_ref"].values[:, 0], u_ref, rtol=1e-12)
    np.testing.assert_allclose(pr["w_ref"].values[:, 0], w_ref, rtol=1e-12)
    root = tree.to_dataset()
    assert root.attrs["depth_filled"] == pytest.approx(D)
    assert root.attrs["z_convention"].startswith("z up from the bed")
    # the piston particles sit at x0 + X(t_end) with velocity X'(t_end)
    kind = root["kind"].values
    piston = kind == PISTON
    motion = CASE.build(make_spec("wavemaker", dp=0.1, t_end=0.3,
                                  overrides={"flume_length": 3.0, "probe_x": 1.5})).piston
    x_end = root["x"].values[-1][piston]
    x_start = root["x"].values[0][piston]
    np.testing.assert_allclose(x_end - x_start, motion.position(0.3), rtol=0, atol=1e-15)
    np.testing.assert_allclose(root["u"].values[-1][piston], motion.velocity(0.3), rtol=1e-14)
    assert motion.position(0.3) > 0.0
    tree.close()


def test_periodic_problems_touch_none_of_the_new_branches():
    spec = make_spec("taylor_green", "corrected", nx=16, t_end=0.01)
    sim = Simulation(get_case("taylor_green").build(spec))
    assert not sim.has_bound and sim.piston is None and not sim.probe_on
    assert not sim.wall_eq18 and not sim.detect_fs


def test_ramp_reference_is_the_one_the_piston_uses():
    # the case's ramp is references.piston.ramp over ramp_periods periods
    spec = make_spec("wavemaker", overrides={"ramp_periods": 1.5})
    motion = CASE.build(spec).piston
    for t in (0.3, 1.1, 2.9, 3.5):
        f = float(ramp(t, 3.0))
        assert motion._ramp(t)[0] == f


def test_standard_scheme_refuses_shifting_with_a_free_surface():
    from harness.errors import CapabilityError
    from harness.registry import get_backend

    spec = make_spec("wavemaker", "standard", overrides={"shifting": -2.0})
    with pytest.raises(CapabilityError, match="shifting"):
        get_backend("numba").check(spec)


def _probe_run(spec, u, u_ref, status="ok"):
    from harness.runner import RunResult

    t = np.arange(0.0, spec.t_end + 1e-9, 0.01)
    probes = xr.Dataset({"u": (("time", "probe"), u(t)[:, None]),
                         "u_ref": (("time", "probe"), u_ref(t)[:, None])},
                        coords={"time": t, "probe": [0]})
    tree = xr.DataTree(xr.Dataset(attrs={"spec_json": spec.to_json()}),
                       children={"probes": xr.DataTree(probes)})
    norms = {"probe_l1_u": 99.0, "other_metric": 7.0}
    return RunResult(spec, "numba", tree, None, status, "", norms)


def test_rescored_takes_the_probe_norms_over_another_window_of_the_stored_series():
    from harness.errors import HarnessError
    from harness.runner import rescored

    spec = make_spec("wavemaker", t_end=15.0)
    ref = lambda t: 0.2 * np.cos(math.pi * t)
    # right until 9 s, then 20 % low: the default window 5-15 s sees part of it
    num = lambda t: np.where(t < 9.0, 1.0, 0.8) * ref(t)
    res = _probe_run(spec, num, ref)
    early, late = rescored(res, (5.0, 8.0)), rescored(res, (10.0, 15.0))
    assert early.norms["probe_l1_u"] < 1e-12
    assert late.norms["probe_l1_u"] == pytest.approx(0.2, rel=1e-12)
    assert late.norms["amplitude_ratio_u"] == pytest.approx(0.8, rel=1e-9)
    assert late.norms["other_metric"] == 7.0 and late.spec == spec  # the run is unchanged
    assert rescored(res, None) is res
    diverged = _probe_run(spec, num, ref, status="diverged")
    assert rescored(diverged, (5.0, 8.0)) is diverged
    with pytest.raises(HarnessError, match="after the run's end"):
        rescored(res, (5.0, 16.0))
    with pytest.raises(HarnessError, match="START < END"):
        rescored(res, (9.0, 5.0))


def test_study_over_a_window_records_it_and_keeps_the_default_study(tmp_path):
    from harness.study import study_from_runs

    specs = [make_spec("wavemaker", dp=d, t_end=15.0) for d in (0.08, 0.04)]
    ref = lambda t: 0.2 * np.cos(math.pi * t)
    runs = [_probe_run(s, (lambda t, a=a: np.where(t < 9.0, 1.0 - a, 1.0 - 2 * a) * ref(t)), ref)
            for s, a in zip(specs, (0.2, 0.1))]
    whole = study_from_runs(runs, ["probe_l1_u"], tmp_path)
    early = study_from_runs(runs, ["probe_l1_u"], tmp_path, window=(5.0, 9.0))
    assert whole.path != early.path and whole.path.exists() and early.path.exists()
    assert early.dataset.attrs["norm_window"] == "5,9"
    # over 5-9 s the error halves with dp: order one, recovered from the stored series
    assert float(early.dataset["order"].sel(metric="probe_l1_u")) == pytest.approx(1.0, abs=1e-9)


def test_probe_norms_split_a_reflected_wave_from_the_incident_one():
    """A 5 % reflected wave at the probe: eta and u of theory plus it, in linear theory."""
    from references import wavenumber

    spec = make_spec("wavemaker", t_end=15.0)
    p = spec.case_params
    t = np.arange(0.0, 15.0 + 1e-9, 0.01)
    omega, d, z = 2 * math.pi / p["period"], p["depth"], p["probe_z"]
    k = wavenumber(p["period"], d, p["gravity"])
    gain = omega * math.cosh(k * z) / math.sinh(k * d)
    a = p["wave_height"] / 2
    inc = a * np.cos(k * p["probe_x"] - omega * t)
    refl = 0.05 * a * np.cos(k * p["probe_x"] + omega * t + 1.1)
    col = lambda v: (("time", "probe"), v[:, None])
    ds = xr.Dataset({"eta": col(0.95 * inc + refl), "eta_ref": col(inc),
                     "u": col(gain * (0.95 * inc - refl)), "u_ref": col(gain * inc)},
                    coords={"time": t, "probe": [0], "probe_z": ("probe", [z])})
    out = CASE.probe_norms(spec, ds)
    assert out["probe_reflection"] == pytest.approx(0.05 / 0.95, rel=1e-9)
    assert out["probe_incident_ratio"] == pytest.approx(0.95, rel=1e-9)


@pytest.mark.parametrize("sim_class", ["serial", "sorted"])
def test_the_run_statistics_count_the_modes_and_flags_of_each_evaluation(sim_class):
    """The counts a run records per evaluation (eq. (18)'s modes over the boundary
    particles, the free-surface flags) are those of the arrays the evaluation leaves, and
    the corrected operators are switched off exactly at the flagged particles and where
    B is unusable (Table 2, step 7), in both simulations."""
    from backends.numba_parallel.solver import SortedSimulation

    spec = make_spec("wavemaker", "corrected", dp=0.08, t_end=1.0, variant="case4",
                     overrides={"flume_length": 3.0, "probe_x": 1.5})
    sim = (Simulation if sim_class == "serial" else SortedSimulation)(CASE.build(spec))
    for _ in range(30):
        sim.step(1.0)
    before = dict(sim.stats)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    got = {k: sim.stats[k] - before[k] for k in before}
    assert got["evaluations"] == 1
    assert got["wall_eq18"] == np.count_nonzero(sim.wall_mode == WP_EQ18) > 0
    assert got["wall_extrapolated"] == np.count_nonzero(sim.wall_mode == WP_EXTRAPOLATED)
    assert got["free_surface"] == np.count_nonzero(sim.fs) > 0
    np.testing.assert_array_equal(sim.corr, np.where(sim.fs == 1, 0, sim.ev.b_ok))
