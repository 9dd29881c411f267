"""``sph-harness perf``: the perf file's layout, its plots, and the report reading it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness import storage
from harness.cli import main
from harness.errors import SpecError
from harness.perf import PHASES, parse_sizes, perf
from harness.registry import Backend, Capabilities
from tests.helpers import GENERIC_LOOPS


def test_parse_sizes():
    assert parse_sizes("64,128") == ("nx", [64, 128])
    assert parse_sizes("0.04, 0.02") == ("dp", [0.04, 0.02])
    with pytest.raises(SpecError):
        parse_sizes("")


def test_perf_file_plots_and_report(tmp_path):
    res = perf("taylor_green", "numba,numba_parallel", "8,12", schemes="standard,corrected",
               steps=3, params=GENERIC_LOOPS, out=tmp_path)
    ds = res.dataset
    assert dict(ds.sizes) == {"backend": 2, "threads_requested": 1, "scheme": 2, "size": 2}
    assert ds["threads_requested"].values.tolist() == [0]  # no --threads: the default
    assert (ds["status"].values == "ok").all()
    assert (ds["steps"].values == 3).all()
    assert (ds["timing_source"].values == "harness").all()
    # numba_parallel records the OpenMP wait policy its threads ran under; numba none
    pol = ds["omp_wait_policy"]
    assert {str(v).lower() for v in pol.sel(backend="numba_parallel").values.ravel()} <= {
        "active", "passive"}
    assert (pol.sel(backend="numba").values == "").all()
    # and each point its interaction loop: staged for the standard scheme's fast loops
    loop = ds["pair_loop"]
    assert (loop.sel(scheme="standard").values == "lanes").all()
    assert (loop.sel(scheme="corrected").values == "gather").all()
    # in-process: the throughput is over the wall time of the run, no start-up apart
    np.testing.assert_allclose(ds["solver_time"].values, ds["wall_time"].values)
    assert np.isnan(ds["time_startup"].values).all()
    n = ds["n_particles"].sel(backend="numba", scheme="standard").values.ravel()
    assert n.tolist() == [64, 144]
    assert (ds["throughput"].values > 0).all()
    np.testing.assert_allclose(ds["throughput"].values,
                               ds["n_particles"].values / ds["time_per_step"].values)
    for p in PHASES:  # the phases are parts of the time per step
        assert (ds[f"time_{p}"].values >= 0).all()
    parts = sum(ds[f"time_{p}"] for p in PHASES) + ds["time_other"]
    np.testing.assert_allclose(parts.values, ds["time_per_step"].values, rtol=1e-9)
    assert (ds["peak_memory"].values > 0).all()
    assert np.isfinite(ds["cost_exponent"].values).all()
    # the time loop's first step and the steps after it lie inside the run's time
    first, steady = ds["time_first_step"].values, ds["time_per_step_steady"].values
    assert (first > 0).all() and (steady > 0).all()
    assert (first + 2 * steady <= ds["solver_time"].values).all()
    assert np.isfinite(ds["cost_exponent_steady"].values).all()
    np.testing.assert_allclose(ds["speedup"].sel(backend="numba").values, 1.0)
    assert ds["threads"].sel(backend="numba").values.max() == 1
    # the file, the plots and the report
    back = storage.open_result(res.path, "perf")
    assert set(back["backend"].values) == {"numba", "numba_parallel"}
    assert len(res.figures) == 2 and all(f.stat().st_size > 1000 for f in res.figures)
    from harness.report import build_report

    html = build_report([res.path], tmp_path / "report").html.read_text()
    assert "Throughput per backend and scheme" in html  # the report's perf table
    assert "a after the 1st step" in html
    # its steady exponent is the perf file's own (two sizes: the same least-squares line)
    a = float(back["cost_exponent_steady"].sel(backend="numba", threads_requested=0,
                                                scheme="standard"))
    assert f"{a:.3f}" in html
    assert "numba_parallel" in html
    # each timed point with the host's state before its round (harness.hostprobe)
    for k in ("host_compute_scaling", "host_stream_scaling", "host_stream_bandwidth"):
        assert (back[k].values > 0).all(), k
    c = float(back["host_compute_scaling"].values.flat[0])
    assert "host x (compute / stream)" in html and f"{c:.2f} / " in html


def test_timed_runs_use_the_specialised_loops_unless_told_otherwise():
    """perf times the loops a long run compiles (a timed run is too short for ``auto``);
    a ``--set specialise=...`` wins, and the run is capped at the steps asked for."""
    from harness.perf import _spec

    sp = _spec("taylor_green", "standard", "nx", 8, 3, {}, 0).scheme_params
    assert sp["specialise"] == "on" and sp["max_steps"] == 3
    sp = _spec("wavemaker", "corrected", "dp", 0.1, 2, GENERIC_LOOPS, 0).scheme_params
    assert sp["specialise"] == "off" and sp["max_steps"] == 2


def test_cli_json(tmp_path, capsys):
    rc = main(["perf", "taylor_green", "--backends", "numba", "--sizes", "8", "--steps", "2",
               "--set", "specialise=off",
               "--out", str(tmp_path), "--no-plots", "--json", "--quiet"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    (pt,) = out["points"]
    assert pt["backend"] == "numba" and pt["n_particles"] == 64 and pt["throughput"] > 0
    assert out["figures"] == []
    assert out["cost_exponent"]["numba/standard"] is None or math.isnan(
        out["cost_exponent"]["numba/standard"])


class _Float64Only(Backend):
    """A backend that declares float64 only and never runs (its check refuses float32)."""

    name = "float64_only"
    capabilities = Capabilities(cases={"taylor_green"}, schemes={"standard"},
                                precisions={"float64"})


@pytest.fixture
def float64_only(monkeypatch):
    import harness.perf as perf_module

    real = perf_module.get_backend
    monkeypatch.setattr(perf_module, "get_backend",
                        lambda label: _Float64Only() if label == "float64_only" else real(label))


def test_refuses_a_precision_the_backend_lacks(tmp_path, float64_only):
    from harness.errors import CapabilityError

    with pytest.raises(CapabilityError, match="precision 'float32'"):
        perf("taylor_green", "float64_only", "8", steps=1, params={"precision": "float32"},
             out=tmp_path)


def test_a_refused_backend_is_left_out_and_the_others_timed(tmp_path, float64_only):
    res = perf("taylor_green", "numba,float64_only", "8", steps=2,
               params={"precision": "float32", **GENERIC_LOOPS}, out=tmp_path, plots=False)
    ds = res.dataset
    assert str(ds["status"].sel(backend="numba").values.ravel()[0]) == "ok"
    assert str(ds["status"].sel(backend="float64_only").values.ravel()[0]) == "refused"
    assert np.isnan(ds["throughput"].sel(backend="float64_only").values).all()
    (note,) = res.notes
    assert note.startswith("float64_only does not run standard:") and "float32" in note
    assert "left out: float64_only does not run standard" in res.table


def test_timed_runs_are_not_traced_and_the_memory_run_is(tmp_path, monkeypatch):
    """tracemalloc slows every numpy allocation (15-20 % of a flume step measured), so the
    timed runs go untraced and each point's peak memory comes from one more, traced run of
    MEMORY_STEPS steps after its timed ones."""
    import tracemalloc

    import harness.perf as perf_module
    from backends.numba_ref import NumbaBackend

    seen = []
    real_run = NumbaBackend.run

    def spy(self, problem):
        seen.append((int(problem.spec.scheme_params["max_steps"]), tracemalloc.is_tracing()))
        return real_run(self, problem)

    monkeypatch.setattr(NumbaBackend, "run", spy)
    res = perf("taylor_green", "numba", "8,12", steps=3, repeat=2, params=GENERIC_LOOPS,
               out=tmp_path, plots=False)
    timed = [tr for st, tr in seen if st == 3]
    traced = [st for st, tr in seen if tr]
    assert len(timed) == 4 and not any(timed)  # 2 sizes x 2 rounds, none traced
    assert traced == [perf_module.MEMORY_STEPS] * 2  # one traced run per point
    assert (res.dataset["peak_memory"].values > 0).all()
    assert "not traced" in res.dataset.attrs["memory_method"]


def test_a_slow_first_step_is_told_apart_from_the_steps_after_it(tmp_path, monkeypatch):
    """A cost paid once per run (here 0.3 s slept in the first step) lands in
    ``time_first_step`` and in the all-in time per step, not in ``time_per_step_steady``."""
    import time

    from backends.numba_ref.solver import Simulation

    real = Simulation.step

    def step(self, dt_limit):
        if self.steps == 0:
            time.sleep(0.3)
        return real(self, dt_limit)

    monkeypatch.setattr(Simulation, "step", step)
    res = perf("taylor_green", "numba", "8", steps=4, params=GENERIC_LOOPS, out=tmp_path,
               plots=False)
    r = res.dataset.isel(backend=0, threads_requested=0, scheme=0, size=0)
    first, steady = float(r["time_first_step"]), float(r["time_per_step_steady"])
    assert first >= 0.3
    assert steady < 0.05  # three steps of 64 particles: milliseconds, no sleep
    assert float(r["time_per_step"]) >= 0.3 / 4
    assert "1st ms" in res.table and "after the first step" in res.table
