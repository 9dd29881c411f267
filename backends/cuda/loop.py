"""The reference's time loop around the CUDA step: output and probe times, snapshots.

:class:`TimeLoop` is the part of :class:`.solver.CudaSimulation` that runs on the
host between steps, as ``Simulation.run`` of ``backends/numba_ref/solver.py``: each
step is clamped to land on the next snapshot time or probe sample (multiples of
``problem.probe_interval``), ``max_steps`` stops early with a snapshot of the state
reached, a :class:`Diverged` check ends the run with status ``diverged``.
Snapshots copy the state to the host with the pressure of eq. (7) (for the corrected
scheme's walls: eq. (18) of the last force evaluation, as the reference); probe
samples are taken on the host (:mod:`.sampling`). The Dataset has the reference's
variables and attributes (and ``precision``, ``neighbour_table_regrowths``).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from harness.problem import add_diverged_state

from . import sampling


class Diverged(Exception):
    def __init__(self, time: float, reason: str):
        super().__init__(reason)
        self.time, self.reason = time, reason


class TimeLoop:
    """Host-side loop of a simulation with ``step``, ``check`` and device state ``s``."""

    def host_state(self) -> dict[str, np.ndarray]:
        return {n: a.copy_to_host().astype(np.float64)
                for n, a in zip(self.s.names, self.s.fields())}

    def snapshot(self) -> dict[str, np.ndarray]:
        F = self.F
        self.k["eos_volume"][self.blocks(self.n), self.threads](
            self.s.rho, self.mass, F(self.pb.rho0), F(self.b_eos), F(self.gamma),
            F(self.sp["background_pressure"]), self.p_snap, self.vol)
        out = self.host_state()
        out["p"] = self.p_snap.copy_to_host().astype(np.float64)
        if self.wall_eq18:  # boundary pressure of the last force evaluation, eq. (18)
            out["p"][self.bound] = self.p.copy_to_host()[self.bound]
        return out

    def sample_probes(self):
        st = self.host_state()
        return sampling.sample(self.pb, self.kernel, self.h, st["x"], st["z"], st["u"],
                               st["w"], st["rho"], self.pb.mass, self.pb.kind)

    def run(self) -> xr.Dataset:
        """The reference's loop: steps clamped to hit the output and probe times;
        ``max_steps`` (where the spec has it) stops early with a snapshot of the state
        reached."""
        spec = self.pb.spec
        out_times = list(spec.output_times)
        snaps, taken, samples, sample_times = [], [], [], []
        self.t = t = 0.0
        status, reason, t_fail = "ok", "", math.nan
        eps = 1e-12 * max(1.0, spec.t_end)
        interval = self.pb.probe_interval
        n_samples = int(math.floor(spec.t_end / interval + 1e-9)) + 1 if self.probe_on else 0
        k_sample = 0
        if out_times and out_times[0] <= eps:
            snaps.append(self.snapshot())
            taken.append(out_times.pop(0))
        if n_samples:
            samples.append(self.sample_probes())
            sample_times.append(0.0)
            k_sample = 1
        max_steps = int(self.sp.get("max_steps", 0))
        try:
            while t < spec.t_end - eps:
                if max_steps and self.steps >= max_steps:
                    # stopped by max_steps: end with a snapshot of the state reached
                    if not taken or taken[-1] < t - eps:
                        snaps.append(self.snapshot())
                        taken.append(t)
                    reason = f"stopped by max_steps = {max_steps} at t = {t:.6g} s"
                    break
                target = out_times[0] if out_times else spec.t_end
                if k_sample < n_samples:
                    target = min(target, k_sample * interval)
                dt = self.step(target - t)
                t = t + dt
                if abs(target - t) <= eps:
                    t = target
                self.t = t
                self.check(t)
                if self.progress is not None:
                    self.progress(t, self.steps)
                if out_times and t >= out_times[0] - eps:
                    snaps.append(self.snapshot())
                    taken.append(out_times.pop(0))
                if k_sample < n_samples and t >= k_sample * interval - eps:
                    samples.append(self.sample_probes())
                    sample_times.append(k_sample * interval)
                    k_sample += 1
                # the stability limit, not the step actually taken: a step cut short
                # to land on a sample time can be arbitrarily small and is no collapse
                if self.dt_free < 1e-9 * spec.t_end and t < spec.t_end - eps:
                    raise Diverged(t, f"time step collapsed to {self.dt_free:.3g} s")
        except Diverged as exc:
            status, reason, t_fail = "diverged", exc.reason, exc.time
        ds = self.dataset(snaps, taken, t, status, reason, t_fail)
        if status == "diverged":  # the state the divergence was detected in
            add_diverged_state(ds, self.snapshot())
        if self.probe_on:
            sampling.add_probes(ds, self.pb, samples, sample_times)
        return ds

    def dataset(self, snaps, taken, t, status, reason, t_fail) -> xr.Dataset:
        n = self.n
        data = {}
        for name in ("x", "z", "u", "w", "p", "rho"):
            arr = np.stack([s[name] for s in snaps]) if snaps else np.zeros((0, n))
            data[name] = (("snapshot_time", "particle"), arr)
        data["kind"] = (("particle",), self.pb.kind.astype(np.int8))
        attrs = {
            "status": status, "reason": reason, "diverged_time": t_fail, "t_reached": t,
            "steps": self.steps,
            "dt_min": self.dt_min if self.steps else math.nan,
            "dt_max": self.dt_max if self.steps else math.nan,
            **{f"time_{k}": v for k, v in self.times.items()},
            "precision": self.precision,
            "neighbour_table_regrowths": self.retries,
        }
        ne = self.stats["evaluations"]
        if ne:
            nb = max(int(np.count_nonzero(self.bound)), 1)
            attrs["wall_eq18_fraction"] = self.stats["wall_eq18"] / (ne * nb)
            attrs["wall_extrapolated_fraction"] = self.stats["wall_extrapolated"] / (ne * nb)
            attrs["free_surface_particles_mean"] = self.stats["free_surface"] / ne
        return xr.Dataset(
            data,
            coords={"snapshot_time": np.asarray(taken, float), "particle": np.arange(n)},
            attrs=attrs,
        )
