"""Host side of the CUDA backend: device state and the symplectic step.

The same step as the reference (``backends/numba_ref/solver.py``), on device
arrays of one float type (float32 or float64):

    evaluate(state n, t)        ->  a^n, D^n, mu^n  [dt from max |a|, max mu: reductions]
    predictor + boundary state  ->  state n+1/2 (piston at t + dt/2, wrapped)
    evaluate(n+1/2, t + dt/2)   ->  a, D, grad C, grad v at n+1/2
    corrector + shift + boundary state + damping  ->  state n+1 (piston at t + dt)
                                   [divergence checks: device reduction]

Each evaluation rebuilds the cell lists and the neighbour table on the device, then
(Table 2) the include mask of steps 5-6, B of eq. (4) and the free-surface flags of
eq. (19), the pressure of eq. (7) and, for the corrected scheme's walls, of
eq. (18), then the interactions. Problems with boundary particles switch on what
they need, as in the reference, so a periodic all-fluid problem runs as before:
gravity, dynamic boundary particles (standard scheme), the piston (the host
evaluates ``problem.piston.state(t)`` at each stage time, the integration kernels
write its particles), eq. (18) and eq. (19) (corrected scheme), the damping zone
after each corrector, probes at multiples of ``problem.probe_interval`` (the step
is clamped to hit them; sampled on the host by the reference's code) and a particle
leaving the domain box (a device reduction flags the lowest index, the host names
it).

The host reads back a few numbers per step (the time-step maxima unless
``dt_fixed`` is set, the checks, the neighbour overflow, the boundary statistics):
a step whose table overflowed is repeated from state n with a larger table.
Snapshots, probe samples and checkpoints copy the state to the host; the time loop
is :class:`backends.driver.TimeLoop`, as for the reference. Phase times come from
CUDA events (host clocks under the simulator).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from backends import driver
from backends.driver import Diverged, TimeLoop
from backends.sph import equations, ids
from backends.sph.ids import WALL_DEN_MIN
from harness.problem import FLUID, KIND_NAMES, PISTON, Problem

from . import cells, integrate, physics, walls
from .device import cuda_module, events, launch_sizes

DTYPES = {"float32": np.float32, "float64": np.float64}
PHASES = ("neighbours", "renormalisation", "forces", "integration")
_KERNELS: dict = {}


def unsupported(problem: Problem) -> str:
    """Why this backend cannot run ``problem`` ("" when it can)."""
    if not np.isin(problem.kind, ids.KINDS).all():
        return "only fluid, wall and piston particles (harness.problem kinds)"
    if (problem.spec.scheme == "corrected" and np.any(problem.kind != FLUID)
            and problem.normal is None):
        return ("the corrected scheme's wall pressure (eq. (18)) only with problem.normal "
                "for the boundary particles")
    return ""


def kernels(F, threads: int, scan_threads: int) -> dict:
    """All kernels for one float type, built once per process."""
    key = (np.dtype(F).name, threads, scan_threads)
    if key not in _KERNELS:
        ks = cells.build(F, scan_threads)
        ks.update(physics.build(F, ks["separation"]))
        ks.update(walls.build(F, threads, ks["separation"]))
        ks.update(integrate.build(F, threads, ks["prescribe"]))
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


class CudaSimulation(TimeLoop):
    """Device state and one symplectic step; the time loop (snapshots, probes,
    checkpoints) is :class:`backends.driver.TimeLoop`."""

    #: carried by a checkpoint: the neighbour table's regrowths and its size, so that a
    #: resumed run does not grow it again
    counters = ("retries", "table_stride")

    def __init__(self, problem: Problem, precision: str = "float64", progress=None):
        why = unsupported(problem)
        if why:
            raise ValueError(f"the cuda backend runs {why}")
        self.cuda = cuda = cuda_module()
        self.pb, self.progress, self.precision = problem, progress, precision
        self.F = F = DTYPES[precision]
        self.threads, self.scan_threads = launch_sizes(cuda)
        self.k = kernels(F, self.threads, self.scan_threads)
        # sp, corrected, kernel, h, radius, c0, gamma, visc, ddt, laminar (ids.LAMINAR_*)
        vars(self).update(ids.scheme_settings(problem))
        sp = self.sp
        self.need_lap = self.laminar == ids.LAMINAR_CONSISTENT
        self.need_grad = self.need_lap or bool(sp["shift_velocity"])
        self.need_b = self.corrected or self.need_grad
        self.min_det = sp["min_det"] if self.corrected else sp.get("min_det", 0.05)
        self.b_eos = equations.tait_coefficient(self.c0, problem.rho0, self.gamma)
        self.series = equations.hydrostatic_coefficients(self.gamma)
        # Fourtakas's series only, where no pair reaches the power (the reference's choice)
        self.diffusion = ids.diffusion_form(
            self.ddt, *problem.gravity,
            equations.series_reach(problem.rho0, self.b_eos, float(np.hypot(*problem.gravity)),
                                   self.radius))
        self.self_w = float(equations.kernel_w(self.kernel, 0.0, self.h))
        # -- boundaries, piston, free surface (all off for a periodic all-fluid problem)
        kind = problem.kind.astype(np.int8)
        self.bound = kind != FLUID
        self.has_bound = bool(self.bound.any())
        pmask = kind == PISTON
        self.piston = problem.piston if pmask.any() else None
        u0 = problem.u.copy()
        w0 = problem.w.copy()
        px0 = np.zeros(problem.n)
        if self.piston is not None:
            px0[pmask] = problem.x[pmask] - self.piston.position(0.0)
            u0[pmask] = self.piston.velocity(0.0)
            w0[pmask] = 0.0
            self.piston_x0_min = float(px0[pmask].min())
        self.wall_eq18 = self.corrected and self.has_bound
        self.detect_fs = self.corrected and problem.free_surface
        self.need_cg = sp["shifting"] != 0.0 or self.detect_fs
        self.floor = self.has_bound and not self.wall_eq18
        self.stats = {"wall_eq18": 0, "wall_extrapolated": 0, "free_surface": 0,
                      "evaluations": 0}
        d = problem.domain
        self.box_x = self.has_bound and not d.periodic_x
        self.box_z = self.has_bound and not d.periodic_z
        # -- device arrays
        n = self.n = problem.n
        self.grid = cells.CellGrid(d, self.radius)
        stride = int(4.0 * (self.radius / problem.dp) ** 2) + 8
        self.nb = cells.NeighbourBuilder(cuda, self.k, self.grid, n, stride, self.radius, F,
                                         self.threads, self.scan_threads)
        host = [np.ascontiguousarray(a, F) for a in (problem.x, problem.z, u0, w0, problem.rho)]
        self.s = State(cuda, host)     # state n
        self.sh = State(cuda, host)    # state n + 1/2
        self.s1 = State(cuda, host)    # state n + 1

        def arr(*shape):  # zero-filled scratch array on the device
            return cuda.to_device(np.zeros(shape, F))

        def ints(a, dtype=np.int32):
            return cuda.to_device(np.ascontiguousarray(a, dtype))

        self.mass = cuda.to_device(np.ascontiguousarray(problem.mass, F))
        self.kind = ints(kind, np.int8)
        self.moves = ints(kind == FLUID, np.uint8)
        self.include = ints(np.ones(n))
        self.corr, self.fs, self.mode, self.ok = (ints(np.zeros(n)) for _ in range(4))
        self.px0 = cuda.to_device(np.ascontiguousarray(px0, F))
        nrm = problem.normal if self.wall_eq18 else np.zeros((n, 2))
        self.nrm = cuda.to_device(np.ascontiguousarray(nrm.T, F))
        self.box = cuda.to_device(np.array([d.xmin, d.xmax, d.zmin, d.zmax], F))
        self.p, self.p_snap, self.vol, self.mu = arr(n), arr(n), arr(n), arr(n)
        self.ax, self.az, self.drho, self.det_a, self.wsum = (arr(n) for _ in range(5))
        self.bmat, self.grad, self.cg, self.lap = arr(3, n), arr(4, n), arr(2, n), arr(3, n)
        self.sg = arr(2, n)
        #: the continuous switch of the operators at the free surface (``fs_blend``)
        self.blending = bool(self.corrected and problem.free_surface
                             and self.sp.get("fs_blend", 0.0) > 0.0)
        self.weight = cuda.to_device(np.ones(n, F))
        self.out = cuda.to_device(np.zeros(3, F))
        # [non-finite, table overflow, first particle outside, eq. (18), extrapolated, fs]
        self.flags = cuda.to_device(np.zeros(6, np.int32))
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

    def piston_back(self, t: float) -> float:
        """x of the piston's back face at time t (its last particle layer - dp/2)."""
        if self.piston is None:
            return 0.0
        return self.piston_x0_min + self.piston.position(t) - 0.5 * self.pb.dp

    def evaluate(self, st: State, e0: int, t: float) -> None:
        """One force evaluation at state ``st`` and time t; records events e0 .. e0 + 3."""
        k, F, g, pb, sp = self.k, self.F, self.grid, self.pb, self.sp
        bp, th = self.blocks(self.n), self.threads
        self.ev[e0].record()
        self.nb.build(st.x, st.z, self.flags)
        self.ev[e0 + 1].record()
        k["eos_volume"][bp, th](st.rho, self.mass, F(pb.rho0), F(self.b_eos), F(self.gamma),
                                F(sp["background_pressure"]), self.p, self.vol)
        nbr, cnt, lx, lz, h = self.nb.nbr, self.nb.count, F(g.lx), F(g.lz), F(self.h)
        geo = (nbr, cnt, lx, lz, g.px, g.pz)
        if self.corrected and self.has_bound:  # Table 2, steps 5-6
            k["include_mask"][bp, th](st.x, st.z, self.kind, nbr, cnt, F(self.piston_back(t)),
                                      self.piston is not None, F(0.5 * pb.dp), self.include)
        if self.need_b or self.need_cg or self.need_lap:
            k["moments"][bp, th](st.x, st.z, st.u, st.w, self.vol, self.include, *geo,
                                 self.kernel, h, F(self.min_det), self.corrected, self.need_b,
                                 self.need_grad, self.need_cg, self.detect_fs, self.need_lap,
                                 F(self.self_w), self.bmat, self.det_a, self.ok, self.corr,
                                 self.grad, self.cg, self.wsum, self.lap)
        if self.detect_fs:  # Table 2, step 4: eq. (19); step 7: standard operators there
            k["free_surface"][bp, th](self.kind, self.det_a, self.ok, self.bmat, self.wsum,
                                      self.cg, h, F(sp["fs_det_b"]), F(sp["fs_kernel_sum"]),
                                      F(sp["fs_grad_sum"]), F(sp["fs_norm_b"]),
                                      F(sp["fs_det_release"]), F(sp.get("fs_blend", 0.0)),
                                      self.fs, self.corr, self.weight)
        self.ev[e0 + 2].record()
        gx, gz = F(pb.gravity[0]), F(pb.gravity[1])
        if self.wall_eq18:  # Table 2, step 3
            a_p = self.piston.acceleration(t) if self.piston is not None else 0.0
            k["wall_pressure"][bp, th](st.x, st.z, self.kind, self.include, self.mass, st.rho,
                                       *geo, self.nrm, gx, gz, F(a_p), self.kernel, h,
                                       F(pb.rho0), F(self.min_det), F(WALL_DEN_MIN), self.p,
                                       self.mode)
        k["interact"][bp, th](st.x, st.z, st.u, st.w, st.rho, self.p, self.vol, self.mass,
                              self.kind, self.moves, self.include, self.corr, *geo,
                              self.kernel, h, F(self.c0), F(pb.rho0), F(self.b_eos),
                              F(sp["alpha"]), F(pb.nu), F(sp["ddt_coefficient"]),
                              ids.has_artificial(self.visc), self.laminar, self.diffusion,
                              ids.CONTINUITY_FORMS[sp.get("continuity_form", "scheme")],
                              *(F(c) for c in self.series), gx, gz, self.wall_eq18,
                              self.bmat, self.lap, self.grad, self.blending, self.weight,
                              self.ax, self.az, self.drho, self.mu)
        if self.wall_eq18 or self.detect_fs:
            k["count_modes"][self.reduce_blocks(), th](self.mode, self.fs, self.flags)
        self.ev[e0 + 3].record()

    def time_step(self) -> float:
        """The reference's variable time step from the device maxima of |a|^2 and mu."""
        self.k["reduce_step"][self.reduce_blocks(), self.threads](self.ax, self.az, self.mu,
                                                                 self.out)
        a2, mu_max, _ = (float(v) for v in self.out.copy_to_host())
        return equations.time_step(self.sp["cfl"], self.h, self.c0, math.sqrt(a2), mu_max,
                                   self.pb.nu, ids.has_laminar(self.visc))

    def boundary_args(self, t: float) -> tuple:
        """Arguments of :func:`.walls.prescribe` at time t: piston x0, X(t), X'(t), ..."""
        F = self.F
        xp, up = self.piston.state(t)[:2] if self.piston is not None else (0.0, 0.0)
        return (self.px0, F(xp), F(up), self.piston is not None, self.floor, F(self.pb.rho0))

    def step(self, dt_limit: float) -> float:
        """One symplectic step of at most ``dt_limit`` from ``self.t``; repeated if the
        table overflowed."""
        k, F, g, sp, t = self.k, self.F, self.grid, self.sp, self.t
        bp, th = self.blocks(self.n), self.threads
        wrap = (F(g.x0), F(g.z0), F(g.lx), F(g.lz), g.px, g.pz)
        zone = self.pb.damping
        damp = ((True, F(zone.x0), F(zone.x1 - zone.x0), F(zone.lam)) if zone is not None
                else (False, F(0.0), F(1.0), F(0.0)))
        while True:
            k["reset"][1, th](self.out, self.flags, self.n)
            s, sh, s1 = self.s, self.sh, self.s1
            self.evaluate(s, 0, t)
            fixed = sp["dt_fixed"]
            # the step the stability limits allow; a shorter one that only lands on an
            # output or probe time is not a collapse (the caller checks dt_free)
            self.dt_free = fixed if fixed > 0.0 else self.time_step()
            dt = min(self.dt_free, dt_limit)
            k["predictor"][bp, th](F(dt), *s.fields(), self.ax, self.az, self.drho, self.moves,
                                   self.kind, *self.boundary_args(t + 0.5 * dt), *wrap,
                                   *sh.fields())
            self.evaluate(sh, 4, t + 0.5 * dt)
            sg = self.cg
            if sp["shifting"] != 0.0 and self.detect_fs:  # no shift at the free surface
                k["shifting_gradient"][bp, th](self.kind, self.fs, self.cg, self.nb.nbr,
                                               self.nb.count, self.sg)
                sg = self.sg
            k["corrector"][bp, th](F(dt), s.x, s.z, s.u, s.w, s.rho, sh.rho, self.ax, self.az,
                                   self.drho, self.moves, self.kind, F(self.h),
                                   F(sp["shifting"]), bool(sp["shift_velocity"]), sg,
                                   self.grad, *self.boundary_args(t + dt), *damp, *wrap,
                                   *s1.fields())
            k["reduce_check"][self.reduce_blocks(), th](*s1.fields(), F(self.pb.rho0), self.box,
                                                        self.box_x, self.box_z, self.out,
                                                        self.flags)
            self.ev[8].record()
            dev = float(self.out.copy_to_host()[2])
            bad, worst, outside, n18, nex, nfs = (int(v) for v in self.flags.copy_to_host())
            self.account()
            if not worst:
                break
            self.nb.alloc(int(worst * 1.25) + 4)  # repeat the step with a larger table
            self.retries += 1
        self.s, self.s1 = s1, s
        self.last_check = (bad, outside, dev)
        if self.wall_eq18 or self.detect_fs:
            st = self.stats
            st["evaluations"] += 2
            st["wall_eq18"] += n18
            st["wall_extrapolated"] += nex
            st["free_surface"] += nfs
        self.t = t + dt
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
        bad, outside, dev = self.last_check
        if bad:
            raise Diverged(t, "non-finite position, velocity or density")
        if outside < self.n:
            i, d = outside, self.pb.domain
            x, z = float(self.s.x.copy_to_host()[i]), float(self.s.z.copy_to_host()[i])
            raise Diverged(t, f"{KIND_NAMES[int(self.pb.kind[i])]} particle {i} left the "
                              f"domain at (x, z) = ({x:.4g}, {z:.4g}); box "
                              f"[{d.xmin:.4g}, {d.xmax:.4g}] x [{d.zmin:.4g}, {d.zmax:.4g}]")
        if dev > self.sp["max_density_ratio"]:
            raise Diverged(t, f"density deviates by {dev:.3g} of rho0 "
                              f"(limit max_density_ratio={self.sp['max_density_ratio']:g})")

    # -- what the time loop (backends.driver.TimeLoop) asks of the solver -----
    def host_fields(self) -> dict[str, np.ndarray]:
        """x, z, u, w, rho copied to the host as float64 (the problem's order)."""
        return {n: a.copy_to_host().astype(np.float64)
                for n, a in zip(self.s.names, self.s.fields())}

    def load_fields(self, fields: dict[str, np.ndarray]) -> None:
        for n, a in zip(self.s.names, self.s.fields()):
            a.copy_to_device(np.ascontiguousarray(fields[n], self.F))

    @property
    def holds_flags(self) -> bool:
        """Whether the free-surface flags carry over between evaluations (hysteresis)."""
        return self.detect_fs and self.sp["fs_det_release"] > self.sp["fs_det_b"]

    def extra_fields(self) -> dict[str, np.ndarray]:
        return ({"free_surface": self.fs.copy_to_host().astype(np.float64)}
                if self.holds_flags else {})

    def load_extra_fields(self, fields: dict[str, np.ndarray]) -> None:
        if self.holds_flags and "free_surface" in fields:
            flags = (np.asarray(fields["free_surface"]) != 0).astype(self.fs.dtype)
            self.fs.copy_to_device(np.ascontiguousarray(flags))

    def snapshot(self) -> dict[str, np.ndarray]:
        F = self.F
        self.k["eos_volume"][self.blocks(self.n), self.threads](
            self.s.rho, self.mass, F(self.pb.rho0), F(self.b_eos), F(self.gamma),
            F(self.sp["background_pressure"]), self.p_snap, self.vol)
        out = self.host_fields()
        out["p"] = self.p_snap.copy_to_host().astype(np.float64)
        if self.wall_eq18:  # boundary pressure of the last force evaluation, eq. (18)
            out["p"][self.bound] = self.p.copy_to_host()[self.bound]
        return out

    def sample_probes(self):
        """The reference's probe sampling on a float64 host copy of the state."""
        st = self.host_fields()
        return driver.sample_probes(self.pb, self.kernel, self.h, st["x"], st["z"], st["u"],
                                    st["w"], st["rho"], self.pb.mass, self.pb.kind)

    @property
    def table_stride(self) -> int:
        return self.nb.stride

    @table_stride.setter
    def table_stride(self, stride: int) -> None:
        if stride > self.nb.stride:
            self.nb.alloc(stride)

    def phase_times(self) -> dict[str, float]:
        return dict(self.times)

    def load_phase_times(self, d: dict[str, float]) -> None:
        self.times = dict(d)

    def extra_attrs(self) -> dict:
        return {"precision": self.precision, "neighbour_table_regrowths": self.retries}


def simulate(problem: Problem, precision: str = "float64", progress=None) -> xr.Dataset:
    return CudaSimulation(problem, precision, progress).run()
