"""Compile every kernel of the cuda backend to PTX without a GPU, and report it.

    python benchmarks/cuda_ptx_check.py [--cc 9.0] [--out DIR]

Needs numba-cuda and libNVVM (``pip install "numba-cuda[cu13]"`` brings it; no
driver or GPU needed). Step 1 runs one step of tiny Taylor-Green problems (both
schemes, both precisions, the option sets the tests use) under the CUDA simulator
and of a tiny wavemaker (both schemes: walls, piston, eq. (18), eq. (19)) in a
subprocess and records the argument types of every kernel launch. Step 2
compiles each kernel for those types with ``numba.cuda.compile_ptx`` for the
given compute capability, as the GPU would at its first launch, and prints one
line per kernel: PTX size and, for the float32 kernels, the count of float64
arithmetic instructions (conversions excluded), which should be 0: a float64
literal in a float32 kernel would promote its arithmetic to float64.

This catches typing errors (unsupported functions, type unification) before a
GPU session is spent on them. Exit status 1 if a kernel fails to compile or a
float32 kernel computes in float64.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RECORD = r"""
import json, sys
import numpy as np
from harness.cases import get_case
from harness.resolve import make_spec
from backends.cuda import solver

def typ(a):
    if hasattr(a, "copy_to_host"):
        return ["array", np.dtype(a.dtype).name, a.ndim]
    if isinstance(a, (bool, np.bool_)):
        return ["scalar", "boolean"]
    if isinstance(a, (np.floating, np.integer)):
        return ["scalar", np.dtype(type(a)).name]
    if isinstance(a, int):
        return ["scalar", "int64"]
    if isinstance(a, float):
        return ["scalar", "float64"]
    raise TypeError(type(a))

seen = {}
class Rec:
    def __init__(self, name, k):
        self.name, self.k = name, k
    def __getitem__(self, cfg):
        launch = self.k[cfg]
        def call(*args):
            seen.setdefault(self.name, {})[json.dumps([typ(a) for a in args])] = 1
            return launch(*args)
        return call

DEVICE_FUNCTIONS = ("kernel_w", "kernel_f", "separation", "hydrostatic_ratio", "prescribe",
                    "damp_factor")
options = [("taylor_green", "standard", {}), ("taylor_green", "corrected", {}),
           ("taylor_green", "standard",
            {"viscosity": "laminar+artificial", "alpha": 0.1, "ddt": "molteni",
             "kernel": "cubic", "shifting": -2.0, "shift_velocity": True,
             "laminar_form": "consistent"}),
           ("wavemaker", "standard", {}), ("wavemaker", "corrected", {})]
for prec in ("float32", "float64"):
    for case, scheme, extra in options:
        if case == "wavemaker":
            spec = make_spec(case, scheme, dp=0.1, t_end=0.01, output_times=(0.01,),
                             probe_interval=0.01,
                             overrides={"max_steps": 1, "precision": prec, "flume_length": 1.0,
                                        "probe_x": 0.5, **extra})
        else:
            spec = make_spec(case, scheme, nx=8, t_end=1.0, output_times=(1.0,),
                             probe_interval=1.0,
                             overrides={"max_steps": 1, "precision": prec, **extra})
        sim = solver.CudaSimulation(get_case(case).build(spec), prec)
        sim.k = {n: Rec(n, k) for n, k in sim.k.items() if n not in DEVICE_FUNCTIONS}
        sim.nb.k = sim.k
        sim.step(1.0)
        sim.snapshot()
        for n in seen:
            seen[n] = seen[n]
    json.dump({n: list(v) for n, v in seen.items()}, sys.stdout)
    sys.stdout.write("\n")
    seen.clear()
"""


def record() -> dict[str, dict[str, list]]:
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _RECORD], env=env, cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip().splitlines()
    return {"float32": json.loads(out[0]), "float64": json.loads(out[1])}


def numba_type(t):
    import numba
    import numpy as np

    if t[0] == "array":
        return numba.types.Array(numba.from_dtype(np.dtype(t[1])), t[2], "C")
    return getattr(numba.types, t[1])


F64_OP = re.compile(r"^\s*(add|sub|mul|div|fma|neg|abs|sqrt|rcp|min|max|setp)\S*\.f64\b")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cc", default="9.0", help="compute capability (default 9.0: H100)")
    ap.add_argument("--out", help="write each kernel's PTX to this folder")
    args = ap.parse_args(argv)
    cc = tuple(int(v) for v in args.cc.split("."))
    sigs = record()
    import numpy as np
    from numba import cuda

    from backends.cuda import solver

    failed = 0
    for prec, by_kernel in sigs.items():
        ks = solver.kernels(np.dtype(prec).type, 128, 1024)
        for name, variants in sorted(by_kernel.items()):
            for v in variants:
                sig = tuple(numba_type(t) for t in json.loads(v))
                try:
                    ptx, _ = cuda.compile_ptx(ks[name].py_func, sig, cc=cc)
                except Exception as exc:  # noqa: BLE001 - report every kernel
                    failed += 1
                    print(f"FAIL {prec:8s} {name}: {type(exc).__name__}: "
                          f"{str(exc).splitlines()[0]}")
                    continue
                f64 = sum(1 for line in ptx.splitlines() if F64_OP.match(line))
                bad = prec == "float32" and f64 > 0
                failed += bad
                print(f"{'BAD ' if bad else 'ok  '} {prec:8s} {name:15s} ptx {len(ptx):7d} B, "
                      f"f64 arithmetic instructions {f64}")
                if args.out:
                    Path(args.out).mkdir(parents=True, exist_ok=True)
                    Path(args.out, f"{name}_{prec}.ptx").write_text(ptx)
    print("all kernels compile" + ("" if not failed else f"; {failed} problem(s)"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
