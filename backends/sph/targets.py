"""Compile the shared equations (:mod:`.equations`, :mod:`.pairs`) for each target.

A target is a module object whose attributes are the compiled functions: each
function is copied with that module's dictionary as its globals, in which ``F`` is
the target's float type and every name of another shared function is its compiled
copy, so calls between shared functions stay within the target. Compiled code calls
them as ``eq.kernel_f(...)`` with ``eq`` the target module:

* :mod:`.cpu`: ``numba.njit(inline="always")`` with ``F = float`` (float64), for the
  reference's ``@hot`` loops (inlined, so their on-disk cache holds everything);
* :func:`device_functions`: ``numba.cuda.jit(device=True, inline=True)`` with ``F`` =
  ``np.float32`` or ``np.float64``, for the kernels of ``backends.cuda``.
"""

from __future__ import annotations

import functools
import types

import numpy as np

from . import equations, ids, pairs

#: the modules whose functions every target compiles
SOURCES = (equations, pairs)


def shared_functions() -> dict[str, types.FunctionType]:
    """name -> Python function of every function defined in :data:`SOURCES`."""
    out = {}
    for mod in SOURCES:
        for name, value in vars(mod).items():
            if isinstance(value, types.FunctionType) and value.__module__ == mod.__name__:
                out[name] = value
    return out


def fill(namespace: dict, float_type, decorate) -> None:
    """Put into ``namespace`` (a module's dictionary) ``F = float_type``, the
    identifiers, ``math`` and every shared function compiled by ``decorate``, each a
    copy whose globals are ``namespace``."""
    import math

    namespace.update({k: v for k, v in vars(ids).items() if not k.startswith("_")})
    namespace["math"] = math
    namespace["F"] = float_type
    compiled = {}
    for name, f in shared_functions().items():
        g = types.FunctionType(f.__code__, namespace, name, f.__defaults__, f.__closure__)
        g.__qualname__ = name
        g.__module__ = namespace["__name__"]
        g.__doc__ = f.__doc__
        compiled[name] = decorate(g)
    namespace.update(compiled)


@functools.lru_cache(maxsize=None)
def device_functions(float_type) -> types.ModuleType:
    """The shared functions as CUDA device functions computing in ``float_type``.

    Under numba's CUDA simulator they stay the Python copies: its device-function
    wrapper only swaps the ``cuda`` module in a function's globals (scanning all of
    them at every call), and these functions use no ``cuda``.
    """
    from numba import config, cuda

    name = f"{__package__}.cuda_{np.dtype(float_type).name}"
    mod = types.ModuleType(name, f"The shared equations as CUDA device functions, "
                                 f"{np.dtype(float_type).name}.")
    if config.ENABLE_CUDASIM:
        fill(mod.__dict__, float_type, lambda f: f)
    else:
        fill(mod.__dict__, float_type, cuda.jit(device=True, inline=True))
    return mod
