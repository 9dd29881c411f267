"""Interruptions and concurrency: a burst of Ctrl-Cs keeps the checkpoint, two sweeps
into one folder compute each run once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import xarray as xr

from harness import checkpoint
from harness.resolve import make_spec
from harness.runcache import RunLock, run_key

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "NUMBA_NUM_THREADS": "1"}


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "harness.cli", *argv]


def test_a_burst_of_ctrl_c_keeps_the_checkpoint_and_the_run_resumes(tmp_path):
    """Five SIGINTs 2 ms apart while the run steps: the first stops it, the others
    arrive while its checkpoint is written and must not cut that save."""
    out = tmp_path / "runs"
    argv = _cli("run", "taylor_green", "--nx", "40", "--t-end", "5", "--out", str(out),
                "--quiet")
    proc = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        # imports and the numba cache take 4-6 s of CPU: past 9 s it is in its step loop
        while proc.poll() is None and time.monotonic() < deadline:
            if _cpu_seconds(proc.pid) >= 9.0:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        for _ in range(5):
            proc.send_signal(signal.SIGINT)
            time.sleep(0.002)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        err = proc.stderr.read().decode()
        proc.stderr.close()
    assert rc == 130, err
    assert "Traceback" not in err, err
    ckpts = sorted(out.glob("*.ckpt.nc"))
    assert len(ckpts) == 1, err
    ckpt = ckpts[0]
    st = checkpoint.read(ckpt).state
    assert 0.0 < st.t < 5.0 and st.steps > 0
    assert not list(out.glob(".*.tmp")), "a half-written temporary file was left"
    # continue it (to a little later than where it stopped, so the test stays short)
    t_more = st.t + 0.01
    done = subprocess.run(_cli("run", "taylor_green", "--nx", "40", "--t-end", f"{t_more!r}",
                               "--out", str(out), "--quiet", "--resume-from", str(ckpt)),
                          cwd=ROOT, env=ENV, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    run_file = Path(done.stdout.decode().split("run file:")[1].split()[0])
    with xr.open_dataset(run_file) as ds:
        assert float(ds.attrs["resumed_at"]) == pytest.approx(st.t, rel=0, abs=1e-12)
        assert float(ds.attrs["resumed_at"]) > 0
        assert int(ds.attrs["steps"]) > st.steps


def test_stop_guard_holds_signals_while_saving_and_restores_the_handlers():
    """In-process: the first SIGINT raises, the later ones during the save are only
    recorded, and the handler in place before comes back afterwards."""
    before = signal.getsignal(signal.SIGINT)
    saved = []
    with pytest.raises(KeyboardInterrupt):
        with checkpoint.StopGuard() as guard:
            try:
                signal.raise_signal(signal.SIGINT)
                time.sleep(1)  # not reached
            except KeyboardInterrupt:
                with guard.holding():
                    for _ in range(3):
                        signal.raise_signal(signal.SIGINT)
                    saved.append(True)
                raise
    assert saved == [True] and guard.pending == [signal.SIGINT] * 3
    assert signal.getsignal(signal.SIGINT) is before
    # a periodic save: a Ctrl-C pressed during it stops the run right after it
    with checkpoint.StopGuard() as guard:
        with guard.holding():
            signal.raise_signal(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            guard.deliver_pending()


def test_run_lock_is_exclusive_and_released_by_a_dead_holder(tmp_path):
    key = run_key(make_spec("taylor_green", nx=16, t_end=0.1), "numba")
    a, b = RunLock(tmp_path, key), RunLock(tmp_path, key)
    assert a.acquire() and not b.acquire()
    assert a.holder().endswith(str(os.getpid()))
    a.release()
    assert b.acquire()
    b.release()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from harness.runcache import RunLock, run_key;"
         "from harness.resolve import make_spec;"
         "k = run_key(make_spec('taylor_green', nx=16, t_end=0.1), 'numba');"
         f"l = RunLock({str(tmp_path)!r}, k); assert l.acquire(); print('held', flush=True);"
         "time.sleep(60)"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == b"held"
        assert not a.acquire()
        got = []
        waiter = threading.Thread(target=lambda: got.append(a.acquire(blocking=True)))
        waiter.start()
        time.sleep(0.2)
        assert not got
        holder.kill()  # a crashed holder: the kernel drops its lock
        waiter.join(timeout=10)
        assert got == [True]
    finally:
        a.release()
        if holder.poll() is None:
            holder.kill()
        holder.wait(timeout=10)
        holder.stdout.close()


def test_two_sweeps_into_one_folder_compute_each_run_once(tmp_path):
    out = tmp_path / "same"
    argv = _cli("verify", "taylor_green", "--nx", "16,24", "--t-end", "0.3", "--out", str(out),
                "--quiet", "--json")
    procs = [subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE) for _ in range(2)]
    outs = []
    for p in procs:
        so, se = p.communicate(timeout=300)
        assert p.returncode == 0, se.decode()
        outs.append((json.loads(so.decode().strip().splitlines()[-1]), se.decode()))
    (a, _), (b, _) = outs
    assert len(a["runs"]) == len(b["runs"]) == 2
    pids = {str(p.pid) for p in procs}
    for ra, rb in zip(a["runs"], b["runs"]):
        assert ra["run_file"] == rb["run_file"]
        # computed by exactly one of the two, loaded from the cache by the other
        assert sorted([ra["cached"], rb["cached"]]) == [False, True], outs
        with xr.open_dataset(ra["run_file"]) as ds:
            assert ds.attrs["computed_by"].split()[-1] in pids
        norms = {k: v for k, v in ra.items() if k.startswith(("l1", "l2", "linf"))}
        assert norms and norms == {k: rb[k] for k in norms}
    assert a["orders"] == b["orders"]
    assert len(list(out.glob("*.nc"))) >= 2
