"""The shared time loop (backends.driver) on a toy solver: no numba, milliseconds.

The toy moves its particles at constant velocity with a fixed stability step, so
every time the loop stops at is known: output times, probe samples, max_steps, a
resume from any checkpoint, a time-step collapse, a divergence.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from backends.driver import Diverged, TimeLoop
from harness.checkpoint import Checkpointer


class Toy(TimeLoop):
    counters = ("calls",)

    def __init__(self, pb, dt=0.03, x_max=math.inf):
        self.pb, self.progress = pb, None
        self.dt, self.x_max = dt, x_max
        self.x = np.linspace(0.0, 1.0, pb.n)
        self.u = np.ones(pb.n)
        self.t, self.steps, self.dt_min, self.dt_max, self.dt_free = 0.0, 0, math.inf, 0.0, dt
        self.stats = {"wall_eq18": 0, "wall_extrapolated": 0, "free_surface": 0,
                      "evaluations": 0}
        self.times = {"forces": 0.0}
        self.calls = 0

    def step(self, dt_limit):
        self.calls += 1
        self.dt_free = self.dt
        dt = min(self.dt, dt_limit)
        self.x = self.x + self.u * dt
        self.t += dt
        self.steps += 1
        self.dt_min, self.dt_max = min(self.dt_min, dt), max(self.dt_max, dt)
        self.times["forces"] += 1.0
        return dt

    def check(self, t):
        if self.x.max() > self.x_max:
            raise Diverged(t, "too far")

    def host_fields(self):
        zero = np.zeros_like(self.x)
        return {"x": self.x.copy(), "z": zero, "u": self.u.copy(), "w": zero, "rho": zero + 1}

    def load_fields(self, fields):
        self.x, self.u = fields["x"].copy(), fields["u"].copy()

    def snapshot(self):
        return {**self.host_fields(), "p": np.zeros_like(self.x)}

    def sample_probes(self):
        return (self.x[:1].copy(), self.u[:1].copy(), np.full(1, np.nan), np.zeros(1, np.int8))

    def phase_times(self):
        return dict(self.times)

    def load_phase_times(self, d):
        self.times = dict(d)

    def extra_attrs(self):
        return {"calls": self.calls}


def _problem(t_end=1.0, output_times=(0.0, 0.5, 1.0), max_steps=0, interval=0.25):
    spec = SimpleNamespace(t_end=t_end, output_times=output_times,
                           scheme_params={"max_steps": max_steps})
    return SimpleNamespace(spec=spec, n=4, kind=np.zeros(4, np.int8), probe_interval=interval,
                           probes=np.zeros((1, 2)), eta_probes=np.zeros(0), resume=None,
                           checkpoint=None)


def test_steps_land_on_output_and_probe_times():
    ds = Toy(_problem()).run()
    assert ds.attrs["status"] == "ok" and ds.attrs["t_reached"] == 1.0
    np.testing.assert_array_equal(ds["snapshot_time"].values, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(ds["time"].values, [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(ds["probe_u"].values[:, 0], ds["time"].values, atol=1e-12)
    assert "probe_eta" not in ds and ds["probe_flag"].dtype == np.int8
    assert ds.attrs["steps"] == ds.attrs["calls"] == 4 * 9  # 0.25 = 8 x 0.03 + 0.01
    assert ds.attrs["dt_min"] == pytest.approx(0.01) and ds.attrs["dt_max"] == 0.03
    assert ds.attrs["time_forces"] == ds.attrs["steps"]


def test_output_times_on_the_probe_grid_do_not_change_the_steps():
    # 3 x 0.1 = 0.30000000000000004 and 7 x 0.1 = 0.7000000000000001 are an ulp off the
    # decimal output times 0.3 and 0.7: a step must land on the sample's value either
    # way, or a run with snapshots would take different steps from one without
    plain = Toy(_problem(output_times=(0.0, 1.0), interval=0.1)).run()
    snaps = Toy(_problem(output_times=(0.0, 0.3, 0.6, 0.7, 1.0), interval=0.1)).run()
    assert 3 * 0.1 != 0.3 and 7 * 0.1 != 0.7  # the premise of the test
    assert snaps.attrs["steps"] == plain.attrs["steps"]
    np.testing.assert_array_equal(snaps["probe_u"].values, plain["probe_u"].values)
    np.testing.assert_array_equal(snaps["time"].values, plain["time"].values)
    np.testing.assert_array_equal(snaps["snapshot_time"].values, [0.0, 0.3, 0.6, 0.7, 1.0])
    np.testing.assert_array_equal(snaps["x"].values[-1], plain["x"].values[-1])


def test_a_run_resumed_from_any_checkpoint_equals_the_straight_run():
    straight = Toy(_problem()).run()
    states = []
    pb = _problem()
    pb.checkpoint = Checkpointer(states.append, every=0.0)  # after every step
    Toy(pb).run()
    assert [s.steps for s in states] == list(range(1, straight.attrs["steps"] + 1))
    for st in (states[0], states[8], states[20]):
        pb = _problem()
        pb.resume = st
        again = Toy(pb).run()
        for k in ("x", "u", "probe_u", "snapshot_time", "time"):
            np.testing.assert_array_equal(again[k].values, straight[k].values, err_msg=k)
        for k in ("steps", "t_reached", "dt_min", "dt_max", "calls", "time_forces"):
            assert again.attrs[k] == straight.attrs[k], k
        assert again.attrs["resumed_steps"] == st.steps


def test_max_steps_ends_with_a_snapshot_of_the_state_reached():
    ds = Toy(_problem(max_steps=5)).run()
    assert ds.attrs["status"] == "ok" and ds.attrs["steps"] == 5
    assert ds.attrs["reason"].startswith("stopped by max_steps = 5")
    np.testing.assert_allclose(ds["snapshot_time"].values, [0.0, 0.15])


def test_a_collapsed_time_step_and_a_failed_check_end_the_run_as_diverged():
    ds = Toy(_problem(), dt=1e-12).run()
    assert ds.attrs["status"] == "diverged" and ds.attrs["steps"] == 1
    assert ds.attrs["reason"] == "time step collapsed to 1e-12 s"
    ds = Toy(_problem(), x_max=1.1).run()
    assert ds.attrs["status"] == "diverged" and ds.attrs["reason"] == "too far"
    assert ds.attrs["diverged_time"] == pytest.approx(0.12)
    assert ds["diverged_x"].values.max() > 1.1 >= ds["x"].values.max()


def test_ctrl_c_saves_the_state_reached_and_stops():
    saved = []
    pb = _problem()
    pb.checkpoint = Checkpointer(saved.append, every=1e9)
    sim = Toy(pb)
    real = sim.step

    def step(dt_limit):
        if sim.steps == 7:
            raise KeyboardInterrupt
        return real(dt_limit)

    sim.step = step
    with pytest.raises(KeyboardInterrupt):
        sim.run()
    (st,) = saved
    assert st.steps == 7 and st.stats["calls"] == 7 and len(st.probe_samples) == 1
