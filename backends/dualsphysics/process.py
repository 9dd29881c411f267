"""Running GenCase and the solver as child processes.

Each tool runs in its own session (its own process group), its output goes line by
line to a log file in the working directory and to an optional callback (the
solver's PART lines become ``problem.progress`` calls). The solver's C stdio buffers
a pipe, so the command is prefixed with ``stdbuf -oL`` where that exists (else the
lines arrive in bursts; the result is the same).

Ctrl-C and SIGTERM: the harness turns SIGTERM into KeyboardInterrupt; outside the
harness (a plain script) :func:`sigterm_as_interrupt` does the same for the time of
a run. On either, the child's process group gets SIGTERM, then SIGKILL after a grace
period, and the exception goes on to the caller, which keeps the working directory
and returns nothing (no half-written result).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

GRACE_S = 5.0


class ToolError(RuntimeError):
    """A tool ended with a non-zero exit status; the message holds the log's tail."""

    def __init__(self, message: str, returncode: int, log: Path | None = None):
        super().__init__(message)
        self.returncode = returncode
        self.log = log


def line_buffered(cmd: Sequence[str]) -> list[str]:
    """``cmd`` behind ``stdbuf -oL`` where available (line-buffered stdout)."""
    stdbuf = shutil.which("stdbuf")
    return [stdbuf, "-oL", "-eL", *cmd] if stdbuf else list(cmd)


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM to the child's own process group, SIGKILL after GRACE_S."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(GRACE_S)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run_tool(cmd: Sequence[str], cwd: str | Path, log_path: str | Path,
             env: Mapping[str, str] | None = None,
             on_line: Callable[[str], None] | None = None) -> int:
    """Run ``cmd`` in ``cwd``, its output to ``log_path`` (and ``on_line``); returns the
    exit status. Any exception in the caller's thread (KeyboardInterrupt included)
    stops the child first."""
    with open(log_path, "w", encoding="utf-8", errors="replace") as log:
        proc = subprocess.Popen(
            list(cmd), cwd=str(cwd), env=dict(env) if env is not None else None,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, errors="replace", bufsize=1, start_new_session=True)
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                log.write(line)
                if on_line is not None:
                    on_line(line.rstrip("\n"))
            return proc.wait()
        except BaseException:
            _stop(proc)
            raise
        finally:
            if proc.stdout is not None:
                proc.stdout.close()
            if proc.poll() is None:
                _stop(proc)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def sigterm_as_interrupt():
    """While inside: SIGTERM raises KeyboardInterrupt, if SIGTERM still has its
    default action and this is the main thread (the harness's CLI and pool workers
    install their own handlers, which are left alone)."""
    installed = False
    if threading.current_thread() is threading.main_thread():
        try:
            installed = signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
            if installed:
                signal.signal(signal.SIGTERM, _raise_interrupt)
        except (ValueError, OSError):  # not the main interpreter
            installed = False
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def tail(path: str | Path, lines: int = 15) -> str:
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


class Stopwatch:
    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0
