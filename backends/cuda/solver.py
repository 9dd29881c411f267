"""Host side of the CUDA backend: device state, the symplectic step, the time loop.

The same step as the reference (``backends/numba_ref/solver.py``), on device
arrays of one float type (float32 or float64):

    evaluate(state n)  ->  a^n, D^n, mu^n      [dt from max |a|, max mu: device reductions]
    predictor          ->  state n+1/2 (wrapped)
    evaluate(n+1/2)    ->  a, D, grad C, grad v at n+1/2
    corrector + shift  ->  state n+1 (wrapped)   [divergence checks: device reduction]

Each evaluation rebuilds the cell lists and the neighbour table on the device.
The host reads back a few numbers per step (the time-step maxima unless
``dt_fixed`` is set, the checks and the neighbour overflow): a step whose table
overflowed is repeated from state n with a larger table. Snapshots copy the state
to the host. Phase times come from CUDA events (host clocks under the simulator).

Only what Taylor-Green needs is supported: a doubly periodic all-fluid domain,
optional uniform gravity; no walls, piston, free surface, damping or probes.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from harness.problem import FLUID, Problem

from . import cells, integrate, physics
from .device import cuda_module, events, launch_sizes

KERNEL_IDS = {"wendland": physics.WENDLAND, "cubic": physics.CUBIC}
VISC_IDS = {"none": physics.VISC_NONE, "artificial": physics.VISC_ARTIFICIAL,
            "laminar": physics.VISC_LAMINAR, "laminar+artificial": physics.VISC_BOTH}
DDT_IDS = {"none": physics.DDT_NONE, "molteni": physics.DDT_MOLTENI,
           "fourtakas": physics.DDT_FOURTAKAS}
DTYPES = {"float32": np.float32, "float64": np.float64}
PHASES = ("neighbours", "renormalisation", "forces", "integration")
_KERNELS: dict = {}


class Diverged(Exception):
    def __init__(self, time: float, reason: str):
        super().__init__(reason)
        self.time, self.reason = time, reason


def unsupported(problem: Problem) -> str:
    """Why this backend cannot run ``problem`` ("" when it can)."""
    d = problem.domain
    if not (d.periodic_x and d.periodic_z):
        return "only doubly periodic domains (no walls)"
    if np.any(problem.kind != FLUID):
        return "only fluid particles (no wall or piston particles)"
    if problem.piston is not None or problem.damping is not None:
        return "no piston or damping zone"
    if problem.free_surface:
        return "no free surface"
    if problem.probe_interval > 0.0 and (problem.probes.size or problem.eta_probes.size):
        return "no probes"
    return ""


def kernels(F, threads: int, scan_threads: int) -> dict:
    """All kernels for one float type, built once per process."""
    key = (np.dtype(F).name, threads, scan_threads)
    if key not in _KERNELS:
        ks = cells.build(F, scan_threads)
        ks.update(physics.build(F, ks["separation"]))
        ks.update(integrate.build(F, threads))
        _KERNELS[key] = ks
    return _KERNELS[key]


class State:
    """x, z, u, w, rho of every particle, on the device."""

    names = ("x", "z", "u", "w", "rho")

    def __init__(self, cuda, arrays):
        for name, a in zip(self.names, arrays):
            setattr(self, name, cuda.to_device(a))

    def fields(self):
        return tuple(getattr(self, n) for n in self.names)


class CudaSimulation:
    def __init__(self, problem: Problem, precision: str = "float64", progress=None):
        why = unsupported(problem)
        if why:
            raise ValueError(f"the cuda backend runs {why}")
        self.cuda = cuda = cuda_module()
        self.pb, self.progress, self.precision = problem, progress, precision
        self.F = F = DTYPES[precision]
        self.threads, self.scan_threads = launch_sizes(cuda)
        self.k = kernels(F, self.threads, self.scan_threads)
        sp = problem.spec.scheme_params
        self.sp = sp
        self.corrected = problem.spec.scheme == "corrected"
        self.kernel = KERNEL_IDS[sp["kernel"]]
        self.h = problem.h
        self.radius = 2.0 * self.h
        self.c0 = problem.c0
        self.gamma = float(sp["gamma"])
        self.visc = VISC_IDS[sp["viscosity"]]
        self.ddt = DDT_IDS[sp["ddt"]]
        self.laminar = self.visc in (physics.VISC_LAMINAR, physics.VISC_BOTH)
        self.lap_form = 1 if sp["laminar_form"] == "consistent" else 0
        self.need_lap = self.laminar and self.lap_form == 1
        self.need_grad = self.need_lap or bool(sp["shift_velocity"])
        self.need_b = self.corrected or self.need_grad
        self.need_cg = sp["shifting"] != 0.0
        self.min_det = sp["min_det"] if self.corrected else sp.get("min_det", 0.05)
        self.b_eos = self.c0 * self.c0 * problem.rho0 / self.gamma
        n = self.n = problem.n
        self.grid = cells.CellGrid(problem.domain, self.radius)
        stride = int(4.0 * (self.radius / problem.dp) ** 2) + 8
        self.nb = cells.NeighbourBuilder(cuda, self.k, self.grid, n, stride, self.radius, F,
                                         self.threads, self.scan_threads)
        host = [np.ascontiguousarray(getattr(problem, a), F) for a in State.names]
        self.s = State(cuda, host)     # state n
        self.sh = State(cuda, host)    # state n + 1/2
        self.s1 = State(cuda, host)    # state n + 1

        def arr(*shape):  # zero-filled scratch array on the device
            return cuda.to_device(np.zeros(shape, F))

        self.mass = cuda.to_device(np.ascontiguousarray(problem.mass, F))
        self.p, self.vol, self.mu = arr(n), arr(n), arr(n)
        self.ax, self.az, self.drho = arr(n), arr(n), arr(n)
        self.bmat, self.grad, self.cg, self.lap = arr(3, n), arr(4, n), arr(2, n), arr(3, n)
        self.ok = cuda.to_device(np.zeros(n, np.int32))
        self.out = cuda.to_device(np.zeros(3, F))
        self.flags = cuda.to_device(np.zeros(2, np.int32))  # [non-finite, table overflow]
        self.ev = events(9, cuda)
        self.times = dict.fromkeys(PHASES, 0.0)
        self.steps, self.t = 0, 0.0
        self.dt_min, self.dt_max = math.inf, 0.0
        self.retries = 0

    # -- launches -------------------------------------------------------------
    def blocks(self, m: int) -> int:
        return max(1, (m + self.threads - 1) // self.threads)

    def reduce_blocks(self) -> int:
        return min(self.blocks(self.n), 1024)

    def evaluate(self, st: State, e0: int) -> None:
        """One force evaluation at state ``st``; records events e0 .. e0 + 3."""
        k, F, g, pb = self.k, self.F, self.grid, self.pb
        bp, t = self.blocks(self.n), self.threads
        self.ev[e0].record()
        self.nb.build(st.x, st.z, self.flags)
        self.ev[e0 + 1].record()
        k["eos_volume"][bp, t](st.rho, self.mass, F(pb.rho0), F(self.b_eos), F(self.gamma),
                               F(self.sp["background_pressure"]), self.p, self.vol)
        nbr, cnt, lx, lz, h = self.nb.nbr, self.nb.count, F(g.lx), F(g.lz), F(self.h)
        if self.need_b or self.need_cg or self.need_lap:
            k["moments"][bp, t](st.x, st.z, st.u, st.w, self.vol, nbr, cnt, lx, lz,
                                self.kernel, h, F(self.min_det), self.need_b, self.need_grad,
                                self.need_cg, self.need_lap, self.bmat, self.ok, self.grad,
                                self.cg, self.lap)
        self.ev[e0 + 2].record()
        k["interact"][bp, t](st.x, st.z, st.u, st.w, st.rho, self.p, self.vol, self.mass, nbr,
                             cnt, lx, lz, self.kernel, h, F(self.c0), F(pb.rho0), F(self.b_eos),
                             F(1.0 / self.gamma), F(self.sp["alpha"]), F(pb.nu), self.visc,
                             self.ddt, F(self.sp["ddt_coefficient"]), F(pb.gravity[0]),
                             F(pb.gravity[1]), self.corrected, self.ok, self.bmat,
                             self.lap_form, self.lap, self.grad, self.ax, self.az, self.drho,
                             self.mu)
        self.ev[e0 + 3].record()

    def time_step(self) -> float:
        """The reference's variable time step from the device maxima of |a|^2 and mu."""
        self.k["reduce_step"][self.reduce_blocks(), self.threads](self.ax, self.az, self.mu,
                                                                 self.out)
        a2, mu_max, _ = (float(v) for v in self.out.copy_to_host())
        a_max = math.sqrt(a2)
        dt_force = math.sqrt(self.h / a_max) if a_max > 0.0 else math.inf
        dt = self.sp["cfl"] * min(dt_force, self.h / (self.c0 + mu_max))
        if self.laminar and self.pb.nu > 0.0:
            dt = min(dt, 0.125 * self.h * self.h / self.pb.nu)
        return dt

    def step(self, dt_limit: float) -> float:
        """One symplectic step of at most ``dt_limit``; repeated if the table overflowed."""
        k, F, g = self.k, self.F, self.grid
        bp, t = self.blocks(self.n), self.threads
        while True:
            k["reset"][1, self.threads](self.out, self.flags)
            s, sh, s1 = self.s, self.sh, self.s1
            self.evaluate(s, 0)
            fixed = self.sp["dt_fixed"]
            dt = min(fixed if fixed > 0.0 else self.time_step(), dt_limit)
            k["predictor"][bp, t](F(dt), *s.fields(), self.ax, self.az, self.drho, F(g.x0),
                                  F(g.z0), F(g.lx), F(g.lz), *sh.fields())
            self.evaluate(sh, 4)
            k["corrector"][bp, t](F(dt), s.x, s.z, s.u, s.w, s.rho, sh.rho, self.ax, self.az,
                                  self.drho, F(self.h), F(self.sp["shifting"]),
                                  bool(self.sp["shift_velocity"]), self.cg, self.grad, F(g.x0),
                                  F(g.z0), F(g.lx), F(g.lz), *s1.fields())
            k["reduce_check"][self.reduce_blocks(), t](*s1.fields(), F(self.pb.rho0), self.out,
                                                       self.flags)
            self.ev[8].record()
            dev = float(self.out.copy_to_host()[2])
            bad, worst = (int(v) for v in self.flags.copy_to_host())
            self.account()
            if not worst:
                break
            self.nb.alloc(int(worst * 1.25) + 4)  # repeat the step with a larger table
            self.retries += 1
        self.s, self.s1 = s1, s
        self.last_check = (bad, dev)
        self.steps += 1
        self.dt_min, self.dt_max = min(self.dt_min, dt), max(self.dt_max, dt)
        return dt

    def account(self) -> None:
        ev, tm = self.ev, self.times
        ev[8].synchronize()
        ms = [ev[a].elapsed_time(ev[a + 1]) for a in range(8)]
        # evaluation 1: events 0 (start), 1 (table built), 2 (moments done), 3 (forces
        # done); 3 -> 4: time step and predictor; evaluation 2: 4 .. 7; 7 -> 8: corrector
        tm["neighbours"] += 1e-3 * (ms[0] + ms[4])
        tm["renormalisation"] += 1e-3 * (ms[1] + ms[5])
        tm["forces"] += 1e-3 * (ms[2] + ms[6])
        tm["integration"] += 1e-3 * (ms[3] + ms[7])

    def check(self, t: float) -> None:
        bad, dev = self.last_check
        if bad:
            raise Diverged(t, "non-finite position, velocity or density")
        if dev > self.sp["max_density_ratio"]:
            raise Diverged(t, f"density deviates by {dev:.3g} of rho0 "
                              f"(limit max_density_ratio={self.sp['max_density_ratio']:g})")

    # -- the whole run --------------------------------------------------------
    def snapshot(self) -> dict[str, np.ndarray]:
        F = self.F
        self.k["eos_volume"][self.blocks(self.n), self.threads](
            self.s.rho, self.mass, F(self.pb.rho0), F(self.b_eos), F(self.gamma),
            F(self.sp["background_pressure"]), self.p, self.vol)
        arrays = dict(zip(State.names, self.s.fields()), p=self.p)
        return {n: a.copy_to_host().astype(np.float64) for n, a in arrays.items()}

    def run(self) -> xr.Dataset:
        """The reference's loop: steps clamped to hit the output times; ``max_steps``
        (where the spec has it) stops early with a snapshot of the state reached."""
        spec = self.pb.spec
        out_times = list(spec.output_times)
        snaps, taken = [], []
        self.t = t = 0.0
        status, reason, t_fail = "ok", "", math.nan
        eps = 1e-12 * max(1.0, spec.t_end)
        if out_times and out_times[0] <= eps:
            snaps.append(self.snapshot())
            taken.append(out_times.pop(0))
        max_steps = int(self.sp.get("max_steps", 0))
        try:
            while t < spec.t_end - eps:
                if max_steps and self.steps >= max_steps:
                    # stopped by max_steps: end with a snapshot of the state reached
                    if not taken or taken[-1] < t - eps:
                        snaps.append(self.snapshot())
                        taken.append(t)
                    break
                target = out_times[0] if out_times else spec.t_end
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
                if dt < 1e-9 * spec.t_end and t < spec.t_end - eps:
                    raise Diverged(t, f"time step collapsed to {dt:.3g} s")
        except Diverged as exc:
            status, reason, t_fail = "diverged", exc.reason, exc.time
        return self.dataset(snaps, taken, t, status, reason, t_fail)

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
        return xr.Dataset(
            data,
            coords={"snapshot_time": np.asarray(taken, float), "particle": np.arange(n)},
            attrs=attrs,
        )


def simulate(problem: Problem, precision: str = "float64", progress=None) -> xr.Dataset:
    return CudaSimulation(problem, precision, progress).run()
