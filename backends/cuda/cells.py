"""Cell lists built on the device, and the neighbour table they give.

The same cell-linked lists as the reference (``backends/numba_ref/neighbours.py``):
square cells no smaller than the support radius 2h, cell c = ix * ncz + iz, each
particle scanning its 3 x 3 block of cells, with periodic wrap on periodic axes.
On a non-periodic axis the cells of size 2h cover the fixed domain box plus one
cell on each side (:class:`CellGrid`): the reference's ``make_grid`` whenever every
particle is inside the box, as it must be (a particle outside ends the run as
diverged; until the check it is clamped into an edge cell, found, only less
efficiently). Here every stage is a kernel, one thread per particle (or per cell):

1. :func:`cell_keys` -- the cell key of each particle and a histogram of keys
   (atomic increments);
2. :func:`exclusive_scan` -- cell_start[c] = number of particles in cells < c, by
   one block: each thread sums a run of cells, the block scans the run totals in
   shared memory (Hillis and Steele), each thread writes its run's offsets;
3. :func:`scatter` -- a counting sort by key: particle i goes to the next free slot
   of its cell (an atomic counter per cell);
4. :func:`sort_cells` -- each cell's slots sorted by particle index (insertion
   sort, a few particles per cell). The atomic scatter leaves them in arbitrary
   order; sorted, the order is deterministic and the very one the reference's
   serial counting sort produces, so every neighbour sum below adds its terms in
   the reference's order;
5. :func:`neighbours` -- the table nbr[k, i] (k-major, so that the threads of a warp
   read consecutive addresses), count[i], and the largest count of a particle that
   overflowed the stride in flags[1] (the host then grows the table and repeats
   the step).

Float arithmetic is in the dtype ``F`` the kernels are built for; constants are
``F(...)`` so that float32 kernels never promote to float64.
"""

from __future__ import annotations

import math

import numba
from numba import cuda
import numpy as np


def build(F, scan_threads: int):
    """Compile (lazily) the cell-list kernels for float type ``F`` (np.float32/64)."""
    i32 = numba.int32
    HALF = F(0.5)

    @cuda.jit(device=True, inline=True)
    def minimum_image(d, length):
        # positions are wrapped into [lo, lo + L), so |d| < L and the reference's
        # d - L round(d / L) is d - L, d or d + L: the same values without a division
        # (they differ only at |d| = L/2 exactly, beyond the support radius <= L/3)
        if d > HALF * length:
            return d - length
        if d < -HALF * length:
            return d + length
        return d

    @cuda.jit(device=True, inline=True)
    def separation(xi, zi, xj, zj, lx, lz, px, pz):
        """r_i - r_j, minimum image on periodic axes (as the reference)."""
        dx = xi - xj
        dz = zi - zj
        if px:
            dx = minimum_image(dx, lx)
        if pz:
            dz = minimum_image(dz, lz)
        return dx, dz

    @cuda.jit(device=True, inline=True)
    def cell_on_axis(j, n, periodic):
        """Neighbour cell j of an axis of n cells: wrapped where periodic, -1 off the edge
        of a non-periodic axis."""
        if periodic:
            return (j + n) % n
        if j < 0 or j >= n:
            return -1
        return j

    @cuda.jit
    def zero_cells(counts, fill):
        c = cuda.grid(1)
        if c < counts.size:
            counts[c] = 0
            fill[c] = 0

    @cuda.jit
    def cell_keys(x, z, x0, z0, cx, cz, ncx, ncz, cell_of, counts):
        i = cuda.grid(1)
        if i >= x.size:
            return
        ix = int(math.floor((x[i] - x0) / cx))
        iz = int(math.floor((z[i] - z0) / cz))
        ix = min(max(ix, 0), ncx - 1)  # outside the grid: clamped to the edge cells
        iz = min(max(iz, 0), ncz - 1)
        c = ix * ncz + iz
        cell_of[i] = c
        cuda.atomic.add(counts, c, 1)

    @cuda.jit
    def exclusive_scan(counts, start):
        """start[c] = sum of counts[:c] for c <= ncell; launched as ONE block."""
        t = cuda.threadIdx.x
        nt = cuda.blockDim.x
        n = counts.size
        run = (n + nt - 1) // nt
        lo = min(t * run, n)
        hi = min(lo + run, n)
        total = 0
        for c in range(lo, hi):
            total += counts[c]
        sh = cuda.shared.array(scan_threads, i32)
        sh[t] = total
        cuda.syncthreads()
        d = 1
        while d < nt:  # inclusive scan of the run totals
            v = sh[t - d] if t >= d else 0
            cuda.syncthreads()
            sh[t] += v
            cuda.syncthreads()
            d *= 2
        offset = sh[t] - total
        for c in range(lo, hi):
            start[c] = offset
            offset += counts[c]
        if t == nt - 1:
            start[n] = sh[t]

    @cuda.jit
    def scatter(cell_of, start, fill, order):
        i = cuda.grid(1)
        if i < cell_of.size:
            c = cell_of[i]
            slot = cuda.atomic.add(fill, c, 1)
            order[start[c] + slot] = i

    @cuda.jit
    def sort_cells(start, order):
        c = cuda.grid(1)
        if c >= start.size - 1:
            return
        first = start[c]
        for a in range(first + 1, start[c + 1]):
            v = order[a]
            b = a - 1
            while b >= first and order[b] > v:
                order[b + 1] = order[b]
                b -= 1
            order[b + 1] = v

    @cuda.jit
    def neighbours(x, z, cell_of, start, order, ncx, ncz, lx, lz, px, pz, r2max,
                   nbr, count, flags):
        i = cuda.grid(1)
        if i >= x.size:
            return
        stride = nbr.shape[0]
        ci = cell_of[i]
        ix = ci // ncz
        iz = ci - ix * ncz
        xi = x[i]
        zi = z[i]
        k = 0
        for ddx in range(-1, 2):
            jx = cell_on_axis(ix + ddx, ncx, px)
            if jx < 0:
                continue
            for ddz in range(-1, 2):
                jz = cell_on_axis(iz + ddz, ncz, pz)
                if jz < 0:
                    continue
                c = jx * ncz + jz
                for s in range(start[c], start[c + 1]):
                    j = order[s]
                    if j == i:
                        continue
                    dx, dz = separation(xi, zi, x[j], z[j], lx, lz, px, pz)
                    if dx * dx + dz * dz < r2max:
                        if k < stride:
                            nbr[k, i] = j
                        k += 1
        count[i] = min(k, stride)
        if k > stride:  # overflow: flags[1] = the largest count, the host regrows
            cuda.atomic.max(flags, 1, k)

    return dict(separation=separation, zero_cells=zero_cells, cell_keys=cell_keys,
                exclusive_scan=exclusive_scan, scatter=scatter, sort_cells=sort_cells,
                neighbours=neighbours)


def _axis(lo: float, hi: float, periodic: bool, radius: float):
    """(origin, cell size, cells, length) of one axis, as the reference's ``_axis``:
    periodic, n = floor(L / radius) >= 3 cells of size L / n over [lo, hi); else cells
    of size radius over [lo - radius, hi + radius] (the reference's box when every
    particle lies in [lo, hi])."""
    if periodic:
        length = hi - lo
        n = int(math.floor(length / radius))
        if n < 3:
            raise ValueError(f"periodic length {length:g} must hold at least 3 cells of the "
                             f"kernel support {radius:g}")
        return lo, length / n, n, length
    lo_p, hi_p = lo - radius, hi + radius
    n = max(1, int(math.ceil((hi_p - lo_p) / radius)))
    return lo_p, radius, n, n * radius


class CellGrid:
    """Cell grid over the domain box: periodic axes wrap, the others carry a margin.

    ``x0, z0`` origin, ``cx, cz`` cell sizes, ``ncx, ncz`` cells, ``lx, lz`` the
    periodic lengths (on a non-periodic axis the grid's length, unused),
    ``px, pz`` the periodic flags.
    """

    def __init__(self, domain, radius: float):
        self.px, self.pz = bool(domain.periodic_x), bool(domain.periodic_z)
        self.x0, self.cx, self.ncx, self.lx = _axis(domain.xmin, domain.xmax, self.px, radius)
        self.z0, self.cz, self.ncz, self.lz = _axis(domain.zmin, domain.zmax, self.pz, radius)
        self.ncell = self.ncx * self.ncz


class NeighbourBuilder:
    """Device arrays of the cell lists and the neighbour table, and the launches."""

    def __init__(self, cuda, kernels, grid: CellGrid, n: int, stride: int, radius: float,
                 F, threads: int, scan_threads: int):
        self.cuda, self.k, self.g, self.n, self.F = cuda, kernels, grid, n, F
        self.threads, self.scan_threads = threads, scan_threads
        self.r2max = F(radius) * F(radius)
        self.cell_of = cuda.device_array(n, np.int32)
        self.order = cuda.device_array(n, np.int32)
        self.counts = cuda.device_array(grid.ncell, np.int32)
        self.fill = cuda.device_array(grid.ncell, np.int32)
        self.start = cuda.device_array(grid.ncell + 1, np.int32)
        self.count = cuda.device_array(n, np.int32)
        self.alloc(stride)

    def alloc(self, stride: int) -> None:
        self.stride = stride
        self.nbr = self.cuda.device_array((stride, self.n), np.int32)

    def blocks(self, m: int) -> int:
        return max(1, (m + self.threads - 1) // self.threads)

    def build(self, x, z, flags) -> None:
        """Cell lists and neighbour table for positions (x, z) (device arrays); a count
        above the stride is recorded in flags[1] (atomic maximum)."""
        g, k, F, t = self.g, self.k, self.F, self.threads
        bc, bp = self.blocks(g.ncell + 1), self.blocks(self.n)
        k["zero_cells"][bc, t](self.counts, self.fill)
        k["cell_keys"][bp, t](x, z, F(g.x0), F(g.z0), F(g.cx), F(g.cz), g.ncx, g.ncz,
                              self.cell_of, self.counts)
        k["exclusive_scan"][1, self.scan_threads](self.counts, self.start)
        k["scatter"][bp, t](self.cell_of, self.start, self.fill, self.order)
        k["sort_cells"][bc, t](self.start, self.order)
        k["neighbours"][bp, t](x, z, self.cell_of, self.start, self.order, g.ncx, g.ncz,
                               F(g.lx), F(g.lz), g.px, g.pz, self.r2max, self.nbr,
                               self.count, flags)
