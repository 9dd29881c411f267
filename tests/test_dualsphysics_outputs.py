"""The dualsphysics backend's readers on real DualSPHysics 5.4 outputs (trimmed,
under tests/data/dualsphysics; tests/data/dualsphysics/make_data.py regenerates
them): the binary PART files, the log, the CSVs, and their conversion to the
harness's probe series and particle fields."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from backends.dualsphysics import bi4, dataset, outputs
from backends.dualsphysics.case_xml import KC_DUMMY, Gauge

DATA = Path(__file__).parent / "data" / "dualsphysics"


# -- binary files ----------------------------------------------------------------------
def test_part_head():
    head = outputs.read_head(DATA / "Part_Head.ibi4")
    v = head.values
    assert v["AppName"].startswith("DualSPHysics5 v5.4")
    assert v["Data2d"] is True and v["Dp"] == pytest.approx(0.1)
    assert (v["CaseNp"], v["CaseNfixed"], v["CaseNmoving"], v["CaseNfluid"]) == (82, 40, 10, 32)
    assert [b["Type"] for b in head.blocks] == ["Fixed", "Moving", "Fluid"]
    k = head.kinds()
    assert k.shape == (82,) and list(np.bincount(k)) == [32, 40, 10]
    assert (k[:40] == 1).all() and (k[40:50] == 2).all() and (k[50:] == 0).all()
    # B = c0^2 rho0 / gamma, the harness's c0 = 20 sqrt(g d)
    c0 = 20.0 * np.sqrt(9.81 * 0.4)
    assert v["B"] == pytest.approx(c0 ** 2 * 1000.0 / 7.0, rel=1e-6)


def test_part_file():
    code, root = bi4.read_bi4(DATA / "Part_0001.bi4")
    assert code == "JPartDataBi4" and root.name == "JPartDataBi4"
    part = outputs.read_part(DATA / "Part_0001.bi4")
    assert part.time == pytest.approx(0.0506, abs=1e-3) and part.step == 78
    # the engine stores particles in its own (cell) order; every Idp once
    assert sorted(part.idp.tolist()) == list(range(82))
    assert part.pos.dtype == np.float64 and part.pos.shape == (82, 3)   # SavePosDouble
    assert np.all(part.pos[:, 1] == 0.0)                                # 2-D, y = 0
    assert part.vel.shape == (82, 3) and part.rho.shape == (82,)
    assert np.all((part.rho > 990.0) & (part.rho < 1010.0))
    assert part.values["dtmin"] > 0 and part.values["Npok"] == 82
    assert outputs.part_time(DATA / "Part_0001.bi4") == part.time
    # the fluid starts on the lattice ((i + 1/2) dp, (j + 1/2) dp): 0.05 .. 0.75
    fl = part.idp >= 50
    assert part.pos[fl, 0].min() == pytest.approx(0.05, abs=0.01)
    # fields_of puts them in Idp order
    f = dataset.fields_of(DATA / "Part_0001.bi4", outputs.read_head(DATA / "Part_Head.ibi4"))
    assert np.array_equal(f["x"][part.idp], part.pos[:, 0])


def test_excluded_particles_list_file():
    gone = outputs.read_excluded(DATA / "PartOut_000.obi4")
    assert [g.idp.size for g in gone] == [8, 12]
    assert gone[0].time < gone[1].time
    assert set(gone[0].values["Motive"].tolist()) == {2}   # excluded by density
    assert outputs.EXCLUSION_MOTIVE[2] == "density"
    code, items = bi4.read_bi4_list(DATA / "PartOut_000.obi4")
    assert code == "JPartOutBi4" and len(items) == 3


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(bi4.Bi4FormatError, match="not a JBinaryData"):
        bi4.parse_bi4(b"hello" * 20)
    data = (DATA / "Part_0001.bi4").read_bytes()
    with pytest.raises(bi4.Bi4FormatError, match="truncated"):
        bi4.parse_bi4(data[:3000])


# -- log ----------------------------------------------------------------------------------
def test_log_and_progress_lines():
    text = (DATA / "solver.log").read_text()
    s = outputs.parse_log(text)
    assert s["finished"] and s["error"] == ""
    assert s["steps"] == 159 and s["excluded_particles"] == 0 and s["part_files"] == 3
    assert s["simulation_runtime"] > 0 and s["steps_per_second"] > 0
    assert s["last_progress"] == outputs.Progress(2, 0.100538, 159)
    p = outputs.parse_progress_line("00001   0.050603        1,078       78     1,082  24  "
                                    "0.71  16-12-2026 15:45:58")
    assert p == outputs.Progress(1, 0.050603, 1078)
    assert outputs.parse_progress_line("PART   PartTime   TotalSteps") is None
    assert outputs.parse_progress_line("Part_0000        694 (100.0%) particles") is None


def test_error_log():
    s = outputs.parse_log((DATA / "solver_error.log").read_text())
    assert not s["finished"]
    assert "Exception" in s["error"] and "Case configuration was not found" in s["error"]


def test_parts_csv():
    p = outputs.read_parts_csv(DATA / "RunPARTs.csv")
    assert p["TimeStep"].size == 3 and p["TimeStep"][0] == 0.0
    assert p["NpOut"].tolist() == [0, 8, 12] and p["NpOutRho"].tolist() == [0, 8, 12]
    assert p["DtMin"][1] == pytest.approx(6.13e-4, rel=1e-2)
    assert np.all(p["DtMax"][1:] >= p["DtMin"][1:])


# -- gauges --------------------------------------------------------------------------------
def test_velocity_and_mesh_gauges():
    t, u, w = outputs.read_velocity_gauge(DATA / "GaugesVel_ProbeVel_0.csv")
    tm, um, wm = outputs.read_mesh_velocity(DATA / "GaugesMesh_Probe_0_Vel.csv", KC_DUMMY)
    assert t.size == 9 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.allclose(t[:tm.size], tm[:t.size], atol=1e-6)
    # the velocity gauge is the unnormalised kernel sum, the mesh gauge the Shepard
    # normalised one: at a probe inside the fluid they differ by the kernel sum (~1)
    ratio = w[1:5] / wm[1:5]
    assert np.all((ratio > 0.9) & (ratio < 1.1))
    td, ud, wd = outputs.read_mesh_velocity(DATA / "GaugesMesh_Dry_Vel.csv", KC_DUMMY)
    assert np.isnan(ud).all() and np.isnan(wd).all()   # above the water: the dummy
    _, ud_raw, _ = outputs.read_mesh_velocity(DATA / "GaugesMesh_Dry_Vel.csv")
    assert np.allclose(ud_raw, KC_DUMMY)


def test_swl_gauge():
    s = outputs.read_swl_gauge(DATA / "GaugesSWL_ProbeEta_0.csv")
    assert s["t"].size == 9
    assert np.all(np.abs(s["swlz"] - 0.4) < 0.01)  # the still level, depth 0.4
    assert np.all(s["z0"] == 0.2) and np.all(s["z2"] == 0.78)


def test_wavepaddle_file():
    wp = outputs.read_wavepaddle(DATA / "WavePaddle_mkb0010.csv")
    assert wp["Time"][:3].tolist() == [0.0, 0.01, 0.02]
    assert "Position" in wp and "Elevation_o2" in wp
    assert wp["Position"][0] == 0.0 and np.all(np.abs(wp["Position"]) < 0.01)


# -- conversion -----------------------------------------------------------------------------
def test_interpolate():
    ts = np.array([0.0, 0.0105, 0.0204, 0.0302])
    vs = np.array([0.0, 1.05, np.nan, 3.02])
    out = dataset.interpolate(ts, vs, np.array([0.0, 0.01, 0.015, 0.025, 0.03, 0.04]))
    assert out[0] == 0.0 and out[1] == pytest.approx(1.0)
    assert np.isnan(out[2]) and np.isnan(out[3])      # a NaN neighbour
    assert np.isnan(out[5])                           # past the last sample
    lin = dataset.interpolate(ts, 100 * ts, np.array([0.03]))
    assert lin[0] == pytest.approx(3.0)


def test_probe_series_from_real_gauges(tmp_path):
    for f in ("GaugesMesh_Probe_0_Vel.csv", "GaugesSWL_ProbeEta_0.csv",
              "GaugesMesh_Dry_Vel.csv"):
        shutil.copy(DATA / f, tmp_path / f)
    gauges = (Gauge("mesh", "Probe_0", 0, (0.4, 0.2)), Gauge("mesh", "Dry", 1, (0.4, 0.6)),
              Gauge("swl", "ProbeEta_0", 0, (0.4, 0.2)))
    times = dataset.probe_times(0.06, 0.01)
    assert times.tolist() == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06])
    s = dataset.probe_series(tmp_path, gauges, 2, 1, 0.4, times)
    assert s["probe_u"].shape == (7, 2) and s["probe_eta"].shape == (7, 2)
    assert np.isfinite(s["probe_u"][:, 0]).all() and np.isnan(s["probe_u"][:, 1]).all()
    assert (s["probe_flag"][:, 1] & dataset.FLAG_VELOCITY_THIN).all()
    assert not (s["probe_flag"][:, 0] & dataset.FLAG_VELOCITY_THIN).any()
    assert np.all(np.abs(s["probe_eta"][:, 0]) < 0.01)
    assert np.isnan(s["probe_eta"][:, 1]).all()  # probe 1 has no eta probe
    # at t = 0 the gauges sampled exactly: the values are the first rows
    t, _, w = outputs.read_mesh_velocity(DATA / "GaugesMesh_Probe_0_Vel.csv", KC_DUMMY)
    assert s["probe_w"][0, 0] == w[0]
    assert s["probe_w"][1, 0] == pytest.approx(np.interp(0.01, t, w))


def test_eta_without_a_crossing_is_nan(tmp_path):
    lines = (DATA / "GaugesSWL_ProbeEta_0.csv").read_text().splitlines()
    # the gauge reports its upper point when the whole line is wet, its lower one when dry
    rows = [lines[0], lines[1].replace(";0.399341;", ";0.78;"),
            lines[2].replace(";0.399105;", ";0.2;"), lines[3]]
    (tmp_path / "GaugesSWL_E.csv").write_text("\n".join(rows) + "\n")
    s = dataset.probe_series(tmp_path, (Gauge("swl", "E", 0, (0.4, 0.2)),), 0, 1, 0.4,
                             np.array([0.0, 0.010496]))
    assert np.isnan(s["probe_eta"]).all()
    assert (s["probe_flag"] == dataset.FLAG_ETA_NONE).all()


def test_particle_fields_and_pressure(tmp_path):
    head = outputs.read_head(DATA / "Part_Head.ibi4")
    f = dataset.fields_of(DATA / "Part_0001.bi4", head)
    assert set(f) == set(dataset.FIELDS) and all(v.shape == (82,) for v in f.values())
    v = head.values
    p = v["B"] * ((f["rho"] / v["RhopZero"]) ** v["Gamma"] - 1.0)
    assert np.array_equal(f["p"], p)
    fl = head.kinds() == 0
    # hydrostatic within a loose band after 0.05 s: the bottom row carries about
    # rho g (d - z) (GenCase starts the column from its top particle, half a row low)
    bottom = fl & (f["z"] < 0.1)
    assert 0.6 * 1000 * 9.81 * 0.35 < f["p"][bottom].mean() < 1.3 * 1000 * 9.81 * 0.35
    # snapshots on (snapshot_time, particle), ordered by Idp, with the engine's times
    (tmp_path / "data").mkdir()
    shutil.copy(DATA / "Part_0001.bi4", tmp_path / "data" / "Part_0001.bi4")
    chosen = dataset.select_parts(tmp_path / "data", (0.05, 0.5))
    assert len(chosen) == 1 and chosen[0][0] == 0.05 and chosen[0][2] > 0.05
    ds = dataset.snapshot_dataset(head, chosen)
    assert ds["x"].dims == ("snapshot_time", "particle") and ds.sizes["particle"] == 82
    assert ds["kind"].values.tolist() == head.kinds().tolist()
    assert ds["snapshot_time_engine"].values[0] == chosen[0][2]
    assert ds["particle_id"].values.tolist() == list(range(82))
