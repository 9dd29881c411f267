"""The dualsphysics backend's child-process handling, with ordinary shell commands in
place of the engine (no DualSPHysics needed)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from backends.dualsphysics import process


def test_output_goes_to_the_log_and_the_callback(tmp_path):
    lines = []
    rc = process.run_tool(["sh", "-c", "echo one; echo two >&2; exit 3"], tmp_path,
                          tmp_path / "t.log", on_line=lines.append)
    assert rc == 3
    assert sorted(lines) == ["one", "two"]
    assert sorted((tmp_path / "t.log").read_text().split()) == ["one", "two"]
    assert process.tail(tmp_path / "t.log", 1) in ("one", "two")


def test_an_exception_in_the_callback_stops_the_child(tmp_path):
    pidfile = tmp_path / "pid"

    def boom(line):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        process.run_tool(["sh", "-c", f"echo $$ > {pidfile}; echo go; sleep 30"], tmp_path,
                         tmp_path / "t.log", on_line=boom)
    pid = int(pidfile.read_text())
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_sigterm_becomes_an_interrupt_only_where_it_has_its_default():
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals are for the main thread")
    old = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        with pytest.raises(KeyboardInterrupt):
            with process.sigterm_as_interrupt():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1)
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL

        def mine(signum, frame):
            raise RuntimeError("the harness's own handler")
        signal.signal(signal.SIGTERM, mine)
        with process.sigterm_as_interrupt():
            assert signal.getsignal(signal.SIGTERM) is mine  # left alone
    finally:
        signal.signal(signal.SIGTERM, old)


def test_line_buffered_prefix():
    cmd = process.line_buffered(["solver", "case"])
    assert cmd[-2:] == ["solver", "case"]
    assert cmd[0].endswith("stdbuf") or cmd == ["solver", "case"]
