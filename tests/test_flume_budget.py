"""Flume budgets (harness.cases.flume_budget) on synthetic snapshots with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from harness.cases.flume_budget import run_budget
from harness.errors import HarnessError
from harness.problem import FLUID, WALL

DP, DEPTH, LENGTH = 0.05, 0.6, 12.0


def _flume(stretch=1.0, u=0.0, times=(0.0, 1.0)):
    """A still lattice of fluid over one row of bed particles; the second snapshot has
    the fluid's heights above the bed stretched by ``stretch`` and velocity ``u``, the
    densities unchanged."""
    xs = np.arange(0.5 * DP, LENGTH, DP)
    zs = np.arange(0.5 * DP, DEPTH, DP)
    xf, zf = (a.ravel() for a in np.meshgrid(xs, zs, indexing="ij"))
    xb, zb = xs, np.full(xs.size, -0.5 * DP)
    x = np.r_[xf, xb]
    z0 = np.r_[zf, zb]
    kind = np.r_[np.full(xf.size, FLUID), np.full(xb.size, WALL)].astype(np.int8)
    z1 = np.where(kind == FLUID, z0 * stretch, z0)
    rho = np.full(x.size, 1000.0)
    u1 = np.where(kind == FLUID, u, 0.0)
    snap = lambda a, b: np.stack([a, b])  # noqa: E731
    return xr.Dataset({"x": (("snapshot_time", "particle"), snap(x, x)),
                       "z": (("snapshot_time", "particle"), snap(z0, z1)),
                       "u": (("snapshot_time", "particle"), snap(0 * x, u1)),
                       "rho": (("snapshot_time", "particle"), snap(rho, rho)),
                       "kind": (("particle",), kind)},
                      coords={"snapshot_time": np.asarray(times)}, attrs={"dp": DP})


def test_a_still_lattice_keeps_every_budget():
    b = run_budget(_flume())
    for k in ("volume", "volume_level", "surface_level", "centre_x", "centre_z"):
        assert b[k].values[1] == b[k].values[0], k
    assert b["expansion"].values.tolist() == [0.0, 0.0]
    # 12 rows of dp: the SPH volume and the particles' top give the same depth
    assert b["volume_level"].values[0] == pytest.approx(DEPTH)
    assert b["surface_level"].values[0] == pytest.approx(DEPTH)


def test_particles_spread_apart_at_constant_density_show_as_expansion():
    b = run_budget(_flume(stretch=1.03, u=0.1))
    top = DEPTH - 0.5 * DP
    # the top row rises by 3 % of its height; the densities, hence the SPH volume, not
    assert b["expansion"].values[1] == pytest.approx(0.03 * top, rel=1e-9)
    assert b["volume"].values[1] == pytest.approx(b["volume"].values[0], rel=1e-12)
    assert b["centre_z"].values[1] == pytest.approx(1.03 * b["centre_z"].values[0], rel=1e-12)
    mass = 1000.0 * DP * DP * (LENGTH / DP) * (DEPTH / DP)
    assert b["momentum_x"].values[1] == pytest.approx(0.1 * mass, rel=1e-9)


def test_a_budget_needs_the_initial_snapshot_and_a_window_with_fluid():
    with pytest.raises(HarnessError, match="t = 0"):
        run_budget(_flume(times=(0.5, 1.0)))
    with pytest.raises(HarnessError, match="no fluid particle"):
        run_budget(_flume(), window=(20.0, 30.0))
    with pytest.raises(HarnessError, match="has none"):
        run_budget(_flume().drop_vars("rho"))


def test_the_budget_command_reads_a_stored_run_and_refuses_another_case(tmp_path, capsys):
    import json

    from harness.cli import main

    flume = ["--dp", "0.1", "--set", "flume_length=2", "--set", "probe_x=0.5", "--t-end", "0.05",
             "--set", "window_start=0", "--set", "window_end=0.05"]
    assert main(["run", "wavemaker", "--variant", "case4", *flume, "--out", str(tmp_path),
                 "--quiet"]) == 0
    capsys.readouterr()
    (run,) = tmp_path.glob("wavemaker_*.nc")
    assert main(["budget", str(run), "--window", "0.2,1.8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["snapshot_time"][0] == 0.0 and out["expansion"][0] == 0.0
    assert abs(out["volume"][-1] / out["volume"][0] - 1) < 1e-3  # 0.05 s of a still start
    assert main(["run", "taylor_green", "--nx", "8", "--t-end", "0.01", "--out",
                 str(tmp_path), "--quiet"]) == 0
    (tg,) = tmp_path.glob("taylor_green_*.nc")
    capsys.readouterr()
    assert main(["budget", str(tg)]) == 2
    assert "for wavemaker runs" in capsys.readouterr().err
