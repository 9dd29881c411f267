"""Properties of the standard and corrected schemes on short periodic Taylor-Green runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.cases.taylor_green import exact
from harness.errors import SpecError
from harness.resolve import make_spec
from harness.runner import run_spec

CASE = get_case("taylor_green")


def _sim(scheme="standard", nx=16, **over):
    spec = make_spec("taylor_green", scheme, nx=nx, t_end=1.0, overrides=over)
    return Simulation(CASE.build(spec))


def _momentum(sim):
    return np.array([np.sum(sim.mass * sim.u), np.sum(sim.mass * sim.w)])


def _momentum_scale(sim):
    return float(np.sum(sim.mass * np.hypot(sim.u, sim.w)))


# a perturbed lattice: on the regular one the Taylor-Green symmetry alone keeps the
# momentum at zero, whatever the scheme, and the test could not tell them apart
DISORDER = dict(viscosity="laminar+artificial", alpha=0.1, perturbation=0.2)


def test_standard_scheme_conserves_mass_count_and_momentum():
    sim = _sim("standard", **DISORDER)
    n0, m0 = sim.pb.n, sim.mass.copy()
    p0 = _momentum(sim)
    assert np.abs(p0).max() > 1e-4 * _momentum_scale(sim)  # not zero by symmetry here
    drift = 0.0
    for _ in range(20):
        dt = sim.step(1.0)
        assert dt > 0
        drift = max(drift, float(np.abs(_momentum(sim) - p0).max()))
    assert sim.steps == 20
    # particle masses never change: total mass is exactly constant
    assert sim.x.size == sim.u.size == sim.rho.size == n0
    np.testing.assert_array_equal(sim.mass, m0)
    assert sim.mass.sum() == m0.sum()
    # pressure (eq. 9), artificial (eq. 10) and Lo-Shao viscous forces are antisymmetric
    # pair forces, so sum m v changes only by round-off: eps times the momentum scale,
    # times the number of steps and terms -- 1e-12 leaves a factor > 1e3 of margin
    assert drift < 1e-12 * _momentum_scale(sim)
    # positions stay wrapped into the periodic box
    assert sim.x.min() >= 0.0 and sim.x.max() < 1.0
    assert sim.z.min() >= 0.0 and sim.z.max() < 1.0


def test_standard_pair_forces_sum_to_zero():
    sim = _sim("standard", **DISORDER)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    total = np.array([np.sum(sim.mass * sim.ev.ax), np.sum(sim.mass * sim.ev.az)])
    scale = np.sum(sim.mass * np.hypot(sim.ev.ax, sim.ev.az))
    assert scale > 1.0  # real forces, of order |grad p| / rho ~ pi
    assert np.abs(total).max() < 1e-13 * scale  # round-off of ~5000 pair terms


def test_corrected_scheme_does_not_conserve_momentum():
    # Characterisation, not a defect of the code: eq. (17),
    # -(1/rho_i) sum_j V_j (p_j - p_i) B_i grad_i W_ij, is not antisymmetric in i, j
    # (B_i != B_j on a disordered set), so sum m v drifts. It must drift visibly above
    # the standard scheme's round-off level (1e-12 of the scale) on the same particles.
    sim = _sim("corrected", **DISORDER)
    p0 = _momentum(sim)
    for _ in range(20):
        sim.step(1.0)
    drift = float(np.abs(_momentum(sim) - p0).max())
    assert drift > 1e-8 * _momentum_scale(sim)
    np.testing.assert_array_equal(sim.mass, CASE.build(sim.pb.spec).mass)


def test_run_file_holds_every_particle_in_every_snapshot(tmp_path):
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.02, n_snapshots=3,
                     overrides=DISORDER)
    res = run_spec(spec, out_dir=tmp_path)
    assert res.status == "ok"
    with xr.open_dataset(res.path) as ds:
        assert ds.sizes["particle"] == 256
        assert ds.sizes["snapshot_time"] == 3
        assert int(ds.attrs["n_particles"]) == 256
        x, z = ds["x"].values, ds["z"].values
        assert np.isfinite(x).all() and np.isfinite(z).all()
    # particles keep their index: between snapshots (0.01 s apart) each moves by at most
    # max|v| * 0.01; |v| <= U = 1 initially and |a| <~ 3.5 (|grad p|/rho = pi plus noise)
    # changes it by < 0.04 within 0.01 s, so 1.1 U * 0.01 bounds the displacement
    for a, b in ((0, 1), (1, 2)):
        dx = (x[b] - x[a] + 0.5) % 1.0 - 0.5
        dz = (z[b] - z[a] + 0.5) % 1.0 - 0.5
        assert np.hypot(dx, dz).max() <= 1.1 * 1.0 * 0.01


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_density_rate_of_the_divergence_free_field_vanishes_on_a_lattice(scheme):
    # the continuity operator alone: density diffusion (on by default) acts on the
    # initial non-uniform density and is tested separately
    sim = _sim(scheme, nx=32, ddt="none")
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    # the discrete divergence of the Taylor-Green field cancels exactly by the lattice's
    # x <-> z symmetry; what remains is round-off: ~30 terms of size <= rho U / h, each
    # with relative error eps -> ~1e-14 rho U / h; the bound is 1e-13 rho U / h
    scale = sim.pb.rho0 * 1.0 / sim.h
    assert np.abs(sim.ev.drho).max() < 1e-13 * scale


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_density_rate_of_a_compressive_field(scheme):
    # u = sin(k x), w = 0: drho/dt = -rho div v = -rho k cos(k x). On a lattice the SPH
    # divergence of a Fourier mode is the mode times a constant multiplier m(k h).
    mult = {}
    for nx in (32, 64):
        sim = _sim(scheme, nx=nx, ddt="none")
        k = 2 * math.pi
        u = np.sin(k * sim.x)
        sim.evaluate(sim.x, sim.z, u, np.zeros_like(u), sim.rho)
        expect = -sim.rho * k * np.cos(k * sim.x)
        big = np.abs(np.cos(k * sim.x)) > 0.3
        ratio = sim.ev.drho[big] / expect[big]
        assert np.ptp(ratio) < 1e-10  # the same multiplier everywhere (round-off)
        mult[nx] = float(np.mean(ratio))
    if scheme == "corrected":
        # B makes the operator consistent: 1 - m = O((k h)^2) -> 0 under refinement,
        # measured 0.0076 and 0.0019; at least first order asked
        assert abs(1 - mult[64]) < 0.5 * abs(1 - mult[32])
        assert abs(1 - mult[64]) < 0.01
    else:
        # the standard operator tends to the lattice moment c = 0.964 (Poisson prediction,
        # test_operators), not to 1: a 3.6 % plateau at h/dp = 1.2247
        assert 0.02 < 1 - mult[64] < 0.05


def test_continuity_form_standard_takes_eq8_and_keeps_the_corrected_momentum():
    # continuity_form=standard: a particle with the corrected operators takes eq. (8) for
    # its density rate, i.e. exactly the standard scheme's (same h), with the standard
    # operator's 3.6 % lattice plateau, and its acceleration stays eq. (17)'s
    k = 2 * math.pi
    sims = {name: _sim(scheme, nx=32, ddt="none", coefh=0.85, **over)
            for name, scheme, over in (("standard", "standard", {}),
                                       ("corrected", "corrected", {}),
                                       ("mixed", "corrected", {"continuity_form": "standard"}))}
    for sim in sims.values():
        u = np.sin(k * sim.x)
        sim.evaluate(sim.x, sim.z, u, np.zeros_like(u), sim.rho)
    scale = float(np.abs(sims["standard"].ev.drho).max())
    np.testing.assert_allclose(sims["mixed"].ev.drho, sims["standard"].ev.drho, rtol=0,
                               atol=1e-12 * scale)
    assert np.abs(sims["corrected"].ev.drho - sims["standard"].ev.drho).max() > 1e-3 * scale
    np.testing.assert_array_equal(sims["mixed"].ev.ax, sims["corrected"].ev.ax)
    np.testing.assert_array_equal(sims["mixed"].ev.az, sims["corrected"].ev.az)


def _shift_density_change(dr_x, dr_z):
    sim = _sim("corrected", nx=32)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    tab = sim.table
    rho = sim.rho.copy()
    sim.k.shift_density(tab.nbr, tab.dx, tab.dz, tab.count, tab.fk, sim.mass / rho,
                        sim.include, sim.kind, dr_x(sim.x, sim.z), dr_z(sim.x, sim.z), rho)
    return sim, rho - sim.rho


def test_shift_density_follows_the_volume_change_of_the_shift():
    # shifts dr = eps (sin kx, 0): the particles' volumes change by eps k cos(kx), and
    # the density by -rho eps k cos(kx) times eq. (8)'s lattice multiplier (0.964)
    eps, k = 1e-5, 2 * math.pi
    sim, d = _shift_density_change(lambda x, z: eps * np.sin(k * x), lambda x, z: 0 * x)
    expect = -sim.rho * eps * k * np.cos(k * sim.x)
    big = np.abs(np.cos(k * sim.x)) > 0.3
    ratio = d[big] / expect[big]
    assert np.ptp(ratio) < 1e-8
    assert 0.95 < ratio.mean() < 0.98
    # a shift that moves every particle alike changes no volume and no density
    sim, d = _shift_density_change(lambda x, z: 0 * x + 3e-5, lambda x, z: 0 * x - 2e-5)
    assert np.abs(d).max() < 1e-12 * sim.pb.rho0


def _acceleration_error(scheme, nx):
    sim = _sim(scheme, nx=nx)
    sim.evaluate(sim.x, sim.z, sim.u, sim.w, sim.rho)
    tg = exact(sim.pb.spec.case_params)
    k = 2 * math.pi / tg.length
    x, z = sim.x, sim.z
    u, w = tg.velocity_field(x, z, 0.0)
    # p = -rho U^2 (cos 2kx + cos 2kz) / 4 -> dp/dx = rho U^2 k sin(2kx) / 2
    dpdx = 0.5 * tg.rho * tg.velocity**2 * k * np.sin(2 * k * x)
    dpdz = 0.5 * tg.rho * tg.velocity**2 * k * np.sin(2 * k * z)
    # the momentum equation divides by the particle's density (EOS inverse of the exact
    # p); using rho0 instead adds an O(Mach^2) = 0.5 % floor unrelated to resolution.
    # nu lap u = -2 k^2 nu u for the Taylor-Green mode.
    ax = -dpdx / sim.rho - 2 * k * k * tg.nu * u
    az = -dpdz / sim.rho - 2 * k * k * tg.nu * w
    err = np.hypot(sim.ev.ax - ax, sim.ev.az - az)
    return float(np.sqrt(np.mean(err**2) / np.mean(ax**2 + az**2)))


def test_corrected_acceleration_converges_to_the_exact_one():
    e32 = _acceleration_error("corrected", 32)
    e64 = _acceleration_error("corrected", 64)
    assert e64 < e32
    # "at least first order": halving dp at fixed h/dp at least halves the error
    # (measured order 2.0: the corrected gradient and the consistent Laplacian are
    # second-order on a lattice)
    assert math.log2(e32 / e64) >= 1.0
    assert e64 < 0.02


def test_standard_acceleration_stalls_at_the_lattice_aliasing_error():
    # Characterisation: at fixed h/dp the standard pressure gradient is off by the lattice
    # moment factor c = 0.964 and the Lo-Shao Laplacian by a similar fraction, so the
    # error does not go to zero (measured 0.065 at nx = 32, 0.043 at nx = 64) -- unlike
    # the corrected scheme's 0.0075 at nx = 64.
    e64 = _acceleration_error("standard", 64)
    assert e64 > 0.02
    assert e64 > 2 * _acceleration_error("corrected", 64)


# --------------------------------------------------------------------------
# divergence
# --------------------------------------------------------------------------

# Mach 0.1 (U = 100, c0 = 1000) but the Courant number at 1: the symplectic scheme is
# unstable for the acoustic waves and the density blows up within a few hundred steps
UNSTABLE = {"velocity": 100.0, "c0": 1000.0, "cfl": 1.0, "ddt": "none"}


@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_unstable_run_is_recorded_as_diverged(scheme, tmp_path):
    spec = make_spec("taylor_green", scheme, nx=16, t_end=0.01, n_snapshots=5,
                     overrides=UNSTABLE)
    res = run_spec(spec, out_dir=tmp_path)
    assert res.status == "diverged"
    assert res.reason
    ds = xr.open_dataset(res.path, decode_times=False)
    try:
        assert ds.attrs["status"] == "diverged"
        assert ds.attrs["reason"] == res.reason
        assert 0.0 < float(ds.attrs["diverged_time"]) < spec.t_end
        # the completed snapshots are kept, and none of them holds a NaN or inf
        assert ds.sizes["snapshot_time"] >= 1
        assert ds["snapshot_time"].values.max() < float(ds.attrs["diverged_time"])
        for name in ("x", "z", "u", "w", "p", "rho"):
            assert np.isfinite(ds[name].values).all(), name
    finally:
        ds.close()
    # the state the divergence was detected in is kept apart, with its time and reason
    st = xr.open_dataset(res.path, group="diverged_state")
    try:
        assert st.attrs["time"] == pytest.approx(float(res.tree.attrs["diverged_time"]))
        assert st.attrs["reason"] == res.reason
        assert st["rho"].sizes["particle"] == int(res.tree.attrs["n_particles"])
        # it is the blown-up state: the density is off rho0 by more than the limit
        rho0 = spec.case_params["rho0"]
        assert np.nanmax(np.abs(st["rho"].values / rho0 - 1.0)) > 0.5
    finally:
        st.close()


def test_the_same_run_at_a_stable_courant_number_is_ok():
    # control for the test above: only cfl differs
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.01, n_snapshots=2,
                     overrides={**UNSTABLE, "cfl": 0.2})
    res = run_spec(spec)
    assert res.status == "ok", res.reason


def test_initial_state_outside_the_eos_range_is_refused_before_any_work(tmp_path):
    # the exact initial pressure reaches -rho0 U^2 / 2, below the equation of state's
    # floor -B = -rho0 c0^2 / gamma when U / c0 >= sqrt(2 / gamma): no density exists
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.5,
                     overrides={"velocity": 100.0, "c0": 1.0, "cfl": 0.99})
    with pytest.raises(SpecError, match=r"c0 = 1 m/s is too small for velocity = 100 m/s.*"
                                        r"U/c0 < sqrt\(2/gamma\) = 0\.535"):
        run_spec(spec, out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []  # refused with a clear error: no file, no run
    # the bound is the one stated: just inside it the same spec builds
    gamma = spec.scheme_params["gamma"]
    inside = make_spec("taylor_green", "standard", nx=16, t_end=0.5,
                       overrides={"velocity": 100.0, "c0": 100.0 / math.sqrt(2.0 / gamma) * 1.01})
    pb = CASE.build(inside)
    assert np.isfinite(pb.rho).all() and pb.rho.min() > 0.0


def test_fourtakas_hydrostatic_series_matches_the_power():
    """The series used for (1 + eps)^(1/gamma) - 1 in the interaction loop agrees with
    the power to round-off over the range it is used for, and the power is used beyond."""
    from backends.sph.cpu import hydrostatic_ratio
    from backends.sph.ids import SERIES_EPS

    for gamma in (7.0, 1.0, 3.0):
        a = 1.0 / gamma
        c2 = a * (a - 1.0) / 2.0
        c3 = c2 * (a - 2.0) / 3.0
        c4 = c3 * (a - 3.0) / 4.0
        c5 = c4 * (a - 4.0) / 5.0
        eps = np.concatenate([-np.geomspace(1e-9, 0.2, 60), np.geomspace(1e-9, 0.2, 60)])
        exact = np.expm1(a * np.log1p(eps))
        got = np.array([hydrostatic_ratio(e, a, c2, c3, c4, c5) for e in eps])
        small = np.abs(eps) < SERIES_EPS
        assert np.max(np.abs(got - exact)[small] / np.abs(exact[small])) < 1e-12
        # beyond it the power, whose "- 1" cancels ~log10(1/eps) digits
        assert np.max(np.abs(got - exact)[~small] / np.abs(exact[~small])) < 1e-12
