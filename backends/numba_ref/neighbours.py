"""O(N) neighbour search with cell-linked lists (Hockney and Eastwood; Monaghan and
Lattanzio 1985), with optional periodic wrap in x and z.

Particles are binned into square cells no smaller than the kernel support radius,
by a counting sort (``cell_start`` / ``cell_order``); each particle then scans its
3 x 3 block of cells. The result is a fixed-stride neighbour table: for particle i,
``nbr[i, :count[i]]`` are its neighbours j != i with r_ij < radius, and beside them
dx = x_i - x_j and dz = z_i - z_j (minimum image on periodic axes). A table that
would overflow its stride reports the count needed so the caller can grow it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .compile import hot


@dataclass(frozen=True)
class Grid:
    """Cell grid: origin, cell sizes (>= the search radius), cell counts, periodic flags."""

    x0: float
    z0: float
    cx: float
    cz: float
    ncx: int
    ncz: int
    lx: float
    lz: float
    periodic_x: bool
    periodic_z: bool


def _axis(lo: float, hi: float, periodic: bool, coords: np.ndarray, radius: float):
    if periodic:
        length = hi - lo
        n = int(math.floor(length / radius))
        if n < 3:
            raise ValueError(
                f"periodic length {length:g} must hold at least 3 cells of the "
                f"kernel support {radius:g}"
            )
        return lo, length / n, n, length
    lo_p = min(lo, float(coords.min())) - radius
    hi_p = max(hi, float(coords.max())) + radius
    n = max(1, int(math.ceil((hi_p - lo_p) / radius)))
    return lo_p, radius, n, n * radius


def make_grid(domain, radius: float, x: np.ndarray, z: np.ndarray) -> Grid:
    """Cells over the domain on periodic axes, over the particles' box otherwise."""
    x0, cx, ncx, lx = _axis(domain.xmin, domain.xmax, domain.periodic_x, x, radius)
    z0, cz, ncz, lz = _axis(domain.zmin, domain.zmax, domain.periodic_z, z, radius)
    return Grid(x0, z0, cx, cz, ncx, ncz, lx, lz, domain.periodic_x, domain.periodic_z)


@njit(cache=True)
def bin_particles(x, z, x0, z0, cx, cz, ncx, ncz):
    """Counting sort of particles into cells. Returns (cell_of, cell_start, order).

    Particles outside the grid are clamped into the edge cells (they are found,
    only less efficiently); the caller checks the domain separately.
    """
    n = x.size
    ncell = ncx * ncz
    cell_of = np.empty(n, np.int64)
    counts = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        ix = int(math.floor((x[i] - x0) / cx))
        iz = int(math.floor((z[i] - z0) / cz))
        ix = min(max(ix, 0), ncx - 1)
        iz = min(max(iz, 0), ncz - 1)
        c = ix * ncz + iz
        cell_of[i] = c
        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    start = counts.copy()
    order = np.empty(n, np.int64)
    fill = counts[:-1].copy()
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return cell_of, start, order


@njit(inline="always")
def _neighbour_cell(j, n, periodic, length):
    """(cell index, image shift, valid) of the neighbour cell j on an axis of n cells:
    across a periodic edge the cell holds the images shifted by one period (the cells
    are >= the radius, and >= 3 per period); off a non-periodic edge there is none."""
    if 0 <= j < n:
        return j, 0.0, True
    if not periodic:
        return j, 0.0, False
    if j < 0:
        return j + n, -length, True
    return j - n, length, True


@hot
def build_table(x, z, radius, x0, z0, cx, cz, ncx, ncz, lx, lz, px, pz,
                nbr, dxs, dzs, counts):
    """Fill the neighbour table; returns the largest count found (> stride: overflow).

    counts[i] is the number of neighbours found; where it exceeds the stride only
    the first ``stride`` are stored and the caller must grow the table and rebuild.
    """
    n = x.size
    stride = nbr.shape[1]
    cell_of, start, order = bin_particles(x, z, x0, z0, cx, cz, ncx, ncz)
    r2max = radius * radius
    for i in prange(n):
        ci = cell_of[i]
        ix = ci // ncz
        iz = ci - ix * ncz
        k = 0
        for ddx in range(-1, 2):
            jx, shift_x, valid = _neighbour_cell(ix + ddx, ncx, px, lx)
            if not valid:
                continue
            for ddz in range(-1, 2):
                jz, shift_z, valid = _neighbour_cell(iz + ddz, ncz, pz, lz)
                if not valid:
                    continue
                c = jx * ncz + jz
                for s in range(start[c], start[c + 1]):
                    j = order[s]
                    if j == i:
                        continue
                    dx = x[i] - x[j]
                    dz = z[i] - z[j]
                    if shift_x != 0.0:
                        dx -= shift_x
                    if shift_z != 0.0:
                        dz -= shift_z
                    if dx * dx + dz * dz < r2max:
                        if k < stride:
                            nbr[i, k] = j
                            dxs[i, k] = dx
                            dzs[i, k] = dz
                        k += 1
        counts[i] = k
    return np.max(counts) if n > 0 else 0


class NeighbourTable:
    """Reusable neighbour table that grows its stride when a particle overflows it.

    ``build`` is the compiled :func:`build_table` of the flavour in use (serial by
    default); ``dtype`` the floating type of the stored dx, dz. Every pass over the
    pairs streams whole rows of the table, so the stride is kept at the largest count
    plus ``margin``: a first guess that proves too wide is trimmed once, after the
    first build, and an overflow grows it to the new largest count plus ``margin``
    (and rebuilds). A stride of 31 for at most 20 neighbours cost the multi-threaded
    backend ~10 % of its step, the table being the largest stream of memory traffic.
    """

    def __init__(self, n: int, stride: int = 32, build=None, dtype=np.float64,
                 margin: int = 3):
        self.n = n
        self.build = build_table if build is None else build
        self.dtype = dtype
        self.margin = int(margin)
        self._trimmed = False
        self._alloc(stride)

    def _alloc(self, stride: int) -> None:
        self.stride = stride
        # int32 indices: the table is streamed through at every pass over the pairs
        self.nbr = np.zeros((self.n, stride), np.int32)
        self.dx = np.zeros((self.n, stride), self.dtype)
        self.dz = np.zeros((self.n, stride), self.dtype)
        self.count = np.zeros(self.n, np.int64)

    def update(self, x, z, radius: float, grid: Grid) -> None:
        while True:
            worst = self.build(
                x, z, radius, grid.x0, grid.z0, grid.cx, grid.cz, grid.ncx, grid.ncz,
                grid.lx, grid.lz, grid.periodic_x, grid.periodic_z,
                self.nbr, self.dx, self.dz, self.count,
            )
            if worst <= self.stride:
                break
            self._alloc(int(worst) + self.margin)
        if not self._trimmed:
            self._trimmed = True
            keep = int(worst) + self.margin
            if self.stride > keep:
                self.stride = keep
                self.nbr = np.ascontiguousarray(self.nbr[:, :keep])
                self.dx = np.ascontiguousarray(self.dx[:, :keep])
                self.dz = np.ascontiguousarray(self.dz[:, :keep])

