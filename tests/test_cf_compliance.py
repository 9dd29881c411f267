"""Every kind of result file passes the IOOS compliance checker's CF-1.8 checks with no
high- or medium-priority failure; the harness's own readers still get float seconds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import harness
from harness import storage
from harness.crosscheck import crosscheck
from harness.perf import perf
from tests.helpers import GENERIC_LOOPS

cc_runner = pytest.importorskip(
    "compliance_checker.runner",
    reason="compliance-checker is not installed (pip install compliance-checker)")

FLUME = {"flume_length": 3.0, "probe_x": 1.5}


def _failures(path: Path) -> dict[str, list[str]]:
    """High/medium failures of the cf:1.8 checks on ``path`` (offline: the checker
    ships its CF standard-name table)."""
    suite = cc_runner.CheckSuite()
    suite.load_all_available_checkers()
    ds = suite.load_dataset(str(path))
    try:
        results = suite.run_all(ds, ["cf:1.8"], skip_checks=[])["cf:1.8"][0]
    finally:
        ds.close()  # an open checker dataset can crash the interpreter at exit
    out: dict[str, list[str]] = {"high": [], "medium": []}
    for r in results:
        v = r.value
        failed = (v[0] < v[1]) if isinstance(v, tuple) else not v
        if failed and r.weight >= 2:
            out["high" if r.weight == 3 else "medium"].append(f"{r.name}: {'; '.join(r.msgs)}")
    return out


def _group_file(path: Path, group: str, target: Path) -> Path:
    """Copy one group of ``path`` into a file of its own, as it is (netCDF4 level: no
    encoding added on the way)."""
    import netCDF4

    with netCDF4.Dataset(path) as src, netCDF4.Dataset(target, "w") as dst:
        g = src[group]
        dst.setncatts({k: g.getncattr(k) for k in g.ncattrs()})
        for name, dim in g.dimensions.items():
            dst.createDimension(name, None if dim.isunlimited() else len(dim))
        for name, var in g.variables.items():
            fill = var.getncattr("_FillValue") if "_FillValue" in var.ncattrs() else None
            out = dst.createVariable(name, var.datatype, var.dimensions, fill_value=fill)
            out.setncatts({k: var.getncattr(k) for k in var.ncattrs() if k != "_FillValue"})
            out[...] = var[...]
    return target


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("cf")
    harness.run("wavemaker", "standard", dp=0.1, t_end=0.05, params=FLUME, out=out / "run")
    run = next((out / "run").glob("*.nc"))
    harness.verify("taylor_green", "standard", nx=[8, 12], t_end=0.02, out=out / "study")
    harness.compare("taylor_green", "standard,corrected", nx=[8, 12], t_end=0.02,
                    out=out / "cmp", plots=False)
    perf("taylor_green", "numba", "8", steps=2, params=GENERIC_LOOPS, out=out / "perf",
         plots=False)
    crosscheck("taylor_green", "numba,numba_parallel", 2, nx=8, out=out / "xc")
    return {
        "run": run,
        "probes": _group_file(run, "probes", out / "probes.nc"),
        "study": next((out / "study").glob("study_*.nc")),
        "comparison": next((out / "cmp").glob("comparison_*.nc")),
        "perf": next((out / "perf").glob("perf_*.nc")),
        "crosscheck": next((out / "xc").glob("crosscheck_*.nc")),
    }


@pytest.mark.parametrize("kind", ["run", "probes", "study", "comparison", "perf", "crosscheck"])
def test_no_high_or_medium_cf_failures(files, kind):
    bad = _failures(files[kind])
    assert not bad["high"] and not bad["medium"], bad


@pytest.mark.parametrize("kind", ["run", "study", "comparison", "perf", "crosscheck"])
def test_global_conventions_history_and_date(files, kind):
    ds = storage.open_result(files[kind])
    a = ds.attrs
    assert a["Conventions"] == "CF-1.8"
    assert a["title"] and a["date_created"].endswith("Z")
    line = a["history"].splitlines()[-1]
    assert line.startswith(a["date_created"][:4]) and ": " in line


def test_time_coordinates_read_back_as_float_seconds(files):
    tree = storage.open_result(files["run"], "run")
    t = tree["snapshot_time"]
    assert t.dtype.kind == "f" and t.attrs["units"] == storage.TIME_UNITS
    assert t.attrs["standard_name"] == "time"
    np.testing.assert_allclose(float(t.values[-1]), 0.05, rtol=1e-9)
    pt = tree["probes"]["time"]
    assert pt.dtype.kind == "f" and float(pt.values[0]) == 0.0
    assert tree["probes"]["u"].attrs["standard_name"] == "sea_water_x_velocity"
    assert tree["particle"].dtype == np.int32
    segs = json.loads(tree.attrs["segments"])
    assert len(segs) == 1 and segs[0]["t_start"] == 0.0
    assert segs[0]["t_end"] == pytest.approx(0.05) and segs[0]["host"]


def test_history_is_appended_when_a_file_is_rewritten(files, tmp_path):
    ds = storage.open_result(files["study"], "study")
    first = ds.attrs["history"]
    target = storage.write_study(ds, tmp_path / "again.nc")
    again = storage.open_result(target, "study")
    lines = again.attrs["history"].splitlines()
    assert len(lines) == len(first.splitlines()) + 1 and lines[0] == first.splitlines()[0]
    assert again.attrs["date_created"] == ds.attrs["date_created"]


def test_a_resumed_run_lists_its_segments_and_its_checkpoint_keeps_them(tmp_path):
    from harness import checkpoint
    from harness.resolve import make_spec
    from harness.runner import run_spec

    def tg(t_end):
        return make_spec("taylor_green", "standard", nx=8, t_end=t_end,
                         output_times=(0.0, 0.02, t_end) if t_end > 0.02 else (0.0, t_end))

    short = run_spec(tg(0.02), "numba", tmp_path / "short")
    longer = run_spec(tg(0.04), "numba", tmp_path / "ext", resume_from=short.path)
    back = storage.open_result(longer.path, "run")
    segs = json.loads(back.attrs["segments"])
    assert int(back.attrs["n_segments"]) == 2
    assert [s["t_start"] for s in segs] == [0.0, pytest.approx(0.02)]
    assert [s["t_end"] for s in segs] == [pytest.approx(0.02), pytest.approx(0.04)]
    assert all(s["host"] and s["wall_time"] >= 0 for s in segs)
    # a checkpoint written from that state keeps the list
    stored = checkpoint.read(longer.path)
    assert len(stored.state.segments) == 2
    ck = checkpoint.write(tmp_path / "x.ckpt.nc", stored.state, stored.spec, "numba",
                          stored.backend_version)
    assert checkpoint.read(ck).state.segments == stored.state.segments
