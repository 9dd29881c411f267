"""Where the CUDA backend runs: numba-cuda on a GPU, or numba's CUDA simulator.

``numba.cuda`` is imported lazily (:func:`cuda_module`): the backend is listed by
``sph-harness backends`` on machines without numba-cuda or without a GPU, and the
simulator is chosen by ``NUMBA_ENABLE_CUDASIM=1`` in the environment *before*
``numba.cuda`` is first imported in the process (numba reads it once).

Launch sizes: on a GPU a block of 128 threads for particle kernels and one block
of 1024 for the cell-count scan; under the simulator every thread is a Python
thread, so both are 32 (the results do not depend on them).
"""

from __future__ import annotations

import os
import time


def simulator_requested() -> bool:
    """True when the environment asks numba for its CUDA simulator."""
    return os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0")


def cuda_module():
    """``numba.cuda`` (numba-cuda where installed, else numba's built-in target)."""
    from numba import cuda

    return cuda


def using_simulator(cuda=None) -> bool:
    cuda = cuda or cuda_module()
    return ".simulator" in getattr(cuda.to_device, "__module__", "")


def implementation(cuda=None) -> str:
    """"numba-cuda" (the NVIDIA-maintained package) or "numba built-in"."""
    cuda = cuda or cuda_module()
    impl = getattr(cuda, "implementation", "")
    return "numba-cuda" if impl == "NVIDIA" else "numba built-in"


def status() -> tuple[bool, str]:
    """(usable, one-line reason): what :meth:`CudaBackend.available` reports."""
    try:
        cuda = cuda_module()
    except Exception as exc:  # noqa: BLE001 - numba-cuda missing or broken
        return False, (f"numba-cuda is not importable ({type(exc).__name__}: {exc}); "
                       "install it with 'pip install numba-cuda'")
    if using_simulator(cuda):
        return True, ("numba CUDA simulator (NUMBA_ENABLE_CUDASIM=1): kernels run as Python "
                      "threads on the CPU, correct but very slow (tests only)")
    try:
        ok = cuda.is_available()
    except Exception as exc:  # noqa: BLE001
        return False, f"no CUDA device: {type(exc).__name__}: {exc}"
    if not ok:
        why = ""
        try:
            why = cuda.cuda_error() or ""
        except Exception:  # noqa: BLE001 - older numba has no cuda_error()
            pass
        if not why:
            try:
                from numba.cuda.cudadrv import nvvm

                if not nvvm.is_available():
                    why = "libNVVM (the CUDA compiler numba uses) was not found"
            except Exception:  # noqa: BLE001
                pass
        why = " ".join(str(why).split()) or "numba.cuda.is_available() is false"
        return False, f"no CUDA device: {why}"
    try:
        dev = cuda.get_current_device()
        name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
        cc = ".".join(map(str, dev.compute_capability))
        return True, f"CUDA device {name} (compute capability {cc}), {implementation(cuda)}"
    except Exception as exc:  # noqa: BLE001
        return False, f"no CUDA device: {type(exc).__name__}: {exc}"


def launch_sizes(cuda=None) -> tuple[int, int]:
    """(threads per block of particle kernels, threads of the one-block scan)."""
    return (32, 32) if using_simulator(cuda) else (128, 1024)


class _HostEvent:
    """Stand-in for a CUDA event under the simulator (which records no time)."""

    def __init__(self):
        self.t = 0.0

    def record(self, stream=0):
        self.t = time.perf_counter()

    def synchronize(self):
        pass

    def elapsed_time(self, other) -> float:
        return (other.t - self.t) * 1e3


def events(n: int, cuda=None) -> list:
    """n timing events: CUDA events on a GPU, host clocks under the simulator."""
    cuda = cuda or cuda_module()
    if using_simulator(cuda):
        return [_HostEvent() for _ in range(n)]
    return [cuda.event(timing=True) for _ in range(n)]
