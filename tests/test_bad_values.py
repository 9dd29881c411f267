"""Bad values that used to run anyway: each refused on one line with exit 2, before any
run; and waves outside the references' validity, with their explicit override."""

from __future__ import annotations

import math

import pytest

from harness.cases import get_case
from harness.cli import main
from harness.errors import SpecError
from harness.resolve import make_spec
from harness.runner import check_norms_setup
from harness.sweep import spec_sweep

WM = get_case("wavemaker")


def _refused(capsys, argv, *needles):
    rc = main(argv)
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, (out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# --------------------------------------------------------------------- tolerances
@pytest.mark.parametrize("opt, value", [("--tol", "-1e-10"), ("--tol", "nan"),
                                        ("--tol32", "-0.05"), ("--tol32", "nan")])
def test_crosscheck_refuses_a_negative_or_nan_tolerance(tmp_path, capsys, opt, value):
    _refused(capsys, ["crosscheck", "taylor_green", "--backends", "numba", "--nx", "16",
                      f"{opt}={value}", "--out", str(tmp_path / "o")], opt, repr(value))
    assert not (tmp_path / "o").exists()


def test_crosscheck_api_refuses_a_negative_tolerance():
    from harness.crosscheck import crosscheck

    with pytest.raises(SpecError, match="'tol32' = -1"):
        crosscheck("taylor_green", "numba", 1, nx=16, tol32=-1.0, out=None)


SUITE = """
[suite]
{head}
[[study]]
name = "tg"
case = "taylor_green"
nx = {nx}
t_end = 0.02
{entry}
"""


@pytest.mark.parametrize("head, entry, needle", [
    ("l1_tolerance = -0.1", "", "'l1_tolerance' in [suite]"),
    ("order_tolerance = nan", "", "'order_tolerance' in [suite]"),
    ("max_slowdown = 0.0", "", "'max_slowdown' in [suite]"),
    ("", "l1_tolerance = -1.0", "'l1_tolerance' in [[study]] 'tg'"),
    ("", "order_tolerance = -0.2", "'order_tolerance' in [[study]] 'tg'"),
    ("", "max_slowdown = -2.0", "'max_slowdown' in [[study]] 'tg'"),
    ("", "max_l1 = { l1_speed = -1.0 }", "max_l1.l1_speed"),
    ("", "max_l1 = { l1_speed = nan }", "max_l1.l1_speed"),
    ("", "min_order = { l1_speed = nan }", "min_order.l1_speed"),
])
def test_nightly_refuses_bad_thresholds(tmp_path, capsys, head, entry, needle):
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE.format(head=head, entry=entry, nx="[16, 24]"))
    _refused(capsys, ["nightly", "--suite", str(suite), "--out", str(tmp_path / "o"),
                      "--quiet"], needle)
    assert not (tmp_path / "o").exists()


def test_nightly_takes_any_finite_min_order(tmp_path):
    from harness.nightly import load_suite

    suite = tmp_path / "s.toml"
    suite.write_text(SUITE.format(head="l1_tolerance = 0.0", nx="[16, 24]",
                                  entry="min_order = { l1_speed = -3.0 }\n"
                                        "max_l1 = { l1_speed = 0.0 }"))
    (e,) = load_suite(suite).entries
    assert e.min_order == {"l1_speed": -3.0} and e.max_l1 == {"l1_speed": 0.0}
    assert e.l1_tolerance == 0.0


# --------------------------------------------------------------- run options
@pytest.mark.parametrize("value", ["-1", "nan"])
def test_run_refuses_a_negative_checkpoint_interval(tmp_path, capsys, value):
    _refused(capsys, ["run", "taylor_green", "--nx", "16", "--checkpoint-every", value,
                      "--out", str(tmp_path / "o"), "--quiet"], "--checkpoint-every",
             repr(value))


@pytest.mark.parametrize("argv, needle", [
    (["verify", "taylor_green", "--nx", "16,16,32"], "'nx' = 16 is given twice"),
    (["verify", "wavemaker", "--dp", "0.1,0.1"], "'dp' = 0.1 is given twice"),
    (["compare", "taylor_green", "--variants", "SS", "--nx", "32,16,32"],
     "'nx' = 32 is given twice"),
])
def test_duplicated_resolutions_are_refused(tmp_path, capsys, argv, needle):
    _refused(capsys, argv + ["--out", str(tmp_path / "o"), "--quiet"], needle)
    assert not (tmp_path / "o").exists()


def test_duplicated_resolutions_in_a_nightly_suite(tmp_path, capsys):
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE.format(head="", entry="", nx="[16, 16]"))
    _refused(capsys, ["nightly", "--suite", str(suite), "--out", str(tmp_path / "o")],
             "'nx' = 16 is given twice")


def test_unsorted_resolutions_are_accepted():
    dps = [s.dp for s in spec_sweep("taylor_green", None, None, nx=[32, 16])]
    assert dps[0] == pytest.approx(dps[1] / 2)  # kept in the order given


def test_the_same_set_name_with_two_values_is_refused(tmp_path, capsys):
    line = _refused(capsys, ["run", "taylor_green", "--nx", "16", "--set", "perturbation=0.1",
                             "--set", "perturbation=0.2", "--out", str(tmp_path / "o")],
                    "perturbation", "'0.1'", "'0.2'")
    assert "twice" in line
    _refused(capsys, ["crosscheck", "taylor_green", "--backends", "numba", "--set",
                      "coefh=1.0", "--set", "coefh = 1.2", "--out", str(tmp_path / "o")],
             "coefh", "'1.0'", "'1.2'")


def test_the_same_set_value_twice_is_fine():
    from harness.cli import build_parser

    args = build_parser().parse_args(["run", "taylor_green", "--set", "perturbation=0.1",
                                      "--set", "perturbation=0.1", "--set", "seed_x=1"])
    assert args.params == [("perturbation", "0.1"), ("seed_x", "1")]
    assert build_parser().parse_args(["run", "taylor_green"]).params == []


# ------------------------------------------------------------- wave validity
@pytest.mark.parametrize("over, needles", [
    ({"wave_height": "0.5"},
     ("H/L = 0.111", "Miche breaking limit 0.142 tanh(kd) = 0.103", "d = 0.66 m",
      "T = 2 s", "allow_invalid_wave=true")),
    ({"depth": "0.3", "probe_z": "0.2", "wave_height": "0.1"},
     ("Ursell number", "= 39.3", "limit 8 pi^2/3 = 26.3", "d = 0.3 m", "allow_invalid_wave")),
])
def test_an_invalid_wave_is_refused_with_its_number(tmp_path, capsys, over, needles):
    sets = [a for k, v in over.items() for a in ("--set", f"{k}={v}")]
    _refused(capsys, ["run", "wavemaker", *sets, "--out", str(tmp_path / "o"), "--quiet"],
             *needles)
    assert not (tmp_path / "o").exists()


def test_a_still_tank_needs_no_valid_wave():
    make_spec("wavemaker", dp=0.1, overrides={"wave_height": 0.5, "piston_enabled": False})


def test_allow_invalid_wave_builds_and_records_the_override():
    assert "allow_invalid_wave" in WM.params and WM.params["allow_invalid_wave"].default is False
    # T = 1 s in 0.66 m: nearly deep water, H/L = 0.16 breaks, the Ursell number is 2.1
    over = {"wave_height": "0.25", "period": "1"}
    with pytest.raises(SpecError, match="Miche"):
        make_spec("wavemaker", dp=0.1, t_end=0.1, overrides=over)
    spec = make_spec("wavemaker", dp=0.1, t_end=0.1,
                     overrides={**over, "allow_invalid_wave": "true"})
    a = WM.build(spec).attrs
    assert a["steepness_valid"] == 0 and a["stokes_valid"] == 0 and a["ursell_valid"] == 1
    assert a["steepness"] == pytest.approx(0.25 / a["wavelength"], rel=1e-12)
    assert a["steepness_limit"] == pytest.approx(0.142 * math.tanh(a["kd"]), rel=1e-12)
    assert a["steepness"] > a["steepness_limit"]
    assert a["ursell"] < a["ursell_limit"] == pytest.approx(8 * math.pi**2 / 3)
    assert a["allow_invalid_wave"] == 1 and a["wave_validity_overridden"] == 1
    assert "breaks" in a["stokes_validity"]


def test_the_paper_wave_is_valid_and_not_overridden():
    a = WM.build(make_spec("wavemaker", dp=0.1, t_end=0.1)).attrs
    assert a["stokes_valid"] == a["steepness_valid"] == a["ursell_valid"] == 1
    assert a["steepness_limit"] == pytest.approx(0.103, abs=5e-4)
    assert a["allow_invalid_wave"] == 0 and a["wave_validity_overridden"] == 0


def test_the_validity_check_in_references():
    from references import wavelength
    from references.stokes import miche_limit, validity

    wl = wavelength(1.0, 0.66)
    v = validity(0.25, wl, 0.66)
    assert not v.steepness_ok and v.ursell_ok and not v.valid
    assert v.steepness_limit == pytest.approx(float(miche_limit(2 * math.pi * 0.66 / wl)))
    both = validity(0.5, wavelength(2.0, 0.66), 0.66)
    assert not both.steepness_ok and not both.ursell_ok


# ------------------------------------------------- damping zone and norm window
def test_a_damping_zone_at_the_probe_is_refused(tmp_path, capsys):
    _refused(capsys, ["run", "wavemaker", "--dp", "0.1", "--t-end", "0.3", "--set",
                      "flume_length=3", "--set", "probe_x=1.5", "--set", "window_start=0",
                      "--set", "window_end=0.3", "--out", str(tmp_path / "o"), "--quiet"],
             "damping zone starts at x0 = 1.5 m", "probe_x = 1.5 m")
    spec = make_spec("wavemaker", dp=0.1, t_end=0.3,
                     overrides={"flume_length": 3.0, "probe_x": 1.5, "damping_length": 1.2,
                                "window_start": 0.0, "window_end": 0.3})
    check_norms_setup(spec)  # 1.8 m > 1.5 m + 2h: fine
    check_norms_setup(make_spec("wavemaker", dp=0.1, t_end=0.3, overrides={
        "flume_length": 3.0, "probe_x": 1.5, "damping_lambda": 0.0, "window_start": 0.0,
        "window_end": 0.3}))  # no damping zone


@pytest.mark.parametrize("argv, needle", [
    (["run", "wavemaker", "--dp", "0.1", "--t-end", "3"], "5..15 s"),
    (["run", "wavemaker", "--dp", "0.1", "--t-end", "10"], "t_end = 10 s"),
    (["run", "wavemaker", "--dp", "0.1", "--t-end", "6", "--set", "window_start=1",
      "--set", "window_end=7"], "1..7 s"),
    (["verify", "wavemaker", "--dp", "0.1,0.08", "--t-end", "3"], "5..15 s"),
    (["compare", "wavemaker", "--variants", "SS", "--dp", "0.1", "--t-end", "3"], "5..15 s"),
    (["verify", "wavemaker", "--dp", "0.1,0.08", "--window", "5,20"], "ends at 20 s"),
])
def test_a_window_the_run_never_reaches_is_refused(tmp_path, capsys, argv, needle):
    _refused(capsys, argv + ["--out", str(tmp_path / "o"), "--quiet"], needle)
    assert not (tmp_path / "o").exists()


def test_a_window_inside_the_run_passes_the_check():
    check_norms_setup(make_spec("wavemaker", dp=0.1, t_end=15.0))
    check_norms_setup(make_spec("wavemaker", dp=0.1, t_end=3.0,
                                overrides={"window_start": 1.0, "window_end": 3.0}))
    # an explicit --window replaces the run's own window
    check_norms_setup(make_spec("wavemaker", dp=0.1, t_end=3.0), (1.0, 3.0))
    check_norms_setup(make_spec("taylor_green", nx=16, t_end=0.1))  # no probe window
