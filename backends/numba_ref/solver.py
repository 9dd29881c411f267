"""The reference solver: one simulation of a :class:`harness.problem.Problem`.

Readable on purpose: each step is the paper's Table 2 in order (pressure from the
EOS, B of eq. (4), forces, symplectic update), each stage a compiled function from
the neighbouring modules. The loop over steps is Python (:class:`backends.driver.TimeLoop`,
shared with the other in-process backends); every loop over particles
is compiled with numba. The compiled functions are called through ``self.k``, a
:class:`.compile.Kernels` holding each by its name in the module that defines it
(``self.k.interact`` is :func:`.forces.interact`, ``self.k.renormalisation``
:func:`.operators.renormalisation`, ...): the serial reference by default, the same
source compiled with ``parallel=True`` for ``backends.numba_parallel``.

Problems with boundary particles (the wavemaker) add, each switched on only when the
problem has what it needs, so a periodic all-fluid problem runs exactly as before:

* gravity from ``problem.gravity``;
* dynamic boundary particles (DualSPHysics DBC, standard scheme): density from the
  continuity equation with fluid neighbours only, clamped to >= rho0, pressure from
  the equation of state, positions prescribed, no acceleration;
* the piston: its particles sit at x0 + X(t) with velocity X'(t), both evaluated
  analytically at each stage time (t at the predictor's force evaluation, t + dt/2
  at the corrector's, t + dt after the step);
* corrected scheme (Table 2): steps 5-6 (:func:`boundaries.include_mask`) before B of
  eq. (4); wall and piston pressure from eq. (18) (:func:`boundaries.wall_pressure`;
  their density is then held fixed); free-surface particles from eq. (19)
  (:func:`boundaries.free_surface_flags`) use eqs. (9) and (11), the rest eqs. (16)
  and (17); free-surface particles are not shifted, their neighbours only along the
  surface (:func:`boundaries.shifting_gradient`);
* the damping zone after each corrector (:func:`boundaries.damp`);
* probes sampled at multiples of ``problem.probe_interval`` (the step is clamped to
  hit them, as for snapshot times), returned as ``probe_u``, ``probe_w``,
  ``probe_eta``, ``probe_flag`` on (time, probe);
* a particle leaving the domain box ends the run as ``diverged``, naming it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from backends import driver
from backends.driver import Diverged, TimeLoop
from harness.problem import FLUID, KIND_NAMES, PISTON, Problem

from backends.sph import equations, ids
from backends.sph.ids import WALL_DEN_MIN

from . import boundaries, eos, forces, operators
from .compile import Kernels, reference_kernels
from .neighbours import VerletList, neighbour_skin


@dataclass
class PhaseTimes:
    """Wall time spent in each phase of the step, seconds."""

    neighbours: float = 0.0
    renormalisation: float = 0.0
    forces: float = 0.0
    integration: float = 0.0


@dataclass
class Evaluation:
    """Scratch arrays of one force evaluation (floating arrays of type ``dtype``)."""

    n: int
    dtype: type = np.float64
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
        n, f = self.n, self.dtype
        self.ax, self.az, self.drho, self.p, self.mu = (np.zeros(n, f) for _ in range(5))
        self.volume = np.zeros(n, f)
        self.bmat = np.zeros((n, 2, 2), f)
        self.bmat[:, 0, 0] = self.bmat[:, 1, 1] = 1.0
        self.det_a = np.ones(n, f)
        self.b_ok = np.zeros(n, np.uint8)
        self.wsum, self.cgx, self.cgz = (np.zeros(n, f) for _ in range(3))
        self.sgx, self.sgz = np.zeros(n, f), np.zeros(n, f)
        self.lap_norm = np.zeros((n, 3), f)
        self.gux, self.guz, self.gwx, self.gwz = (np.zeros(n, f) for _ in range(4))
        # float64 in either precision: the shifts are added to the float64 positions
        self.shift_dx, self.shift_dz = np.zeros(n), np.zeros(n)


#: ``specialise = auto`` compiles the specialised loops for a run of at least this many
#: particle-steps (about 25 s of the reference's time): short runs and tests keep the
#: generic loops. A specialised interaction compiles once per machine (then it comes from
#: numba's disk cache) and takes far longer than the generic one: measured from numba's
#: compile events on a 2-core machine running two other processes, 8-12 s for the exact
#: serial flavour, 7-44 s for the fast-math one (the standard scheme's the slowest), 28-33 s
#: for the exact parallel one and 72-81 s for the fast-math parallel one, against 5-7 s
#: (serial) and 15-25 s (parallel) for the generic loops; on the idle machine, with the
#: series-only diffusion, the standard scheme's fast-math serial interaction took 4.3 s
#: (gather) and 9.5 s (staged, ``pair_loop``)
SPECIALISE_WORK = 2e7


def specialise_loops(problem: Problem, mode: str) -> bool:
    """Whether a run uses the specialised interaction and table loops: ``on``, ``off``,
    or ``auto``: when particles x steps reach :data:`SPECIALISE_WORK`, the steps being
    t_end / :meth:`harness.problem.Problem.dt_bound` (an upper bound of every step) or
    ``max_steps`` if fewer."""
    if mode not in ("auto", "on", "off"):
        raise ValueError(f"specialise must be auto, on or off, not {mode!r}")
    if mode != "auto":
        return mode == "on"
    sp = problem.spec.scheme_params
    steps = problem.spec.t_end / problem.dt_bound()
    if int(sp.get("max_steps", 0) or 0) > 0:
        steps = min(steps, float(sp["max_steps"]))
    return problem.n * steps >= SPECIALISE_WORK


def staged_pairs(mode: str, fast: bool, stored: bool, diffusion: int) -> bool:
    """Whether the interaction runs as :func:`.forces.interact_lanes` (each row staged,
    the pairs in vector lanes) rather than the gather loop :func:`.forces.interact`
    (scheme parameter ``pair_loop``): ``lanes``, ``gather``, or ``auto``: the staged
    loop for the fast-math flavour's interaction from the Verlet candidates (the
    standard scheme's) where no pair reaches the power of Fourtakas's hydrostatic ratio
    (a library call would be made for every lane). Measured in one process
    (``docs/performance.md``): 1.14-1.26x on the standard flume and Taylor-Green, but
    0.92-1.07x where the pairs come from a stored table (the corrected scheme), whose
    gather loop already reads contiguous rows."""
    if mode not in ("auto", "gather", "lanes"):
        raise ValueError(f"pair_loop must be auto, gather or lanes, not {mode!r}")
    if mode != "auto":
        return mode == "lanes"
    return fast and not stored and diffusion != ids.DDT_FOURTAKAS


def uses_fastmath(problem: Problem) -> bool:
    """Whether a run's loops are the fast-math flavour (scheme parameter ``fastmath``,
    ``on`` unless set; a spec from before the parameter existed has it at its default)."""
    return problem.spec.scheme_params.get("fastmath", "on") == "on"


class Simulation(TimeLoop):
    """State and settings of one run and its step; :meth:`run` (the loop of
    :class:`backends.driver.TimeLoop`) returns the snapshot Dataset.

    ``kernels`` is the flavour of the compiled hot loops (:mod:`.compile`; default the
    serial reference); ``dtype`` the floating type of every per-particle field but
    the positions (which stay float64) and of the neighbour table's values.
    """

    def __init__(self, problem: Problem, progress=None, kernels: Kernels | None = None,
                 dtype=np.float64):
        self.pb = problem
        self.k = reference_kernels(uses_fastmath(problem)) if kernels is None else kernels
        self.dtype = dtype
        # sp, corrected, kernel, h, radius, c0, gamma, visc, ddt, laminar (ids.LAMINAR_*)
        vars(self).update(ids.scheme_settings(problem))
        sp = self.sp
        #: all the interaction pass needs (forces.ForceParams)
        self.force_params = forces.force_params(
            self.h, self.c0, problem.rho0, self.gamma, sp["alpha"], problem.nu,
            sp["ddt_coefficient"], problem.gravity[0], problem.gravity[1], self.visc,
            self.ddt, sp["laminar_form"], sp.get("continuity_form", "scheme"))
        self.progress = progress
        n = problem.n
        self.x, self.z = problem.x.copy(), problem.z.copy()
        self.u, self.w = problem.u.astype(dtype), problem.w.astype(dtype)
        self.rho = problem.rho.astype(dtype)
        self.mass = problem.mass.astype(dtype)
        self.kind = problem.kind.astype(np.int8)
        #: problem index of each particle; the reference never reorders its particles,
        #: a subclass may (backends.numba_parallel sorts them by cell)
        self.index = np.arange(n)
        self.moves = (self.kind == FLUID).astype(np.uint8)
        self.include = np.ones(n, np.uint8)
        #: the neighbour table of every evaluation (a Verlet list, searched again only
        #: when a particle has moved half the skin; the table itself is exact)
        self.skin = neighbour_skin(problem, self.radius, sp.get("neighbour_skin", 0.0))
        #: whether a pass other than the interaction reads the neighbour table
        #: whether the interaction and the table run with this run's switches compiled in
        #: (``specialise``; :meth:`.compile.Kernels.specialised`)
        self.specialise = specialise_loops(problem, sp.get("specialise", "auto"))
        self.needs_table = (self.corrected or sp["shifting"] != 0.0 or sp["shift_velocity"]
                            or self.laminar == ids.LAMINAR_CONSISTENT)
        self.table = VerletList(
            n, self.radius, self.skin, self.k, self.kernel, self.h,
            with_w=self.corrected or sp["shifting"] != 0.0,
            dtype=dtype,
            specialise=self.specialise)
        #: the continuous switch of the operators at the free surface (``fs_blend``)
        self.blending = bool(self.corrected and problem.free_surface
                             and sp.get("fs_blend", 0.0) > 0.0)
        #: the staged interaction loop (``pair_loop``; :func:`staged_pairs`)
        self.lanes = staged_pairs(sp.get("pair_loop", "auto"), self.k.fast, self.needs_table,
                                  self.force_params.diffusion)
        loop = "interact_lanes" if self.lanes else "interact"
        self.interact = (self.k.specialised(loop, forces.interact_flags(
            self.needs_table, self.corrected, self.kernel, self.force_params,
            self.blending)) if self.specialise else getattr(self.k, loop))
        #: eq. (7)'s power by multiplications in the fast-math loops (eos.whole_exponent)
        self.eos_whole = eos.whole_exponent(self.gamma, self.k.fast)
        self.ev = Evaluation(n, dtype)
        self.weight = np.ones(n if self.blending else 1, dtype)
        self.corr = np.zeros(n, np.uint8)
        self.self_w = equations.kernel_w(self.kernel, 0.0, self.h)
        self.times = PhaseTimes()
        self.steps = 0
        self.dt_min = math.inf
        self.dt_max = 0.0
        self.dt_free = math.inf
        self.t = 0.0
        # -- boundaries, piston, free surface (all off for a periodic all-fluid problem)
        self.bound = self.kind != FLUID
        self.has_bound = bool(self.bound.any())
        self.piston_mask = self.kind == PISTON
        self.index_masks()
        self.piston = problem.piston if self.piston_mask.any() else None
        if self.piston is not None:
            self.piston_x0 = self.x[self.piston_mask] - self.piston.position(0.0)
            self.u[self.piston_mask] = self.piston.velocity(0.0)
            self.w[self.piston_mask] = 0.0
        #: ``damping_form = wave``: the zone damps each particle's velocity about its
        #: running period mean (these, state carried by a checkpoint)
        self.damping_wave = (problem.damping is not None
                             and sp.get("damping_form", "velocity") == "wave")
        if self.damping_wave:
            if not problem.damping.period > 0.0:
                raise ValueError("damping_form=wave needs the damping zone's wave period")
            self.damp_u_mean = np.zeros(n, dtype)
            self.damp_w_mean = np.zeros(n, dtype)
        self.wall_eq18 = self.corrected and self.has_bound
        self.detect_fs = self.corrected and problem.free_surface
        self.fs = np.zeros(n, np.uint8)
        self.wall_mode = np.zeros(n, np.int8)
        self.stats = {"wall_eq18": 0, "wall_extrapolated": 0, "free_surface": 0,
                      "evaluations": 0}
        if self.wall_eq18:
            nrm = problem.normal
            if nrm is None:
                raise ValueError("the corrected scheme's wall pressure (eq. (18)) needs "
                                 "problem.normal for the boundary particles")
            self.normal_x = np.ascontiguousarray(nrm[:, 0], dtype=float)
            self.normal_z = np.ascontiguousarray(nrm[:, 1], dtype=float)

    def index_masks(self) -> None:
        """The indices of the boundary particles (``bound_at``) and of the piston's
        (``piston_at``, in piston_x0's order), from the masks ``bound`` and ``piston_mask``:
        assigning through indices costs a few microseconds where a mask over every particle
        cost 5-26 us a call at dp 0.02. A renumbering of the particles makes them anew."""
        self.bound_at = np.flatnonzero(self.bound)
        self.piston_at = np.flatnonzero(self.piston_mask)

    #: the Verlet list's cell searches so far and the fluid particles the wall guard put
    #: back on a wall's face (summed over the steps), carried by a checkpoint
    counters = ("neighbour_searches", "wall_guard_corrections")
    wall_guard_corrections: int = 0

    @property
    def neighbour_searches(self) -> int:
        return self.table.builds

    @neighbour_searches.setter
    def neighbour_searches(self, value: int) -> None:
        self.table.builds = int(value)

    def extra_attrs(self) -> dict:
        """The neighbour list's skin (m) and how often it was searched; with a wall guard,
        how many corrections it made."""
        out = {"neighbour_skin": self.skin, "neighbour_searches": self.table.builds,
               "specialised_loops": int(self.specialise),
               "fastmath_loops": int(self.k.fast),
               "pair_loop": "lanes" if self.lanes else "gather"}
        if self.sp.get("wall_guard", "none") != "none":
            out["wall_guard_corrections"] = int(self.wall_guard_corrections)
        return out

    @property
    def wk(self) -> np.ndarray:
        """W_ij of the current neighbour table."""
        return self.table.wk

    @property
    def fk(self) -> np.ndarray:
        """F_ij = (1/r) dW/dr of the current neighbour table."""
        return self.table.fk

    # -- one force evaluation -------------------------------------------------
    def piston_state(self, t: float) -> tuple[float, float, float]:
        """The piston's (X, X', X'') at time t (:meth:`.PistonMotion.state`), kept for the
        last t asked: a step asks for it several times at each of its three times, and
        between the compiled loops each call from Python took ~12 us (against 1.8 us in
        a loop of its own: the loops' data has pushed the interpreter's out of the
        caches; line timings of the corrected flume at dp 0.02)."""
        memo = self.__dict__.get("_piston_memo")
        if memo is None or memo[0] != t:
            memo = self._piston_memo = (t, self.piston.state(t))
        return memo[1]

    def piston_back(self, t: float) -> float:
        """x of the piston's back face at time t (its last particle layer - dp/2)."""
        if self.piston is None:
            return 0.0
        if "_piston_x0_min" not in self.__dict__:  # a re-sort permutes, never changes it
            self._piston_x0_min = float(self.piston_x0.min())
        return self._piston_x0_min + self.piston_state(t)[0] - 0.5 * self.pb.dp

    def evaluate(self, x, z, u, w, rho, t: float | None = None) -> float:
        """One force evaluation at state (x, z, u, w, rho) and time t (default self.t)."""
        t = self.t if t is None else t
        pb, ev, tab = self.pb, self.ev, self.table
        t0 = time.perf_counter()
        # the candidates; and the pairs r < radius with W_ij, F_ij for the passes that
        # read them (the interaction makes its pairs itself)
        tab.update(x, z, pb.domain, table=self.needs_table)
        t1 = time.perf_counter()
        volume = ev.volume
        self.k.particle_volume(self.mass, rho, volume)
        if self.corrected and self.has_bound:  # Table 2, steps 5-6: who stays in the neighbourhood
            self.k.include_mask(tab.nbr, tab.dx, tab.dz, tab.count, x, z, self.kind,
                                self.piston_back(t), self.piston is not None,
                                0.5 * pb.dp, self.include)
        consistent = self.laminar == ids.LAMINAR_CONSISTENT
        gradients = consistent or bool(self.sp["shift_velocity"])
        if self.detect_fs:  # Table 2, step 4: the sums of eq. (19)
            sums = operators.SUMS_SURFACE
        elif self.sp["shifting"] != 0.0:
            sums = operators.SUMS_SHEPARD
        else:
            sums = operators.SUMS_NONE
        if self.corrected or gradients:
            # B of eq. (4) (the velocity gradient needs it in the standard scheme too),
            # the kernel sums and the velocity gradients: one pass over the table
            min_det = self.sp["min_det"] if self.corrected else self.sp.get("min_det", 0.05)
            moments = (self.k.specialised("moments", (int(sums), bool(gradients)))
                       if self.specialise else self.k.moments)
            moments(tab.nbr, tab.dx, tab.dz, tab.count, self.wk, self.fk, volume,
                    self.include, min_det, self.self_w, sums, gradients, u, w, ev.bmat,
                    ev.det_a, ev.b_ok, ev.wsum, ev.cgx, ev.cgz, ev.gux, ev.guz, ev.gwx,
                    ev.gwz)
        elif sums == operators.SUMS_SHEPARD:
            self.k.kernel_sums(tab.nbr, tab.count, self.wk, self.fk, tab.dx, tab.dz, volume,
                               self.self_w, ev.wsum, ev.cgx, ev.cgz)
        n_surface = 0
        if self.corrected and not self.detect_fs:
            self.corr[:] = ev.b_ok
        if self.detect_fs:  # step 7: the standard operators at the free surface
            self.k.free_surface_flags(self.kind, ev.det_a, ev.b_ok, ev.bmat, ev.wsum,
                                      ev.cgx, ev.cgz, self.h, self.sp["fs_det_b"],
                                      self.sp["fs_kernel_sum"], self.sp["fs_grad_sum"],
                                      self.sp["fs_norm_b"], self.sp["fs_det_release"],
                                      self.fs)
            n_surface = self.k.surface_operators(ev.b_ok, self.fs, self.corr)
            if self.blending:
                self.k.correction_weights(self.kind, self.corr, ev.det_a,
                                          self.sp["fs_det_b"], self.sp["fs_blend"],
                                          self.weight)
        if consistent:
            self.k.laplacian_weights(tab.nbr, tab.dx, tab.dz, tab.count, self.fk, volume,
                                     self.include, self.h, ev.lap_norm)
        t2 = time.perf_counter()
        self.k.pressure(rho, pb.rho0, self.c0, self.gamma, self.sp["background_pressure"], ev.p,
                        self.eos_whole)
        if self.wall_eq18:  # Table 2, step 3
            a_piston = self.piston_state(t)[2] if self.piston is not None else 0.0
            self.k.wall_pressure(
                tab.nbr, tab.dx, tab.dz, tab.count, self.wk, self.fk, self.mass, rho,
                self.kind, self.include, self.normal_x, self.normal_z, pb.gravity[0],
                pb.gravity[1], a_piston, self.h, pb.rho0, self.sp["min_det"], WALL_DEN_MIN,
                ev.p, self.wall_mode)
        mu_max = self.interact(
            tab.pairs(), (tab.nbr, tab.dx, tab.dz, tab.count, tab.fk), self.needs_table,
            x, z, (self.mass, volume, rho, u, w, ev.p),
            self.kind, self.moves, self.include, self.corrected, self.corr,
            (self.blending, self.weight), ev.bmat,
            self.force_params, (ev.lap_norm, ev.gux, ev.guz, ev.gwx, ev.gwz),
            ev.ax, ev.az, ev.drho, ev.mu)
        if self.wall_eq18:  # wall density is not integrated: eq. (18) gives the pressure
            ev.drho[self.bound_at] = 0.0
        if self.wall_eq18 or self.detect_fs:
            st = self.stats
            st["evaluations"] += 1
            n_eq18, n_extrapolated = self.k.wall_mode_counts(self.wall_mode, self.bound_at)
            st["wall_eq18"] += n_eq18
            st["wall_extrapolated"] += n_extrapolated
            st["free_surface"] += n_surface
        t3 = time.perf_counter()
        self.times.neighbours += t1 - t0
        self.times.renormalisation += t2 - t1
        self.times.forces += t3 - t2
        return mu_max

    # -- one symplectic step --------------------------------------------------
    def step(self, dt_limit: float) -> float:
        """Advance one symplectic step of at most ``dt_limit`` from ``self.t``."""
        ev = self.ev
        t = self.t
        mu_max = self.evaluate(self.x, self.z, self.u, self.w, self.rho, t)
        a_max = self.k.max_acceleration(ev.ax, ev.az, self.moves)
        if self.sp["dt_fixed"] > 0.0:
            dt = self.sp["dt_fixed"]
        else:
            dt = equations.time_step(self.sp["cfl"], self.h, self.c0, a_max, mu_max,
                                     self.pb.nu, ids.has_laminar(self.visc))
        self.dt_free = dt  # what stability allows; the run loop checks it for a collapse
        dt = min(dt, dt_limit)
        t0 = time.perf_counter()
        xn, zn, un, wn, rhon = self.x, self.z, self.u, self.w, self.rho
        xh, zh, uh, wh, rhoh = self.stage_buffers("half")
        self.k.predictor(dt, xn, zn, un, wn, rhon, ev.ax, ev.az, ev.drho, self.moves,
                         xh, zh, uh, wh, rhoh)
        if self.has_bound:
            self.boundary_state(xh, uh, rhoh, t + 0.5 * dt)
        self.wrap(xh, zh)
        self.times.integration += time.perf_counter() - t0
        self.evaluate(xh, zh, uh, wh, rhoh, t + 0.5 * dt)
        t0 = time.perf_counter()
        x1, z1, u1, w1, rho1 = self.stage_buffers("next")
        self.k.corrector(dt, xn, zn, un, wn, rhon, rhoh, ev.ax, ev.az, ev.drho, self.moves,
                         x1, z1, u1, w1, rho1)
        if self.sp["shifting"] != 0.0:
            if self.detect_fs:
                # free surface: no shift at it, only along it next to it
                self.k.shifting_gradient(self.table.nbr, self.table.count, self.kind,
                                         self.fs, ev.cgx, ev.cgz, ev.sgx, ev.sgz)
                gx_c, gz_c = ev.sgx, ev.sgz
            else:
                gx_c, gz_c = ev.cgx, ev.cgz
            self.k.shift_displacements(dt, self.h, self.sp["shifting"], u1, w1, gx_c, gz_c,
                                       self.moves, ev.shift_dx, ev.shift_dz)
            if self.sp.get("shift_density", False):
                # the density follows the shift's volume change (last evaluation's table)
                tab = self.table
                self.k.shift_density(tab.nbr, tab.dx, tab.dz, tab.count, tab.fk,
                                     self.mass / rho1, self.include, self.kind, ev.shift_dx,
                                     ev.shift_dz, rho1)
            self.k.apply_shift(ev.shift_dx, ev.shift_dz, self.moves, self.sp["shift_velocity"],
                               u1, w1, ev.gux, ev.guz, ev.gwx, ev.gwz, x1, z1)
        if self.has_bound:
            self.boundary_state(x1, u1, rho1, t + dt)
            if self.sp.get("wall_guard", "none") == "kinematic":
                self.guard_walls(x1, z1, u1, w1)
        if self.pb.damping is not None:
            damping = self.pb.damping
            if self.damping_wave:
                self.k.damp_wave(dt, x1, u1, w1, self.kind, damping.x0, damping.x1,
                                 damping.lam, damping.period, self.damp_u_mean,
                                 self.damp_w_mean)
            else:
                self.k.damp(dt, x1, u1, w1, self.kind, damping.x0, damping.x1, damping.lam)
        self.wrap(x1, z1)
        self.x, self.z, self.u, self.w, self.rho = x1, z1, u1, w1, rho1
        self._stage["next"] = (xn, zn, un, wn, rhon)  # the next step writes into these
        self.times.integration += time.perf_counter() - t0
        self.t = t + dt
        self.steps += 1
        self.dt_min = min(self.dt_min, dt)
        self.dt_max = max(self.dt_max, dt)
        return dt

    def stage_buffers(self, name: str) -> tuple[np.ndarray, ...]:
        """(x, z, u, w, rho) arrays a step writes its half step (``half``) or its new state
        (``next``) into, every entry (:func:`.integrator.predictor`, ``corrector``):
        allocated once, not copied from the state at every step; ``next`` then swaps
        with the state the step started from. Made afresh whenever a field's shape or
        type no longer matches (a resume, a re-sort keep them; neither depends on their
        old contents)."""
        stage = self.__dict__.setdefault("_stage", {})
        bufs = stage.get(name)
        state = (self.x, self.z, self.u, self.w, self.rho)
        if bufs is None or any(b.shape != a.shape or b.dtype != a.dtype or b is a
                               for b, a in zip(bufs, state)):
            bufs = tuple(np.empty_like(a) for a in state)
            stage[name] = bufs
        return bufs

    def boundary_state(self, x, u, rho, t: float) -> None:
        """Prescribed piston position and velocity at time t; DBC density floor."""
        if self.piston is not None:
            xp, up, _ = self.piston_state(t)
            x[self.piston_at] = self.piston_x0 + xp
            u[self.piston_at] = up
        if not self.wall_eq18:
            self.k.clamp_density(rho, self.kind, self.pb.rho0)

    def wrap(self, x, z) -> None:
        d = self.pb.domain
        if d.periodic_x:
            self.k.wrap(x, d.xmin, d.lx)
        if d.periodic_z:
            self.k.wrap(z, d.zmin, d.lz)

    def check(self, t: float) -> None:
        d = self.pb.domain
        one = self.rho.dtype.type
        finite, ratio, i = self.k.state_health(
            self.x, self.z, self.u, self.w, self.rho, one(self.pb.rho0), one(1.0), d.xmin,
            d.xmax, d.zmin, d.zmax, self.has_bound and not d.periodic_x,
            self.has_bound and not d.periodic_z)
        if not finite:
            raise Diverged(t, "non-finite position, velocity or density")
        if self.has_bound:
            if i >= 0:
                raise Diverged(t, f"{KIND_NAMES[int(self.kind[i])]} particle "
                                  f"{int(self.index[i])} left the "
                                  f"domain at (x, z) = ({self.x[i]:.4g}, {self.z[i]:.4g}); box "
                                  f"[{d.xmin:.4g}, {d.xmax:.4g}] x [{d.zmin:.4g}, {d.zmax:.4g}]")
            self.check_walls(t)
        if ratio > self.sp["max_density_ratio"]:
            raise Diverged(t, f"density deviates by {ratio:.3g} of rho0 "
                              f"(limit max_density_ratio={self.sp['max_density_ratio']:g})")

    # -- walls: the no-penetration guard and the check that nothing got through --
    def wall_cells(self) -> dict:
        """What the guard and the wall check need, made on first use: per particle (so
        that numba_parallel's re-sort permutes them) the walls' normals into the fluid
        (``wall_nx``, ``wall_nz``) and which boundary particles form a wall's first layer
        (``wall_outer``, :func:`boundaries.first_layer`, from the initial lattice); a cell
        grid of side dp over the domain for :func:`boundaries.bin_boundary`; the piston's
        top."""
        cells = getattr(self, "_wall_cells", None)
        if cells is not None:
            return cells
        pb = self.pb
        nrm = pb.normal if pb.normal is not None else np.zeros((pb.n, 2))
        outer = boundaries.first_layer(pb.x, pb.z, pb.kind, np.ascontiguousarray(nrm[:, 0]),
                                       np.ascontiguousarray(nrm[:, 1]), pb.dp)
        self.wall_nx = np.ascontiguousarray(nrm[self.index, 0], dtype=float)
        self.wall_nz = np.ascontiguousarray(nrm[self.index, 1], dtype=float)
        self.wall_outer = outer[self.index]
        self.wall_flag = np.zeros(pb.n, np.int8)
        self.wall_next = np.full(pb.n, -1, np.int64)
        # the cell the lists hold each particle in (-1: none), in the lists' numbering
        self.wall_binned = np.full(pb.n, -1, np.int64)
        d, cell = pb.domain, float(pb.dp)
        ncx = max(1, int(math.ceil((d.xmax - d.xmin) / cell)))
        ncz = max(1, int(math.ceil((d.zmax - d.zmin) / cell)))
        top = (float(pb.z[pb.kind == PISTON].max()) + 0.5 * pb.dp if self.piston is not None
               else -math.inf)
        cells = dict(x0=float(d.xmin), z0=float(d.zmin), cell=cell, ncx=ncx, ncz=ncz,
                     head=np.full(ncx * ncz, -1, np.int64), near=np.zeros(ncx * ncz, np.uint8),
                     top=top)
        self._wall_cells = cells
        return cells

    def bin_walls(self, x, z) -> dict:
        c = self.wall_cells()
        self.k.bin_boundary(x, z, self.kind, c["x0"], c["z0"], c["cell"], c["ncx"], c["ncz"],
                            c["head"], self.wall_next, c["near"], self.wall_binned)
        return c

    def guard_walls(self, x, z, u, w) -> None:
        """``wall_guard = kinematic``: fluid behind a wall's face goes back onto it, without
        its velocity into the wall (:func:`boundaries.wall_guard`), at the end of a step."""
        c = self.bin_walls(x, z)
        # the check after the step reads the same boundary positions (the guard moves
        # fluid only): it uses this binning instead of making its own
        self._walls_binned = True
        self.k.wall_guard(x, z, u, w, self.kind, self.wall_outer, self.wall_nx, self.wall_nz,
                          0.5 * self.pb.dp, c["x0"], c["z0"], c["cell"], c["ncx"], c["ncz"],
                          c["head"], self.wall_next, c["near"], self.wall_flag)
        self.wall_guard_corrections += int(np.count_nonzero(self.wall_flag))

    def check_walls(self, t: float) -> None:
        """Diverged at the first fluid particle behind the piston or more than half a
        spacing inside a wall (:func:`boundaries.inside_walls`)."""
        c = self.wall_cells() if self.__dict__.pop("_walls_binned", False) else \
            self.bin_walls(self.x, self.z)
        back = self.piston_back(t) if self.piston is not None else -math.inf
        self.k.inside_walls(self.x, self.z, self.kind, self.wall_outer, self.wall_nx,
                            self.wall_nz, 0.5 * self.pb.dp, back, c["top"], c["x0"], c["z0"],
                            c["cell"], c["ncx"], c["ncz"], c["head"], self.wall_next,
                            c["near"], self.wall_flag)
        bad = np.flatnonzero(self.wall_flag)
        if bad.size:
            i = int(bad[np.argmin(self.index[bad])])
            f = int(self.wall_flag[i])
            where = ("behind the piston" if f == 1 else
                     f"inside the {KIND_NAMES[f - 1]} (past its first particle layer)")
            raise Diverged(t, f"fluid particle {int(self.index[i])} is {where} at (x, z) = "
                              f"({self.x[i]:.4g}, {self.z[i]:.4g})")

    # -- what the time loop (backends.driver.TimeLoop) asks of the solver -----
    def in_problem_order(self, a: np.ndarray) -> np.ndarray:
        """A new float64 (or integer) array of per-particle values in the problem's order."""
        out = np.empty(a.shape, np.float64 if a.dtype.kind == "f" else a.dtype)
        out[self.index] = a
        return out

    def snapshot(self) -> dict[str, np.ndarray]:
        p = np.empty_like(self.rho)
        self.k.pressure(self.rho, self.pb.rho0, self.c0, self.gamma,
                        self.sp["background_pressure"], p, self.eos_whole)
        if self.wall_eq18:  # boundary pressure of the last force evaluation, eq. (18)
            p[self.bound_at] = self.ev.p[self.bound_at]
        return {name: self.in_problem_order(a) for name, a in (
            ("x", self.x), ("z", self.z), ("u", self.u), ("w", self.w), ("p", p),
            ("rho", self.rho))}

    def sample_probes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """u, w (at ``problem.probes``), eta (at ``problem.eta_probes``) and the flags."""
        return driver.sample_probes(self.pb, self.kernel, self.h, self.x, self.z, self.u, self.w,
                                    self.rho, self.mass, self.kind)

    def host_fields(self) -> dict[str, np.ndarray]:
        return {k: self.in_problem_order(getattr(self, k)) for k in ("x", "z", "u", "w", "rho")}

    def load_fields(self, fields: dict[str, np.ndarray]) -> None:
        for k in ("x", "z", "u", "w", "rho"):
            a = np.asarray(fields[k], float)[self.index]
            setattr(self, k, a if k in ("x", "z") else a.astype(self.dtype))

    @property
    def holds_flags(self) -> bool:
        """Whether the free-surface flags carry over between evaluations (hysteresis)."""
        return self.detect_fs and self.sp["fs_det_release"] > self.sp["fs_det_b"]

    def extra_fields(self) -> dict[str, np.ndarray]:
        """The free-surface flags where their hysteresis makes them state; the damping
        zone's period means with ``damping_form = wave``."""
        out = {"free_surface": self.in_problem_order(self.fs.astype(float))} \
            if self.holds_flags else {}
        if self.damping_wave:
            out["damping_u_mean"] = self.in_problem_order(self.damp_u_mean)
            out["damping_w_mean"] = self.in_problem_order(self.damp_w_mean)
        return out

    def load_extra_fields(self, fields: dict[str, np.ndarray]) -> None:
        if self.holds_flags and "free_surface" in fields:
            self.fs[:] = (np.asarray(fields["free_surface"])[self.index] != 0)
        if self.damping_wave:
            for name in ("u", "w"):
                if f"damping_{name}_mean" in fields:
                    mean = np.asarray(fields[f"damping_{name}_mean"], float)
                    getattr(self, f"damp_{name}_mean")[:] = mean[self.index]

    def phase_times(self) -> dict[str, float]:
        return dict(self.times.__dict__)

    def load_phase_times(self, d: dict[str, float]) -> None:
        self.times = PhaseTimes(**d)


def simulate(problem: Problem, progress=None) -> xr.Dataset:
    return Simulation(problem, progress).run()
