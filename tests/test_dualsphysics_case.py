"""The dualsphysics backend without the engine: locating it, its options, the flume
layout, the case XML and the motion file (backends/dualsphysics)."""

from __future__ import annotations

import math
import os
import stat
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from harness.cases import get_case
from harness.errors import CapabilityError, SpecError

try:
    from harness.resolve import make_spec
except ImportError:  # pragma: no cover - older layout
    from harness.spec import make_spec  # type: ignore

from backends.dualsphysics import DualSPHysicsBackend
from backends.dualsphysics import case_xml, layout, locate, motion, options

DATA = Path(__file__).parent / "data" / "dualsphysics"


def spec_for(**over):
    base = {"flume_length": 4.0, "probe_x": 2.0}
    base.update(over)
    return make_spec("wavemaker", "standard", dp=0.1, t_end=1.0, variant="SSpeer",
                     overrides=base, n_snapshots=3)


@pytest.fixture(scope="module")
def problem():
    return get_case("wavemaker").build(spec_for())


# -- locating the engine ---------------------------------------------------------------
def test_not_found_names_the_variable(tmp_path):
    env = {"PATH": str(tmp_path)}  # DUALSPHYSICS_DIR unset, nothing on PATH
    with pytest.raises(locate.EngineNotFound, match="DUALSPHYSICS_DIR"):
        locate.locate(env)
    old = {k: os.environ.get(k) for k in ("DUALSPHYSICS_DIR", "PATH")}
    try:
        os.environ.pop("DUALSPHYSICS_DIR", None)
        os.environ["PATH"] = str(tmp_path)
        ok, reason = DualSPHysicsBackend().available()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    assert ok is False
    assert "DUALSPHYSICS_DIR" in reason and "PATH" in reason


def test_dir_without_executables_says_where_it_looked(tmp_path):
    with pytest.raises(locate.EngineNotFound, match=r"DUALSPHYSICS_DIR=.*bin/linux"):
        locate.locate({"DUALSPHYSICS_DIR": str(tmp_path), "PATH": ""})
    with pytest.raises(locate.EngineNotFound, match="not a folder"):
        locate.locate({"DUALSPHYSICS_DIR": str(tmp_path / "nope"), "PATH": ""})


def _fake_tool(path: Path, outputs: dict[str, str]) -> None:
    """A shell script printing a recorded real output for each argument."""
    lines = ["#!/bin/sh", 'case "$1" in']
    for arg, text_file in outputs.items():
        lines.append(f'  {arg}) cat "{text_file}" ;;')
    lines += ["  *) echo unknown; exit 1 ;;", "esac"]
    path.write_text("\n".join(lines) + "\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)


def test_fake_installation_versions_from_real_outputs(tmp_path):
    """An installation laid out as the package (bin/linux/), whose tools print what
    the real ones print: the versions come from -info and -ver."""
    locate._probe_cached.cache_clear()
    b = tmp_path / "bin" / "linux"
    b.mkdir(parents=True)
    _fake_tool(b / "DualSPHysics5.4CPU_linux64", {"-info": DATA / "solver_info.txt",
                                                  "-ver": DATA / "solver_ver.txt"})
    _fake_tool(b / "GenCase_linux64", {"-ver": DATA / "gencase_ver.txt"})
    eng = locate.locate({"DUALSPHYSICS_DIR": str(tmp_path), "PATH": ""})
    assert eng.version == "5.4.355"
    assert eng.gencase_version.version == "5.0.229"
    assert eng.solver_gpu is None
    assert eng.features["WaveGen"] is True
    assert "DUALSPHYSICS_DIR" in eng.found_by
    # the same tools found on PATH instead
    locate._probe_cached.cache_clear()
    eng2 = locate.locate({"PATH": f"/nonexistent:{b}"})
    assert eng2.found_by == "PATH" and eng2.solver == b / "DualSPHysics5.4CPU_linux64"
    be = DualSPHysicsBackend(install_dir=str(tmp_path))
    assert be.available() == (True, "")
    assert be.version == "5.4.355"
    assert "GenCase v5.0.229" in be.description
    locate._probe_cached.cache_clear()


def test_banner_and_info_parsers():
    assert locate.parse_banner((DATA / "solver_ver.txt").read_text()).version == "5.4.355"
    g = locate.parse_banner((DATA / "gencase_ver.txt").read_text(), "GenCase")
    assert (g.name, g.version, g.date) == ("GenCase", "5.0.229", "29-01-2021")
    ver, feats = locate.parse_info((DATA / "solver_info.txt").read_text())
    assert ver.version == "5.4.355" and ver.full == "DualSPHysics5 v5.4.355 (08-04-2025)"
    assert feats["CPU"] is True and feats["GPU"] is False
    assert locate.parse_info("no json here") is None
    assert locate.parse_banner("nothing") is None


def test_registers_as_a_builtin_or_entry_point():
    """The registration proposed for harness/registry.py (BUILTIN_BACKENDS) and
    pyproject.toml builds a backend named 'dualsphysics' that lists without the engine."""
    from harness import registry

    built = registry._build([], {"dualsphysics": ("backends.dualsphysics",
                                                  "DualSPHysicsBackend", "xarray")})
    be = built["dualsphysics"]
    assert isinstance(be, DualSPHysicsBackend) and be.name == "dualsphysics"
    assert isinstance(be.version, str) and isinstance(be.description, str)
    assert "wavemaker" in be.capabilities.cases


# -- options ------------------------------------------------------------------------------
def test_options_precedence():
    env = {"DUALSPHYSICS_THREADS": "3", "DUALSPHYSICS_PISTON": "wavegen",
           "DUALSPHYSICS_KEEP": "yes", "DUALSPHYSICS_PART_DT": "0.2"}
    o = options.resolve(None, {"threads": 0}, env)
    assert (o.threads, o.piston, o.keep_workdir, o.part_dt) == (3, "wavegen", True, 0.2)
    o = options.resolve({"threads": 1, "piston": None}, {"threads": 2}, env)
    assert o.threads == 1 and o.piston == "wavegen"   # constructor > spec > environment
    assert options.resolve(None, {"threads": 2}, env).threads == 2
    with pytest.raises(SpecError, match="DUALSPHYSICS_PISTON"):
        options.resolve(None, None, {"DUALSPHYSICS_PISTON": "paddle"})
    with pytest.raises(SpecError, match="not a number"):
        options.resolve(None, None, {"DUALSPHYSICS_THREADS": "many"})
    with pytest.raises(TypeError, match="unknown dualsphysics option"):
        DualSPHysicsBackend(colour="red")


# -- check ----------------------------------------------------------------------------------
def test_check_refuses_what_the_engine_lacks():
    be = DualSPHysicsBackend()
    be.check(spec_for())
    with pytest.raises(CapabilityError, match="scheme 'corrected'"):
        be.check(make_spec("wavemaker", "corrected", dp=0.1, t_end=1.0,
                           overrides={"flume_length": 4.0, "probe_x": 2.0}))
    with pytest.raises(CapabilityError, match="case 'taylor_green'"):
        be.check(make_spec("taylor_green", "standard", nx=16, t_end=0.1))
    with pytest.raises(CapabilityError, match="viscosity 'laminar\\+artificial'"):
        be.check(spec_for(viscosity="laminar+artificial"))
    with pytest.raises(CapabilityError, match="background pressure"):
        be.check(spec_for(background_pressure=100.0))


# -- layout -----------------------------------------------------------------------------------
def test_layout_fills_the_depth_exactly_and_keeps_h(problem):
    lay = layout.flume_layout(problem)
    assert lay.nz == problem.attrs["fluid_rows"] == 7
    assert lay.dp == pytest.approx(0.66 / 7)
    assert lay.depth == pytest.approx(0.66)
    assert lay.nx == round(4.0 / lay.dp) and abs(lay.length - 4.0) <= lay.dp / 2
    assert lay.coefh * math.sqrt(2.0) * lay.dp == pytest.approx(problem.h)
    assert lay.layers == problem.attrs["boundary_layers_used"]
    # boxes run from their first lattice node to their last; none shares a node
    f, b, p, w = lay.fluid, lay.bed, lay.piston, lay.far_wall
    half = lay.dp / 2
    assert (f.x0, f.z0) == pytest.approx((half, half))
    assert f.x0 + f.sx == pytest.approx(lay.length - half)
    assert b.z0 + b.sz == pytest.approx(-half)
    assert p.x0 + p.sx == pytest.approx(-half) and w.x0 == pytest.approx(lay.length + half)
    assert b.x0 <= -lay.travel - lay.layers * lay.dp
    # the damping zone keeps its length and ends at the engine's far wall
    assert lay.damping_x1 == pytest.approx(lay.length)
    assert lay.damping_x1 - lay.damping_x0 == pytest.approx(
        problem.damping.x1 - problem.damping.x0)
    # the domain's lower corner is a lattice node (GenCase's lattice starts there)
    for v in lay.domain_min:
        assert (v / lay.dp - 0.5) == pytest.approx(round(v / lay.dp - 0.5))
    assert lay.counts() == {"fluid": 42 * 7, "wall": 345, "piston": 55}


# -- case XML -----------------------------------------------------------------------------------
def _xml(problem, **kw):
    lay = layout.flume_layout(problem)
    case = case_xml.build_case(problem, lay, **kw)
    return lay, case, ET.fromstring(case.xml)


def _params(root):
    return {p.get("key"): p.get("value") for p in root.iter("parameter")}


def test_case_xml_holds_the_run(problem):
    lay, case, root = _xml(problem)
    sp = problem.spec.scheme_params
    assert float(root.find("casedef/geometry/definition").get("dp")) == pytest.approx(lay.dp)
    ctes = root.find("casedef/constantsdef")
    assert float(ctes.find("coefh").get("value")) == pytest.approx(lay.coefh, rel=1e-12)
    assert float(ctes.find("speedsound").get("value")) == pytest.approx(problem.c0)
    assert ctes.find("speedsound").get("auto") == "false"
    assert float(ctes.find("cflnumber").get("value")) == sp["cfl"]
    assert float(ctes.find("gravity").get("z")) == pytest.approx(-9.81)
    prm = _params(root)
    assert prm["Boundary"] == "1" and prm["StepAlgorithm"] == "2"
    assert prm["Kernel"] == "2" and prm["ViscoTreatment"] == "1"
    assert float(prm["Visco"]) == sp["alpha"]
    assert prm["DensityDT"] == "2" and float(prm["DensityDTvalue"]) == sp["ddt_coefficient"]
    assert prm["Shifting"] == "0" and float(prm["TimeMax"]) == 1.0
    assert prm["SavePosDouble"] == "1"
    # gauges at the probe points, the probe interval as their period
    g = root.find("execution/special/gauges")
    assert float(g.find("default/computedt").get("value")) == problem.probe_interval
    assert float(g.find("default/outputdt").get("value")) == problem.probe_interval
    (px, pz), = problem.probes
    for tag in ("velocity", "mesh"):
        pt = g.find(f"{tag}/point")
        assert (float(pt.get("x")), float(pt.get("z"))) == (px, pz)
    assert float(g.find("mesh/kclimit").get("value")) == 0.5
    swl = g.find("swl")
    assert float(swl.find("point0").get("x")) == problem.eta_probes[0]
    assert float(swl.find("point2").get("x")) == problem.eta_probes[0]
    assert float(swl.find("masslimit").get("coef")) == 0.5
    assert {x.kind for x in case.gauges} == {"velocity", "mesh", "swl"}
    # damping
    z = root.find("execution/special/damping/dampingzone")
    assert float(z.find("limitmin").get("x")) == pytest.approx(lay.damping_x0)
    assert float(z.find("limitmax").get("x")) == pytest.approx(lay.damping_x1)
    assert float(z.find("redumax").get("value")) == problem.damping.lam
    # motion: the piston (mkbound 10) reads the motion file; no wave generator
    obj = root.find("casedef/motion/objreal")
    assert obj.get("ref") == "10"
    f = obj.find("mvrectfile/file")
    assert f.get("name") == case_xml.MOTION_FILE
    assert (f.get("fields"), f.get("fieldtime"), f.get("fieldx")) == ("2", "0", "1")
    assert root.find("execution/special/wavepaddles") is None
    # the geometry: fluid, bed, far wall, piston boxes; mkbound 10 for the piston
    cmds = list(root.find("casedef/geometry/commands/mainlist"))
    tags = [c.tag for c in cmds]
    assert tags.count("drawbox") == 4
    assert [c.get("mk") for c in cmds if c.tag == "setmkbound"] == ["0", "10"]


def test_case_xml_wavegen_and_options(problem):
    _, case, root = _xml(problem, piston="wavegen")
    p = root.find("execution/special/wavepaddles/piston")
    cp = problem.spec.case_params
    assert p.find("mkbound").get("value") == "10"
    assert float(p.find("waveheight").get("value")) == cp["wave_height"]
    assert float(p.find("waveperiod").get("value")) == cp["period"]
    assert p.find("waveorder").get("value") == str(cp["wave_order"])
    assert float(p.find("ramp").get("value")) == cp["ramp_periods"]
    assert root.find("casedef/motion/objreal/mvnull") is not None
    assert case.settings["piston_driver"] == "wavegen"
    # the engine reads savemotion's periods as an integer (7.5 periods for 15 s is refused)
    long = get_case("wavemaker").build(make_spec("wavemaker", "standard", dp=0.1, t_end=15.0))
    _, _, root = _xml(long, piston="wavegen")
    sm = root.find("execution/special/wavepaddles/piston/savemotion")
    assert sm.get("periods") == "8" and sm.get("periodsteps").isdigit()

    pb = get_case("wavemaker").build(spec_for(ddt="molteni", kernel="cubic", shifting=-2.0,
                                              dt_fixed=1e-4, damping_lambda=0.0))
    _, _, root = _xml(pb)
    prm = _params(root)
    assert (prm["DensityDT"], prm["Kernel"], prm["Shifting"]) == ("1", "1", "3")
    assert float(prm["ShiftCoef"]) == -2.0 and float(prm["ShiftTFS"]) == 1.5
    assert float(prm["DtFixed"]) == 1e-4
    assert root.find("execution/special/damping") is None


def test_part_schedule_lands_on_every_snapshot_time():
    segs = case_xml.part_schedule((0.0, 0.37, 1.0), 1.0, 0.1)
    assert [s[0] for s in segs] == [0.0, 0.37]
    for (a, dt), b in zip(segs, (0.37, 1.0)):
        n = round((b - a) / dt)
        assert a + n * dt == pytest.approx(b) and dt <= 0.1 + 1e-12
    assert case_xml.part_schedule((), 2.0, 5.0) == [(0.0, 2.0)]


# -- motion file ---------------------------------------------------------------------------------
def test_motion_file_is_the_harness_law(problem, tmp_path):
    info = motion.write_motion_file(tmp_path / "m.csv", problem.piston, 1.0, 1e-3)
    t, x = motion.read_motion_file(tmp_path / "m.csv")
    assert info["rows"] == t.size and t[0] == 0.0 and t[-1] >= 1.0
    assert np.allclose(np.diff(t), 1e-3)
    ref = np.array([problem.piston.state(v)[0] for v in t])
    assert np.array_equal(x, ref)  # 17 digits: the law itself
    # the engine's reader skips '#' lines and splits on ';'
    assert (tmp_path / "m.csv").read_text().splitlines()[0].startswith("#")
    # linear interpolation between rows is within (dt^2/8) max|X''| of the law
    tm = np.linspace(0.0, 1.0, 3001)
    err = np.abs(np.interp(tm, t, x) - [problem.piston.state(v)[0] for v in tm])
    amax = max(abs(problem.piston.state(v)[2]) for v in tm)
    assert err.max() <= (1e-3) ** 2 / 8 * amax * 1.01
    assert motion.default_dt(problem.piston) == pytest.approx(1e-3)
    # a real motion file written for the engine (tests/data) reads the same way
    t2, x2 = motion.read_motion_file(DATA / "piston_motion.csv")
    assert t2.size == 11 and x2[0] == 0.0
