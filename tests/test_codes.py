"""Codes side by side (#11, item 4): the backend axis of ``compare``, the code-to-code
metric, refused combinations, older comparison files in the report, and ``perf`` of
an external engine."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

import harness
from harness import metrics, registry, storage
from harness.cli import main
from harness.comparison import (code_differences, comparison_table, finish_comparison,
                                with_backend_dim)
from harness.registry import Capabilities
from harness.resolve import make_spec
from harness.runner import RunResult
from tests.helpers import GENERIC_LOOPS

TG_NX = [8]
TG_T_END = 0.02  # about seven steps at nx 8


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def two_codes(tmp_path_factory):
    """Taylor-Green nx 8 on numba and numba_parallel (one thread: the same arithmetic
    in another order of the particles)."""
    out = tmp_path_factory.mktemp("codes")
    res = harness.compare("taylor_green", "standard,corrected", nx=TG_NX, t_end=TG_T_END,
                          backends="numba,numba_parallel", params={"threads": 1}, out=out)
    return res, out


# --------------------------------------------------------------------------
# the code-to-code metric on series with a known answer
# --------------------------------------------------------------------------

def test_shifted_sine_gives_its_analytic_difference():
    """a = sin(w t), b = sin(w (t - s)) over whole periods, reference sin(w t):
    |b - a| = 2 |sin(w s / 2)| |cos(w t - w s / 2)|, so the difference is
    2 |sin(w s / 2)| sum |cos(w t_k - w s / 2)| / sum |sin(w t_k)|. With N samples per
    period, N divisible by 4, and w s / 2 a multiple of 2 pi / N, the two sums run
    over the same set of values (a quarter period apart), so the answer is exact."""
    n, periods, m = 400, 3, 7
    period = 2.0
    w = 2 * math.pi / period
    t = np.arange(n * periods) * (period / n)
    s = 2 * m * period / n
    a, b = np.sin(w * t), np.sin(w * (t - s))
    got = metrics.l1_difference(np.sin(w * t), a, b)
    assert got == pytest.approx(2 * abs(math.sin(w * s / 2)), rel=1e-12)
    # against the reference itself it is eq. (22)
    assert metrics.l1_difference(a, a, b) == pytest.approx(metrics.l1_relative(a, b), rel=1e-15)
    # a NaN sample is left out of both sums, as eq. (22) does
    b2 = b.copy()
    b2[5] = np.nan
    keep = np.arange(t.size) != 5
    assert metrics.l1_difference(a, a, b2) == pytest.approx(
        np.abs(b - a)[keep].sum() / np.abs(a)[keep].sum(), rel=1e-14)


def test_resample_onto_keeps_common_samples_and_interpolates_otherwise():
    t = np.arange(0, 10.0001, 0.01)
    inside, vals, interp = metrics.resample_onto(t, t.copy(), 2 * t)
    assert not interp and inside.all()
    np.testing.assert_array_equal(vals, 2 * t)
    # another interval and offset: linear interpolation, exact on a linear signal
    tb = 0.005 + np.arange(0, 9.9, 0.02)
    inside, vals, interp = metrics.resample_onto(t, tb, 0.5 * tb + 0.1)
    assert interp
    assert t[inside][0] >= tb[0] and t[inside][-1] <= tb[-1]
    np.testing.assert_allclose(vals, 0.5 * t[inside] + 0.1, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="overlap"):
        metrics.resample_onto(t, tb + 100.0, tb)


def _probe_run(backend, spec, t, u, u_ref):
    probes = xr.Dataset({"u": (("time", "probe"), u[:, None]),
                         "u_ref": (("time", "probe"), u_ref[:, None])},
                        coords={"time": t, "probe": [0]})
    tree = xr.DataTree(xr.Dataset(), children={"probes": xr.DataTree(probes)})
    return RunResult(spec, backend, tree, None, "ok", "")


def test_probe_difference_over_the_window_with_other_sample_times():
    """u_b - u_a = 0.002 inside the settled window (5-15 s), 1 outside it; the
    reference is 0.1: the difference over the window is 0.02, on a's times, with b
    interpolated from its own (coarser, offset) samples."""
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=16.0)
    assert (spec.case_params["window_start"], spec.case_params["window_end"]) == (5.0, 15.0)
    ta = np.arange(0, 16.0001, 0.01)
    tb = 0.005 + np.arange(0, 15.99, 0.02)

    def ub(t):
        far = (t < 4.9) | (t > 15.1)
        return 0.01 * t + np.where(far, 1.0, 0.002)

    a = _probe_run("one", spec, ta, 0.01 * ta, np.full(ta.size, 0.1))
    b = _probe_run("two", spec, tb, ub(tb), np.full(tb.size, 0.1))
    d = code_differences(a, b, ["probe_l1_u", "probe_l1_w", "linf_peak"])
    assert d.interpolated
    assert d.values["probe_l1_u"] == pytest.approx(0.02, rel=1e-9)
    assert math.isnan(d.values["probe_l1_w"])  # no w series in these runs
    assert math.isnan(d.values["linf_peak"])   # not a code-to-code norm
    # over another window the samples outside count
    d = code_differences(a, b, ["probe_l1_u"], window=(1.0, 15.0))
    assert d.values["probe_l1_u"] > 0.1


# --------------------------------------------------------------------------
# the backend axis
# --------------------------------------------------------------------------

def test_backend_axis_in_the_file_and_round_off_between_numba_codes(two_codes):
    res, out = two_codes
    ds = res.dataset
    assert list(ds["backend"].values) == ["numba", "numba_parallel"]
    assert ds["l1_u"].dims == ("backend", "variant", "dp")
    assert (ds["status"].values == "ok").all() and res.refused == []
    stored = storage.open_result(res.path, "comparison")
    assert list(stored["backend"].values) == ["numba", "numba_parallel"]
    assert "numba_numba_parallel" in res.path.name
    for n in ("l1_speed", "l1_u", "l1_w", "l1_p"):
        diff = stored[f"code_diff_{n}"]
        assert diff.dims == ("backend", "variant", "dp")
        assert np.isnan(diff.sel(backend="numba").values).all()  # the reference code
        # the two codes differ by round-off (another order of the sums) ...
        assert (diff.sel(backend="numba_parallel").values < 1e-10).all(), n
        # ... while each code's error against theory is a discretisation error
        assert (stored[n].values > 1e-4).all(), n
    assert "linf_peak" in stored and "code_diff_linf_peak" not in stored
    assert (stored["code_diff_reference"].values == "numba").all()
    assert (stored["code_diff_interpolated"].sel(backend="numba_parallel").values == 0).all()
    # the table: a backend column and the differences beside the L1
    md = res.markdown.read_text()
    assert "| backend | variant |" in md and "diff at dp=0.125" in md
    assert "| numba_parallel | corrected | corrected |" in md and "| ref |" in md
    csv = res.csv.read_text().splitlines()
    assert csv[0].startswith("backend,variant,scheme")
    assert len(csv) == 1 + 2 * 2 * 5  # backends x variants x norms
    # one figure per norm, a line per (code, variant)
    assert len(res.figures) == 5


def test_the_report_draws_a_line_per_code_and_variant(two_codes, tmp_path):
    from harness.report import build_report
    from harness.report.loading import _Flat
    from harness.report.sections_physics import _convergence_series

    res, _ = two_codes
    flat = _Flat("C1", res.path, "comparison", storage.open_result(res.path))
    labels = {c.series.label for c in _convergence_series(flat) if c.metric == "l1_u"}
    assert labels == {f"{b} · {v}" for b in ("numba", "numba_parallel")
                      for v in ("standard", "corrected")}
    rep = build_report([res.path], tmp_path / "rep")
    md = rep.markdown.read_text()
    assert "Code-to-code differences of C1" in md
    assert sum("convergence-taylor-green" in p.name for p in rep.figures) == 5


def test_wavemaker_probe_series_of_two_codes_on_one_axis(tmp_path):
    """A short flume on numba and numba_parallel: the probe differences are round-off,
    the report draws both codes' series on one axis against theory."""
    from harness.report import build_report

    res = harness.compare("wavemaker", "SSpeer", dp=[0.1], t_end=0.5,
                          backends="numba,numba_parallel", out=tmp_path / "wm",
                          params={"flume_length": 3.0, "probe_x": 1.0,
                                  "damping_length": 1.0, "window_start": 0.2,
                                  "window_end": 0.5, "threads": 1})
    ds = res.dataset
    for n in ("probe_l1_u", "probe_l1_w"):
        assert float(ds[f"code_diff_{n}"].sel(backend="numba_parallel").values.ravel()[0]) \
            < 1e-10
        assert (ds[n].values > 1e-3).all()
    rep = build_report([res.path], tmp_path / "rep")  # the run files found beside it
    (fig,) = [p for p in rep.figures if "codes-c1-sspeer" in p.name]
    assert fig.stat().st_size > 10000
    md = rep.markdown.read_text()
    assert "codes side by side" in md and "numba_parallel: L1 u =" in md


def test_one_backend_keeps_working_and_old_files_load(tmp_path):
    """``--backend`` alone: the backend axis of length one; a file written before the
    axis (variant x dp) loads in the report with the axis added."""
    res = harness.compare("taylor_green", "standard", nx=TG_NX, t_end=TG_T_END,
                          backend="numba", out=tmp_path / "one")
    assert res.dataset.sizes["backend"] == 1
    legacy = res.dataset.isel(backend=0, drop=True)
    legacy = legacy.drop_vars([v for v in legacy.data_vars if str(v).startswith("code_diff")])
    legacy.attrs = {k: v for k, v in legacy.attrs.items() if k not in ("backends", "refused")}
    assert "backend" not in legacy.dims
    path = storage.write_result(legacy, tmp_path / "old" / "comparison_old.nc", "comparison")
    back = with_backend_dim(storage.open_result(path))
    assert back["l1_u"].dims == ("backend", "variant", "dp")
    assert list(back["backend"].values) == ["numba"]
    assert "| standard | standard |" in comparison_table(storage.open_result(path))
    from harness.report import build_report

    rep = build_report([path], tmp_path / "rep")
    assert "standard" in rep.markdown.read_text()
    assert any("convergence-taylor-green" in p.name for p in rep.figures)
    # finish_comparison's call without backends (the nightly's) keeps that layout
    old = finish_comparison("taylor_green", ["standard"], {"standard": res.runs},
                            ["l1_u"])
    assert old.dataset["l1_u"].dims == ("variant", "dp")


class _StandardOnly:
    """The numba backend declaring the standard scheme only (its check refuses the
    corrected one), registered under another name for the test."""

    @staticmethod
    def make():
        from backends.numba_ref import NumbaBackend

        class StandardOnly(NumbaBackend):
            name = "standard_only"
            capabilities = Capabilities(cases={"taylor_green"}, schemes={"standard"},
                                        boundaries={"periodic"})
        return StandardOnly()


@pytest.fixture
def standard_only(monkeypatch):
    real = registry.list_backends
    fake = _StandardOnly.make()
    monkeypatch.setattr(registry, "list_backends", lambda: {**real(), "standard_only": fake})


def test_refused_combinations_are_left_out_and_listed_once(tmp_path, capsys, standard_only):
    rc = main(["compare", "taylor_green", "--backends", "numba,standard_only",
               "--variants", "standard,corrected", "--nx", "8", "--t-end", str(TG_T_END),
               "--out", str(tmp_path), "--json", "--quiet", "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    summary = json.loads(out)
    (line,) = summary["refused"]
    assert line.startswith("standard_only does not run corrected:") and "scheme" in line
    assert err.count("left out: standard_only does not run corrected") == 1
    runs = summary["runs"]
    assert len(runs) == 3  # four combinations, one refused: not run
    assert {(r["backend"], r["variant"]) for r in runs} == {
        ("numba", "standard"), ("numba", "corrected"), ("standard_only", "standard")}
    assert all(r["status"] == "ok" for r in runs)
    ds = storage.open_result(summary["comparison_file"], "comparison")
    st = ds["status"].sel(backend="standard_only", variant="corrected").values
    assert st.tolist() == ["refused"]
    assert "scheme" in str(ds["reason"].sel(backend="standard_only", variant="corrected")
                           .values[0])
    assert np.isnan(ds["l1_u"].sel(backend="standard_only", variant="corrected")).all()
    # the same code in both: the difference at standard is exactly zero
    assert float(ds["code_diff_l1_u"].sel(backend="standard_only", variant="standard")
                 .values[0]) == 0.0
    assert "standard_only does not run corrected" in ds.attrs["refused"]
    md = open(summary["markdown"]).read()
    assert md.count("standard_only does not run corrected") == 1
    assert "| standard_only | corrected |" not in md


def test_nothing_to_run_is_bad_input(tmp_path, capsys, standard_only):
    rc = main(["compare", "taylor_green", "--backends", "standard_only", "--variants",
               "corrected", "--nx", "8", "--t-end", str(TG_T_END), "--out", str(tmp_path),
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "nothing to run" in err and "standard_only does not run corrected" in err


# --------------------------------------------------------------------------
# perf of an external engine
# --------------------------------------------------------------------------

def _engine():
    try:
        be = registry.get_backend("dualsphysics")
    except Exception as exc:  # noqa: BLE001 - not installed in this environment
        return False, f"no dualsphysics backend ({exc})"
    return be.available()


def test_perf_of_an_external_engine_uses_its_own_steps(tmp_path):
    ok, why = _engine()
    if not ok:
        pytest.skip(f"DualSPHysics not available: {why}")
    from harness.perf import perf

    res = perf("wavemaker", "dualsphysics", "0.1", steps=20, threads="1", out=tmp_path,
               plots=False, params={"flume_length": 3.0, "probe_x": 1.0,
                                    "damping_length": 1.0})
    r = res.dataset.isel(backend=0, threads_requested=0, scheme=0, size=0)
    assert str(r["status"].values) == "ok"
    assert str(r["timing_source"].values) == "engine log"
    assert int(r["steps"]) == 20  # the engine's step count (-nsteps), from its log
    assert float(r["threads"]) == 1
    solver, wall = float(r["solver_time"]), float(r["wall_time"])
    assert 0 < solver < wall  # the engine's own solver time, without start-up
    assert float(r["time_startup"]) > 0 and float(r["time_conversion"]) >= 0
    assert solver + float(r["time_startup"]) + float(r["time_conversion"]) == \
        pytest.approx(wall, rel=1e-9)
    assert float(r["throughput"]) == pytest.approx(
        float(r["n_particles"]) * 20 / solver, rel=1e-12)
    assert float(r["throughput_wall"]) < float(r["throughput"])
    # the engine's own particles (its lattice), not the harness problem's
    assert float(r["n_particles"]) != float(r["harness_n_particles"])
    assert "engine" in res.table


def test_perf_window_of_an_external_engine_is_timed_by_its_own_clock(tmp_path):
    """``--window``: the engine's SimRuntime and steps at its PARTs at T0 and T1 (from
    ``RunPARTs.csv``), beside the harness's own clock on the same flume."""
    ok, why = _engine()
    if not ok:
        pytest.skip(f"DualSPHysics not available: {why}")
    from harness.perf import perf

    res = perf("wavemaker", "numba,dualsphysics", "0.1", window="0.05:0.15", threads="1",
               out=tmp_path, plots=False, params={"flume_length": 3.0, "probe_x": 1.0,
                                                  "damping_length": 1.0, **GENERIC_LOOPS})
    ds = res.dataset.isel(threads_requested=0, scheme=0, size=0)
    assert (ds["status"].values == "ok").all()
    eng = ds.sel(backend="dualsphysics")
    steps, solver = int(eng["steps"]), float(eng["solver_time"])
    # the two codes take about the same steps over the same 0.1 s (h and CFL alike)
    harness_steps = int(ds["steps"].sel(backend="numba"))
    assert 0.8 < steps / harness_steps < 1.25
    # a part of the engine's own simulation time (the run's wall time less its
    # start-up and conversion), not all of it: the steps before T0 are left out
    whole = float(eng["wall_time"]) - float(eng["time_startup"]) - float(eng["time_conversion"])
    assert 0 < solver < 0.9 * whole
    assert float(eng["throughput"]) == pytest.approx(
        float(eng["n_particles"]) * steps / solver, rel=1e-12)
    assert "timed over the window" in res.table


def test_the_files_with_a_backend_axis_are_cf_clean(two_codes, tmp_path):
    pytest.importorskip("compliance_checker.runner",
                        reason="compliance-checker is not installed")
    from harness.perf import perf
    from tests.test_cf_compliance import _failures

    res, _ = two_codes
    assert _failures(res.path) == {"high": [], "medium": []}
    pf = perf("taylor_green", "numba,numba_parallel", "0.125", steps=2, threads="1,2",
              params=GENERIC_LOOPS, out=tmp_path, plots=False)
    assert _failures(pf.path) == {"high": [], "medium": []}
