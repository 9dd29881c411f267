"""The reference time loop on the multi-threaded kernels, with particles sorted by cell.

:class:`SortedSimulation` is :class:`backends.numba_ref.solver.Simulation` (the same
step, the same equations, the same compiled Python source) run with
:func:`backends.numba_ref.compile.parallel_kernels`, where every outer particle
loop is a ``prange`` over threads (the streaming ones, such as the predictor, only where
the threads spin between parallel regions: :func:`backends.numba_parallel.threads_spin`).
Two things are added:

* every ``sort_every`` steps the particles are renumbered in cell order (the
  stable counting sort of :func:`backends.numba_ref.neighbours.bin_particles`), so
  a particle's neighbours lie close to it in memory. Every per-particle array of
  the simulation and of its scratch evaluation is permuted together;
  ``Simulation.index`` keeps the problem index of each particle, so snapshots,
  kinds and messages are returned in the problem's order and compare one-to-one
  with the reference;
* ``dtype`` float32 stores the particle fields and the neighbour table's values in
  single precision (positions stay float64: at 15 m a float32 position resolves
  only ~1e-6 m, a few per cent of one step's displacement). numba's arithmetic
  follows its operands, so scalars and accumulators stay float64 inside the loops.
  A float32 density resolves only 6e-5 kg/m3 at 1000 kg/m3, i.e. c0^2 x 6e-5 of
  pressure (0.16 Pa in the wavemaker at c0 = 51 m/s); harness.crosscheck lists the
  measured differences from float64.

Only the summation order inside each particle's neighbour loop differs from the
reference (neighbours come in the sorted numbering), so float64 results agree with
it to round-off.
"""

from __future__ import annotations

import numpy as np

from backends.numba_parallel import threads_spin
from backends.numba_ref.compile import parallel_kernels
from backends.numba_ref.neighbours import bin_particles, make_grid
from backends.numba_ref.solver import Simulation, uses_fastmath
from harness.schemes import EXECUTION_DEFAULTS

#: per-particle arrays that are not permuted with the particles: the boundary's cell lists
#: (``wall_next``) and the map of particle to cell they were built from (``wall_binned``)
#: are in the numbering they were built in; :func:`backends.numba_ref.boundaries.bin_boundary`
#: sees the map change after a renumbering and builds them again. (The neighbour table
#: and its kernel values live in ``Simulation.table``, which follows a renumbering itself.)
_NOT_PERMUTED: frozenset[str] = frozenset({"wall_next", "wall_binned"})


class SortedSimulation(Simulation):
    """Simulation on the parallel kernels, re-sorted by cell every ``sort_every`` steps."""

    #: the sort count, carried by a checkpoint
    counters = Simulation.counters + ("sorts",)

    def __init__(self, problem, progress=None, sort_every: int = EXECUTION_DEFAULTS["sort_every"],
                 dtype=np.float64):
        super().__init__(problem, progress, kernels=parallel_kernels(
            uses_fastmath(problem), spinning=threads_spin()), dtype=dtype)
        self.sort_every = int(sort_every)
        self.sorts = 0

    def step(self, dt_limit: float) -> float:
        if self.sort_every > 0 and self.steps % self.sort_every == 0:
            self.sort_by_cell()
        return super().step(dt_limit)

    def sort_by_cell(self) -> None:
        """Renumber the particles in cell order, permuting every per-particle array."""
        grid = make_grid(self.pb.domain, self.radius, self.x, self.z)
        _, _, perm = bin_particles(self.x, self.z, grid.x0, grid.z0, grid.cx, grid.cz,
                                   grid.ncx, grid.ncz)
        n = self.pb.n
        if self.piston is not None:  # piston_x0 follows the piston particles' order
            full = np.zeros(n)
            full[self.piston_mask] = self.piston_x0
        # the neighbour table and its kernel values are rebuilt at every evaluation
        for obj in (self, self.ev):
            for name, a in list(vars(obj).items()):
                if (isinstance(a, np.ndarray) and a.ndim >= 1 and a.shape[0] == n
                        and name not in _NOT_PERMUTED):
                    setattr(obj, name, a[perm])
        if self.piston is not None:
            self.piston_x0 = full[perm][self.piston_mask]
        self.index_masks()
        self.table.renumber(perm)  # the Verlet list follows, no new search
        self.sorts += 1
