"""The reference time loop: one simulation of a :class:`harness.problem.Problem`.

Readable on purpose: each step is the paper's Table 2 in order (pressure from the
EOS, B of eq. (4), forces, symplectic update), each stage a compiled function from
the neighbouring modules. The loop over steps is Python; every loop over particles
is compiled with numba.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from harness.problem import FLUID, Problem

from . import eos, forces, integrator, operators
from .kernels import KERNEL_IDS, SUPPORT, kernel_w
from .neighbours import NeighbourTable, make_grid

VISC_IDS = {"none": forces.VISC_NONE, "artificial": forces.VISC_ARTIFICIAL,
            "laminar": forces.VISC_LAMINAR, "laminar+artificial": forces.VISC_BOTH}
DDT_IDS = {"none": forces.DDT_NONE, "molteni": forces.DDT_MOLTENI,
           "fourtakas": forces.DDT_FOURTAKAS}


@dataclass
class PhaseTimes:
    """Wall time spent in each phase of the step, seconds."""

    neighbours: float = 0.0
    renormalisation: float = 0.0
    forces: float = 0.0
    integration: float = 0.0

    def as_attrs(self) -> dict[str, float]:
        return {f"time_{k}": v for k, v in self.__dict__.items()}


@dataclass
class Diverged(Exception):
    time: float
    reason: str


@dataclass
class Evaluation:
    """Scratch arrays of one force evaluation."""

    n: int
    ax: np.ndarray = field(init=False)
    az: np.ndarray = field(init=False)
    drho: np.ndarray = field(init=False)
    p: np.ndarray = field(init=False)
    bmat: np.ndarray = field(init=False)
    det_a: np.ndarray = field(init=False)
    b_ok: np.ndarray = field(init=False)
    wsum: np.ndarray = field(init=False)
    cgx: np.ndarray = field(init=False)
    cgz: np.ndarray = field(init=False)

    def __post_init__(self):
        n = self.n
        self.ax, self.az, self.drho, self.p = (np.zeros(n) for _ in range(4))
        self.bmat = np.zeros((n, 2, 2))
        self.bmat[:, 0, 0] = self.bmat[:, 1, 1] = 1.0
        self.det_a = np.ones(n)
        self.b_ok = np.zeros(n, np.uint8)
        self.wsum, self.cgx, self.cgz = np.zeros(n), np.zeros(n), np.zeros(n)
        self.lap_norm = np.ones(n)
        self.gux, self.guz, self.gwx, self.gwz = (np.zeros(n) for _ in range(4))


class Simulation:
    """State and settings of one run; :meth:`run` returns the snapshot Dataset."""

    def __init__(self, problem: Problem, progress=None):
        self.pb = problem
        sp = problem.spec.scheme_params
        self.sp = sp
        self.corrected = problem.spec.scheme == "corrected"
        self.kernel = KERNEL_IDS[sp["kernel"]]
        self.h = problem.h
        self.radius = SUPPORT * self.h
        self.c0 = problem.c0
        self.gamma = float(sp["gamma"])
        self.visc = VISC_IDS[sp["viscosity"]]
        self.ddt = DDT_IDS[sp["ddt"]]
        self.lap_form = 1 if sp["laminar_form"] == "consistent" else 0
        self.progress = progress
        n = problem.n
        self.x, self.z = problem.x.copy(), problem.z.copy()
        self.u, self.w = problem.u.copy(), problem.w.copy()
        self.rho = problem.rho.copy()
        self.mass = problem.mass.copy()
        self.kind = problem.kind.astype(np.int8)
        self.moves = (self.kind == FLUID).astype(np.uint8)
        self.include = np.ones(n, np.uint8)
        self.table = NeighbourTable(n, stride=int(4.0 * (self.radius / problem.dp) ** 2) + 8)
        self.wk = np.zeros_like(self.table.dx)
        self.fk = np.zeros_like(self.table.dx)
        self.ev = Evaluation(n)
        self.corr = np.zeros(n, np.uint8)
        self.self_w = kernel_w(self.kernel, 0.0, self.h)
        self.times = PhaseTimes()
        self.steps = 0
        self.dt_min = math.inf
        self.dt_max = 0.0

    # -- one force evaluation -------------------------------------------------
    def evaluate(self, x, z, u, w, rho) -> float:
        pb, ev, tab = self.pb, self.ev, self.table
        t0 = time.perf_counter()
        grid = make_grid(pb.domain, self.radius, x, z)
        tab.update(x, z, self.radius, grid)
        if self.wk.shape != tab.dx.shape:
            self.wk = np.zeros_like(tab.dx)
            self.fk = np.zeros_like(tab.dx)
        operators.kernel_table(self.kernel, self.h, tab.nbr, tab.dx, tab.dz, tab.count,
                               self.wk, self.fk)
        t1 = time.perf_counter()
        volume = self.mass / rho
        if self.corrected:
            operators.renormalisation(tab.nbr, tab.dx, tab.dz, tab.count, self.fk, volume,
                                      self.include, self.sp["min_det"], ev.bmat, ev.det_a,
                                      ev.b_ok)
            self.corr[:] = ev.b_ok
        needs_sums = self.sp["shifting"] != 0.0
        if needs_sums:
            operators.kernel_sums(tab.nbr, tab.count, self.wk, self.fk, tab.dx, tab.dz, volume,
                                  self.self_w, ev.wsum, ev.cgx, ev.cgz)
        laminar = self.visc in (forces.VISC_LAMINAR, forces.VISC_BOTH)
        if laminar and self.lap_form == 1:
            operators.laplacian_norm(tab.nbr, tab.dx, tab.dz, tab.count, self.fk, volume,
                                     self.include, self.h, ev.lap_norm)
            for f, gx_, gz_ in ((u, ev.gux, ev.guz), (w, ev.gwx, ev.gwz)):
                operators.corrected_gradient(f, tab.nbr, tab.dx, tab.dz, tab.count, self.fk,
                                             volume, ev.bmat, gx_, gz_)
        t2 = time.perf_counter()
        eos.pressure(rho, pb.rho0, self.c0, self.gamma, self.sp["background_pressure"], ev.p)
        mu_max = forces.interact(
            tab.nbr, tab.dx, tab.dz, tab.count, self.fk, self.mass, rho, u, w, ev.p,
            self.kind, self.moves, self.corr, ev.bmat, self.include,
            self.h, self.c0, pb.rho0, self.gamma, self.sp["alpha"], pb.nu, self.visc,
            self.ddt, self.sp["ddt_coefficient"], pb.gravity[0], pb.gravity[1],
            self.lap_form, ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz, ev.ax, ev.az, ev.drho,
        )
        t3 = time.perf_counter()
        self.times.neighbours += t1 - t0
        self.times.renormalisation += t2 - t1
        self.times.forces += t3 - t2
        return mu_max

    # -- one symplectic step --------------------------------------------------
    def step(self, dt_limit: float) -> float:
        ev = self.ev
        mu_max = self.evaluate(self.x, self.z, self.u, self.w, self.rho)
        a_max = integrator.max_acceleration(ev.ax, ev.az, self.moves)
        if self.sp["dt_fixed"] > 0.0:
            dt = self.sp["dt_fixed"]
        else:
            dt = integrator.time_step(self.sp["cfl"], self.h, self.c0, a_max, mu_max, self.pb.nu,
                                      self.visc in (forces.VISC_LAMINAR, forces.VISC_BOTH))
        dt = min(dt, dt_limit)
        t0 = time.perf_counter()
        xn, zn, un, wn, rhon = self.x, self.z, self.u, self.w, self.rho
        xh, zh, uh, wh, rhoh = xn.copy(), zn.copy(), un.copy(), wn.copy(), rhon.copy()
        integrator.predictor(dt, xn, zn, un, wn, rhon, ev.ax, ev.az, ev.drho, self.moves,
                             xh, zh, uh, wh, rhoh)
        self.wrap(xh, zh)
        self.times.integration += time.perf_counter() - t0
        self.evaluate(xh, zh, uh, wh, rhoh)
        t0 = time.perf_counter()
        x1, z1, u1, w1, rho1 = xn.copy(), zn.copy(), un.copy(), wn.copy(), rhon.copy()
        integrator.corrector(dt, xn, zn, un, wn, rhon, rhoh, ev.ax, ev.az, ev.drho, self.moves,
                             x1, z1, u1, w1, rho1)
        if self.sp["shifting"] != 0.0:
            integrator.shift(dt, self.h, self.sp["shifting"], u1, w1, ev.cgx, ev.cgz,
                             self.moves, x1, z1)
        self.wrap(x1, z1)
        self.x, self.z, self.u, self.w, self.rho = x1, z1, u1, w1, rho1
        self.times.integration += time.perf_counter() - t0
        self.steps += 1
        self.dt_min = min(self.dt_min, dt)
        self.dt_max = max(self.dt_max, dt)
        return dt

    def wrap(self, x, z) -> None:
        d = self.pb.domain
        if d.periodic_x:
            integrator.wrap(x, d.xmin, d.lx)
        if d.periodic_z:
            integrator.wrap(z, d.zmin, d.lz)

    def check(self, t: float) -> None:
        if not (np.isfinite(self.x).all() and np.isfinite(self.z).all()
                and np.isfinite(self.u).all() and np.isfinite(self.w).all()
                and np.isfinite(self.rho).all()):
            raise Diverged(t, "non-finite position, velocity or density")
        ratio = float(np.max(np.abs(self.rho / self.pb.rho0 - 1.0)))
        if ratio > self.sp["max_density_ratio"]:
            raise Diverged(t, f"density deviates by {ratio:.3g} of rho0 "
                              f"(limit max_density_ratio={self.sp['max_density_ratio']:g})")

    # -- the whole run --------------------------------------------------------
    def snapshot(self) -> dict[str, np.ndarray]:
        p = np.empty_like(self.rho)
        eos.pressure(self.rho, self.pb.rho0, self.c0, self.gamma,
                     self.sp["background_pressure"], p)
        return {"x": self.x.copy(), "z": self.z.copy(), "u": self.u.copy(),
                "w": self.w.copy(), "p": p, "rho": self.rho.copy()}

    def run(self) -> xr.Dataset:
        spec = self.pb.spec
        out_times = list(spec.output_times)
        snaps: list[dict[str, np.ndarray]] = []
        taken: list[float] = []
        t = 0.0
        status, reason, t_fail = "ok", "", math.nan
        eps = 1e-12 * max(1.0, spec.t_end)
        if out_times and out_times[0] <= eps:
            snaps.append(self.snapshot())
            taken.append(out_times.pop(0))
        try:
            while t < spec.t_end - eps:
                target = out_times[0] if out_times else spec.t_end
                dt = self.step(target - t)
                t = t + dt
                if abs(target - t) <= eps:
                    t = target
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
        n = self.pb.n
        data = {}
        for name in ("x", "z", "u", "w", "p", "rho"):
            arr = np.stack([s[name] for s in snaps]) if snaps else np.zeros((0, n))
            data[name] = (("snapshot_time", "particle"), arr)
        data["kind"] = (("particle",), self.kind.copy())
        attrs = {
            "status": status,
            "reason": reason,
            "diverged_time": t_fail,
            "t_reached": t,
            "steps": self.steps,
            "dt_min": self.dt_min if self.steps else math.nan,
            "dt_max": self.dt_max if self.steps else math.nan,
            **self.times.as_attrs(),
        }
        return xr.Dataset(
            data,
            coords={"snapshot_time": np.asarray(taken, float), "particle": np.arange(n)},
            attrs=attrs,
        )


def simulate(problem: Problem, progress=None) -> xr.Dataset:
    return Simulation(problem, progress).run()
