"""The host probe (harness.hostprobe) and what perf keeps of it with each point."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from harness import hostprobe
from harness.hostprobe import STREAM_BYTES, HostState, measure
from harness.perf import HOST_VARIABLES, _probe_threads, perf
from tests.helpers import GENERIC_LOOPS


def test_the_state_is_the_ratio_of_the_two_counts_times():
    h = HostState(2, compute_one=4e-3, compute_many=2.5e-3, stream_one=2e-3, stream_many=1e-3)
    assert h.compute_ratio == pytest.approx(1.6)
    assert h.stream_ratio == pytest.approx(2.0)
    assert h.stream_bandwidth == pytest.approx(STREAM_BYTES / 2e-3)
    nan = HostState(2, *(math.nan,) * 4)
    assert math.isnan(nan.compute_ratio) and math.isnan(nan.stream_bandwidth)


def test_measure_times_both_loops_or_says_it_cannot():
    h = measure(1, rounds=1)
    assert h.threads == 1
    for v in (h.compute_one, h.compute_many, h.stream_one, h.stream_many):
        assert 0.0 < v < 1.0
    assert h.stream_bandwidth == pytest.approx(STREAM_BYTES / h.stream_one)
    # more threads than numba has: not timed, and numba's thread count is left alone
    before = numba.get_num_threads()
    too_many = measure(numba.config.NUMBA_NUM_THREADS + 1)
    assert math.isnan(too_many.compute_ratio) and math.isnan(too_many.stream_ratio)
    assert numba.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        measure(0)
    with pytest.raises(ValueError, match="rounds"):
        measure(1, rounds=0)


def test_measure_leaves_numbas_thread_count_as_it_was():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    numba.set_num_threads(1)
    try:
        h = measure(2, rounds=1)
        assert numba.get_num_threads() == 1
        assert h.compute_ratio > 0.0 and h.stream_ratio > 0.0
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def test_probe_threads_is_the_largest_count_within_numbas():
    cap = numba.config.NUMBA_NUM_THREADS
    assert _probe_threads([0]) == min(2, cap)
    assert _probe_threads([1, 2]) == min(2, cap)
    assert _probe_threads([1, cap + 3]) == cap


def test_perf_keeps_the_probe_of_the_round_of_each_kept_run(tmp_path, monkeypatch):
    """Each point carries the host state measured before the round its fastest run came
    from: with a probe that reports its round, every timed point's values are one of the
    rounds', the file records them, and a skipped point has none."""
    states = iter([HostState(2, 2.0, 1.0, 2.0, 1.6), HostState(2, 2.0, 1.25, 4.0, 4.0)])
    seen = []

    def fake(threads, rounds=7):
        seen.append(threads)
        return next(states)

    monkeypatch.setattr(hostprobe, "measure", fake)
    res = perf("taylor_green", "numba", "8", steps=2, params=GENERIC_LOOPS, out=tmp_path,
               repeat=2, threads=[1, 2], plots=False)
    ds = res.dataset
    assert seen == [_probe_threads([1, 2])] * 2  # once before each round
    assert set(HOST_VARIABLES) <= set(ds.data_vars)
    ok = ds["status"].values == "ok"
    skipped = ds["status"].values == "skipped"  # numba does not honour threads=2
    assert ok.any() and skipped.any()
    c = ds["host_compute_scaling"].values
    bw = ds["host_stream_bandwidth"].values
    rounds = [(2.0, STREAM_BYTES / 2.0), (1.6, STREAM_BYTES / 4.0)]
    for cc, b in zip(c[ok], bw[ok]):  # the compute ratio and bandwidth of one round
        assert any(cc == pytest.approx(r[0]) and b == pytest.approx(r[1]) for r in rounds)
    assert np.isnan(c[skipped]).all()
    assert ds.attrs["host_probe_threads"] == _probe_threads([1, 2])
    assert "host x" in res.table
