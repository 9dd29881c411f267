"""Nightly suites: thresholds, baseline, regressions named, history, bad suites exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import harness.runcache as runcache
import harness.runner as runner
from harness.cli import main
from harness.nightly import load_suite, read_history

ROOT = Path(__file__).resolve().parent.parent

TINY = """
[suite]
name = "tiny"
max_slowdown = 100.0

[[study]]
name = "tg"
case = "taylor_green"
scheme = "standard"
nx = [16, 24]
t_end = 0.02
norms = ["l1_speed", "l1_u"]
max_l1 = {{ l1_speed = {max_l1} }}

[[comparison]]
name = "cmp"
case = "taylor_green"
variants = ["SS", "case4"]
nx = [16]
t_end = 0.02
norms = ["l1_u"]
"""


def suite_file(tmp_path, name="tiny.toml", max_l1=0.5, text=None) -> Path:
    p = tmp_path / name
    p.write_text(text if text is not None else TINY.format(max_l1=max_l1))
    return p


def nightly(capsys, *argv):
    rc = main(["nightly", *map(str, argv), "--quiet"])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def _row(out: str, metric: str) -> list[str]:
    for line in out.splitlines():
        cells = line.split()
        if cells and cells[0] == metric:
            return cells
    raise AssertionError(f"{metric} not in the table:\n{out}")


def test_a_regression_that_doubles_an_l1_exits_1_and_names_the_metric(
        tmp_path, capsys, monkeypatch):
    suite, out = suite_file(tmp_path), tmp_path / "night"
    rc, text, err = nightly(capsys, "--suite", suite, "--out", out, "--accept", "--no-report")
    assert rc == 0, text + err
    base = json.loads((out / "baseline" / "baseline.json").read_text())
    fine = "tg.l1_speed@dp=0.0416667"
    assert fine in base["metrics"]
    measured = base["metrics"][fine]["value"]

    # the same code again: every metric holds against the baseline
    rc, text, err = nightly(capsys, "--suite", suite, "--out", out, "--no-report")
    assert rc == 0, text + err
    assert "pass" in _row(text, fine) and "FAIL" not in text

    # a "code change" that doubles the L1 of |v| (for new and cached runs alike)
    def doubled(fn):
        def wrap(tree):
            norms = fn(tree)
            if "l1_speed" in norms:
                norms["l1_speed"] *= 2.0
            return norms
        return wrap
    monkeypatch.setattr(runcache, "final_norms", doubled(runner.final_norms))
    monkeypatch.setattr(runner, "final_norms", doubled(runner.final_norms))
    rc, text, err = nightly(capsys, "--suite", suite, "--out", out, "--no-report")
    assert rc == 1
    row = _row(text, fine)
    assert "FAIL" in row and "2.00x" in " ".join(row)
    assert fine in err and "regression" in err
    assert "tg.l1_u@dp=0.0416667" not in err  # only what regressed is named
    # the order is unchanged by a uniform doubling and passes
    assert "pass" in _row(text, "tg.order(l1_speed)")

    # the history has the three nights, one row per metric each
    hist = read_history(out)
    assert hist["night_id"].nunique() == 3
    per_night = hist.groupby("night_id")["metric"].count()
    assert per_night.nunique() == 1
    last = hist[hist["night_id"] == hist["night_id"].iloc[-1]]
    assert last.set_index("metric").loc[fine, "value"] == pytest.approx(2 * measured)
    assert last.set_index("metric").loc[fine, "verdict"] == "FAIL"


def test_a_threshold_below_the_measured_value_fails(tmp_path, capsys):
    out = tmp_path / "night"
    rc, text, err = nightly(capsys, "--suite", suite_file(tmp_path), "--out", out,
                            "--no-report", "--json")
    assert rc == 0
    summary = json.loads(text)
    metric = "tg.l1_speed@dp=0.0416667"
    (m,) = [m for m in summary["metrics"] if m["metric"] == metric]
    strict = suite_file(tmp_path, "strict.toml", max_l1=m["value"] / 2)
    rc, text, err = nightly(capsys, "--suite", strict, "--out", out, "--no-report")
    assert rc == 1
    assert metric in err
    row = " ".join(_row(text, metric))
    assert "FAIL" in row and "above the largest allowed" in row


def test_accept_writes_the_baseline_where_asked(tmp_path, capsys):
    out, base = tmp_path / "night", tmp_path / "mybase"
    rc, text, err = nightly(capsys, "--suite", suite_file(tmp_path), "--out", out,
                            "--baseline", base, "--accept", "--no-report")
    assert rc == 0
    data = json.loads((base / "baseline.json").read_text())
    assert data["suite"] == "tiny" and len(data["metrics"]) > 5
    csv = pd.read_csv(base / "metrics.csv")
    assert set(csv["metric"]) == set(data["metrics"])
    assert not (out / "baseline").exists()
    rc, text, err = nightly(capsys, "--suite", suite_file(tmp_path), "--out", out,
                            "--baseline", base, "--no-report")
    assert rc == 0 and data["night_id"] in text


def test_two_nights_at_once_leave_a_consistent_history(tmp_path):
    study_only = TINY.format(max_l1=0.5).split("[[comparison]]")[0]
    suite, out = suite_file(tmp_path, text=study_only), tmp_path / "night"
    cmd = [sys.executable, "-m", "harness.cli", "nightly", "--suite", str(suite),
           "--out", str(out), "--no-report", "--quiet"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    outs = [p.communicate(timeout=240) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e.decode()
    files = sorted((out / "history").iterdir())
    assert len(files) == 2 and all(f.suffix == ".csv" for f in files)  # no temporaries
    hist = read_history(out)
    assert hist["night_id"].nunique() == 2
    counts = hist.groupby("night_id")["metric"].nunique()
    assert (counts == counts.iloc[0]).all()
    assert set(hist["verdict"]) == {"pass"}
    assert hist["value"].notna().all()
    # the consolidated view the report plots
    view = pd.read_csv(out / "report" / "history.csv")
    assert {"night", "metric", "value", "threshold", "verdict"} <= set(view.columns)
    # the runs both nights shared are each stored once
    runs = [f for f in (out / "runs").glob("taylor_green_*.nc")]
    assert len(runs) == 2


def test_history_skips_an_unreadable_file(tmp_path):
    (tmp_path / "history").mkdir()
    (tmp_path / "history" / "a.csv").write_text("night,night_id,metric,value\n"
                                                "2026-01-01,n1,m,1.0\n")
    (tmp_path / "history" / "b.csv").write_bytes(b"\x00\xff\xfe garbage \"unclosed\n")
    (tmp_path / "history" / ".c.csv.x.tmp").write_text("partial")
    with pytest.warns(RuntimeWarning, match="b.csv"):
        hist = read_history(tmp_path)
    assert list(hist["metric"]) == ["m"]


def test_the_report_is_written_with_the_history(tmp_path, capsys):
    pytest.importorskip("harness.report")
    out = tmp_path / "night"
    rc, text, err = nightly(capsys, "--suite", suite_file(tmp_path), "--out", out)
    assert rc == 0, text + err
    assert (out / "report" / "index.html").is_file()
    assert (out / "report" / "summary.md").is_file()
    summary = json.loads((out / "nightly.json").read_text())
    assert summary["ok"] and summary["report_error"] == ""


def test_the_shipped_suites_are_valid():
    for name in ("smoke.toml", "nightly.toml"):
        suite = load_suite(ROOT / "reports" / "suites" / name)
        assert suite.entries
    night = load_suite(ROOT / "reports" / "suites" / "nightly.toml")
    cases = {e.case for e in night.entries}
    assert cases == {"taylor_green", "wavemaker"}
    schemes = {s.scheme for e in night.entries for v in e.specs.values() for s in v}
    assert schemes == {"standard", "corrected"}
    (table3,) = [e for e in night.entries if e.name == "wm_table3"]
    assert table3.kind == "comparison" and len(table3.labels) == 13
    # three resolutions everywhere, but the one-resolution case4 gate at a coarse dp
    (gate,) = [e for e in night.entries if e.name == "wm_case4_coarse"]
    assert [s.variant for v in gate.specs.values() for s in v] == ["case4"]
    assert all(len(v) == 3 for e in night.entries if e is not gate for v in e.specs.values())


BAD_SUITES = [
    pytest.param("[suite\nname = 1", "invalid TOML", id="bad-toml"),
    pytest.param("[suite]\nnmae = 'x'\n[[study]]\nname='a'\ncase='taylor_green'\nnx=[16,24]",
                 "unknown key 'nmae'", id="unknown-suite-key"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'\nnx=[16,24]\ntend=0.1",
                 "unknown key 'tend'", id="unknown-study-key"),
    pytest.param("[[studies]]\nname='a'", "unknown key 'studies'", id="unknown-table"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'\nnx=[16,24]\n"
                 "max_l1={l1_sped=0.1}", "unknown norm 'l1_sped'", id="unknown-norm"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'", "'nx' and 'dp'", id="no-nx"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'\nnx=[16]", "two resolutions",
                 id="one-resolution"),
    pytest.param("[[comparison]]\nname='a'\ncase='taylor_green'\nnx=[16]\n"
                 "variants=['case99']", "case99", id="unknown-variant"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'\nnx=[16,24]\n"
                 "params={coefh=9}", "'coefh'", id="out-of-range-param"),
    pytest.param("[[study]]\nname='a'\ncase='taylor_green'\nnx='16'", "'nx'",
                 id="wrong-type"),
    pytest.param("[suite]\nname='empty'", "no [[study]]", id="empty"),
    pytest.param(None, "no such suite file", id="missing-file"),
]


@pytest.mark.parametrize("text,needle", BAD_SUITES)
def test_a_bad_suite_exits_2_with_one_line(tmp_path, capsys, text, needle):
    path = tmp_path / "missing.toml" if text is None else suite_file(tmp_path, "bad.toml",
                                                                       text=text)
    rc, out, err = nightly(capsys, "--suite", path, "--out", tmp_path / "night")
    assert rc == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0] and "Traceback" not in err
    assert out == ""
    assert not (tmp_path / "night").exists()


def test_a_corrupt_baseline_exits_2(tmp_path, capsys):
    base = tmp_path / "base"
    base.mkdir()
    (base / "baseline.json").write_text("{not json")
    rc, out, err = nightly(capsys, "--suite", suite_file(tmp_path), "--out", tmp_path / "n",
                           "--baseline", base)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "baseline" in err
    assert not (tmp_path / "n").exists()
