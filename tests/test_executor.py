"""The executor: cache and resume by run key, failures recorded, pool and Dask agree.

Real Taylor-Green runs at nx = 16..32 and t_end = 0.02 (a fraction of a second each).
"Executed" counts the calls of the runner (``harness.executor.run_spec``), so a test
can tell a run that was done from one that was loaded. The run keys, the cache and
the source fingerprint are :mod:`harness.runcache`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import xarray as xr

import harness.executor as ex
from harness import runcache
from harness.cli import main
from harness.errors import SpecError
from harness.executor import InProcessExecutor, ProcessPoolExecutor, run_many
from harness.resolve import make_spec
from harness.runcache import INDEX_DIR, RunKey, Task, find_cached, run_key
from harness.storage import open_result

T_END = 0.02


def spec(nx=16, scheme="standard", **over):
    return make_spec("taylor_green", scheme, nx=nx, t_end=T_END, overrides=over)


@pytest.fixture
def executed(monkeypatch):
    """The specs actually run (in this process), in order."""
    calls: list = []
    real = ex.run_spec

    def counting(s, backend="numba", out_dir=None, progress=None, **kw):
        calls.append(s)
        return real(s, backend, out_dir, progress=progress, **kw)

    monkeypatch.setattr(ex, "run_spec", counting)
    return calls


def run_files(d: Path) -> list[Path]:
    return sorted(p for p in Path(d).glob("*.nc") if not p.name.startswith("."))


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


# --------------------------------------------------------------------------
# cache
# --------------------------------------------------------------------------

def test_a_finished_run_is_loaded_not_rerun(tmp_path, executed):
    tasks = [(spec(16), "numba"), (spec(24), "numba")]
    first = run_many(tasks, tmp_path)
    assert len(executed) == 2 and [r.cached for r in first] == [False, False]
    second = run_many(tasks, tmp_path)
    assert len(executed) == 2, "a finished run was run again"
    assert [r.cached for r in second] == [True, True]
    for a, b in zip(first, second):
        assert a.path == b.path and a.norms == b.norms and a.status == b.status == "ok"
    # the run file records its key; the index names the file
    attrs = open_result(first[0].path, "run").attrs
    key = run_key(tasks[0][0], "numba")
    assert attrs["run_key"] == key.id and key.matches(attrs)
    entry = json.loads((tmp_path / INDEX_DIR / f"{key.id}.json").read_text())
    assert entry["status"] == "ok" and (tmp_path / entry["path"]) == first[0].path
    # --no-cache reruns
    run_many(tasks, tmp_path, cache=False)
    assert len(executed) == 4
    # duplicates in one sweep run once
    run_many(tasks + tasks, tmp_path / "dup")
    assert len(executed) == 6
    assert len(run_files(tmp_path / "dup")) == 2


def test_a_changed_parameter_reruns_only_the_affected_runs(tmp_path, executed):
    a, b, c = spec(16), spec(24), spec(16, "corrected")
    run_many([(a, "numba"), (b, "numba"), (c, "numba")], tmp_path)
    assert len(executed) == 3
    c2 = spec(16, "corrected", cfl=0.1)
    res = run_many([(a, "numba"), (b, "numba"), (c2, "numba")], tmp_path)
    assert [s.content_hash() for s in executed[3:]] == [c2.content_hash()]
    assert [r.cached for r in res] == [True, True, False]
    assert len(run_files(tmp_path)) == 4  # the old c is kept beside the new one


def test_a_changed_backend_version_reruns(tmp_path, executed, monkeypatch):
    from harness.registry import get_backend

    tasks = [(spec(16), "numba"), (spec(24), "numba")]
    run_many(tasks, tmp_path)
    be = get_backend("numba")
    monkeypatch.setattr(type(be), "version", be.version + ".post1")
    res = run_many(tasks, tmp_path)
    assert len(executed) == 4 and not any(r.cached for r in res)
    assert {open_result(r.path, "run").attrs["backend_version"] for r in res} == \
        {be.version}
    # and the new results are the cache from now on
    run_many(tasks, tmp_path)
    assert len(executed) == 4


def test_a_file_is_done_only_when_it_is_a_complete_run_of_the_key(tmp_path, executed):
    (res,) = run_many([(spec(16), "numba")], tmp_path)
    # a truncated file with the right name is not a finished run
    data = res.path.read_bytes()
    res.path.write_bytes(data[: len(data) // 3])
    (again,) = run_many([(spec(16), "numba")], tmp_path)
    assert len(executed) == 2 and not again.cached
    open_result(again.path, "run")  # whole again
    # an index entry pointing at a missing file, and no file: rerun
    again.path.unlink()
    (third,) = run_many([(spec(16), "numba")], tmp_path)
    assert len(executed) == 3 and third.path.is_file()
    # a run file without an index entry (killed between the two writes) is found
    for f in (tmp_path / INDEX_DIR).iterdir():
        f.unlink()
    (fourth,) = run_many([(spec(16), "numba")], tmp_path)
    assert len(executed) == 3 and fourth.cached
    assert len(list((tmp_path / INDEX_DIR).iterdir())) == 1  # repaired


def test_a_failed_run_is_recorded_does_not_stop_the_others_and_is_retried(
        tmp_path, executed, monkeypatch):
    from backends.numba_ref import NumbaBackend

    real = NumbaBackend.run
    bad_dp = spec(24).dp

    def flaky(self, problem):
        if problem.dp == bad_dp:
            raise RuntimeError("simulated backend bug")
        return real(self, problem)

    monkeypatch.setattr(NumbaBackend, "run", flaky)
    tasks = [(spec(16), "numba"), (spec(24), "numba"), (spec(32), "numba")]
    res = run_many(tasks, tmp_path)
    assert [r.status for r in res] == ["ok", "failed", "ok"]
    assert "simulated backend bug" in res[1].reason
    assert open_result(res[1].path, "run").attrs["status"] == "failed"
    # the failed run is retried by the next sweep (and now succeeds); the others not
    monkeypatch.setattr(NumbaBackend, "run", real)
    res2 = run_many(tasks, tmp_path)
    assert [s.dp for s in executed[3:]] == [bad_dp]
    assert [r.status for r in res2] == ["ok", "ok", "ok"]
    assert [r.cached for r in res2] == [True, False, True]
    # a failure never replaces a completed run's file
    monkeypatch.setattr(NumbaBackend, "run", flaky)
    (again,) = run_many([tasks[1]], tmp_path, cache=False)
    assert again.status == "failed" and again.path.name.endswith("_failed.nc")
    assert open_result(res2[1].path, "run").attrs["status"] == "ok"
    monkeypatch.setattr(NumbaBackend, "run", real)
    (back,) = run_many([tasks[1]], tmp_path)
    assert back.cached and back.status == "ok"


def test_bad_input_is_refused_before_any_run(tmp_path, executed):
    from harness.errors import HarnessError

    bad = make_spec("taylor_green", "standard", nx=16, t_end=T_END,
                    overrides={"velocity": 5.0, "c0": 1.0})  # EOS-impossible start
    with pytest.raises(HarnessError, match="c0"):
        run_many([(spec(16), "numba"), (bad, "numba")], tmp_path)
    assert executed == [] and not run_files(tmp_path)
    with pytest.raises(HarnessError, match="unknown backend"):
        run_many([(spec(16), "fortran")], tmp_path)


# --------------------------------------------------------------------------
# interrupted sweeps
# --------------------------------------------------------------------------

def test_an_interrupted_sweep_resumes_with_nothing_lost_and_no_duplicate(
        tmp_path, executed, monkeypatch):
    real = ex.run_spec  # the counting wrapper

    def interrupt_second(s, backend="numba", out_dir=None, progress=None, **kw):
        if len(executed) == 1:
            executed.append(s)
            raise KeyboardInterrupt
        return real(s, backend, out_dir, progress=progress, **kw)

    monkeypatch.setattr(ex, "run_spec", interrupt_second)
    rc = main(["verify", "taylor_green", "--nx", "16,24,32", "--t-end", str(T_END),
               "--out", str(tmp_path), "--quiet"])
    assert rc == 130
    (done,) = run_files(tmp_path)
    started = open_result(done, "run").attrs["start_time"]
    monkeypatch.setattr(ex, "run_spec", real)
    rc = main(["verify", "taylor_green", "--nx", "16,24,32", "--t-end", str(T_END),
               "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    # the interrupted one and the third ran; the first was kept as it was
    assert [s.dp for s in executed] == [1 / 16, 1 / 24, 1 / 24, 1 / 32]
    assert open_result(done, "run").attrs["start_time"] == started
    runs = [f for f in run_files(tmp_path) if not f.name.startswith("study_")]
    assert len(runs) == 3 and len({f.name.rsplit("_", 1)[1] for f in runs}) == 3
    assert not list(tmp_path.glob(".*.tmp"))


KILLED_SWEEP = textwrap.dedent("""
    import sys, time
    import harness.executor as ex
    real = ex.run_spec
    n = [0]
    def slow_after_first(spec, backend="numba", out_dir=None, progress=None, **kw):
        n[0] += 1
        if n[0] >= 2:
            time.sleep(120)   # the second run "takes long"; the test kills us here
        return real(spec, backend, out_dir, progress=progress, **kw)
    ex.run_spec = slow_after_first
    from harness.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def test_a_killed_sweep_resumes_with_nothing_lost_and_no_duplicate(tmp_path, executed):
    out = tmp_path / "sweep"
    argv = ["verify", "taylor_green", "--nx", "16,24,32", "--t-end", str(T_END),
            "--out", str(out), "--quiet"]
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SWEEP, *argv],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            idx = out / INDEX_DIR
            if idx.is_dir() and any(idx.glob("*.json")) and run_files(out):
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.3)
        os.killpg(proc.pid, signal.SIGKILL)  # killed mid-sweep, as by the OOM killer
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        proc.stderr.close()
    (first,) = run_files(out)
    started = open_result(first, "run").attrs["start_time"]
    assert main(argv) == 0
    assert sorted(s.dp for s in executed) == [1 / 32, 1 / 24], "exactly the missing runs ran"
    assert open_result(first, "run").attrs["start_time"] == started
    runs = [f for f in run_files(out) if not f.name.startswith("study_")]
    assert len(runs) == 3
    assert len(list((out / INDEX_DIR).glob("*.json"))) == 3


def _children_cpu_seconds(pid: int) -> list[float]:
    """CPU seconds (user + system) of each live child process of ``pid`` (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:  # fields: state, ppid, ..., utime (11), stime (12)
            out.append((int(fields[11]) + int(fields[12])) / tick)
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_sigterm_of_a_pool_sweep_saves_every_run_in_progress_and_resumes(tmp_path):
    """SIGTERM to the parent (``kill``, a batch scheduler) of a ``--jobs 2`` sweep: each
    worker's run saves its checkpoint, nothing hangs, and the next sweep continues both
    runs from their checkpoints instead of from t = 0."""
    t_end = 0.7
    run_many([(spec(16), "numba")], tmp_path / "warm")  # the kernels in numba's disk cache
    out = tmp_path / "sweep"
    # the generic loops (specialise=off): runs this large would otherwise compile their
    # specialised loops in each worker (~7 s: numba's disk cache does not find them again
    # in a new process), and a worker still compiling at the signal has nothing to save
    argv = ["verify", "taylor_green", "--nx", "80,84", "--t-end", str(t_end),
            "--set", "specialise=off", "--out", str(out), "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "harness.cli", *argv, "--jobs", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "NUMBA_NUM_THREADS": "1"},
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        # both workers well into their runs: imports and loading the cached kernels take
        # 4-6 s CPU (measured: 4.2 s to import the harness and the reference backend), a
        # run to t = 1 ~20 s CPU (nx 80/84, about 2.4e7 particle-steps; nx 40/44 had become
        # shorter than 9 s with the Verlet list), so to t = 0.7 ~14 s, and 9 s is inside
        # the step loop of both
        while time.monotonic() < deadline and proc.poll() is None:
            if sum(c >= 9.0 for c in _children_cpu_seconds(proc.pid)) >= 2:
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.stderr.read().decode()
        assert not run_files(out), "a run finished before the signal: make the runs longer"
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)  # before the fix a worker could hang the pool here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        err = proc.stderr.read().decode()
        proc.stderr.close()
    assert rc == 143, err
    ckpts = sorted((out / "checkpoints").glob("*.ckpt.nc"))
    assert len(ckpts) == 2, err
    saved = {}
    for c in ckpts:
        with xr.open_dataset(c) as ds:
            saved[round(float(ds.attrs["t"]), 12)] = int(ds.attrs["steps"])
    assert all(0.0 < t < t_end for t in saved), saved
    assert main(argv + ["--jobs", "2", "--json"]) == 0  # the same command resumes both
    for f in run_files(out):
        if f.name.startswith("study_"):
            continue
        a = open_result(f, "run").attrs
        assert round(float(a["resumed_at"]), 12) in saved, f.name
        assert int(a["resumed_steps"]) == saved[round(float(a["resumed_at"]), 12)]
        assert a["status"] == "ok" and float(a["t_reached"]) == pytest.approx(t_end)
    assert not list((out / "checkpoints").glob("*.ckpt.nc"))  # removed once written


# --------------------------------------------------------------------------
# process pool and Dask
# --------------------------------------------------------------------------

def _norms(results):
    return [(r.spec.content_hash(), r.status, r.norms) for r in results]


def test_process_pool_and_dask_give_the_same_norms_as_in_process(tmp_path):
    tasks = [(spec(16), "numba"), (spec(24, "corrected"), "numba"), (spec(32), "numba")]
    ref = run_many(tasks, tmp_path / "inproc", executor=InProcessExecutor())
    pool = run_many(tasks, tmp_path / "pool", executor=ProcessPoolExecutor(2))
    assert _norms(pool) == _norms(ref)
    assert all(r.path.parent == tmp_path / "pool" and r.path.is_file() for r in pool)
    assert len(list((tmp_path / "pool" / INDEX_DIR).glob("*.json"))) == 3
    # written by the workers, found by the parent's cache
    assert all(find_cached(Task(s, b).keyed(), tmp_path / "pool") for s, b in tasks)

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with ex.DaskExecutor(cluster) as dask_ex:
            dres = run_many(tasks, tmp_path / "dask", executor=dask_ex)
            assert _norms(dres) == _norms(ref)
            again = run_many(tasks, tmp_path / "dask", executor=dask_ex)
            assert all(r.cached for r in again)


def test_make_executor_follows_the_options():
    assert isinstance(ex.make_executor(), InProcessExecutor)
    assert isinstance(ex.make_executor(jobs=1), InProcessExecutor)
    pool = ex.make_executor(jobs=3)
    assert isinstance(pool, ProcessPoolExecutor) and pool.jobs == 3


def test_cli_cache_and_no_cache(tmp_path, capsys):
    argv = ["verify", "taylor_green", "--nx", "16,24", "--t-end", str(T_END),
            "--out", str(tmp_path), "--json", "--quiet"]
    assert main(argv + ["--jobs", "1"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert [r["cached"] for r in first["runs"]] == [False, False]
    assert main(argv) == 0
    second = json.loads(capsys.readouterr().out)
    assert [r["cached"] for r in second["runs"]] == [True, True]
    assert [r["l1_speed"] for r in second["runs"]] == [r["l1_speed"] for r in first["runs"]]
    assert main(argv + ["--no-cache"]) == 0
    third = json.loads(capsys.readouterr().out)
    assert [r["cached"] for r in third["runs"]] == [False, False]


def test_cached_only_runs_nothing_and_names_what_is_missing(tmp_path, executed):
    from harness.errors import MissingRunsError

    tasks = [(spec(16), "numba"), (spec(24), "numba"), (spec(16, "corrected"), "numba")]
    run_many(tasks[:2], tmp_path)
    assert len(executed) == 2
    # all stored: loaded, nothing runs
    res = run_many(tasks[:2], tmp_path, cache="only")
    assert len(executed) == 2 and [r.cached for r in res] == [True, True]
    # one missing: an error naming exactly it, and still nothing runs or is written
    before = run_files(tmp_path)
    with pytest.raises(MissingRunsError) as err:
        run_many(tasks, tmp_path, cache="only")
    assert len(executed) == 2 and run_files(tmp_path) == before
    assert [t.spec.content_hash() for t in err.value.missing] == [tasks[2][0].content_hash()]
    msg = str(err.value)
    assert "1 of 3 runs" in msg and "corrected dp=" in msg and "\n" not in msg
    with pytest.raises(MissingRunsError):
        run_many(tasks[:1], tmp_path / "empty", cache="only")
    assert not (tmp_path / "empty").exists()
    with pytest.raises(SpecError, match="cache must be"):
        run_many(tasks[:1], tmp_path, cache="sometimes")


def test_cli_cached_only_exits_2_naming_the_missing_runs(tmp_path, capsys, executed):
    argv = ["verify", "taylor_green", "--nx", "16,24", "--t-end", str(T_END),
            "--out", str(tmp_path), "--json", "--quiet"]
    run_many([(spec(16), "numba")], tmp_path)
    assert main(argv + ["--cached-only"]) == 2
    out, err = capsys.readouterr()
    assert len(executed) == 1 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert "--cached-only: 1 of 2 runs" in err and "standard dp=" in err
    run_many([(spec(24), "numba")], tmp_path)
    assert main(argv + ["--cached-only"]) == 0
    assert len(executed) == 2
    assert [r["cached"] for r in json.loads(capsys.readouterr().out)["runs"]] == [True, True]
    # the two cache options exclude each other
    assert main(argv + ["--cached-only", "--no-cache"]) == 2
    assert "not allowed with" in capsys.readouterr().err


def test_compare_cached_only_tabulates_the_stored_part_of_a_sweep(tmp_path, capsys, executed):
    """--cached-only on a sweep still going: the stored runs are tabulated, their order
    fitted over the stored resolutions, the rest listed as not stored; nothing runs, and
    the partial table is its own file; with nothing stored it is the one-line error."""
    from harness.comparison import NOT_STORED, compare
    from harness.errors import MissingRunsError

    kw = dict(nx=[16, 24, 32], t_end=T_END, out=tmp_path, plots=False)
    with pytest.raises(MissingRunsError):
        compare("taylor_green", "standard,corrected", cache="only", **kw)
    done = compare("taylor_green", "standard", nx=[16, 24], t_end=T_END, out=tmp_path,
                   plots=False)
    ran = len(executed)
    part = compare("taylor_green", "standard,corrected", cache="only", **kw)
    assert len(executed) == ran == 2
    st = part.dataset["status"].sel(backend="numba")
    assert list(st.sel(variant="standard").values) == ["ok", "ok", NOT_STORED]
    assert set(st.sel(variant="corrected").values) == {NOT_STORED}
    # the order over the two stored resolutions is the finished comparison's
    for n in ("l1_u", "l1_p"):
        got = float(part.dataset["order"].sel(backend="numba", variant="standard", metric=n))
        want = float(done.dataset["order"].sel(backend="numba", variant="standard", metric=n))
        assert got == pytest.approx(want, rel=1e-12)
    assert part.not_stored == ["numba standard at dp=" + f"{part.dataset['dp'].values[2]:g}",
                               "numba corrected at dp=" + ",".join(
                                   f"{d:g}" for d in sorted(part.dataset["dp"].values,
                                                            reverse=True))]
    assert "## Not stored yet (4 of 6 runs" in part.table
    assert part.path != done.path and done.path.is_file()
    # the CLI: the table on stdout, one stderr line naming what is missing, exit 0
    rc = main(["compare", "taylor_green", "--variants", "standard,corrected", "--nx",
               "16,24,32", "--t-end", str(T_END), "--out", str(tmp_path), "--cached-only",
               "--no-plots", "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 0 and len(executed) == 2
    assert "not_stored" in out and "--cached-only: tabulated the stored runs" in err


@pytest.mark.parametrize("opt", [["--jobs", "0"], ["--jobs", "two"]])
def test_bad_jobs_exits_2_with_one_line(tmp_path, capsys, opt):
    rc = main(["verify", "taylor_green", "--nx", "16,24", "--out", str(tmp_path / "o"), *opt])
    out, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--jobs" in err
    assert not (tmp_path / "o").exists()


def test_run_key_identity():
    s = spec(16)
    k = run_key(s, "numba")
    assert k == run_key(make_spec("taylor_green", "standard", nx=16, t_end=T_END), "numba")
    assert k.id != run_key(s, "numba", source="abc").id
    assert k.id != RunKey(k.spec_hash, k.backend, k.backend_version, "9.9").id
    assert len(runcache.source_fingerprint()) == 16


# --------------------------------------------------------------------------
# the source fingerprint: the code that produces results, listed
# --------------------------------------------------------------------------

#: harness modules that only orchestrate or present results (everything else in
#: harness/ must be listed in runcache.RESULT_SOURCES)
NOT_RESULT_SOURCES = {
    "harness/__init__.py", "harness/api.py", "harness/atomic.py", "harness/backend_choice.py",
    "harness/cli.py",
    "harness/cli_types.py", "harness/comparison.py", "harness/console.py",
    "harness/crosscheck.py", "harness/errors.py", "harness/executor.py",
    "harness/figures.py", "harness/hostprobe.py", "harness/perf.py", "harness/plugins.py",
    "harness/provenance.py",
    "harness/registry.py", "harness/runcache.py", "harness/schema.py", "harness/study.py",
    "harness/sweep.py",
}
NOT_RESULT_FOLDERS = ("harness/nightly/", "harness/report/")


def test_every_harness_module_is_classified_for_the_fingerprint():
    root = Path(runcache.__file__).resolve().parent
    listed = {name for name, _ in runcache.result_source_files()}
    for f in sorted(root.rglob("*.py")):
        name = f.relative_to(root.parent).as_posix()
        if name in NOT_RESULT_SOURCES or name.startswith(NOT_RESULT_FOLDERS):
            assert name not in listed, f"{name} only presents results but is fingerprinted"
        else:
            assert name in listed, (f"{name}: add it to runcache.RESULT_SOURCES when a change "
                                    "to it can change a run's result, else to "
                                    "NOT_RESULT_SOURCES here")
    # every entry of the list names something that exists
    for entry in runcache.RESULT_SOURCES:
        assert runcache.result_source_files([entry]), f"{entry} matches no file"
    assert {"harness/runner.py", "harness/spec.py", "harness/cases/base.py",
            "backends/numba_ref/solver.py", "references/taylor_green.py"} <= listed


def _fake_packages(root: Path) -> None:
    files = {
        "harness/__init__.py": "", "harness/spec.py": "SPEC = 1\n",
        "harness/runner.py": "RUN = 1\n", "harness/cli.py": "CLI = 1\n",
        "harness/cases/__init__.py": "", "harness/cases/base.py": "CASE = 1\n",
        "harness/report/__init__.py": "", "harness/report/render.py": "HTML = 1\n",
        "harness/nightly/night.py": "NIGHT = 1\n",
        "backends/__init__.py": "", "backends/numba_ref/solver.py": "STEP = 1\n",
        "references/__init__.py": "", "references/taylor_green.py": "TG = 1\n",
    }
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)


def test_a_report_edit_keeps_the_fingerprint_and_a_backend_edit_changes_it(
        tmp_path, monkeypatch):
    _fake_packages(tmp_path)
    monkeypatch.setattr(runcache, "_package_dir", lambda name: tmp_path / name)
    names = [n for n, _ in runcache.result_source_files()]
    assert "backends/numba_ref/solver.py" in names and "harness/cases/base.py" in names
    assert not [n for n in names if n.startswith(("harness/report/", "harness/nightly/"))]
    before = runcache.source_fingerprint()
    for presentation in ("harness/report/render.py", "harness/nightly/night.py",
                         "harness/cli.py"):
        (tmp_path / presentation).write_text("EDITED = 2\n")
    (tmp_path / "harness/report/sections.py").write_text("NEW = 1\n")  # a new report module
    assert runcache.source_fingerprint() == before
    seen = [before]
    for changed in ("backends/numba_ref/solver.py", "harness/cases/base.py",
                    "harness/spec.py", "references/stokes.py"):  # the last one is new
        (tmp_path / changed).write_text("CHANGED = 1\n")
        seen.append(runcache.source_fingerprint())
        assert len(set(seen)) == len(seen), f"editing {changed} kept the fingerprint"

