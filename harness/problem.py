"""What a backend receives: the run specification plus the particles built from it.

The harness builds a :class:`Problem` from a case; backends only compute. Every
array is float64 (or int8 for ``kind``) and has one entry per particle.
``docs/backends.md`` describes the whole contract (what comes back, and what the
harness does around a run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .spec import RunSpec

FLUID, WALL, PISTON = 0, 1, 2
KIND_NAMES = {FLUID: "fluid", WALL: "wall", PISTON: "piston"}

#: a diverged run's Dataset carries the state the divergence was detected in as
#: ``diverged_<field>`` on (particle) (:func:`add_diverged_state`); the harness moves
#: them to the run file's ``diverged_state`` group (the snapshots stay the completed,
#: finite ones), to show where and how a run blew up
DIVERGED_PREFIX, DIVERGED_GROUP = "diverged_", "diverged_state"
DIVERGED_FIELDS = ("x", "z", "u", "w", "p", "rho")

#: bits of a run's ``probe_flag`` (time, probe): the Shepard sum at the velocity probe
#: is below 0.5 (u, w are NaN); no free-surface crossing on the probe's vertical (eta NaN)
FLAG_VELOCITY_THIN, FLAG_ETA_NONE = 1, 2


@dataclass(frozen=True)
class Domain:
    """Axis-aligned box; periodic axes wrap positions and neighbour search."""

    xmin: float
    xmax: float
    zmin: float
    zmax: float
    periodic_x: bool = False
    periodic_z: bool = False

    @property
    def lx(self) -> float:
        return self.xmax - self.xmin

    @property
    def lz(self) -> float:
        return self.zmax - self.zmin


@dataclass(frozen=True)
class PistonMotion:
    """Prescribed horizontal motion of the ``PISTON`` particles.

    X(t) = F(t) * sum_k a_k sin(k (omega t + phase)), with the ramp
    F(s) = 1 - (1 - s)^3 (1 + 3 s), s = clamp(t / ramp_time, 0, 1) (zero slope at
    both ends; ``docs/conventions.md``, "Piston wavemaker"). ``amplitudes[k-1]`` is
    a_k in metres.
    """

    amplitudes: tuple[float, ...]
    omega: float
    phase: float = 0.0
    ramp_time: float = 0.0

    def _parts(self, t: float) -> tuple[float, float, float]:
        """Unramped S(t) and its first two time derivatives."""
        psi = self.omega * t + self.phase
        s0 = s1 = s2 = 0.0
        for k, a in enumerate(self.amplitudes, start=1):
            s0 += a * math.sin(k * psi)
            s1 += a * k * self.omega * math.cos(k * psi)
            s2 -= a * (k * self.omega) ** 2 * math.sin(k * psi)
        return s0, s1, s2

    def _ramp(self, t: float) -> tuple[float, float, float]:
        """F, F', F'' of the ramp (references.piston.ramp and its derivatives, at one
        time: :func:`references.piston.ramp_state`)."""
        from references.piston import ramp_state

        return ramp_state(t, self.ramp_time)

    def state(self, t: float) -> tuple[float, float, float]:
        """(X, X', X'') at time t: displacement, velocity and acceleration of the piston."""
        s0, s1, s2 = self._parts(float(t))
        f0, f1, f2 = self._ramp(float(t))
        return f0 * s0, f1 * s0 + f0 * s1, f2 * s0 + 2.0 * f1 * s1 + f0 * s2

    def position(self, t: float) -> float:
        return self.state(t)[0]

    def velocity(self, t: float) -> float:
        return self.state(t)[1]

    def acceleration(self, t: float) -> float:
        return self.state(t)[2]


@dataclass(frozen=True)
class DampingZone:
    """Velocity damping at the far end (paper eqs. (20)-(21), DualSPHysics form).

    v <- v * max(0, 1 - dt * lam * s^2), s = clamp((x - x0)/(x1 - x0), 0, 1).
    The paper prints the numerator as x - x1, which damps most at the zone's start
    and not at all at the wall; DualSPHysics (JDsDamping) uses x - x0, strongest at
    the far wall, as here (``docs/conventions.md``, "Damping zone"). The backends
    apply it (fluid particles, once per step after the corrector).
    """

    x0: float
    x1: float
    lam: float
    #: the wave period, for ``damping_form = wave`` (the period mean it damps about)
    period: float = 0.0


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle in the (x, z) plane."""

    xmin: float
    xmax: float
    zmin: float
    zmax: float

    @property
    def lx(self) -> float:
        return self.xmax - self.xmin

    @property
    def lz(self) -> float:
        return self.zmax - self.zmin


@dataclass(frozen=True)
class WaveTarget:
    """The wave a piston law was designed to make: height H (m), period T (s), the
    Stokes order of the paddle law (1 Biesel, 2 Madsen), in still water of the
    geometry's depth. An engine with its own wave generator builds its paddle from it."""

    height: float
    period: float
    order: int


#: the names of :attr:`CaseGeometry.walls`
WALL_NAMES = ("bed", "piston", "far_wall")


@dataclass(frozen=True)
class CaseGeometry:
    """The case as data, without particles: what an engine that makes its own particles
    needs to build the same case (``docs/backends.md``, "The case as data").

    Coordinates as the problem's (x along the flume or the box, z up). ``fluid`` is
    the region the fluid fills at t = 0; ``walls`` names the solid boundaries around
    it: ``bed`` (the plane z = fluid.zmin, under the fluid and the piston's travel),
    ``piston`` (the fluid-side face at x = fluid.xmin + X(t), X from ``piston``),
    ``far_wall`` (x = fluid.xmax); the piston and the far wall rise to ``wall_top``.
    ``still_water_depth`` is the depth of the still water above the bed (None: no free
    surface); ``damping`` the velocity damping zone; ``probes`` the velocity probe
    points (x, z) and ``eta_probes`` the x of the free-surface probes.
    """

    domain: Domain
    fluid: Box
    rho0: float
    gravity: tuple[float, float] = (0.0, 0.0)
    still_water_depth: float | None = None
    walls: tuple[str, ...] = ()
    wall_top: float | None = None
    piston: PistonMotion | None = None
    wave: WaveTarget | None = None
    damping: DampingZone | None = None
    probes: tuple[tuple[float, float], ...] = ()
    eta_probes: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        unknown = [w for w in self.walls if w not in WALL_NAMES]
        if unknown:
            raise ValueError(f"unknown wall(s) {', '.join(unknown)}; known: "
                             f"{', '.join(WALL_NAMES)}")

    @property
    def periodic(self) -> tuple[str, ...]:
        """The periodic axes: ``("x", "z")``, ``("x",)``, ... or ``()``."""
        return tuple(a for a, on in (("x", self.domain.periodic_x),
                                     ("z", self.domain.periodic_z)) if on)

    @property
    def still_water_level(self) -> float | None:
        """z of the still free surface (the bed plus the depth), None without one."""
        if self.still_water_depth is None:
            return None
        return self.fluid.zmin + self.still_water_depth


@dataclass
class Problem:
    """One fully specified simulation: spec, initial particles and physics context."""

    spec: RunSpec
    x: np.ndarray
    z: np.ndarray
    u: np.ndarray
    w: np.ndarray
    rho: np.ndarray
    mass: np.ndarray
    kind: np.ndarray
    domain: Domain
    dp: float
    h: float
    rho0: float
    c0: float
    nu: float = 0.0
    gravity: tuple[float, float] = (0.0, 0.0)
    free_surface: bool = False
    still_level: float = 0.0
    piston: PistonMotion | None = None
    damping: DampingZone | None = None
    probes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    eta_probes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    probe_interval: float = 0.0
    #: unit normal of each boundary particle, pointing into the fluid,
    #: shape (n, 2), zero for fluid particles (used by the corrected scheme's eq. (18))
    normal: np.ndarray | None = None
    #: case facts recorded in the run file's attributes (depth filled, spacings, ...)
    attrs: dict = field(default_factory=dict)
    #: optional hook the backend calls as progress(t, steps) after each step
    progress: Callable[[float, int], None] | None = None
    #: a state to continue from (harness.checkpoint.RunState), for backends that can
    resume: Any = None
    #: where to save the state every so often (harness.checkpoint.Checkpointer)
    checkpoint: Any = None
    #: the case as data (box, periodicity, depth, walls, piston law, damping, probes),
    #: for an engine that builds its own particles; set by the case
    geometry: CaseGeometry | None = None
    #: the backend's own options for this run (typed, defaults filled; empty for a
    #: backend without options), set by the runner from the backend label
    backend_options: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.x.size)

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))

    def dt_bound(self) -> float:
        """An upper bound of the time step: ``dt_fixed``, else CFL h / c0 (every scheme's
        acoustic limit, ``backends.sph.equations.time_step``, is at most that)."""
        sp = self.spec.scheme_params
        fixed = float(sp.get("dt_fixed", 0.0) or 0.0)
        if fixed > 0:
            return fixed
        return float(sp["cfl"]) * float(self.h) / float(self.c0)


def add_diverged_state(ds, state: dict[str, np.ndarray]) -> None:
    """What a backend adds to a diverged run's Dataset ``ds``: the state ``state``
    (x, z, u, w, p, rho per particle, in the snapshots' particle order) in which the
    divergence was detected, as ``diverged_<field>`` on (particle)."""
    for name in DIVERGED_FIELDS:
        ds[f"{DIVERGED_PREFIX}{name}"] = (("particle",), np.asarray(state[name], np.float64))
