"""``sph-harness report``: the HTML page and Markdown summary built from result files.

Real run and study files come from short Taylor-Green runs (seconds); a wavemaker
run with walls, piston, free-surface flags and probes, a comparison, a perf file,
a pytest-benchmark JSON and a nightly history are synthetic. The page is opened
in a real headless browser (Debian's ``chromium``) when one is installed.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import harness
from harness import metrics, report, storage
from harness.cli import main
from harness.errors import StorageError
from harness.provenance import collect
from harness.report import ReportError, build_report
from harness.report.loading import _categories, _Flat, _read_run
from harness.report.sections_physics import _convergence_series
from harness.study import fit_dataset

DATA_URI = "data:image/png;base64,"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tg_dir(tmp_path_factory) -> Path:
    """A corrected-scheme run and a three-resolution standard-scheme study."""
    d = tmp_path_factory.mktemp("tg")
    harness.run("taylor_green", scheme="corrected", nx=16, t_end=0.05, out=d / "run")
    harness.verify("taylor_green", nx=[16, 24, 32], t_end=0.05, out=d / "study")
    return d


@pytest.fixture(scope="module")
def tg_report(tg_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return build_report([tg_dir / "run", tg_dir / "study"], out)


def wavemaker_tree(dp: float = 0.1, length: float = 6.0, depth: float = 0.66) -> xr.DataTree:
    """A wave-flume-like run: fluid with a free-surface row, bed and end wall, piston,
    two snapshots and one probe with its theory and settled window."""
    xs, zs = np.arange(dp / 2, length, dp), np.arange(dp / 2, depth, dp)
    fx, fz = (a.ravel() for a in np.meshgrid(xs, zs))
    bx, bz = np.meshgrid(np.arange(-2.5 * dp, length + 3 * dp, dp), -np.arange(dp / 2, 3 * dp, dp))
    wx, wz = np.meshgrid(length + np.arange(dp / 2, 3 * dp, dp), np.arange(dp / 2, depth + 0.2, dp))
    px, pz = np.meshgrid(-np.arange(dp / 2, 3 * dp, dp), np.arange(dp / 2, depth + 0.2, dp))
    x = np.concatenate([fx, bx.ravel(), wx.ravel(), px.ravel()])
    z = np.concatenate([fz, bz.ravel(), wz.ravel(), pz.ravel()])
    kind = np.concatenate([np.zeros(fx.size), np.ones(bx.size + wx.size),
                           np.full(px.size, 2)]).astype(np.int8)
    n = x.size
    k, om = 2 * math.pi / 4.52, math.pi
    times = np.array([0.0, 2.0])
    shape = (times.size, n)
    fields = {v: np.zeros(shape) for v in ("x", "z", "u", "w", "p", "rho", "u_ref", "w_ref",
                                             "p_ref")}
    for i, t in enumerate(times):
        fl = kind == 0
        fields["x"][i], fields["z"][i] = x, z
        fields["u"][i] = 0.2 * np.cos(k * x - om * t) * fl
        fields["w"][i] = 0.1 * np.sin(k * x - om * t) * fl
        fields["p"][i] = 1000 * 9.81 * np.maximum(depth - z, 0.0)
        fields["rho"][i] = 1000.0
        fields["u_ref"][i], fields["w_ref"][i] = fields["u"][i], fields["w"][i]
        fields["p_ref"][i] = fields["p"][i]
    ds = xr.Dataset({k_: (("snapshot_time", "particle"), v) for k_, v in fields.items()},
                    coords={"snapshot_time": times, "particle": np.arange(n)})
    ds["kind"] = (("particle",), kind,
                  {"flag_values": [0, 1, 2], "flag_meanings": "fluid wall piston"})
    surface = ((kind == 0) & (z > depth - dp)).astype(np.int8)
    ds["free_surface"] = (("snapshot_time", "particle"), np.tile(surface, (times.size, 1)))
    for m in ("l1_u", "l1_w"):
        ds[m] = (("snapshot_time",), np.array([0.0, 0.05]))
    ds.attrs = {"case": "wavemaker", "scheme": "corrected", "variant": "case4", "dp": dp,
                "nu": 1e-6, "t_end": 2.0, "n_particles": n, "steps": 400, "wall_time": 2.0,
                "throughput": n * 400 / 2.0, "backend": "numba", "backend_version": "0.1.0",
                "status": "ok", "reason": "", "spec_hash": "feedc0de00000001",
                "case_depth": depth, "case_window_start": 5.0, "case_window_end": 15.0,
                "probe_l1_u": 0.08, "probe_l1_w": 0.11, **collect().as_attrs()}
    t = np.arange(0.0, 20.0, 0.05)
    ramp = np.clip(t / 4.0, 0.0, 1.0)
    ur, wr, er = (a * ramp for a in (0.3 * np.cos(om * t), 0.2 * np.sin(om * t),
                                     0.075 * np.cos(om * t)))
    probes = xr.Dataset(
        {"u": (("time", "probe"), 1.05 * ur[:, None]), "w": (("time", "probe"), 0.95 * wr[:, None]),
         "eta": (("time", "probe"), np.roll(er, 2)[:, None]),
         "u_ref": (("time", "probe"), ur[:, None]), "w_ref": (("time", "probe"), wr[:, None]),
         "eta_ref": (("time", "probe"), er[:, None])},
        coords={"time": t, "probe": [0], "probe_x": ("probe", [6.0]), "probe_z": ("probe", [0.4])},
        attrs={"window_start": 5.0, "window_end": 15.0})
    return xr.DataTree(ds, children={"probes": xr.DataTree(probes)})


def comparison_dataset() -> xr.Dataset:
    """variant x dp with norms, statuses, throughput and per-variant fits (no constant)."""
    variants = ["case4", "SS", "case9"]
    dp = np.array([0.04, 0.02, 0.01])
    l1u = np.array([0.2 * (dp / 0.04) ** 1.0, [0.3, 0.28, 0.31], 0.25 * (dp / 0.04) ** 0.7])
    status = np.array([["ok"] * 3, ["ok", "ok", "diverged"], ["ok"] * 3])
    ds = xr.Dataset(
        {"l1_u": (("variant", "dp"), l1u), "l1_w": (("variant", "dp"), 1.3 * l1u),
         "status": (("variant", "dp"), status),
         "reason": (("variant", "dp"), np.where(status == "ok", "", "NaN in the velocity at t = 3 s")),
         "n_particles": (("variant", "dp"), np.tile([2000.0, 8000.0, 32000.0], (3, 1))),
         "throughput": (("variant", "dp"), np.array([[1e5, 9e4, 8e4]] * 3))},
        coords={"variant": variants, "dp": dp, "scheme": ("variant", ["corrected", "standard",
                                                                      "corrected"]),
                "alpha": ("variant", [3.0, 1.0, 1.0])})
    fits = [fit_dataset(dp, {"l1_u": l1u[i], "l1_w": 1.3 * l1u[i]}, status[i] == "ok")
            for i in range(3)]
    ds = xr.merge([ds, xr.concat(fits, dim="variant").assign_coords(variant=variants)])
    ds.attrs = {"case": "wavemaker", "backend": "numba", **collect().as_attrs()}
    return ds


def perf_dataset() -> xr.Dataset:
    """Throughput falling like N^-0.2: time per step ~ N^1.2."""
    n = np.array([1000.0, 4000.0, 16000.0])
    th = 1e6 * n ** -0.2
    return xr.Dataset({"throughput": (("backend", "n_particles"), np.stack([th, 2 * th]))},
                      coords={"backend": ["numba", "fast"], "n_particles": n},
                      attrs={"case": "taylor_green", "scheme": "standard",
                             **collect().as_attrs()})


def benchmark_json(path: Path) -> Path:
    """A pytest-benchmark JSON (as --benchmark-json writes it), two benchmarks."""
    def bench(name, median, extra):
        return {"group": None, "name": name, "fullname": f"benchmarks/test_bench_step.py::{name}",
                "params": None, "param": None, "extra_info": extra,
                "options": {"timer": "perf_counter"},
                "stats": {"min": median * 0.9, "max": median * 1.5, "mean": median * 1.05,
                          "stddev": median * 0.1, "rounds": 20, "median": median,
                          "iqr": median * 0.2, "q1": median * 0.92, "q3": median * 1.12,
                          "iqr_outliers": 0, "stddev_outliers": 1, "outliers": "1;0",
                          "ld15iqr": median * 0.9, "hd15iqr": median * 1.4,
                          "ops": 1 / (median * 1.05), "total": median * 21, "iterations": 1}}

    data = {"machine_info": {"node": "testhost", "python_version": "3.11.7",
                             "cpu": {"brand_raw": "Test CPU"}},
            "commit_info": {"id": "0123456789abcdef0123", "dirty": False},
            "benchmarks": [
                bench("test_taylor_green_step[64-standard]", 0.00971,
                      {"case": "taylor_green", "scheme": "standard", "particles": 4096,
                       "particle_steps_per_s": 421941.25}),
                bench("test_neighbour_search[64]", 0.0014, {"particles": 4096})],
            "datetime": "2026-12-12T09:06:00.000000", "version": "5.2.3"}
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def figure_links(md: Path) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md.read_text(encoding="utf-8"))


def embedded_pngs(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', html)]


# --------------------------------------------------------------------------
# building the report
# --------------------------------------------------------------------------

def test_run_and_study_give_both_files(tg_report):
    res = tg_report
    assert isinstance(res, report.ReportResult)
    assert res.html.name == "index.html" and res.html.is_file()
    assert res.markdown.name == "summary.md" and res.markdown.is_file()
    assert res.notes == ()
    html = res.html.read_text(encoding="utf-8")
    for anchor in ("overview", "status", "convergence", "decay", "snapshots", "performance",
                   "provenance"):
        assert f'id="{anchor}"' in html, anchor
    # one convergence plot per norm of the study, the decay, one snapshot per scheme, speed
    names = [p.name for p in res.figures]
    assert sum("convergence-taylor-green" in n for n in names) == 5
    assert sum("snapshot" in n for n in names) == 2
    assert any("tg-decay" in n for n in names) and any("throughput" in n for n in names)
    md = res.markdown.read_text(encoding="utf-8")
    assert "| S1 | taylor_green | standard · numba | l1_u |" in md
    assert len(res.inputs) == 5  # one run, three study runs, one study


def test_every_figure_embedded_and_linked(tg_report):
    res = tg_report
    html = res.html.read_text(encoding="utf-8")
    assert html.count(DATA_URI) == len(res.figures) > 0
    pngs = embedded_pngs(html)
    assert [p[:8] for p in pngs] == [PNG_MAGIC] * len(res.figures)
    assert pngs == [p.read_bytes() for p in res.figures]  # page order = figure order
    links = figure_links(res.markdown)
    assert [res.markdown.parent / link for link in links] == list(res.figures)
    assert all((res.markdown.parent / link).is_file() for link in links)


def test_page_is_self_contained(tg_report):
    html = tg_report.html.read_text(encoding="utf-8")
    assert "<script" not in html.lower() and "<link" not in html.lower()
    assert not re.search(r'(src|href)\s*=\s*"(https?:|//|file:)', html)
    assert "<style>" in html
    srcs = re.findall(r'<img[^>]*\ssrc="([^"]*)"', html)
    assert srcs and all(s.startswith(DATA_URI) for s in srcs)


def test_provenance_and_parameters(tg_report, tg_dir):
    html = tg_report.html.read_text(encoding="utf-8")
    run = storage.open_result(next((tg_dir / "run").glob("*.nc")))
    a = run.attrs
    for key in ("harness_version", "host", "python", "version_numpy"):
        assert str(a[key]) in html, key
    # every parameter of the run is listed, and the scheme differs between inputs
    for key in ("scheme_kernel", "scheme_cfl", "case_re", "case_velocity", "spec_hash", "nx"):
        assert f"<td>{key}</td>" in html, key
    assert '<tr class="diff"><td>scheme</td>' in html


def test_decay_uses_the_peak_of_each_snapshot(tg_dir):
    path = next((tg_dir / "run").glob("*.nc"))
    run = _read_run("R1", path, storage.open_result(path))
    tree = storage.open_result(path)
    u, w = tree["u"].values, tree["w"].values
    assert np.allclose(run.peak, np.hypot(u, w).max(axis=1))
    assert run.last_time == pytest.approx(0.05)
    assert set(run.snap["cats"]) == {"fluid"}


def test_directory_and_repeated_paths_are_read_once(tg_dir, tmp_path):
    files = report.collect_paths([tg_dir, tg_dir / "run"])
    assert len(files) == len(set(files)) == 5
    with pytest.raises(ReportError, match="holds no result files"):
        report.collect_paths([tmp_path])


# --------------------------------------------------------------------------
# the command line and bad input
# --------------------------------------------------------------------------

def test_cli_prints_the_two_paths(tg_dir, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(tg_dir / "study"), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [str(out / "index.html"), str(out / "summary.md")]


def _one_line_error(capsys, argv, name: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert name in err
    return err


def test_corrupt_file_exits_2_naming_it(tmp_path, capsys):
    bad = tmp_path / "corrupt.nc"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    err = _one_line_error(capsys, ["report", str(bad), "--out", str(tmp_path / "rep")], str(bad))
    assert "not a netCDF/HDF5 file" in err
    assert not (tmp_path / "rep").exists()  # nothing written


def test_truncated_netcdf_exits_2(tg_dir, tmp_path, capsys):
    good = next((tg_dir / "run").glob("*.nc")).read_bytes()
    bad = tmp_path / "truncated.nc"
    bad.write_bytes(good[: len(good) // 3])
    _one_line_error(capsys, ["report", str(bad), "--out", str(tmp_path / "rep")], str(bad))


def test_foreign_netcdf_exits_2_naming_it(tmp_path, capsys):
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"t": ("x", np.arange(3.0))}).to_netcdf(foreign)
    err = _one_line_error(capsys, ["report", str(foreign), "--out", str(tmp_path / "rep")],
                          str(foreign))
    assert "not an sph-harness result" in err
    with pytest.raises(StorageError):
        build_report([foreign], tmp_path / "rep2")


def test_bad_file_inside_a_folder_exits_2(tg_dir, tmp_path, capsys):
    folder = tmp_path / "mixed"
    shutil.copytree(tg_dir / "run", folder)
    bad = folder / "sub" / "junk.nc"
    bad.parent.mkdir()
    bad.write_bytes(b"not netcdf at all")
    _one_line_error(capsys, ["report", str(folder), "--out", str(tmp_path / "rep")], "junk.nc")


def test_bad_benchmark_json_exits_2(tg_dir, tmp_path, capsys):
    bad = tmp_path / "bench.json"
    bad.write_text("{not json", encoding="utf-8")
    _one_line_error(capsys, ["report", str(tg_dir / "run"), "--out", str(tmp_path / "rep"),
                             "--benchmark-json", str(bad)], str(bad))
    bad.write_text(json.dumps({"results": []}), encoding="utf-8")
    _one_line_error(capsys, ["report", str(tg_dir / "run"), "--out", str(tmp_path / "rep"),
                             "--benchmark-json", str(bad)], "pytest-benchmark")


# --------------------------------------------------------------------------
# the other inputs
# --------------------------------------------------------------------------

def test_benchmark_json_included(tg_dir, tmp_path, capsys):
    bj = benchmark_json(tmp_path / "0001_bench.json")
    out = tmp_path / "rep"
    assert main(["report", str(tg_dir / "run"), "--out", str(out),
                 "--benchmark-json", str(bj)]) == 0
    capsys.readouterr()
    html = (out / "index.html").read_text(encoding="utf-8")
    md = (out / "summary.md").read_text(encoding="utf-8")
    for text in (html, md):
        assert "test_taylor_green_step[64-standard]" in text
        assert "test_neighbour_search[64]" in text
        assert "9.71 ms" in text          # median
        assert "1.942 ms" in text         # IQR
        assert "particle_steps_per_s=4.219e+05" in text
        assert "commit 0123456789ab" in text
    assert any("benchmarks" in link for link in figure_links(out / "summary.md"))
    assert html.count(DATA_URI) == len(figure_links(out / "summary.md"))


def test_wavemaker_snapshot_and_probes(tmp_path):
    path = storage.write_run(wavemaker_tree(), tmp_path / "in" / "wm.nc")
    res = build_report([path], tmp_path / "rep")
    assert res.notes == ()
    names = [p.name for p in res.figures]
    assert any("snapshot-r1" in n for n in names) and any("probes-r1" in n for n in names)
    html = res.html.read_text(encoding="utf-8")
    tree = storage.open_result(path)
    kind = tree["kind"].values
    fs = tree["free_surface"].values[-1].astype(bool)
    counts = {"fluid": int(((kind == 0) & ~fs).sum()), "free surface": int(fs.sum()),
              "wall": int((kind == 1).sum()), "piston": int((kind == 2).sum())}
    for name, n in counts.items():
        assert n > 0 and f"{n} {name}" in html, name
    assert "settled window 5-15 s" in html
    assert "probe_l1_u" in html and "0.08" in html
    assert 'id="decay"' not in html  # not a Taylor-Green run


def test_a_diverged_run_is_shown_in_the_state_it_diverged_in(tmp_path):
    from harness.runner import run_spec
    from harness.resolve import make_spec

    # Courant number 1 at Mach 0.1: blows up within a few hundred steps (test_scheme.py)
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.01, n_snapshots=5,
                     overrides={"velocity": 100.0, "c0": 1000.0, "cfl": 1.0, "ddt": "none"})
    res = run_spec(spec, out_dir=tmp_path / "runs")
    assert res.status == "diverged"
    rep = build_report([res.path], tmp_path / "rep")
    html = rep.html.read_text(encoding="utf-8")
    t_div = float(res.tree.attrs["diverged_time"])
    assert f"the state it diverged in, t = {t_div:.4g} s" in html
    assert res.reason in html
    assert any("snapshot-r1" in f.name for f in rep.figures)


def test_categories_follow_the_flag_attributes():
    ds = xr.Dataset({"kind": ("particle", np.array([0, 0, 1, 2, 3], np.int8),
                              {"flag_values": [0, 1, 2, 3],
                               "flag_meanings": "fluid wall piston gate"}),
                     "free_surface": (("snapshot_time", "particle"),
                                      np.array([[0, 1, 1, 0, 0]], np.int8))},
                    coords={"snapshot_time": [0.0]})
    cats = _categories(ds, 0)
    # only fluid particles can be on the free surface
    assert cats.tolist() == ["fluid", "free_surface", "wall", "piston", "gate"]


def test_comparison_lines_and_recomputed_constant(tmp_path):
    cmp_path = storage.write_result(comparison_dataset(), tmp_path / "in" / "cmp.nc",
                                    "comparison")
    flat = _Flat("C1", cmp_path, "comparison", storage.open_result(cmp_path))
    convs = {(c.metric, c.series.label): c for c in _convergence_series(flat)}
    assert set(convs) == {(m, v) for m in ("l1_u", "l1_w") for v in ("case4", "SS", "case9")}
    c = convs[("l1_u", "case9")]
    fit = metrics.fit_order(c.series.dp, c.series.err)
    assert c.series.order == pytest.approx(0.7) == pytest.approx(fit.order)
    assert c.series.constant == pytest.approx(fit.constant)
    ss = convs[("l1_u", "SS")]
    assert ss.series.used.tolist() == [True, True, False]  # the diverged run is left out
    res = build_report([cmp_path], tmp_path / "rep")
    html = res.html.read_text(encoding="utf-8")
    assert "Variants of C1" in html and "NaN in the velocity at t = 3 s" in html
    assert sum("convergence-wavemaker" in p.name for p in res.figures) == 2


def test_perf_file_cost_exponent(tmp_path):
    path = storage.write_result(perf_dataset(), tmp_path / "in" / "perf.nc", "perf")
    res = build_report([path], tmp_path / "rep")
    md = res.markdown.read_text(encoding="utf-8")
    rows = [r for r in md.splitlines() if r.startswith("| taylor_green | ")]
    assert len(rows) == 2 and all("| 1.200 ± 0.000" in r for r in rows), rows
    assert any("throughput" in p.name for p in res.figures)


def test_history_from_frame_and_csv(tg_dir, tmp_path):
    rows = [{"night": f"2026-12-0{i + 1}T03:00:00+00:00", "metric": m, "value": v(i),
             "threshold": t, "verdict": "FAIL" if m == "order" and v(i) < t else "pass"}
            for i in range(5)
            for m, v, t in (("l1_u", lambda i: 0.01 * (1 + 0.1 * i), 0.02),
                            ("order", lambda i: 0.9 - 0.05 * i, 0.8))]
    frame = pd.DataFrame(rows)
    csv = tmp_path / "history.csv"
    frame.to_csv(csv, index=False)
    for hist in (frame, csv):
        res = build_report([tg_dir / "run"], tmp_path / "rep", history=hist)
        html = res.html.read_text(encoding="utf-8")
        assert 'id="history"' in html and "Latest value of each metric" in html
        assert sum("history" in p.name for p in res.figures) == 1
        assert re.search(r"<td>order</td><td>2026-12-05T03:00:00\+00:00</td>"
                         r'<td class="num">0.7</td>', html)
    with pytest.raises(ReportError, match="lacks the column"):
        build_report([tg_dir / "run"], tmp_path / "rep", history=frame.drop(columns="value"))


def test_history_of_one_night_is_a_table_and_many_metrics_are_capped(tg_dir, tmp_path):
    one = pd.DataFrame({"night": ["2026-12-01T03:00:00+00:00"] * 2, "metric": ["a", "b"],
                        "value": [1.0, 2.0]})
    res = build_report([tg_dir / "run"], tmp_path / "rep1", history=one)
    assert not any("history" in p.name for p in res.figures)
    assert "One night so far" in res.html.read_text(encoding="utf-8")
    many = pd.DataFrame([{"night": f"night-{i}", "metric": f"m{k:02d}", "value": float(i + k),
                          "verdict": "FAIL" if k == 50 and i == 1 else "pass"}
                         for i in range(2) for k in range(60)])
    res = build_report([tg_dir / "run"], tmp_path / "rep2", history=many)
    assert sum("history" in p.name for p in res.figures) == 3  # 36 panels of 60
    md = res.markdown.read_text(encoding="utf-8")
    assert "all 60 are in the table" in md and "| m59 | night-1 |" in md
    assert "m50" in md.split("Nightly metric history (")[1].split(",")[0]  # failing first


def test_rebuild_replaces_old_figures(tg_dir, tmp_path):
    out = tmp_path / "rep"
    first = build_report([tg_dir / "run", tg_dir / "study"], out)
    second = build_report([tg_dir / "run"], out)
    assert len(second.figures) < len(first.figures)
    left = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert left == sorted(p.name for p in second.figures)


# --------------------------------------------------------------------------
# a real browser
# --------------------------------------------------------------------------

def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None


CHROMIUM = _chromium()
needs_browser = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no headless browser: install Debian's chromium package "
           "(apt-get install chromium) to check the page in a real browser")

# injected into a copy of the page only: the report itself has no script
_PROBE = """<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  window.__errors.push(e.message || ('failed to load ' + (e.target && e.target.tagName)));
}, true);
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i], r = im.getBoundingClientRect();
    if (im.complete && im.naturalWidth > 0 && im.naturalHeight > 0 && r.width > 50
        && r.height > 50 && getComputedStyle(im).visibility === 'visible') ok++;
  }
  document.body.setAttribute('data-images', ok + '/' + imgs.length);
  document.body.setAttribute('data-errors', String(window.__errors.length));
});
</script>"""


def _run_browser(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
           "--enable-logging=stderr", "--v=0", "--hide-scrollbars", *args, page.as_uri()]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180,
                          stdin=subprocess.DEVNULL)


def _page_console_errors(stderr: str, page: Path) -> list[str]:
    """Console messages and uncaught errors that concern the page (not the browser's
    own complaints about D-Bus, GPU or sandbox on a headless machine)."""
    uri = page.as_uri()
    return [line for line in stderr.splitlines()
            if ("CONSOLE" in line and uri in line) or "Uncaught" in line
            or ("ERROR:CONSOLE" in line)]


@needs_browser
def test_page_loads_in_a_headless_browser(tg_dir, tmp_path):
    bj = benchmark_json(tmp_path / "bench.json")
    wm = storage.write_run(wavemaker_tree(), tmp_path / "in" / "wm.nc")
    res = build_report([tg_dir / "run", tg_dir / "study", wm], tmp_path / "rep",
                       extra_json=[bj])
    n_fig = len(res.figures)
    assert n_fig >= 10

    # 1. the page as written: loads without console errors and renders something
    shot = tmp_path / "shot.png"
    proc = _run_browser(res.html, tmp_path / "profile1", f"--screenshot={shot}",
                        "--window-size=1280,4000")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _page_console_errors(proc.stderr, res.html) == []
    from matplotlib.image import imread

    img = imread(shot)
    assert img.shape[0] == 4000 and img.shape[1] == 1280
    assert float(img[..., :3].std()) > 0.05  # not a blank page

    # 2. a copy with a probe script: every <img> decoded and laid out
    probe_page = res.html.with_name("probe.html")
    probe_page.write_text(res.html.read_text(encoding="utf-8").replace(
        "<head>", "<head>" + _PROBE, 1), encoding="utf-8")
    proc = _run_browser(probe_page, tmp_path / "profile2", "--window-size=1280,4000",
                        "--virtual-time-budget=10000", "--dump-dom")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _page_console_errors(proc.stderr, probe_page) == []
    m = re.search(r'data-images="(\d+)/(\d+)"', proc.stdout)
    assert m, proc.stdout[:500]
    assert (int(m.group(1)), int(m.group(2))) == (n_fig, n_fig)
    assert 'data-errors="0"' in proc.stdout
