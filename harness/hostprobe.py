"""The state of the host at the time of a measurement: its thread scaling and its memory
bandwidth.

A multi-threaded backend's speed-up over one thread is the code's scaling times what the
machine gives at that moment, and a one-thread throughput is only as good as the memory
bandwidth the neighbours of a shared virtual machine leave. On the 2-core machine this
project is measured on, the kernel reports no steal time, yet for tens of minutes at a
time the same two-thread flume run was 1.1-1.4x instead of 1.9x faster than its one-thread
run, and the one-thread run itself 25-30 % slower: in such a phase a plain streaming loop
over 96 MB took 5.5 ms on one thread against 1.8 ms in a quiet one, while a loop of pure
arithmetic still scaled 1.8-2.0x. Other tenants take memory bandwidth and shared cache,
not cores. A figure measured in such a phase says nothing about the code.

:func:`measure` times two fixed loops on one thread and on ``threads`` threads, in
alternating pairs, the median of each: a compute-bound one (arithmetic on an array in
every core's L2; ``compute_ratio``, about ``threads`` wherever the cores are there) and a
streaming one (``out = a * c + b`` over :data:`STREAM_BYTES` of three arrays, beyond the
last-level cache; ``stream_bandwidth`` on one thread, ``stream_ratio``). ``sph-harness
perf`` measures it before each of its rounds and keeps with each point the values of the
round its kept (fastest) run came from, so that a speed-up or a throughput is read
against what the host allowed when it was measured. Of the three, the one-thread bandwidth
told the quiet phases here from the contended ones (44-54 GB/s against 10-37); the
streaming loop's two-thread ratio moved between 1.2 and 2.2 from one round to the next
within a quiet phase, and the compute ratio stays near ``threads`` unless the cores
themselves are busy (another process on this machine).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["HostState", "measure", "cells", "PROBE_SIZE", "PROBE_ITERATIONS",
           "STREAM_BYTES"]

#: elements of the compute probe's array (16,384 float64: 128 KiB, in every core's L2)
PROBE_SIZE = 16_384
#: arithmetic iterations per element (~3 ms of one core here)
PROBE_ITERATIONS = 32
#: bytes the streaming probe moves per call (two arrays read, one written)
STREAM_BYTES = 96 * 2**20


@dataclass(frozen=True)
class HostState:
    """Median times (s) of the two probe loops on one thread and on ``threads``."""

    threads: int
    compute_one: float
    compute_many: float
    stream_one: float
    stream_many: float

    @staticmethod
    def _ratio(one: float, many: float) -> float:
        return one / many if (many > 0.0 and math.isfinite(one)) else math.nan

    @property
    def compute_ratio(self) -> float:
        """The compute loop's speed-up on ``threads`` threads (NaN if not timed)."""
        return self._ratio(self.compute_one, self.compute_many)

    @property
    def stream_ratio(self) -> float:
        """The streaming loop's speed-up on ``threads`` threads (NaN if not timed)."""
        return self._ratio(self.stream_one, self.stream_many)

    @property
    def stream_bandwidth(self) -> float:
        """Bytes per second the streaming loop moved on one thread (NaN if not timed)."""
        return STREAM_BYTES / self.stream_one if self.stream_one > 0.0 else math.nan


def cells(compute_ratio: float, stream_ratio: float, bandwidth: float,
          missing: str = "-") -> tuple[str, str]:
    """A point's host state as a table shows it: ("compute / stream" speed-ups, one-thread
    GB/s), ``missing`` where a value was not measured (NaN)."""
    ratios = (f"{compute_ratio:.2f} / {stream_ratio:.2f}"
              if math.isfinite(compute_ratio) and math.isfinite(stream_ratio) else missing)
    return ratios, (f"{bandwidth / 1e9:.1f}" if math.isfinite(bandwidth) else missing)


_KERNELS = None


def _kernels():
    """The probe loops, compiled on first use (numba's ``prange``; cached on disk)."""
    global _KERNELS
    if _KERNELS is None:
        from numba import njit, prange

        @njit(parallel=True, cache=True)
        def compute_probe(a, out, iterations):
            for i in prange(a.size):
                s = a[i]
                for k in range(iterations):
                    s = 0.999 * s + 0.001 * math.sqrt(s + k)
                out[i] = s

        @njit(parallel=True, cache=True)
        def stream_probe(a, b, out):
            for i in prange(a.size):
                out[i] = a[i] * 1.0001 + b[i]

        _KERNELS = compute_probe, stream_probe
    return _KERNELS


def measure(threads: int, rounds: int = 7) -> HostState:
    """The host's state now: each probe loop in ``rounds`` pairs of calls (one thread,
    then ``threads``), the median of each count's times, so that one lucky or unlucky
    call does not decide it. NaN times where numba cannot run that many threads."""
    import numba

    threads = int(threads)
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    if int(rounds) < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    if threads > numba.config.NUMBA_NUM_THREADS:
        return HostState(threads, *(math.nan,) * 4)
    compute, stream = _kernels()
    a = np.linspace(1.0, 2.0, PROBE_SIZE)
    out = np.empty_like(a)
    n = STREAM_BYTES // (3 * 8)
    sa, sb, so = np.ones(n), np.ones(n), np.empty(n)
    calls = (lambda: compute(a, out, PROBE_ITERATIONS), lambda: stream(sa, sb, so))
    counts = (1, threads)
    times = [[[] for _ in counts] for _ in calls]
    before = numba.get_num_threads()
    try:
        for call in calls:  # compile (or load) and warm both thread counts
            for t in counts:
                numba.set_num_threads(t)
                call()
        for _ in range(int(rounds)):
            for c, call in enumerate(calls):
                for k, t in enumerate(counts):
                    numba.set_num_threads(t)
                    t0 = time.perf_counter()
                    call()
                    times[c][k].append(time.perf_counter() - t0)
    finally:
        numba.set_num_threads(before)
    med = [float(np.median(v)) for per in times for v in per]
    return HostState(threads, *med)
