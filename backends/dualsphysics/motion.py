"""The piston's motion file: the harness's piston law, sampled for DualSPHysics.

DualSPHysics moves a boundary with ``<mvrectfile>`` from a table of times and
displacements (``JMotionDataMov``): between rows the displacement is interpolated
linearly and each step moves the particles by the difference, so their velocity
over a step is that step's chord of X(t). The table here samples
:meth:`harness.problem.PistonMotion.state` every ``dt`` from 0 to past the end of
the run, with a header line (``#`` lines are skipped by the engine's reader) and
``;`` between the two columns ``time [s]`` and ``X [m]``; 17 significant digits,
so the file is the law itself, not a rounding of it.

The linear interpolation's error is at most (dt^2 / 8) max|X''|: 1.6e-7 m at the
default dt = 1 ms for the paper's paddle (max|X''| ~ 1.3 m/s^2), against a stroke of
0.12 m.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness.problem import PistonMotion

HEADER = "# time [s];x [m]  (sampled from the harness's PistonMotion)"


def default_dt(motion: PistonMotion) -> float:
    """min(1 ms, T / 2000)."""
    period = 2.0 * math.pi / motion.omega if motion.omega > 0 else math.inf
    return min(1e-3, period / 2000.0)


def sample(motion: PistonMotion, t_end: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, X(t)) every ``dt`` from 0 to t_end + 2 dt (at least two rows)."""
    n = int(math.ceil(t_end / dt)) + 3
    t = np.arange(n) * dt
    x = np.array([motion.state(float(v))[0] for v in t])
    return t, x


def write_motion_file(path: str | Path, motion: PistonMotion, t_end: float,
                      dt: float | None = None) -> dict:
    """Write the table to ``path``; returns what the case XML and the attrs need."""
    dt = default_dt(motion) if not dt else float(dt)
    t, x = sample(motion, t_end, dt)
    lines = [HEADER] + [f"{a:.17g};{b:.17g}" for a, b in zip(t, x)]
    Path(path).write_text("\n".join(lines) + "\n")
    return {"file": Path(path).name, "dt": dt, "rows": int(t.size), "duration": float(t[-1])}


def read_motion_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, X) of a motion file written by :func:`write_motion_file` (or any two-column
    ``;``, ``,`` or tab separated table with ``#`` comment lines)."""
    rows = []
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        for sep in (";", ",", "\t", " "):
            if sep in line:
                parts = [p for p in line.split(sep) if p.strip()]
                break
        else:
            parts = [line]
        rows.append((float(parts[0]), float(parts[1])))
    arr = np.array(rows, float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]
