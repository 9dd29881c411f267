"""The fast-math flavours of the numba loops (``fastmath``, default ``on``): the same
source compiled with LLVM's fast-math flags but nnan and ninf; runs agree with the exact
loops (``fastmath=off``) to round-off, record which they used, and a non-finite state is
still a divergence."""

from __future__ import annotations

import numpy as np
import pytest

from backends.numba_ref import compile as flavours
from backends.numba_ref.solver import Simulation
from harness.cases import get_case
from harness.registry import get_backend
from harness.resolve import make_spec


def test_fast_flavours_are_the_same_source_with_the_fast_flags_and_their_own_names():
    exact, fast = flavours.reference_kernels(), flavours.reference_kernels(True)
    pfast = flavours.parallel_kernels(True)
    assert fast is flavours.reference_kernels(True) and fast is not exact
    flags = flavours.FAST_OPTIONS["fastmath"]
    assert "nnan" not in flags and "ninf" not in flags and {"reassoc", "contract"} <= flags
    for name in ("interact", "compact_table", "moments", "state_health"):
        a, b, c = getattr(exact, name), getattr(fast, name), getattr(pfast, name)
        assert a.py_func.__code__ is b.py_func.__code__ is c.py_func.__code__, name
        assert not a.targetoptions.get("fastmath"), name
        assert b.targetoptions["fastmath"] == c.targetoptions["fastmath"], name
        assert b.targetoptions["error_model"] == "numpy", name
        assert len({a.py_func.__qualname__, b.py_func.__qualname__,
                    c.py_func.__qualname__}) == 3, name
    spec_flags = (True, True, 0, True, 0, 2, 0, False)
    s = fast.specialised("interact", spec_flags)
    assert s.targetoptions["error_model"] == "numpy" and not s.targetoptions.get("parallel")
    assert pfast.specialised("interact", spec_flags).targetoptions["parallel"]
    assert s is not exact.specialised("interact", spec_flags)


def _pair(case, scheme, size, variant=None, steps=20):
    sims = {}
    for mode in ("off", "on"):
        kw = dict(dp=size) if case == "wavemaker" else dict(nx=size)
        spec = make_spec(case, scheme, t_end=1.0, variant=variant,
                         overrides={"fastmath": mode}, **kw)
        sim = Simulation(get_case(case).build(spec))
        for _ in range(steps):
            sim.step(1.0)
        sims[mode] = sim
    return sims["off"], sims["on"]


@pytest.mark.parametrize("case,scheme,size,variant", [
    ("taylor_green", "corrected", 16, None),
    ("wavemaker", None, 0.08, "case4"),
    ("wavemaker", None, 0.08, "SS"),
])
def test_fast_loops_give_the_exact_loops_results_to_round_off(case, scheme, size, variant):
    off, on = _pair(case, scheme, size, variant)
    assert off.k.flavour == "serial" and on.k.flavour == "serial_fast"
    assert on.steps == off.steps and on.t == pytest.approx(off.t, rel=1e-12)
    for f in ("x", "z", "u", "w", "rho"):
        a, b = getattr(off, f), getattr(on, f)
        scale = max(float(np.max(np.abs(a))), 1e-300)
        assert float(np.max(np.abs(a - b))) / scale <= 1e-9, f
    assert np.array_equal(off.fs, on.fs)  # the same free-surface particles


def test_a_run_records_its_flavour_and_a_nan_is_still_a_divergence():
    spec = make_spec("taylor_green", "standard", nx=16, t_end=0.05,
                     overrides={"fastmath": "on"})
    pb = get_case("taylor_green").build(spec)
    ok = get_backend("numba").run(pb)
    assert ok.attrs["status"] == "ok" and ok.attrs["fastmath_loops"] == 1
    pb = get_case("taylor_green").build(spec)
    pb.u[3] = np.nan  # no fast-math flag may assume this away
    bad = get_backend("numba").run(pb)
    assert bad.attrs["status"] == "diverged", bad.attrs.get("reason")
    off = make_spec("taylor_green", "standard", nx=16, t_end=0.05,
                    overrides={"fastmath": "off"})
    assert get_backend("numba").run(get_case("taylor_green").build(off)).attrs[
        "fastmath_loops"] == 0
    # the default is on and hash-neutral: a spec without it is the spec with it at "on"
    plain = make_spec("taylor_green", "standard", nx=16, t_end=0.05)
    assert plain.content_hash() == spec.content_hash() != off.content_hash()
