"""Tests of harness.storage (result files) and harness.provenance."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from harness import provenance, storage
from harness.errors import HarnessError, SpecError, StorageError
from harness.storage import (
    KIND_ATTR,
    SCHEMA_ATTR,
    SCHEMA_VERSION,
    check_finite,
    netcdf_attrs,
    open_result,
    run_path,
    write_atomic,
    write_result,
    write_run,
    write_study,
)


# --------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------

def make_run_tree() -> xr.DataTree:
    rng = np.random.default_rng(7)
    n_snap, n_part = 3, 5
    root = xr.Dataset(
        {
            "x": (
                ("snapshot_time", "particle"),
                rng.random((n_snap, n_part)),
                {"units": "m", "long_name": "horizontal particle position"},
            ),
            "kind": (
                ("particle",),
                np.array([0, 0, 1, 1, 2], dtype=np.int8),
                {
                    "long_name": "particle kind",
                    "flag_values": [0, 1, 2],
                    "flag_meanings": "fluid wall piston",
                },
            ),
        },
        coords={
            "snapshot_time": ("snapshot_time", [0.0, 0.5, 1.0], {"units": "s", "long_name": "snapshot time"}),
            "particle": ("particle", np.arange(n_part)),
        },
        attrs={
            "case": "taylor_green",
            "scheme": "improved",
            "dp": 0.02,
            "converged": True,
            "scheme_params": {"alpha": 0.01, "delta": 0.1, "nested": {"a": [1, 2]}},
            "note": None,
            "steps": np.int64(1234),
            "wall_time": np.float32(1.5),
        },
    )
    probes = xr.Dataset(
        {
            "u": (
                ("time", "probe"),
                rng.standard_normal((4, 2)),
                {"units": "m s-1", "long_name": "horizontal velocity at probe"},
            ),
        },
        coords={
            "time": ("time", [0.0, 0.1, 0.2, 0.3], {"units": "s"}),
            "probe": ("probe", ["p0", "p1"]),
        },
        attrs={"sampled": False},
    )
    return xr.DataTree.from_dict({"/": root, "/probes": probes})


def make_study() -> xr.Dataset:
    variants = ["SS", "improved"]
    dps = [0.04, 0.02, 0.01]
    l1 = np.array([[0.1, 0.05, 0.025], [0.05, 0.0125, 0.003125]])
    return xr.Dataset(
        {
            "l1": (("variant", "dp"), l1, {"units": "1", "long_name": "L1 relative error of u"}),
            "order": (("variant",), [1.0, 2.0], {"units": "1", "long_name": "observed order"}),
        },
        coords={"variant": variants, "dp": ("dp", dps, {"units": "m"})},
        attrs={"suite": "nightly", "complete": True, "runs": ["a", "b"]},
    )


def assert_one_line_naming(exc: BaseException, path: Path) -> None:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    assert str(path) in msg, msg


def leftover_temps(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def open_fds_to(path: Path) -> list[str]:
    fd_dir = Path("/proc/self/fd")
    hits = []
    for fd in fd_dir.iterdir():
        try:
            if os.path.realpath(fd) == os.path.realpath(path):
                hits.append(fd.name)
        except OSError:
            pass
    return hits


# --------------------------------------------------------------------------
# netcdf_attrs
# --------------------------------------------------------------------------

def test_netcdf_attrs_converts_every_type():
    out = netcdf_attrs(
        {
            "flag": True,
            "np_flag": np.bool_(False),
            "none": None,
            "i": np.int32(3),
            "f": np.float32(0.5),
            "s": "text",
            "d": {"a": 1, "b": [1.0, 2.0], "c": np.int64(4), "t": True},
            "nums": [1, 2, 3],
            "floats": (0.1, 2),
            "arr": np.array([1.5, 2.5]),
            "strs": ["a", "b"],
            "bools": [True, False],
            "empty": [],
            "mixed": [1, "a"],
            "path": Path("/tmp/x"),
            "zero_d": np.array(2.0),
            "huge": 2**70,
            "a/b": 1,
        }
    )
    assert out["flag"] == 1 and type(out["flag"]) is int
    assert out["np_flag"] == 0 and type(out["np_flag"]) is int
    assert out["none"] == ""
    assert type(out["i"]) is int and out["i"] == 3
    assert type(out["f"]) is float and out["f"] == 0.5
    assert out["s"] == "text"
    assert json.loads(out["d"]) == {"a": 1, "b": [1.0, 2.0], "c": 4, "t": True}
    assert out["nums"].dtype == np.int64 and out["nums"].tolist() == [1, 2, 3]
    assert out["floats"].dtype == np.float64 and out["floats"].tolist() == [0.1, 2.0]
    assert out["arr"].tolist() == [1.5, 2.5]
    assert json.loads(out["strs"]) == ["a", "b"]
    assert json.loads(out["bools"]) == [True, False]
    assert json.loads(out["empty"]) == []
    assert json.loads(out["mixed"]) == [1, "a"]
    assert out["path"] == "/tmp/x"
    assert out["zero_d"] == 2.0 and type(out["zero_d"]) is float
    assert out["huge"] == str(2**70)
    assert "a/b" not in out and out["a_b"] == 1
    for value in out.values():
        assert isinstance(value, (str, int, float, np.ndarray))
        assert not isinstance(value, bool)


def test_netcdf_attrs_does_not_modify_input_and_keeps_colliding_keys():
    src = {"a/b": 1, "a_b": 2, "flag": True}
    out = netcdf_attrs(src)
    assert src == {"a/b": 1, "a_b": 2, "flag": True}
    assert sorted(out.values()) == [1, 1, 2]
    assert len(out) == 3


# --------------------------------------------------------------------------
# round trips
# --------------------------------------------------------------------------

def test_run_round_trip(tmp_path):
    tree = make_run_tree()
    path = tmp_path / "runs" / "run.nc"
    returned = write_run(tree, path)
    assert returned == path and isinstance(returned, Path)

    back = open_result(path, kind="run")
    assert isinstance(back, xr.DataTree)
    assert set(back.children) == {"probes"}

    # values
    np.testing.assert_array_equal(back["x"].values, tree["x"].values)
    np.testing.assert_array_equal(back["kind"].values, tree["kind"].values)
    np.testing.assert_array_equal(back["snapshot_time"].values, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(back["probes/u"].values, tree["probes/u"].values)
    assert back["probes"]["probe"].values.tolist() == ["p0", "p1"]
    assert back["probes/u"].dims == ("time", "probe")
    assert back["x"].dims == ("snapshot_time", "particle")
    # time in seconds stays a float, not a timedelta
    assert back["probes"]["time"].dtype.kind == "f"

    # units and long names
    assert back["x"].attrs["units"] == "m"
    assert back["x"].attrs["long_name"] == "horizontal particle position"
    assert back["snapshot_time"].attrs["units"] == storage.TIME_UNITS  # CF: with a reference
    assert back["probes/u"].attrs["units"] == "m s-1"
    assert back["probes/u"].attrs["long_name"] == "horizontal velocity at probe"
    assert back["kind"].attrs["flag_values"].tolist() == [0, 1, 2]
    assert back["kind"].attrs["flag_meanings"] == "fluid wall piston"

    # global attributes
    attrs = back.attrs
    assert attrs[KIND_ATTR] == "run"
    assert attrs[SCHEMA_ATTR] == SCHEMA_VERSION
    assert attrs["case"] == "taylor_green"
    assert attrs["dp"] == 0.02
    assert attrs["converged"] == 1
    assert json.loads(attrs["scheme_params"]) == {"alpha": 0.01, "delta": 0.1, "nested": {"a": [1, 2]}}
    assert attrs["note"] == ""
    assert attrs["steps"] == 1234
    assert attrs["wall_time"] == 1.5
    assert back["probes"].attrs["sampled"] == 0


def test_write_run_leaves_caller_object_unchanged(tmp_path):
    tree = make_run_tree()
    before_root = dict(tree.attrs)
    before_probe = dict(tree["probes"].attrs)
    write_run(tree, tmp_path / "run.nc")
    assert KIND_ATTR not in tree.attrs
    assert tree.attrs["converged"] is True
    assert tree.attrs.keys() == before_root.keys()
    assert tree["probes"].attrs == before_probe


def test_run_from_plain_dataset(tmp_path):
    ds = make_run_tree().to_dataset()
    path = write_run(ds, tmp_path / "flat.nc")
    back = open_result(path)
    assert isinstance(back, xr.DataTree)
    assert not back.children
    np.testing.assert_array_equal(back["x"].values, ds["x"].values)


def test_study_round_trip(tmp_path):
    study = make_study()
    path = write_study(study, tmp_path / "study.nc")
    back = open_result(path, kind="study")
    assert isinstance(back, xr.Dataset)
    xr.testing.assert_allclose(back[["l1", "order"]], study[["l1", "order"]])
    assert back["variant"].values.tolist() == ["SS", "improved"]
    assert back["l1"].attrs["long_name"] == "L1 relative error of u"
    assert back["dp"].attrs["units"] == "m"
    assert back.attrs[KIND_ATTR] == "study"
    assert back.attrs[SCHEMA_ATTR] == 1
    assert back.attrs["complete"] == 1
    assert json.loads(back.attrs["runs"]) == ["a", "b"]


@pytest.mark.parametrize("kind", ["comparison", "perf"])
def test_other_flat_kinds_round_trip(tmp_path, kind):
    path = write_result(make_study(), tmp_path / f"{kind}.nc", kind)
    back = open_result(path, kind=kind)
    assert isinstance(back, xr.Dataset)
    assert back.attrs[KIND_ATTR] == kind


def test_xarray_open_dataset_reads_root_of_run_file(tmp_path):
    tree = make_run_tree()
    path = write_run(tree, tmp_path / "run.nc")
    with xr.open_dataset(path, engine="netcdf4") as ds:
        assert "x" in ds.data_vars
        assert "u" not in ds.data_vars  # lives in the probes group
        np.testing.assert_array_equal(ds["x"].values, tree["x"].values)
        assert ds.attrs[KIND_ATTR] == "run"
    with xr.open_dataset(path, engine="netcdf4", group="probes") as probes:
        np.testing.assert_array_equal(probes["u"].values, tree["probes/u"].values)


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
def test_open_result_leaves_no_open_handle(tmp_path):
    run = write_run(make_run_tree(), tmp_path / "run.nc")
    study = write_study(make_study(), tmp_path / "study.nc")
    tree = open_result(run)
    ds = open_result(study)
    assert open_fds_to(run) == []
    assert open_fds_to(study) == []
    # data stay usable after the file is gone
    run.unlink()
    study.unlink()
    assert float(tree["probes/u"].sum()) == pytest.approx(float(make_run_tree()["probes/u"].sum()))
    assert ds["l1"].shape == (2, 3)


# --------------------------------------------------------------------------
# atomic writes
# --------------------------------------------------------------------------

def test_write_atomic_creates_parents_and_overwrites(tmp_path):
    target = tmp_path / "a" / "b" / "out.nc"
    ds1 = xr.Dataset({"v": ("n", [1.0, 2.0])})
    ds2 = xr.Dataset({"v": ("n", [3.0, 4.0, 5.0])})
    assert write_atomic(ds1, target) == target
    assert write_atomic(ds2, str(target)) == target
    with xr.open_dataset(target, engine="netcdf4") as back:
        assert back["v"].values.tolist() == [3.0, 4.0, 5.0]
    assert leftover_temps(target.parent) == []
    # the final file gets the usual permissions, not mkstemp's private 0600
    assert target.stat().st_mode & 0o777 == 0o666 & ~storage._umask()


def test_failed_write_mid_way_keeps_target_and_removes_temp(tmp_path, monkeypatch):
    target = tmp_path / "run.nc"
    write_run(make_run_tree(), target)
    original = target.read_bytes()
    seen: list[Path] = []

    def broken_to_netcdf(self, filepath, *args, **kwargs):
        p = Path(filepath)
        assert p.exists() and p.parent == tmp_path and p.name.endswith(".tmp")
        p.write_bytes(b"\x89HDF\r\n\x1a\n partial garbage")
        seen.append(p)
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(xr.DataTree, "to_netcdf", broken_to_netcdf)
    with pytest.raises(StorageError) as info:
        write_run(make_run_tree(), target)
    assert_one_line_naming(info.value, target)
    assert "disk full" in str(info.value)
    assert isinstance(info.value.__cause__, OSError)
    assert seen and not seen[0].exists()
    assert target.read_bytes() == original
    assert leftover_temps(tmp_path) == []
    monkeypatch.undo()
    assert isinstance(open_result(target, kind="run"), xr.DataTree)


def test_failed_write_of_unserialisable_object(tmp_path):
    target = tmp_path / "study.nc"
    write_study(make_study(), target)
    original = target.read_bytes()
    # a dict attribute is not valid netCDF: write_atomic does not sanitise
    bad = xr.Dataset({"v": ("n", [1.0])}, attrs={"params": {"a": 1}})
    with pytest.raises(StorageError) as info:
        write_atomic(bad, target)
    assert_one_line_naming(info.value, target)
    # nor is a variable of arbitrary Python objects
    bad2 = xr.Dataset({"v": ("n", np.array([object(), object()], dtype=object))})
    with pytest.raises(StorageError):
        write_study(bad2, target)
    assert target.read_bytes() == original
    assert leftover_temps(tmp_path) == []


def test_interrupt_during_write_propagates_and_cleans_up(tmp_path, monkeypatch):
    target = tmp_path / "s.nc"

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_study(make_study(), target)
    assert not target.exists()
    assert leftover_temps(tmp_path) == []


def test_write_rejects_non_xarray_objects(tmp_path):
    with pytest.raises(StorageError) as info:
        write_atomic({"v": 1}, tmp_path / "x.nc")
    assert_one_line_naming(info.value, tmp_path / "x.nc")
    with pytest.raises(StorageError):
        write_study(make_run_tree(), tmp_path / "y.nc")  # a study is flat
    with pytest.raises(StorageError):
        write_result(make_study(), tmp_path / "z.nc", "nonsense")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------
# errors from open_result
# --------------------------------------------------------------------------

def _plain_netcdf(path: Path, **attrs) -> Path:
    xr.Dataset({"v": ("n", np.arange(100.0))}, attrs=attrs).to_netcdf(path, engine="netcdf4")
    return path


def _case_missing(tmp_path):
    return tmp_path / "nope.nc", "no such file"


def _case_random_bytes(tmp_path):
    p = tmp_path / "random.nc"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return p, "not a netCDF/HDF5 file"


def _case_text(tmp_path):
    p = tmp_path / "notes.nc"
    p.write_text("this is a text file\nwith two lines\n")
    return p, "not a netCDF/HDF5 file"


def _case_empty(tmp_path):
    p = tmp_path / "empty.nc"
    p.write_bytes(b"")
    return p, "not a netCDF/HDF5 file"


def _case_truncated(tmp_path):
    full = write_run(make_run_tree(), tmp_path / "full.nc")
    data = full.read_bytes()
    p = tmp_path / "half.nc"
    p.write_bytes(data[: len(data) // 2])
    return p, "corrupt or truncated"


def _case_truncated_header(tmp_path):
    full = write_study(make_study(), tmp_path / "full.nc")
    p = tmp_path / "stub.nc"
    p.write_bytes(full.read_bytes()[:64])
    return p, "corrupt or truncated"


def _case_no_kind(tmp_path):
    p = _plain_netcdf(tmp_path / "foreign.nc", title="someone else's file")
    return p, "is a netCDF file but not an sph-harness result (no sph_harness_kind attribute)"


def _case_unknown_kind(tmp_path):
    p = _plain_netcdf(tmp_path / "odd.nc", **{KIND_ATTR: "banana", SCHEMA_ATTR: 1})
    return p, "unknown sph_harness_kind 'banana'"


def _case_wrong_kind(tmp_path):
    p = write_study(make_study(), tmp_path / "study.nc")
    return p, "is a study file, expected a run file"


def _case_newer_schema(tmp_path):
    p = _plain_netcdf(tmp_path / "future.nc", **{KIND_ATTR: "study", SCHEMA_ATTR: SCHEMA_VERSION + 1})
    return p, "newer than the supported"


def _case_no_schema(tmp_path):
    p = _plain_netcdf(tmp_path / "noschema.nc", **{KIND_ATTR: "study"})
    return p, SCHEMA_ATTR


def _case_bad_schema(tmp_path):
    p = _plain_netcdf(tmp_path / "badschema.nc", **{KIND_ATTR: "study", SCHEMA_ATTR: "one"})
    return p, "invalid sph_harness_schema"


def _case_directory(tmp_path):
    p = tmp_path / "adir.nc"
    p.mkdir()
    return p, "is a directory"


ERROR_CASES = {
    "missing": (_case_missing, None),
    "random_bytes": (_case_random_bytes, None),
    "text": (_case_text, None),
    "empty": (_case_empty, None),
    "truncated_half": (_case_truncated, None),
    "truncated_header": (_case_truncated_header, None),
    "no_kind": (_case_no_kind, None),
    "unknown_kind": (_case_unknown_kind, None),
    "wrong_kind": (_case_wrong_kind, "run"),
    "newer_schema": (_case_newer_schema, None),
    "no_schema": (_case_no_schema, None),
    "bad_schema": (_case_bad_schema, None),
    "directory": (_case_directory, None),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_open_result_errors_are_one_line_storage_errors(tmp_path, case):
    make, kind = ERROR_CASES[case]
    path, expected = make(tmp_path)
    with pytest.raises(StorageError) as info:
        open_result(path, kind=kind)
    assert isinstance(info.value, HarnessError)
    assert_one_line_naming(info.value, path)
    assert expected in str(info.value)


def test_open_result_rejects_unknown_requested_kind(tmp_path):
    path = write_study(make_study(), tmp_path / "s.nc")
    with pytest.raises(StorageError) as info:
        open_result(path, kind="banana")
    assert_one_line_naming(info.value, path)


def test_open_result_accepts_str_path(tmp_path):
    path = write_study(make_study(), tmp_path / "s.nc")
    assert isinstance(open_result(str(path)), xr.Dataset)


# --------------------------------------------------------------------------
# run_path and check_finite
# --------------------------------------------------------------------------

def test_run_path_is_readable_safe_and_unique(tmp_path):
    p = run_path(tmp_path, "taylor_green", "improved", 0.005, "numba", "0123456789abcdef")
    assert p.parent == tmp_path
    assert p.name == "taylor_green_improved_numba_dp0p005_0123456789abcdef.nc"
    assert p.name.count(".") == 1  # only the extension
    tiny = run_path(tmp_path, "wavemaker", "SS", 1e-5, "numba", "ff")
    assert tiny.name == "wavemaker_SS_numba_dp1em05_ff.nc"
    assert re.fullmatch(r"[A-Za-z0-9_.-]+", tiny.name)
    odd = run_path(tmp_path, "my case/x", "a b", 0.01, "gpu:0", "h")
    assert odd.parent == tmp_path and "/" not in odd.name and " " not in odd.name
    names = {
        run_path(tmp_path, "c", "s", dp, b, h).name
        for dp in (0.01, 0.02)
        for b in ("numba", "cuda")
        for h in ("aa", "bb")
    }
    assert len(names) == 8


@pytest.mark.parametrize("dp", [0.0, -0.01, float("nan"), float("inf"), "abc", None, True])
def test_run_path_rejects_bad_dp(tmp_path, dp):
    with pytest.raises(SpecError, match="dp"):
        run_path(tmp_path, "c", "s", dp, "b", "h")


def test_run_path_rejects_empty_parts(tmp_path):
    with pytest.raises(SpecError, match="spec_hash"):
        run_path(tmp_path, "c", "s", 0.01, "b", "")
    with pytest.raises(SpecError, match="case"):
        run_path(tmp_path, "///", "s", 0.01, "b", "h")


def test_check_finite_names_bad_variables():
    ds = xr.Dataset(
        {
            "ok": ("n", [1.0, 2.0, 3.0]),
            "has_nan": ("n", [1.0, np.nan, 3.0]),
            "has_inf": ("n", [1.0, 2.0, -np.inf]),
            "ints": ("n", [1, 2, 3]),
            "names": ("n", ["a", "b", "c"]),
            "cplx": ("n", np.array([1, 2, complex(np.nan, 0)])),
        },
        coords={"n": [0.0, np.nan, 2.0]},  # coordinates are not data variables
    )
    assert sorted(check_finite(ds)) == ["cplx", "has_inf", "has_nan"]
    assert check_finite(make_study()) == []


def test_check_finite_on_run_tree():
    tree = make_run_tree()
    assert check_finite(tree) == []
    probes = tree["probes"].to_dataset(inherit=False)
    probes["u"][0, 0] = np.nan
    root = tree.to_dataset(inherit=False)
    bad_tree = xr.DataTree.from_dict({"/": root, "/probes": probes})
    assert check_finite(bad_tree) == ["probes/u"]


# --------------------------------------------------------------------------
# provenance
# --------------------------------------------------------------------------

def _assert_netcdf_safe(attrs):
    for key, value in attrs.items():
        assert isinstance(key, str)
        assert type(value) in (str, int, float), (key, value)


def test_provenance_outside_git_repo(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    prov = provenance.collect(repo_dir=tmp_path)
    assert prov.git_commit == ""
    assert prov.git_dirty is False
    assert prov.harness_version
    assert prov.host and prov.platform and prov.python and prov.cpu_model
    assert prov.n_cpus == (os.cpu_count() or 0)  # what the process sees, 0 when unknown
    versions = prov.package_versions
    assert set(versions) == {"numpy", "numba", "xarray", "netCDF4", "scipy", "pandas"}
    assert versions["numpy"] == np.__version__
    assert versions["xarray"] == xr.__version__
    attrs = prov.as_attrs()
    _assert_netcdf_safe(attrs)
    assert attrs["git_dirty"] == 0
    assert attrs["version_numpy"] == np.__version__


@pytest.mark.parametrize("seen, recorded", [(7, 7), (None, 0)])
def test_provenance_records_the_cpu_count_the_process_sees(monkeypatch, seen, recorded):
    # os.cpu_count() is what the harness records; None (unknown) is stored as 0
    monkeypatch.setattr(os, "cpu_count", lambda: seen)
    prov = provenance.collect()
    assert prov.n_cpus == recorded
    assert prov.as_attrs()["n_cpus"] == recorded


def test_provenance_without_git_program(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no git on PATH
    prov = provenance.collect()
    assert prov.git_commit == "" and prov.git_dirty is False
    _assert_netcdf_safe(prov.as_attrs())


def test_provenance_missing_package_and_prefix(monkeypatch):
    import importlib.metadata as md

    real = md.version

    def fake(name):
        if name in ("numba", "sph-harness"):
            raise md.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(provenance.importlib.metadata, "version", fake)
    prov = provenance.collect()
    assert prov.package_versions["numba"] == "missing"
    assert prov.harness_version == "0+unknown"
    attrs = prov.as_attrs(prefix="prov_")
    assert all(k.startswith("prov_") for k in attrs)
    assert attrs["prov_version_numba"] == "missing"
    _assert_netcdf_safe(attrs)


def test_provenance_in_harness_checkout():
    repo = Path(provenance.__file__).resolve().parent.parent
    if shutil.which("git") is None or not (repo / ".git").exists():
        pytest.skip("harness is not running from a git checkout")
    prov = provenance.collect()
    assert re.fullmatch(r"[0-9a-f]{40}", prov.git_commit)
    assert isinstance(prov.git_dirty, bool)
    hash(prov)  # frozen and hashable


def test_provenance_attrs_survive_a_run_file(tmp_path):
    tree = make_run_tree()
    tree.attrs.update(provenance.collect().as_attrs())
    back = open_result(write_run(tree, tmp_path / "run.nc"))
    assert back.attrs["version_xarray"] == xr.__version__
    assert back.attrs["n_cpus"] == (os.cpu_count() or 0)
