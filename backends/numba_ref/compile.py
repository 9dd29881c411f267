"""One Python source, two compiled flavours of every hot particle loop.

Each hot function of this package is written once, with its outer loop over
particles as ``numba.prange`` and no write to another particle's entry (gather
only), so its iterations are independent. :func:`hot` compiles it for the
reference, ``njit`` with the on-disk cache (:func:`cached`): without ``parallel=True``
numba treats ``prange`` exactly as ``range``, so the reference stays one thread,
readable and bit-for-bit what a ``range`` loop gives. It also records the source, so that
:func:`parallel_kernels` can compile the very same function with
``parallel=True`` for the multi-threaded backend
(``backends.numba_parallel``): the equations exist once.

Rules the hot functions keep so that both flavours agree: no scalar carried from
one particle to the next (a maximum is written per particle into an array and
reduced with ``np.max`` after the loop: exact in any order), and no write to
``out[j]`` for a neighbour j. The counting sort of :func:`neighbours.bin_particles`
is inherently serial and is compiled once, serially, for both.

A hot loop registered with :func:`ranges` (the interactions) has a second hot function
over a range of particles, and the parallel flavour's specialised loop is a ``prange``
over such ranges, each run by that function compiled serially: inside a ``prange`` body
the switches of a specialised loop are not constants (see :func:`ranges`).

Fast-math flavours (``fastmath`` scheme parameter, default ``on``): the same sources
compiled once more with :data:`FAST_OPTIONS`, LLVM's fast-math flags but ``nnan`` and
``ninf`` (the compiler may reassociate sums, contract a multiply and an add into one
fused operation, take a reciprocal for a division; it may not assume that no value is
NaN or infinite, so a diverging state is still seen as one) and numpy's error model (a
float division by zero gives inf, it is not tested for at every division). The results
differ from the exact flavour's by round-off (``docs/performance.md`` has what was
measured); ``fastmath=off`` gives the exact loops, bit for bit the ``range`` loops of
the source.

A :class:`Kernels` is a flat namespace of the compiled hot functions, by name;
:class:`solver.Simulation` calls every hot loop through one.

The equations the loops call (``backends.sph``) are inlined into them, so the on-disk
cache of a loop holds them too; numba keys that cache on the loop's own file only, so
:func:`cached` adds the shared equations' source to the key: an edit there recompiles.
"""

from __future__ import annotations

import functools
import hashlib
import types
from pathlib import Path
from typing import Callable

import numba
from numba import njit
from numba.core.caching import FunctionCache

#: hot function name -> its Python source function (filled at import by ``@hot``)
_SOURCES: dict[str, types.FunctionType] = {}
#: hot functions the parallel flavour also runs on one thread (``@hot(serial=True)``):
#: loops that cost less than a parallel region even with spinning threads (the periodic
#: wrap, the count of eq. (18)'s modes over the boundary particles)
_SERIAL: set[str] = set()
#: streaming loops of a few flops per particle (``@hot(streaming=True)``: the predictor,
#: the corrector, the state check, the maxima, the volumes, the density floor, the
#: damping zone, the boundary cells' pass, the free-surface switch): parallel in the
#: flavour for spinning threads (:func:`parallel_kernels` ``spinning=True``), on one thread
#: in the one for sleeping threads, where each parallel region waits for a thread to wake. Measured
#: on the standard flume, two threads, serial and parallel compiles called alternately:
#: spinning, at dp 0.02 (29,127 particles) the predictor 0.040 -> 0.021 ms and the
#: corrector 0.068 -> 0.025 ms per call; sleeping (``OMP_WAIT_POLICY=passive``), every
#: parallel call took ~0.07-0.09 ms however small (at dp 0.04 the acceleration maximum
#: 0.007 -> 0.086 ms, the predictor 0.019 -> 0.092; ``docs/performance.md``)
_STREAMING: set[str] = set()

#: numba options of the fast-math flavours: every LLVM fast-math flag but nnan and ninf
#: (NaN and inf keep their meaning: the divergence checks test for them), and no test
#: for a zero divisor at each division
FAST_OPTIONS = {"fastmath": {"nsz", "arcp", "contract", "afn", "reassoc"},
                "error_model": "numpy"}

#: modules whose import registers every hot function
_MODULES = ("boundaries", "eos", "forces", "integrator", "neighbours", "operators")


@functools.lru_cache(maxsize=1)
def _shared_source_hash() -> str:
    """sha256 of the source of ``backends.sph``, the code inlined into every loop."""
    import backends.sph

    h = hashlib.sha256()
    for p in sorted(Path(backends.sph.__file__).parent.glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _stable_closure_hash(py_func) -> str | None:
    """sha256 of ``py_func``'s closure with every numba dispatcher in it replaced by its
    function's module and qualified name. numba keys a closure's cache entry on the
    pickled cell contents, and a pickled dispatcher differs from process to process, so
    a specialised loop (a closure over the inline body, :meth:`Kernels.specialised`)
    was never found again in a new process and was compiled in every one. The body's
    source is in the same module as the loop, whose file numba's index already stamps."""
    from numba.core.dispatcher import Dispatcher
    from numba.core.serialize import dumps

    if py_func.__closure__ is None:
        return None
    cvars = tuple(("dispatcher", c.cell_contents.py_func.__module__,
                   c.cell_contents.py_func.__qualname__)
                  if isinstance(c.cell_contents, Dispatcher) else c.cell_contents
                  for c in py_func.__closure__)
    return hashlib.sha256(dumps(cvars)).hexdigest()


class _SharedSourceCache(FunctionCache):
    """numba's on-disk function cache, its index key extended by :func:`_shared_source_hash`
    and, for a closure, its cells hashed stably (:func:`_stable_closure_hash`)."""

    def _index_key(self, sig, codegen):
        key = super()._index_key(sig, codegen)
        stable = _stable_closure_hash(self._py_func)
        if stable is not None:  # (sig, magic, (code hash, closure hash)): a stable closure hash
            key = (key[0], key[1], (key[2][0], stable))
        return (*key, _shared_source_hash())


def cached(**options):
    """``njit(**options)`` with the on-disk cache keyed also on ``backends.sph``'s source
    (for every compiled function that calls the shared equations)."""
    def decorate(f):
        dispatcher = njit(**options)(f)
        dispatcher._cache = _SharedSourceCache(dispatcher.py_func)
        return dispatcher
    return decorate


def hot(f: types.FunctionType | None = None, *, serial: bool = False,
        streaming: bool = False):
    """Compile ``f`` serially for the reference and record it for the parallel flavour.

    ``@hot(serial=True)`` marks a loop that does not gain from threads: the parallel
    flavour then compiles it without ``parallel=True`` as well. ``@hot(streaming=True)``
    marks a streaming loop that gains only while the threads spin between parallel
    regions (:data:`_STREAMING`).
    """
    if f is None:
        return functools.partial(hot, serial=serial, streaming=streaming)
    if serial and streaming:
        raise ValueError(f"{f.__name__}: serial and streaming exclude each other")
    if f.__name__ in _SOURCES and _SOURCES[f.__name__] is not f:
        raise ValueError(f"two hot functions are called {f.__name__!r}")
    _SOURCES[f.__name__] = f
    if serial:
        _SERIAL.add(f.__name__)
    if streaming:
        _STREAMING.add(f.__name__)
    return cached()(f)


#: hot function name -> its specialiser: ``factory(body, flags)`` returns a Python function
#: with the hot function's own arguments that calls ``body`` (the hot function's source
#: compiled ``inline="always"``) with the arguments that ``flags`` fixes replaced by them
_SPECIALISERS: dict[str, Callable] = {}


def specialiser(name: str):
    """Register the factory of :meth:`Kernels.specialised` for hot function ``name``.

    A hot loop is written once, generic over its switches (which scheme, which kernel,
    which diffusion term, periodic or not); they are run-time arguments, so the compiled
    loop holds every branch and tests them at every pair. The factory's wrapper passes
    them as constants of its closure instead, which numba compiles as compile-time
    constants: the same source, the unused branches gone. Measured on the flume at
    dp 0.04 (in one process, calls alternating): the corrected interaction 25 % and the
    table 22 % faster, the numbers bit-identical (``docs/performance.md``)."""
    def register(factory: Callable) -> Callable:
        if name not in _SOURCES:
            raise ValueError(f"no hot function {name!r} to specialise")
        _SPECIALISERS[name] = factory
        return factory
    return register


#: hot function name -> (its hot function over particle ranges, the factory of the parallel
#: flavour's specialised loop over those ranges) (:func:`ranges`)
_RANGES: dict[str, tuple[str, Callable]] = {}


#: particle ranges per thread of a parallel loop over ranges (:func:`ranges`): numba's
#: thread count when the loop is made (``numba.get_num_threads()``) times this. A loop that
#: asks numba for its thread count itself cannot be cached on disk, so the count is a
#: constant of each compiled loop (one per thread count). Each range costs a call with
#: all the loop's arguments: on the corrected flume (gather loop), 8 ranges on two threads
#: ran the interaction 2-4 % faster than 64 (1.600 against 1.663 ms per call at dp 0.02,
#: 0.371 against 0.380 at dp 0.04; the standard scheme's staged loop 2.104 against 2.111),
#: and 4 ranges per thread still share the work out evenly where a thread falls behind
RANGES_PER_THREAD = 4


def ranges(name: str, range_name: str):
    """Register ``factory(serial, m)`` as the parallel flavour's :meth:`Kernels.specialised`
    loop of hot function ``name``: a ``prange`` over ``m`` particle ranges (m =
    :data:`RANGES_PER_THREAD` x numba's thread count), each run by ``serial``, hot function
    ``range_name`` (``name``'s loop over the particles lo <= i < hi, its last two
    arguments) specialised with the same switches and compiled *without* ``parallel``.

    Why: numba outlines a ``prange`` body into a function of its own and hands it every
    value defined outside the loop as an argument, so the switches that a specialised
    wrapper fixes are constants in the serial loop but run-time values inside the parallel
    one, where every branch stays. Measured on the corrected flume at dp 0.02, one thread:
    specialising made the serial interaction 1.60x faster, the ``prange`` one 1.20x
    (``docs/performance.md``). Inside ``serial`` the switches are constants again."""
    def register(factory: Callable) -> Callable:
        for n in (name, range_name):
            if n not in _SPECIALISERS:
                raise ValueError(f"{n!r} has no specialiser")
        _RANGES[name] = (range_name, factory)
        return factory
    return register


@functools.lru_cache(maxsize=None)
def _inline_body(name: str):
    return njit(inline="always")(_SOURCES[name])


class Kernels:
    """The compiled hot functions of one flavour, as attributes (``k.interact(...)``)."""

    def __init__(self, flavour: str, functions: dict[str, Callable], options=None):
        self.flavour = flavour
        self.__dict__.update(functions)
        self._options = dict(options or {})
        self._specialised = {}

    def __repr__(self) -> str:
        return f"<Kernels {self.flavour}: {len(self.__dict__) - 3} functions>"

    @property
    def fast(self) -> bool:
        """Whether this flavour's loops are compiled with :data:`FAST_OPTIONS`."""
        return "fastmath" in self._options

    def specialised(self, name: str, flags: tuple) -> Callable:
        """Hot function ``name`` of this flavour with the switches ``flags`` compiled in
        (:func:`specialiser`): called with the same arguments as ``getattr(self, name)``,
        the ones ``flags`` fixes ignored, and giving the same numbers. Compiled once per
        flavour and flags, and cached on disk like every hot function."""
        parallel = self._options.get("parallel", False) and name not in _SERIAL
        over_ranges = parallel and name in _RANGES
        # a loop over ranges has their number compiled in: one per thread count
        m = RANGES_PER_THREAD * numba.get_num_threads() if over_ranges else 0
        key = (name, tuple(flags), m)
        if key not in self._specialised:
            # the flavour's options (fast-math), parallel only for a loop that is so
            opts = {k: v for k, v in self._options.items() if k != "parallel"}
            if over_ranges:  # a prange over ranges, each run serially
                range_name, factory = _RANGES[name]
                fn = factory(Kernels(f"{self.flavour}_ranges", {}, options=opts).specialised(
                    range_name, flags), m)
            else:
                fn = _SPECIALISERS[name](_inline_body(name), tuple(flags))
            tag = "_".join(str(int(f)) for f in flags)
            fn.__qualname__ = f"{_SOURCES[name].__qualname__}__{self.flavour}__{tag}"
            fn.__module__ = _SOURCES[name].__module__
            fn.__doc__ = _SOURCES[name].__doc__
            if parallel:
                opts["parallel"] = True
            self._specialised[key] = cached(**opts)(fn)
        return self._specialised[key]


def _register_all() -> None:
    import importlib

    for m in _MODULES:
        importlib.import_module(f"{__package__}.{m}")


@functools.lru_cache(maxsize=2)
def reference_kernels(fast: bool = False) -> Kernels:
    """The reference flavour: the module-level dispatchers created by ``@hot``; with
    ``fast``, the same sources compiled serially with :data:`FAST_OPTIONS`."""
    import importlib

    _register_all()
    if fast:
        return Kernels("serial_fast", {
            name: cached(**FAST_OPTIONS)(_flavour_copy(f, "fast"))
            for name, f in _SOURCES.items()}, options=FAST_OPTIONS)
    out = {}
    for name, f in _SOURCES.items():
        out[name] = getattr(importlib.import_module(f.__module__), name)
    return Kernels("serial", out)


def _flavour_copy(f: types.FunctionType, tag: str) -> types.FunctionType:
    """``f`` under its own qualified name, so numba's on-disk cache (keyed by the
    qualified name, not by the ``parallel`` or fast-math flags) keeps the flavours
    apart."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__, f.__defaults__,
                           f.__closure__)
    g.__qualname__ = f"{f.__qualname__}__{tag}"
    g.__module__ = f.__module__
    g.__doc__ = f.__doc__
    g.__kwdefaults__ = f.__kwdefaults__
    return g


@functools.lru_cache(maxsize=4)
def parallel_kernels(fast: bool = False, spinning: bool = True) -> Kernels:
    """The multi-threaded flavour: each hot source compiled with ``parallel=True``
    (lazily: numba compiles on first call, or loads its cache) but the ``serial`` ones,
    and the ``streaming`` ones only with ``spinning`` threads (:data:`_STREAMING`); with
    ``fast``, also with :data:`FAST_OPTIONS`. Both ``spinning`` settings share every
    compiled loop but the streaming ones (the same names, so the same disk cache)."""
    _register_all()
    extra = FAST_OPTIONS if fast else {}
    tag = "parallel_fast" if fast else "parallel"

    def compiled(name, f):
        one_thread = name in _STREAMING and not spinning
        return cached(parallel=name not in _SERIAL and not one_thread, **extra)(
            _flavour_copy(f, f"{tag}_1t" if one_thread else tag))
    return Kernels(tag, {name: compiled(name, f) for name, f in _SOURCES.items()},
                   options={"parallel": True, **extra})
