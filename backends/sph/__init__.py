"""The SPH equations shared by every backend, written once (``docs/equations.md``).

* :mod:`.ids` -- the identifiers (particle kinds from ``harness.problem``, kernels,
  viscosity, density diffusion, laminar forms, wall-pressure outcomes);
* :mod:`.equations` -- the equations as plain scalar Python functions, one pair or
  one particle at a time, with every float constant written ``F(...)``;
* :mod:`.pairs` -- what one neighbour adds to a particle's sums in each pass,
  composed from :mod:`.equations`;
* :mod:`.targets` -- compiles both for the CPU (:mod:`.cpu`, numba ``njit``) and for
  CUDA device code in float32 or float64 (:func:`.targets.device_functions`).
"""
