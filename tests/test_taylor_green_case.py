"""The taylor_green case: lattice, seeded perturbation, initial state from the exact solution."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.numba_ref.eos import pressure
from harness.cases import get_case
from harness.problem import FLUID
from harness.resolve import make_spec
from references.taylor_green import TaylorGreen
from tests.helpers import density_from_pressure

CASE = get_case("taylor_green")


def _build(nx=16, seed=0, scheme="standard", **over):
    spec = make_spec("taylor_green", scheme, nx=nx, t_end=0.1, seed=seed, overrides=over)
    return spec, CASE.build(spec)


@pytest.mark.parametrize("nx,length", [(16, 1.0), (10, 2.5)])
def test_particles_sit_on_the_cell_centred_lattice(nx, length):
    spec, pb = _build(nx, length=length)
    dp = length / nx
    assert spec.dp == pytest.approx(dp, rel=1e-15)
    assert pb.n == nx * nx
    assert pb.dp == spec.dp
    expect = (np.arange(nx) + 0.5) * dp
    # every particle at dx/2 + i dx: the set of distinct coordinates is the 1-D lattice,
    # and every (i, k) pair occurs exactly once
    ix = np.rint(pb.x / dp - 0.5).astype(int)
    iz = np.rint(pb.z / dp - 0.5).astype(int)
    np.testing.assert_allclose(pb.x, expect[ix], rtol=0, atol=1e-14 * length)
    np.testing.assert_allclose(pb.z, expect[iz], rtol=0, atol=1e-14 * length)
    assert len(set(zip(ix.tolist(), iz.tolist()))) == nx * nx
    assert ix.min() == 0 and ix.max() == nx - 1
    assert (pb.kind == FLUID).all()
    d = pb.domain
    assert (d.xmin, d.xmax, d.zmin, d.zmax) == (0.0, length, 0.0, length)
    assert d.periodic_x and d.periodic_z
    # h = coefh sqrt(2) dp (docs/conventions.md)
    assert pb.h == pytest.approx(spec.scheme_params["coefh"] * math.sqrt(2.0) * dp, rel=1e-15)


def test_perturbation_is_seeded():
    _, a = _build(seed=7, perturbation=0.25)
    _, b = _build(seed=7, perturbation=0.25)
    _, c = _build(seed=8, perturbation=0.25)
    _, lat = _build(seed=7)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.z, b.z)
    assert not np.array_equal(a.x, c.x)
    assert not np.array_equal(a.z, c.z)
    # the offsets stay within +-perturbation dx per axis (mod the periodic wrap) and
    # fill most of that range
    dp = a.dp
    for got, ref in ((a.x, lat.x), (a.z, lat.z)):
        off = (got - ref + 0.5) % 1.0 - 0.5
        assert np.abs(off).max() <= 0.25 * dp * (1 + 1e-12)
        assert np.abs(off).max() > 0.2 * dp
    # positions are wrapped into the periodic box
    assert a.x.min() >= 0.0 and a.x.max() < 1.0
    assert a.z.min() >= 0.0 and a.z.max() < 1.0


def test_seed_does_not_matter_without_perturbation():
    _, a = _build(seed=1)
    _, b = _build(seed=2)
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("perturbation", [0.0, 0.3])
def test_initial_state_is_the_exact_solution_and_the_eos_inverse(perturbation):
    spec, pb = _build(24, seed=3, perturbation=perturbation, re=250.0, velocity=2.0,
                      rho0=1000.0, length=1.0)
    tg = TaylorGreen.from_reynolds(250.0, 2.0, 1.0, 1000.0)
    u, w = tg.velocity_field(pb.x, pb.z, 0.0)
    np.testing.assert_array_equal(pb.u, u)
    np.testing.assert_array_equal(pb.w, w)
    assert pb.nu == pytest.approx(2.0 * 1.0 / 250.0, rel=1e-15)
    # c0 = U / mach with the default mach 0.1
    assert pb.c0 == pytest.approx(20.0, rel=1e-15)
    assert pb.rho0 == 1000.0
    sp = spec.scheme_params
    # density is the EOS inverse of the exact pressure, so the EOS gives back p exactly
    # (to round-off of the power law: a few eps of B = c0^2 rho0 / gamma)
    expect_rho = density_from_pressure(tg.pressure(pb.x, pb.z, 0.0), pb.rho0, pb.c0, sp["gamma"])
    np.testing.assert_allclose(pb.rho, expect_rho, rtol=1e-14)
    p = np.empty_like(pb.rho)
    pressure(pb.rho, pb.rho0, pb.c0, sp["gamma"], 0.0, p)
    b = pb.c0**2 * pb.rho0 / sp["gamma"]
    np.testing.assert_allclose(p, tg.pressure(pb.x, pb.z, 0.0), rtol=0, atol=1e-12 * b)
    # mass = rho dp^2: every particle starts with the volume dp^2
    np.testing.assert_allclose(pb.mass, pb.rho * pb.dp**2, rtol=1e-15)
    np.testing.assert_allclose(pb.mass / pb.rho, pb.dp**2, rtol=1e-15)
    # the density actually varies (the test would not see a constant rho0)
    assert np.ptp(pb.rho) > 1e-4 * pb.rho0


def test_explicit_c0_and_gamma_are_used():
    spec, pb = _build(16, c0=37.0, gamma=3.0)
    assert pb.c0 == 37.0
    tg = TaylorGreen.from_reynolds(100.0)
    expect = density_from_pressure(tg.pressure(pb.x, pb.z, 0.0), 1.0, 37.0, 3.0)
    np.testing.assert_allclose(pb.rho, expect, rtol=1e-14)


def test_reference_particles_follow_the_exact_decay():
    spec, pb = _build(16)
    t = 0.3
    ref = CASE.reference_particles(spec, t, pb.x, pb.z)
    tg = TaylorGreen.from_reynolds(100.0)
    u, w = tg.velocity_field(pb.x, pb.z, t)
    np.testing.assert_array_equal(ref["u_ref"], u)
    np.testing.assert_array_equal(ref["w_ref"], w)
    np.testing.assert_array_equal(ref["p_ref"], tg.pressure(pb.x, pb.z, t))
    # U e^{bt}, b = -8 pi^2 nu / L^2
    assert ref["peak_ref"] == pytest.approx(math.exp(-8 * math.pi**2 * 0.01 * t), rel=1e-14)
