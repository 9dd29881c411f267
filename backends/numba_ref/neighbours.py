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

from backends.sph import cpu as eq

from .compile import hot, specialiser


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


@hot
def build_candidates(x, z, reach, x0, z0, cx, cz, ncx, ncz, lx, lz, px, pz, cand, ccount):
    """The Verlet candidates: every j != i with r_ij < ``reach`` (= the support radius
    plus the skin), indices only, in ascending j; returns the largest count (> stride:
    overflow).

    The 3 x 3 cell scan of :func:`build_table`. Each row is then sorted by j, so that
    the neighbour table :func:`compact_table` makes from it, and with it the order of
    every particle's sums, depends only on the positions of that moment: not on when
    the list was last searched, on the skin, or on a resume from a checkpoint."""
    n = x.size
    stride = cand.shape[1]
    cell_of, start, order = bin_particles(x, z, x0, z0, cx, cz, ncx, ncz)
    r2max = reach * reach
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
                            cand[i, k] = j
                        k += 1
        ccount[i] = k
        if k <= stride:  # ascending j: the order of i's sums depends on nothing else
            _insertion_sort(cand[i], k)
    return np.max(ccount) if n > 0 else 0


@njit(inline="always")
def _insertion_sort(row, m):
    """Sort row[:m] in place (m ~ 40, nearly sorted already by the cell scan)."""
    for a in range(1, m):
        v = row[a]
        b = a - 1
        while b >= 0 and row[b] > v:
            row[b + 1] = row[b]
            b -= 1
        row[b + 1] = v


@njit(inline="always")
def minimum_image(d, periodic, length):
    """d on a periodic axis brought to the nearest image (|d| <= length / 2): the pairs
    of a table are closer than a third of a period, so the image is unique and the
    arithmetic the one :func:`build_table` does (x_i - x_j, then -/+ one period)."""
    if periodic:
        if d > 0.5 * length:
            d -= length
        elif d < -0.5 * length:
            d += length
    return d


@hot
def compact_table(x, z, radius, lx, lz, px, pz, kernel, h, with_w, cand, ccount,
                  nbr, dxs, dzs, wk, fk, counts):
    """The neighbour table from the Verlet candidates: the j with r_ij < ``radius`` now,
    with dx, dz, and the kernel values F_ij (and W_ij where ``with_w``) in the same pass
    (what :func:`backends.numba_ref.operators.kernel_table` does for a built table).
    Returns the largest count (> stride: overflow, the caller grows and redoes it)."""
    n = x.size
    stride = nbr.shape[1]
    r2max = radius * radius
    c_w, c_f = eq.kernel_factors(kernel, h)
    for i in prange(n):
        k = 0
        for c in range(ccount[i]):
            j = cand[i, c]
            dx = minimum_image(x[i] - x[j], px, lx)
            dz = minimum_image(z[i] - z[j], pz, lz)
            if dx * dx + dz * dz < r2max:
                if k < stride:
                    nbr[i, k] = j
                    dxs[i, k] = dx
                    dzs[i, k] = dz
                k += 1
        counts[i] = k
        # the kernel values over the row just written, in a loop of its own: no branch
        # and contiguous rows, so the compiler runs it in vector registers (the same
        # arithmetic per pair: r from the stored values, in the table's float type)
        for q in range(min(k, stride)):
            a = dxs[i, q]
            b = dzs[i, q]
            r = np.sqrt(a * a + b * b)
            if with_w:
                wk[i, q] = eq.kernel_w_with(kernel, r, h, c_w)
            fk[i, q] = eq.kernel_f_with(kernel, r, h, c_f)
    return np.max(counts) if n > 0 else 0


@specialiser("compact_table")
def _compact_table_fixed(body, flags):
    """:func:`compact_table` with (periodic x, periodic z, kernel, with_w) fixed."""
    px_c, pz_c, kernel_c, with_w_c = flags

    def compact_table_fixed(x, z, radius, lx, lz, px, pz, kernel, h, with_w, cand, ccount,
                            nbr, dxs, dzs, wk, fk, counts):
        return body(x, z, radius, lx, lz, px_c, pz_c, kernel_c, h, with_w_c, cand, ccount,
                    nbr, dxs, dzs, wk, fk, counts)
    return compact_table_fixed


@hot(streaming=True)
def max_displacement(x, z, xref, zref, lx, lz, px, pz):
    """max_i |r_i - r_i(reference)| (minimum image on periodic axes); a maximum
    reduction, the same number in any order."""
    d2 = 0.0
    for i in prange(x.size):
        dx = minimum_image(x[i] - xref[i], px, lx)
        dz = minimum_image(z[i] - zref[i], pz, lz)
        d2 = max(d2, dx * dx + dz * dz)
    return math.sqrt(d2)


@hot
def renumber_candidates(cand, ccount, perm, inverse, out, out_count):
    """Candidates after the particles were renumbered (new particle q is old perm[q]):
    row q is old row perm[q] with every index j mapped to inverse[j], sorted (each row
    its own, so the parallel flavour shares the rows out over the threads)."""
    for q in prange(perm.size):
        old = perm[q]
        m = ccount[old]
        out_count[q] = m
        for c in range(m):
            out[q, c] = inverse[cand[old, c]]
        _insertion_sort(out[q], m)  # ascending j again, as a search leaves them


def neighbour_skin(problem, radius: float, fraction: float) -> float:
    """The Verlet skin in metres: ``fraction`` of the support radius, reduced where a
    periodic axis would otherwise hold fewer than 3 cells of radius + skin (the cell
    search needs 3; the skin only saves searches, so a smaller one is always safe)."""
    if fraction < 0:
        raise ValueError(f"neighbour_skin {fraction:g} must be >= 0")
    skin = fraction * radius
    d = problem.domain
    for periodic, length in ((d.periodic_x, d.lx), (d.periodic_z, d.lz)):
        if periodic:
            skin = min(skin, max(0.0, length / 3.0 * (1.0 - 1e-9) - radius))
    return skin


class PackedRows:
    """Row arrays of one width, each row right behind the one before: ``(n, width)``
    C-contiguous views of flat buffers that hold ``width + margin`` columns.

    The passes over the pairs read a particle's row from its first slot to its count and
    then the next particle's, so the slots between a count and the width are memory
    traffic that carries nothing. The rows are therefore exactly as wide as the largest
    count (:meth:`fit`), and the ``margin`` columns of spare memory let a width that grows
    by a few slots be viewed again without a new allocation. Measured (one process, the
    same state stepped alternately, corrected flume dp 0.02, 19.3 neighbours on average,
    at most 20): rows of 20 slots instead of the largest count plus 3 (23) made a step of
    the reference 1.06-1.07x faster and numba_parallel's two-thread step 1.05-1.07x,
    bit-identical (``docs/neighbours.md``).

    A new view reorders where the rows lie, so after :meth:`fit` the rows must be filled
    again; :meth:`tighten` narrows filled rows and keeps their contents."""

    def __init__(self, n: int, dtypes: dict, margin: int):
        self.n, self.margin = int(n), int(margin)
        self._dtypes = dict(dtypes)
        self.width = -1
        self._capacity = -1
        self._buffers: dict[str, np.ndarray] = {}

    def fit(self, width: int) -> None:
        """View the rows at ``width`` columns (contents undefined), allocating buffers of
        ``width + margin`` columns where the present ones are too small."""
        width = max(0, int(width))
        if width > self._capacity:
            self._capacity = width + self.margin if width > 0 else 0
            self._buffers = {name: np.zeros(self.n * self._capacity, dt)
                             for name, dt in self._dtypes.items()}
        self._view(width)

    def tighten(self, largest: int) -> None:
        """After a fill whose largest count was ``largest``: narrow rows wider than
        ``largest + 2 margin`` to ``largest``, keeping each row's first ``largest``
        slots."""
        largest = int(largest)
        if self.width <= largest + 2 * self.margin:
            return
        kept = {name: getattr(self, name)[:, :largest].copy() for name in self._dtypes}
        self._view(largest)
        for name, a in kept.items():
            getattr(self, name)[:, :] = a

    def _view(self, width: int) -> None:
        self.width = width
        size = self.n * width
        for name, buf in self._buffers.items():
            setattr(self, name, buf[:size].reshape(self.n, width))


class VerletList:
    """The neighbour table of every force evaluation from a Verlet list with a skin.

    Candidates are searched by the cell-linked lists (:func:`build_candidates`) within
    ``radius + skin``, with the positions of that moment kept as the reference. At each
    evaluation the table (``nbr``, ``dx``, ``dz``, ``count``: the pairs with r < radius,
    as :class:`NeighbourTable` holds them) and the kernel values ``wk``, ``fk`` come from
    the candidates in one pass (:func:`compact_table`); the cell search is redone only
    when some particle has moved more than skin / 2 since the reference: a pair now
    closer than the radius was then closer than radius + skin, so no neighbour is ever
    missed. The table is exact at every evaluation, each particle's neighbours in
    ascending index: a run's numbers do not depend on the skin or on how often the
    list was searched (only the time spent does), and a resumed run is bit-identical
    to a straight one. ``skin = 0`` searches at every evaluation.

    ``builds`` counts cell searches, ``evaluations`` tables made; both go into a run's
    attributes (``neighbour_builds``, ``neighbour_evaluations``) with the skin.

    The widths of the candidate rows and of the table are counted, not guessed: with
    ``stride = 0`` (the default) the first search and the first table are each one pass
    that only counts (a zero-width array stores nothing, and the loop returns the largest
    count), then the rows are made exactly that wide (:class:`PackedRows`, with ``margin``
    spare columns of memory behind them) and filled. The guess it replaces (4 (radius /
    dp)^2 + 8 slots, trimmed to the count after the first table) allocated and threw away
    338 MB in the first step of Taylor-Green nx 512 (262,144 particles, corrected: 31
    slots for 20 neighbours), memory that a virtual machine whose host maps guest memory
    in lazily is slow to touch the first time. A later overflow widens the rows to the new
    largest count and redoes the pass; a width more than ``2 margin`` above the largest
    count is narrowed to it.
    """

    def __init__(self, n: int, radius: float, skin: float, kernels, kernel: int, h: float,
                 with_w: bool, stride: int = 0, dtype=np.float64, margin: int = 3,
                 specialise: bool = False):
        if skin < 0:
            raise ValueError(f"neighbour skin {skin:g} must be >= 0")
        self.n, self.radius, self.skin = n, float(radius), float(skin)
        self.k, self.kernel, self.h, self.with_w = kernels, kernel, float(h), bool(with_w)
        self.dtype, self.margin = dtype, int(margin)
        #: the table's loop with its switches compiled in (compile.Kernels.specialised)
        self.specialise = bool(specialise)
        self.builds = 0
        self.evaluations = 0
        self.valid = False
        reach_ratio = ((radius + skin) / radius) ** 2
        self._cand = PackedRows(n, {"cand": np.int32}, margin)
        self._cand.fit(int(stride * reach_ratio) + margin if stride > 0 else 0)
        self.ccount = np.zeros(n, np.int64)
        self._table = PackedRows(n, {"nbr": np.int32, "dx": dtype, "dz": dtype,
                                     "wk": dtype, "fk": dtype}, margin)
        self._table.fit(stride)
        self.count = np.zeros(n, np.int64)
        self.xref = np.zeros(n)
        self.zref = np.zeros(n)
        self.lx = self.lz = 0.0
        self.px = self.pz = False

    # the arrays live in PackedRows; these names are what the loops are handed
    cand = property(lambda self: self._cand.cand)
    nbr = property(lambda self: self._table.nbr)
    dx = property(lambda self: self._table.dx)
    dz = property(lambda self: self._table.dz)
    wk = property(lambda self: self._table.wk)
    fk = property(lambda self: self._table.fk)
    stride = property(lambda self: self._table.width)

    def invalidate(self) -> None:
        """Search again at the next update (the particles were changed from outside)."""
        self.valid = False

    def _search(self, x, z, grid: Grid) -> None:
        reach = self.radius + self.skin
        while True:
            worst = self.k.build_candidates(
                x, z, reach, grid.x0, grid.z0, grid.cx, grid.cz, grid.ncx, grid.ncz,
                grid.lx, grid.lz, grid.periodic_x, grid.periodic_z, self.cand, self.ccount)
            if worst <= self._cand.width:
                break
            self._cand.fit(int(worst))
        self._cand.tighten(int(worst))
        self.xref[:] = x
        self.zref[:] = z
        self.builds += 1
        self.valid = True

    def due(self, x, z) -> bool:
        """Whether the candidates must be searched again before the next table."""
        if not self.valid:
            return True
        moved = self.k.max_displacement(x, z, self.xref, self.zref, self.lx, self.lz,
                                        self.px, self.pz)
        return 2.0 * moved > self.skin

    def pairs(self) -> tuple:
        """What a loop that makes its pairs itself from the candidates needs (the
        ``pairs`` argument of :func:`backends.numba_ref.forces.interact`)."""
        return (self.cand, self.ccount, self.radius, self.lx, self.lz, self.px, self.pz,
                self.kernel, self.h)

    def update(self, x, z, domain, table: bool = True) -> None:
        """The candidates for positions (x, z), searched again if due; with ``table``
        also the neighbour table and kernel values at these positions."""
        # the periods of the minimum image (the grid's lengths on periodic axes, which are
        # the domain's; unused on the others): the cell grid itself is made only for a
        # search, not at every evaluation
        self.px, self.pz = bool(domain.periodic_x), bool(domain.periodic_z)
        self.lx = float(domain.lx) if self.px else 0.0
        self.lz = float(domain.lz) if self.pz else 0.0
        if self.due(x, z):
            self._search(x, z, make_grid(domain, self.radius + self.skin, x, z))
        if not table:
            return
        compact = (self.k.specialised("compact_table",
                                      (self.px, self.pz, self.kernel, self.with_w))
                   if self.specialise else self.k.compact_table)
        while True:
            worst = compact(
                x, z, self.radius, self.lx, self.lz, self.px, self.pz, self.kernel, self.h,
                self.with_w, self.cand, self.ccount, self.nbr, self.dx, self.dz, self.wk,
                self.fk, self.count)
            if worst <= self._table.width:
                break
            self._table.fit(int(worst))
        self._table.tighten(int(worst))
        self.evaluations += 1

    def renumber(self, perm: np.ndarray) -> None:
        """Follow a renumbering of the particles (new particle q is old ``perm[q]``)
        without a new search: candidate rows and indices and the reference positions."""
        if not self.valid:
            return
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(perm.size)
        cand = self.cand.copy()  # the rows are rewritten in place, from a copy
        ccount = self.ccount.copy()
        self.k.renumber_candidates(cand, ccount, perm, inverse, self.cand, self.ccount)
        self.xref = self.xref[perm]
        self.zref = self.zref[perm]


class NeighbourTable:
    """Reusable neighbour table, searched in full at every update (the straight build
    that :class:`VerletList` is checked against), in the same packed rows.

    ``build`` is the compiled :func:`build_table` of the flavour in use (serial by
    default); ``dtype`` the floating type of the stored dx, dz. The rows are as wide as
    the largest count (:class:`PackedRows`): an overflow widens them and rebuilds, and
    rows more than ``2 margin`` wider than the largest count (a first guess) are
    narrowed to it.
    """

    nbr = property(lambda self: self._rows.nbr)
    dx = property(lambda self: self._rows.dx)
    dz = property(lambda self: self._rows.dz)
    stride = property(lambda self: self._rows.width)

    def __init__(self, n: int, stride: int = 32, build=None, dtype=np.float64,
                 margin: int = 3):
        self.n = n
        self.build = build_table if build is None else build
        self.dtype = dtype
        self.margin = int(margin)
        # int32 indices: the table is streamed through at every pass over the pairs
        self._rows = PackedRows(n, {"nbr": np.int32, "dx": dtype, "dz": dtype}, margin)
        self._rows.fit(stride)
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
            self._rows.fit(int(worst))
        self._rows.tighten(int(worst))
