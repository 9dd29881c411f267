"""The shared equations compiled for the CPU: ``numba.njit(inline="always")``, float64.

Every function of :mod:`.equations` and :mod:`.pairs` is an attribute of this module
(filled by :func:`.targets.fill`); the reference backend's compiled loops call them as
``eq.name(...)`` (``from backends.sph import cpu as eq``), and numba inlines them there.
They can also be called from Python, as any numba function.
"""

from __future__ import annotations

from numba import njit

from .targets import fill

fill(globals(), float, njit(inline="always"))
