"""What a backend receives: the run specification plus the particles built from it.

The harness builds a :class:`Problem` from a case; backends only compute. Every
array is float64 (or int8 for ``kind``) and has one entry per particle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .spec import RunSpec

FLUID, WALL, PISTON = 0, 1, 2
KIND_NAMES = {FLUID: "fluid", WALL: "wall", PISTON: "piston"}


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
    both ends, REFERENCES.md). ``amplitudes[k-1]`` is a_k in metres.
    """

    amplitudes: tuple[float, ...]
    omega: float
    phase: float = 0.0
    ramp_time: float = 0.0


@dataclass(frozen=True)
class DampingZone:
    """Velocity damping at the far end (paper eqs. (20)-(21), DualSPHysics form).

    v <- v * max(0, 1 - dt * lam * s^2), s = clamp((x - x0)/(x1 - x0), 0, 1).
    """

    x0: float
    x1: float
    lam: float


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
    #: optional hook the backend calls as progress(t, steps) after each step
    progress: Callable[[float, int], None] | None = None

    @property
    def n(self) -> int:
        return int(self.x.size)

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))
