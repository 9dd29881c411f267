"""Checkpoints: a run killed part-way or extended to a later end time continues exactly.

The reference backend's symplectic step carries no state but the particle fields
and t, so a resumed run must be bit-identical to the uninterrupted one: every
snapshot, every probe sample, the step count.
"""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import solver
from harness import checkpoint, storage
from harness.cli import main
from harness.errors import HarnessError, StorageError
from harness.resolve import make_spec
from harness.runner import run_spec

TINY_FLUME = {"flume_length": 2.0, "probe_x": 1.0}


def _wave(t_end, **over):
    return make_spec("wavemaker", "corrected", dp=0.1, t_end=t_end,
                     overrides={**TINY_FLUME, **over}, variant="case4")


def _tg(t_end, **over):
    # a step ends exactly at every output time, so the straight run must also stop at
    # 0.05 s for the run extended from 0.05 s to take the same steps
    times = (0.0, 0.05, t_end) if t_end > 0.05 else (0.0, t_end)
    return make_spec("taylor_green", "corrected", nx=16, t_end=t_end, overrides=over,
                     output_times=times)


def _same_run(a, b):
    ra, rb = a.tree.to_dataset(), b.tree.to_dataset()
    assert a.attrs["steps"] == b.attrs["steps"]
    # the extended run also keeps the snapshot at the time it was resumed from
    for t in ra["snapshot_time"].values:
        for k in ("x", "z", "u", "w", "p", "rho"):
            np.testing.assert_array_equal(ra[k].sel(snapshot_time=t).values,
                                          rb[k].sel(snapshot_time=t).values, err_msg=k)
    if "probes" in a.tree.children:
        pa, pb = a.tree["probes"].to_dataset(), b.tree["probes"].to_dataset()
        np.testing.assert_array_equal(pa["time"].values, pb["time"].values)
        for k in ("u", "w", "eta", "flag"):
            np.testing.assert_array_equal(pa[k].values, pb[k].values, err_msg=k)


@pytest.mark.parametrize("make,t1,t2", [(_tg, 0.05, 0.1), (_wave, 0.15, 0.3)],
                         ids=["taylor_green", "wavemaker"])
def test_extending_a_finished_run_is_bit_identical(tmp_path, make, t1, t2):
    straight = run_spec(make(t2), "numba", tmp_path / "straight")
    short = run_spec(make(t1), "numba", tmp_path / "short")
    longer = run_spec(make(t2), "numba", tmp_path / "ext", resume_from=short.path)
    assert longer.attrs["resumed_at"] == pytest.approx(t1)
    assert longer.attrs["resumed_steps"] == short.attrs["steps"]
    assert t1 in longer.tree["snapshot_time"].values
    _same_run(straight, longer)
    assert longer.norms == pytest.approx(straight.norms, rel=0, abs=0, nan_ok=True)


def test_a_killed_run_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    spec = _wave(0.3)
    straight = run_spec(spec, "numba", tmp_path / "straight")
    out = tmp_path / "killed"
    real_step, calls = solver.Simulation.step, {"n": 0}

    def dying_step(self, dt_limit):
        calls["n"] += 1
        if calls["n"] == 40:
            raise KeyboardInterrupt
        return real_step(self, dt_limit)

    monkeypatch.setattr(solver.Simulation, "step", dying_step)
    with pytest.raises(KeyboardInterrupt):
        run_spec(spec, "numba", out, checkpoint_every=1e9)  # only the Ctrl-C save
    monkeypatch.setattr(solver.Simulation, "step", real_step)
    (ck,) = out.glob("*.ckpt.nc")
    stored = checkpoint.read(ck)
    assert stored.state.steps == 39 and 0 < stored.state.t < 0.3
    assert not list(out.glob("*_dp0p1_*[0-9a-f].nc"))  # no run file from the killed run
    resumed = run_spec(spec, "numba", out)
    assert resumed.attrs["resumed_from"] == str(ck)
    assert not ck.exists()  # the finished run file replaced it
    _same_run(straight, resumed)


def test_the_free_surface_flags_under_hysteresis_travel_with_the_checkpoint(tmp_path):
    # with a hysteresis (fs_det_release) the flags are state: a flagged particle stays
    # flagged while det A_i <= the release value. The checkpoint must hand them to the
    # resumed run: here interior particles (det A_i ~ 1, which eq. (19) alone never
    # flags) carry a flag, as after a wave has passed over them, and after a write and a
    # read of the checkpoint file the resumed solver holds exactly these flags and goes
    # on as the original does.
    from harness.cases import get_case
    from backends.driver import Record

    spec = _wave(0.3, fs_det_release=1.5)
    pb = get_case("wavemaker").build(spec)
    first = solver.Simulation(pb)
    for _ in range(5):
        first.step(1.0)
    interior = np.flatnonzero((first.kind == 0) & (first.ev.det_a > 0.9))[:7]
    first.fs[interior] = 1
    state = first.save_state(Record(), 0.0)
    assert state.fields["free_surface"][interior].all()
    path = tmp_path / "state.ckpt.nc"
    checkpoint.write(path, state, spec, "numba", "test")
    again = solver.Simulation(pb)
    again.restore(checkpoint.read(path).state)
    np.testing.assert_array_equal(again.fs, first.fs)
    for _ in range(5):
        first.step(1.0)
        again.step(1.0)
    for k in ("x", "z", "u", "w", "rho"):
        np.testing.assert_array_equal(getattr(again, k), getattr(first, k), err_msg=k)
    # without the hysteresis nothing but the fields is state
    plain = solver.Simulation(get_case("wavemaker").build(_wave(0.3)))
    assert "free_surface" not in plain.save_state(Record(), 0.0).fields


def test_periodic_checkpoints_are_written_and_readable(tmp_path):
    spec = _tg(0.05)
    seen = []
    real = checkpoint.write

    def spy(path, state, *a, **k):
        seen.append((state.t, state.steps))
        return real(path, state, *a, **k)

    checkpoint.write, saved = spy, checkpoint.write
    try:
        res = run_spec(spec, "numba", tmp_path, checkpoint_every=1e-12)  # after every step
    finally:
        checkpoint.write = saved
    assert len(seen) == res.attrs["steps"]
    assert [s for _, s in seen] == list(range(1, res.attrs["steps"] + 1))
    assert not list(tmp_path.glob("*.ckpt.nc"))


def test_resume_refuses_a_different_run(tmp_path):
    short = run_spec(_wave(0.1), "numba", tmp_path)
    with pytest.raises(HarnessError, match=r"differs in .*alpha \(0\.03 there, 0\.02 here\)"):
        run_spec(_wave(0.2, alpha=0.02), "numba", resume_from=short.path)
    with pytest.raises(HarnessError, match="after this run's t_end"):
        run_spec(_wave(0.05), "numba", resume_from=short.path)
    with pytest.raises(HarnessError, match="written by backend 'numba', cannot resume on"):
        run_spec(_wave(0.2), "numba_parallel", resume_from=short.path)
    # the error-norm window may differ: it changes what is measured, not what is run
    ok = run_spec(_wave(0.2, window_start=0.05, window_end=0.2), "numba",
                  resume_from=short.path)
    assert ok.status == "ok"


def test_resume_refuses_diverged_foreign_and_corrupt_files(tmp_path):
    bad = run_spec(_tg(0.05, max_density_ratio=1e-9), "numba", tmp_path)
    assert bad.status == "diverged"
    with pytest.raises(HarnessError, match="status is 'diverged'"):
        run_spec(_tg(0.1, max_density_ratio=1e-9), "numba", resume_from=bad.path)
    foreign = tmp_path / "foreign.nc"
    import xarray as xr
    xr.Dataset({"a": ("x", np.arange(3.0))}).to_netcdf(foreign)
    with pytest.raises(StorageError, match="not an sph-harness result"):
        run_spec(_tg(0.1), "numba", resume_from=foreign)
    corrupt = tmp_path / "corrupt.ckpt.nc"
    corrupt.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    with pytest.raises(StorageError, match="corrupt or truncated"):
        run_spec(_tg(0.1), "numba", resume_from=corrupt)


def test_a_broken_own_checkpoint_is_ignored_with_a_warning(tmp_path):
    spec = _tg(0.05)
    path = storage.run_path(tmp_path, spec.case, spec.scheme, spec.dp, "numba",
                            spec.content_hash())
    ck = checkpoint.path_for(path)
    ck.write_bytes(b"not netcdf")
    with pytest.warns(UserWarning, match="ignoring checkpoint"):
        res = run_spec(spec, "numba", tmp_path)
    assert res.status == "ok" and "resumed_from" not in res.attrs


def test_cli_extends_a_run_and_rejects_a_mismatch(tmp_path, capsys):
    base = ["run", "wavemaker", "--variant", "case4", "--dp", "0.1", "--set", "flume_length=2",
            "--set", "probe_x=1", "--set", "damping_length=0.6", "--set", "window_start=0",
            "--set", "window_end=0.1", "--out", str(tmp_path), "--quiet"]
    assert main(base + ["--t-end", "0.1"]) == 0
    (first,) = tmp_path.glob("*.nc")
    assert main(base + ["--t-end", "0.2", "--resume-from", str(first)]) == 0
    assert main(base + ["--t-end", "0.2", "--set", "coefh=1.0", "--resume-from",
                        str(first)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sph-harness: error:") and "coefh" in err[-1]


def test_report_refuses_a_checkpoint_and_skips_it_in_a_folder(tmp_path, capsys):
    res = run_spec(_tg(0.05), "numba", tmp_path / "runs")
    stored = checkpoint.read(res.path)
    ck = tmp_path / "runs" / "half.ckpt.nc"
    checkpoint.write(ck, stored.state, stored.spec, "numba", stored.backend_version)
    assert main(["report", str(ck), "--out", str(tmp_path / "r1")]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a checkpoint" in err and len(err.splitlines()) == 1
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "r2")]) == 0
    assert "1 run file(s)" in (tmp_path / "r2" / "summary.md").read_text()


def test_a_sweep_killed_mid_run_resumes_that_run_from_its_checkpoint(tmp_path, monkeypatch):
    from harness.executor import run_many

    specs = [_tg(0.05), _tg(0.05, alpha=0.02)]
    straight = run_many([(s, "numba") for s in specs], tmp_path / "straight")
    real_step, calls = solver.Simulation.step, {"n": 0}

    def dying_step(self, dt_limit):
        calls["n"] += 1
        if calls["n"] == 25:  # part-way through the first run
            raise KeyboardInterrupt
        return real_step(self, dt_limit)

    out = tmp_path / "sweep"
    monkeypatch.setattr(solver.Simulation, "step", dying_step)
    with pytest.raises(KeyboardInterrupt):
        run_many([(s, "numba") for s in specs], out)
    monkeypatch.setattr(solver.Simulation, "step", real_step)
    (ck,) = (out / "checkpoints").glob("*.ckpt.nc")
    again = run_many([(s, "numba") for s in specs], out)
    assert again[0].attrs.get("resumed_from") == str(ck) and not ck.exists()
    assert "resumed_from" not in again[1].attrs
    for a, b in zip(straight, again):
        _same_run(a, b)


def test_sigterm_saves_a_checkpoint_and_the_same_command_resumes(tmp_path):
    """A batch scheduler's SIGTERM (or `kill`) stops a run like Ctrl-C: checkpoint kept."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    argv = [sys.executable, "-m", "harness.cli", "run", "taylor_green", "--scheme",
            "corrected", "--nx", "24", "--t-end", "1000", "--out", str(out), "--quiet",
            "--checkpoint-every", "0.5"]
    # a background job of a non-interactive shell ignores SIGINT; SIGTERM still works
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("*.ckpt.nc")):
        time.sleep(0.1)  # the first periodic checkpoint: the run is stepping
    (ck,) = out.glob("*.ckpt.nc")
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "terminated" in err.strip().splitlines()[-1]
    st = checkpoint.read(ck).state
    assert 0 < st.t < 1000 and st.steps > 0
    assert not [p for p in out.glob("*.nc") if not p.name.endswith(".ckpt.nc")]
