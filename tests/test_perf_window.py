"""``perf --window T0:T1``: the steps between two simulated times of a run from rest,
timed by the clock each backend records at its snapshots."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import harness
from backends.dualsphysics.dataset import part_clock
from backends.dualsphysics.outputs import read_parts_csv
from harness.errors import SpecError
from harness.perf import PHASES, parse_window, perf, window_timing
from tests.helpers import GENERIC_LOOPS

DATA = Path(__file__).parent / "data" / "dualsphysics"


def test_parse_window():
    assert parse_window("0.5:0.7") == (0.5, 0.7)
    assert parse_window(" 0 : 0.1 ") == (0.0, 0.1)
    assert parse_window(None) is None
    for bad in ("0.7:0.5", "0.1:0.1", "-1:1", "nan:1", "0.5", "a:b", "1:2:3"):
        with pytest.raises(SpecError, match="--window"):
            parse_window(bad)


def test_the_time_loop_clocks_each_snapshot():
    """The clock, steps and phase sums at each snapshot: 0 at t = 0, growing, and at the
    last snapshot (the run's end) the run's own totals."""
    tree = harness.run("taylor_green", "corrected", nx=12, t_end=0.05,
                       output_times=[0.0, 0.02, 0.05], params=GENERIC_LOOPS)
    a = tree.attrs
    clock = np.asarray(a["snapshot_wall_time"], float)
    steps = np.asarray(a["snapshot_steps"], int)
    assert clock.size == steps.size == 3
    assert clock[0] == 0.0 and steps[0] == 0
    assert (np.diff(clock) > 0).all() and (np.diff(steps) > 0).all()
    assert steps[-1] == a["steps"] == a["loop_steps"]
    assert clock[-1] <= a["loop_wall_time"]
    for ph in PHASES:
        v = np.asarray(a[f"snapshot_phase_{ph}"], float)
        assert v[0] == 0.0 and (np.diff(v) >= 0).all()
        assert v[-1] == pytest.approx(a[f"time_{ph}"], rel=1e-12, abs=1e-15)


def test_a_resumed_run_does_not_invent_the_clock_it_inherited(tmp_path):
    """Snapshots a resumed run inherited were clocked by another process: NaN and -1;
    the one it takes itself is clocked, with the run's own step count."""
    from harness.resolve import make_spec
    from harness.runner import run_spec

    def spec(t_end):
        return make_spec("taylor_green", "standard", nx=12, t_end=t_end,
                         output_times=(0.0, 0.02, t_end) if t_end > 0.02 else (0.0, t_end),
                         overrides=GENERIC_LOOPS)

    short = run_spec(spec(0.02), "numba", tmp_path / "short")
    longer = run_spec(spec(0.05), "numba", tmp_path / "long", resume_from=short.path)
    a = longer.attrs
    times = longer.tree["snapshot_time"].values.tolist()
    assert times == [0.0, 0.02, 0.05]
    clock = np.asarray(a["snapshot_wall_time"], float)
    assert np.isnan(clock[:2]).all() and clock[2] > 0
    assert list(np.asarray(a["snapshot_steps"])) == [-1, -1, a["steps"]]
    # so a window over the inherited part cannot be timed, one inside the new part can't
    # either (its start was inherited): perf never resumes, and says why it cannot
    assert "not known" in window_timing(longer.tree.to_dataset(), (0.02, 0.05),
                                        n=144.0)["window_note"]


def _clocked(times, clock, steps, phases=None):
    attrs = {"snapshot_wall_time": list(clock), "snapshot_steps": list(steps)}
    for k, v in (phases or {}).items():
        attrs[f"snapshot_phase_{k}"] = list(v)
    return xr.Dataset(coords={"snapshot_time": np.asarray(times, float)}, attrs=attrs)


def test_window_timing_takes_the_steps_between_its_two_snapshots():
    phases = {"neighbours": [0.0, 1.0, 3.0], "renormalisation": [0.0, 0.5, 1.5],
              "forces": [0.0, 2.0, 6.0], "integration": [0.0, 0.1, 0.3]}
    ds = _clocked([0.0, 0.5, 0.7], [0.0, 10.0, 22.0], [0, 400, 1000], phases)
    r = window_timing(ds, (0.5, 0.7), n=1000.0)
    assert r["steps"] == 600 and r["solver_time"] == pytest.approx(12.0)
    assert r["time_per_step"] == pytest.approx(0.02) == r["time_per_step_steady"]
    assert r["throughput"] == pytest.approx(1000.0 * 600 / 12.0)
    assert r["time_neighbours"] == pytest.approx(2.0 / 600)
    assert r["time_forces"] == pytest.approx(4.0 / 600)
    assert r["time_other"] == pytest.approx(0.02 - (2.0 + 1.0 + 4.0 + 0.2) / 600)
    # from t = 0: the whole run, the clock's start included
    assert window_timing(ds, (0.0, 0.7), n=1.0)["steps"] == 1000
    # an external engine's clock has no phases: NaN, the rest still timed
    r = window_timing(_clocked([0.0, 0.5, 0.7], [0.0, 10.0, 22.0], [0, 400, 1000]),
                      (0.5, 0.7), n=1000.0)
    assert r["steps"] == 600 and math.isnan(r["time_forces"]) and math.isnan(r["time_other"])


@pytest.mark.parametrize("ds, why", [
    (_clocked([0.0, 0.5], [0.0, 10.0], [0, 400]), "no snapshot at t = 0.7"),
    (xr.Dataset(coords={"snapshot_time": [0.0, 0.5, 0.7]}), "records no clock"),
    (_clocked([0.0, 0.5, 0.7], [0.0, 10.0], [0, 400]), "do not match"),
    (_clocked([0.0, 0.5, 0.7], [math.nan, math.nan, 22.0], [-1, -1, 1000]), "not known"),
])
def test_window_timing_says_why_it_cannot_time(ds, why):
    r = window_timing(ds, (0.5, 0.7), n=1000.0)
    assert why in r["window_note"]
    assert r["steps"] == 0 and math.isnan(r["throughput"]) and math.isnan(r["time_per_step"])


def test_dualsphysics_part_clock_from_its_runparts_file():
    """The engine's SimRuntime at a PART and the steps up to it (the Steps column counts
    each PART's own steps): rows 0 and 2 of the fixture file."""
    parts = read_parts_csv(DATA / "RunPARTs.csv")
    chosen = [(0.0, Path("data/Part_0000.bi4"), 0.0),
              (0.1, Path("data/Part_0002.bi4"), 0.1002124928246465),
              (9.9, Path("data/Part_9999.bi4"), 9.9)]
    clock, steps = part_clock(chosen, parts)
    assert clock[:2] == [0.0, pytest.approx(0.036449)]
    assert steps[:2] == [0, 78 + 81]
    assert math.isnan(clock[2]) and steps[2] == -1


def test_perf_window_times_the_window_of_each_run(tmp_path):
    res = perf("taylor_green", "numba", "8,12", schemes="corrected", window="0.02:0.05",
               params=GENERIC_LOOPS, out=tmp_path, plots=False)
    ds = res.dataset
    assert (ds["status"].values == "ok").all()
    assert ds.attrs["steps_requested"] == 0
    assert list(np.atleast_1d(ds.attrs["timing_window"])) == [0.02, 0.05]
    # the window's steps alone: the same run from rest to 0.05 s takes more
    whole = harness.run("taylor_green", "corrected", nx=8, t_end=0.05,
                        output_times=[0.0, 0.02, 0.05], params=GENERIC_LOOPS).attrs
    steps = np.asarray(whole["snapshot_steps"])
    assert int(ds["steps"].sel(size=8).values.item()) == steps[2] - steps[1]
    np.testing.assert_allclose(ds["throughput"].values,
                               ds["n_particles"].values * ds["steps"].values
                               / ds["solver_time"].values)
    assert (ds["solver_time"].values < ds["wall_time"].values).all()
    parts = sum(ds[f"time_{p}"] for p in PHASES) + ds["time_other"]
    np.testing.assert_allclose(parts.values, ds["time_per_step"].values, rtol=1e-9)
    assert "timed over the window t = 0.02 .. 0.05 s" in res.table
    # the report keeps a window's points apart from the runs from rest
    from harness.report import build_report

    html = build_report([res.path], tmp_path / "report").html.read_text()
    assert "numba · t 0.02-0.05 s" in html


def test_perf_window_and_steps_are_one_or_the_other(tmp_path):
    with pytest.raises(SpecError, match="not both"):
        perf("taylor_green", "numba", "8", steps=3, window="0:0.01", out=None)
    with pytest.raises(SpecError, match="T0 < T1"):
        perf("taylor_green", "numba", "8", window="0.01:0", out=None)
