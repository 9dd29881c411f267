"""Scheme-variant comparison: the variant x dp Dataset, its tables and figures, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

import harness
from harness.cli import main
from harness.comparison import resolve_variants
from harness.errors import SpecError
from harness.storage import open_result
from harness.variants import TABLE3, get_variant

T_END = 0.02
NX = [16, 24]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    return harness.compare("taylor_green", "SS,case4", nx=NX, t_end=T_END, out=out), out


def test_dataset_has_variant_by_dp_and_the_parameters_as_coordinates(result):
    res, out = result
    ds = res.dataset
    assert list(ds["variant"].values) == ["SS", "case4"]
    np.testing.assert_allclose(ds["dp"].values, [1 / 16, 1 / 24])
    assert list(ds["nx"].values) == NX
    # one backend: the backend axis has length one, labelled with it
    assert list(ds["backend"].values) == ["numba"]
    for n in ("l1_speed", "l1_u", "l1_w", "l1_p", "linf_peak"):
        assert ds[n].dims == ("backend", "variant", "dp")
    for k in ("order", "order_stderr", "order_ci_low", "order_ci_high"):
        assert ds[k].dims == ("backend", "variant", "metric")
    assert (ds["status"].values == "ok").all()
    assert not any(str(v).startswith("code_diff") for v in ds.data_vars)  # one code
    # the scheme and every scheme parameter of each variant, along variant
    assert list(ds["scheme"].values) == ["standard", "corrected"]
    for lab in ("SS", "case4"):
        for name, value in get_variant(lab).params:
            got = ds[name].sel(variant=lab).values.item()
            assert got == value, (lab, name, got, value)
    assert ds["alpha"].dims == ("variant",)
    # the values are the runs' own norms
    for r in res.runs:
        lab = r.spec.variant
        assert float(ds["l1_u"].sel(backend="numba", variant=lab, dp=r.spec.dp)) == \
            r.norms["l1_u"]
    # two resolutions: the order is the slope between them
    l1 = ds["l1_u"].sel(backend="numba", variant="case4").values
    expect = math.log(l1[0] / l1[1]) / math.log(24 / 16)
    assert float(ds["order"].sel(backend="numba", variant="case4", metric="l1_u")) == \
        pytest.approx(expect)
    # stored as a comparison file
    stored = open_result(res.path, "comparison")
    assert stored.attrs["sph_harness_kind"] == "comparison"
    np.testing.assert_array_equal(stored["l1_u"].values, ds["l1_u"].values)
    assert list(stored["variant"].values) == ["SS", "case4"]


def test_tables_and_figures(result):
    res, out = result
    md = res.markdown.read_text()
    assert res.markdown.parent == out and res.csv.parent == out
    assert "## l1_u" in md and "## l1_w" in md
    assert "| SS | standard |" in md and "| case4 | corrected |" in md
    assert "L1 at dp=0.0625" in md and "95 % CI" in md
    df = pd.read_csv(res.csv)
    assert len(df) == 2 * 5  # variants x norms
    row = df[(df["variant"] == "case4") & (df["metric"] == "l1_u")].iloc[0]
    assert row["backend"] == "numba"
    ds = res.dataset.sel(backend="numba")
    assert row["dp=0.0625"] == pytest.approx(float(ds["l1_u"].sel(variant="case4").values[0]))
    assert row["order"] == pytest.approx(float(ds["order"].sel(variant="case4", metric="l1_u")))
    assert {"alpha", "ddt_coefficient"} <= set(df.columns)  # the parameters that differ
    assert len(res.figures) == 5
    for f in res.figures:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000


def test_the_comparison_agrees_with_a_study_of_the_same_variant(result, monkeypatch):
    import harness.executor as ex

    res, out = result
    calls = []
    real = ex.run_spec
    monkeypatch.setattr(ex, "run_spec", lambda *a, **k: calls.append(a) or real(*a, **k))
    study = harness.verify("taylor_green", variant="SS", nx=NX, t_end=T_END, out=out)
    assert calls == []  # the same runs: loaded from the comparison's cache
    assert float(study["order"].sel(metric="l1_u")) == pytest.approx(
        float(res.dataset["order"].sel(backend="numba", variant="SS", metric="l1_u")))


def test_variant_names():
    assert resolve_variants("table3") == list(TABLE3)
    assert resolve_variants("SS, case4,SS") == ["SS", "case4"]
    assert resolve_variants(["standard", "corrected"]) == ["standard", "corrected"]
    with pytest.raises(SpecError, match="case99"):
        resolve_variants("SS,case99")
    with pytest.raises(SpecError, match="empty"):
        resolve_variants(" , ")


def test_cli_compare(tmp_path, capsys):
    rc = main(["compare", "taylor_green", "--variants", "standard,corrected", "--nx", "16,24",
               "--t-end", str(T_END), "--out", str(tmp_path), "--json", "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["variants"] == ["standard", "corrected"]
    assert len(summary["runs"]) == 4 and {r["status"] for r in summary["runs"]} == {"ok"}
    ds = open_result(summary["comparison_file"], "comparison")
    assert ds.sizes == {"backend": 1, "variant": 2, "dp": 2, "metric": 5}
    assert summary["backends"] == ["numba"] and summary["refused"] == []
    assert "| corrected | corrected |" in err  # the table goes to stderr with --json


def test_cli_compare_a_diverged_run_has_no_norms_in_the_summary(tmp_path, capsys):
    """A run that diverges in its first step has only its t = 0 snapshot, whose L1 is 0:
    the summary gives its norms as null (the run did not reach t_end), the table says
    diverged, and the finished run beside it keeps its norms."""
    rc = main(["compare", "taylor_green", "--variants", "standard", "--nx", "8,12",
               "--t-end", str(T_END), "--set", "max_density_ratio=1e-9", "--out",
               str(tmp_path), "--json", "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 1, err
    runs = json.loads(out)["runs"]
    assert {r["status"] for r in runs} == {"diverged"}
    assert all(r["l1_speed"] is None and r["l1_p"] is None for r in runs)
    assert "diverged" in err


@pytest.mark.parametrize("argv,needle", [
    (["--variants", "SS,case99", "--nx", "16,24"], "case99"),
    (["--variants", "SS"], "--dp"),
    (["--variants", "SS", "--nx", "16,x"], "--nx"),
])
def test_cli_compare_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, needle):
    rc = main(["compare", "taylor_green", *argv, "--out", str(tmp_path / "o"), "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_one_scheme_parameter_goes_only_to_that_schemes_variants():
    from harness.comparison import build_specs

    specs = build_specs("wavemaker", ["SS", "case4"], dp=[0.1], t_end=0.1,
                        params={"fs_det_b": "0.5", "alpha": "0.02",
                                "flume_length": "2", "probe_x": "1"})
    (ss,), (c4,) = specs["SS"], specs["case4"]
    assert "fs_det_b" not in ss.scheme_params and c4.scheme_params["fs_det_b"] == 0.5
    assert ss.scheme_params["alpha"] == c4.scheme_params["alpha"] == 0.02
    with pytest.raises(SpecError, match="unknown parameter 'fs_det_b'.*variants SS, SSnew"):
        build_specs("wavemaker", ["SS", "SSnew"], dp=[0.1], params={"fs_det_b": "0.5"})
    with pytest.raises(SpecError, match="unknown parameter 'nonsense'"):
        build_specs("wavemaker", ["SS", "case4"], dp=[0.1], params={"nonsense": "1"})
