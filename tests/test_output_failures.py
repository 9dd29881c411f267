"""Output failures (read-only folder, no permission, full disk) are one line, exit 2,
nothing half written; an unusable --out and a problem too big for the machine are
refused before any computing."""

from __future__ import annotations

import errno
import os
import subprocess
import tempfile
from pathlib import Path

import pytest
import xarray as xr

from harness import storage
from harness.cases import get_case
from harness.cli import main
from harness.errors import SpecError
from harness.registry import get_backend
from harness.resolve import make_spec

TINY = ("--t-end", "0.01", "--quiet")
SUITE = """
[suite]
name = "tiny"
backend = "numba"

[[study]]
name = "tg"
case = "taylor_green"
scheme = "standard"
nx = [8, 16]
t_end = 0.01
"""


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _leftovers(folder: Path) -> list[Path]:
    """Files under ``folder``: results, figures, tables, temporaries."""
    return [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []


def _commands(tmp_path: Path) -> dict[str, list]:
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE)
    src = tmp_path / "src"
    src.mkdir(exist_ok=True)
    return {
        "run": ["run", "taylor_green", "--nx", "8", *TINY],
        "verify": ["verify", "taylor_green", "--nx", "8,16", *TINY],
        "compare": ["compare", "taylor_green", "--variants", "SS", "--nx", "8,16",
                    "--no-plots", *TINY],
        "nightly": ["nightly", "--suite", suite, "--quiet"],
        "report": ["report", src],
    }


@pytest.fixture()
def backend_never_runs(monkeypatch):
    be = get_backend("numba")
    calls = []

    def run(self, problem):
        calls.append(problem)
        raise AssertionError("the backend ran")
    monkeypatch.setattr(type(be), "run", run)
    return calls


def _refuse_writes_under(monkeypatch, folder: Path, code: int):
    """Every temporary file created under ``folder`` fails with ``code`` (root ignores
    permissions, so a chmod would not stop the writes)."""
    real = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve().is_relative_to(folder.resolve()):
            raise OSError(code, os.strerror(code), str(Path(dir) / "x.tmp"))
        return real(*args, dir=dir, **kwargs)
    monkeypatch.setattr(storage.tempfile, "mkstemp", mkstemp)


# --------------------------------------------------------------------------
# an unusable --out: refused before any computing
# --------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "verify", "compare", "nightly", "report"])
@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.ENOSPC])
def test_unwritable_out_is_refused_before_computing(tmp_path, capsys, monkeypatch,
                                                     backend_never_runs, command, code):
    out = tmp_path / "out"
    argv = _commands(tmp_path)[command]
    # out does not exist yet: it is judged by the folder it would be made in
    _refuse_writes_under(monkeypatch, tmp_path, code)
    rc, _, err = _run(capsys, *argv, "--out", out)
    line = _one_line(err)
    assert rc == 2
    assert line.startswith("sph-harness: error: cannot write to ")
    assert str(out) in line and os.strerror(code) in line
    assert backend_never_runs == []
    assert _leftovers(out) == []


def test_runner_probes_the_folder_before_building(tmp_path, monkeypatch, backend_never_runs):
    from harness.errors import StorageError
    from harness.runner import run_spec

    out = tmp_path / "api"
    _refuse_writes_under(monkeypatch, out, errno.EROFS)
    built = []
    case = get_case("taylor_green")
    monkeypatch.setattr(type(case), "build", lambda self, spec: built.append(spec))
    with pytest.raises(StorageError, match="Read-only file system"):
        run_spec(make_spec("taylor_green", nx=8, t_end=0.01), "numba", out)
    assert built == [] and backend_never_runs == []


def test_out_that_is_a_file_is_refused(tmp_path, capsys, backend_never_runs):
    (tmp_path / "afile").write_text("x")
    rc, _, err = _run(capsys, "run", "taylor_green", "--nx", "8", *TINY,
                      "--out", tmp_path / "afile" / "runs")
    assert rc == 2 and "Not a directory" in _one_line(err)
    assert backend_never_runs == []


# --------------------------------------------------------------------------
# a write that fails after the computing
# --------------------------------------------------------------------------

def test_netcdf_error_on_a_full_disk_names_the_path(tmp_path, capsys, monkeypatch):
    """netCDF4 hides errno ("NetCDF: HDF error"): a folder with no space left says so."""
    out = tmp_path / "runs"

    full = []

    def half_written(self, path, *args, **kwargs):
        Path(path).write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)  # a truncated file
        full.append(path)  # the disk filled up while writing
        raise RuntimeError("NetCDF: HDF error")
    monkeypatch.setattr(xr.DataTree, "to_netcdf", half_written)
    real_free = storage._free_bytes
    monkeypatch.setattr(storage, "_free_bytes",
                        lambda d: 0 if full and Path(d) == out else real_free(d))
    monkeypatch.setattr(storage, "check_writable", lambda d, **kw: Path(d))
    rc, _, err = _run(capsys, "run", "taylor_green", "--nx", "8", *TINY, "--out", out)
    line = _one_line(err)
    assert rc == 2
    assert line.startswith(f"sph-harness: error: cannot write {out}/taylor_green_")
    assert line.endswith(".nc: No space left on device")
    assert _leftovers(out) == []


@pytest.mark.parametrize("command", ["verify", "compare", "nightly"])
def test_write_failure_after_the_runs_is_one_line(tmp_path, capsys, monkeypatch, command):
    out = tmp_path / "out"
    argv = _commands(tmp_path)[command]
    real = os.replace

    def replace(src, dst, *a, **k):
        if str(dst).endswith((".nc", ".csv", ".md", ".json")):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst, *a, **k)
    monkeypatch.setattr(storage.os, "replace", replace)
    rc, _, err = _run(capsys, *argv, "--out", out)
    line = _one_line(err)
    assert rc == 2
    assert "cannot write " + str(out) in line and "No space left on device" in line
    assert [p for p in _leftovers(out) if p.suffix in (".nc", ".tmp", ".csv", ".md")] == []


# --------------------------------------------------------------------------
# a real full disk: a 64 KiB tmpfs (needs the right to mount)
# --------------------------------------------------------------------------

@pytest.fixture()
def tiny_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                           capture_output=True, timeout=20)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        if subprocess.run(["umount", str(mnt)], capture_output=True, timeout=20).returncode:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=20)


def test_full_disk_run_and_report(tmp_path, tiny_disk, capsys):
    # a run file bigger than the disk: the netCDF write fails part-way
    runs = tiny_disk / "runs"
    rc, _, err = _run(capsys, "run", "taylor_green", "--nx", "32", *TINY, "--out", runs)
    line = _one_line(err)
    assert rc == 2
    assert f"cannot write {runs}/taylor_green_" in line
    assert ".nc: No space left on device" in line
    assert _leftovers(runs) == []
    # a report whose figures do not fit: no truncated PNG, no page
    src = tmp_path / "src"
    rc, _, err = _run(capsys, "run", "taylor_green", "--nx", "8", *TINY, "--out", src)
    assert rc == 0, err
    rep = tiny_disk / "report"
    rc, _, err = _run(capsys, "report", src, "--out", rep)
    line = _one_line(err)
    assert rc == 2 and "No space left on device" in line and str(rep) in line
    assert _leftovers(rep) == []


def test_a_file_that_cannot_fit_is_refused_before_netcdf_opens_it(tmp_path, monkeypatch):
    monkeypatch.setattr(storage, "_free_bytes", lambda d: 1000)
    ds = xr.Dataset({"a": ("n", list(range(1000)))})
    target = tmp_path / "big.nc"
    with pytest.raises(storage.StorageError,
                       match=r"cannot write .*big\.nc: No space left on device \(needs about"):
        storage.write_study(ds, target)
    assert _leftovers(tmp_path) == []


def test_full_disk_is_refused_before_computing(tiny_disk, capsys, backend_never_runs):
    (tiny_disk / "fill").write_bytes(b"\0" * 65536)
    rc, _, err = _run(capsys, "run", "taylor_green", "--nx", "8", *TINY,
                      "--out", tiny_disk / "runs")
    assert rc == 2
    assert _one_line(err) == (f"sph-harness: error: cannot write to {tiny_disk / 'runs'}: "
                              "No space left on device")
    assert backend_never_runs == []


# --------------------------------------------------------------------------
# a problem too big for the machine
# --------------------------------------------------------------------------

@pytest.mark.parametrize("case,dp", [("taylor_green", 0.125), ("taylor_green", 1 / 40),
                                     ("wavemaker", 0.1), ("wavemaker", 0.05)])
def test_estimate_matches_the_built_count(case, dp):
    spec = make_spec(case, dp=dp, t_end=0.01)
    c = get_case(case)
    assert c.estimate_particles(spec) == c.build(spec).n


def test_too_fine_a_spacing_is_refused_with_the_estimate(capsys, backend_never_runs):
    rc, _, err = _run(capsys, "run", "taylor_green", "--dp", "1e-6", *TINY)
    line = _one_line(err)
    assert rc == 2
    assert line.startswith("sph-harness: error: dp = 1e-06 needs about 1e+12 particles (~")
    assert "over the limit max_memory_gib = " in line and "of this machine's" in line
    assert "--set max_memory_gib=N" in line
    assert backend_never_runs == [] and not Path("reports").exists()


@pytest.mark.parametrize("command", ["verify", "compare", "nightly"])
def test_sweeps_refuse_a_too_big_spec_before_any_run(tmp_path, capsys, backend_never_runs,
                                                     command):
    argv = _commands(tmp_path)[command]
    if command == "nightly":
        big = tmp_path / "big.toml"
        big.write_text(SUITE.replace("nx = [8, 16]", "dp = [0.125, 1e-6]"))
        argv = ["nightly", "--suite", big, "--quiet"]
    else:
        argv = [a if a != "8,16" else "8,4096" for a in argv]
        argv += ["--set", "max_memory_gib=0.01"]
    rc, _, err = _run(capsys, *argv, "--out", tmp_path / "out")
    assert rc == 2 and "over the limit max_memory_gib" in _one_line(err)
    assert backend_never_runs == []


def test_raising_the_limit_lets_the_spec_through(monkeypatch, capsys, backend_never_runs):
    with pytest.raises(SpecError, match=r"max_memory_gib = 1 ;|max_memory_gib = 1;"):
        make_spec("wavemaker", dp=1e-3, overrides={"max_memory_gib": 1.0})
    spec = make_spec("wavemaker", dp=1e-3, overrides={"max_memory_gib": 1e4})
    assert spec.scheme_params["max_memory_gib"] == 1e4
    built = []

    class Built(Exception):
        pass

    def build(self, spec):
        built.append(spec)
        raise Built()
    monkeypatch.setattr(type(get_case("taylor_green")), "build", build)
    rc, _, err = _run(capsys, "run", "taylor_green", "--dp", "1e-4", *TINY,
                      "--set", "max_memory_gib=1")
    assert rc == 2 and "over the limit max_memory_gib = 1" in err and built == []
    with pytest.raises(Built):  # raised on purpose: the build is attempted
        _run(capsys, "run", "taylor_green", "--dp", "1e-4", *TINY,
             "--set", "max_memory_gib=1000")
    assert len(built) == 1 and built[0].dp == 1e-4
    assert backend_never_runs == []


def test_limit_is_listed_and_hash_neutral_at_its_default(capsys):
    rc, out, _ = _run(capsys, "params", "taylor_green")
    assert rc == 0 and "max_memory_gib" in out
    spec = make_spec("taylor_green", nx=16)
    assert "max_memory_gib" not in spec.to_json()
