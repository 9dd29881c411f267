"""Check and time the ``cuda`` backend on a real GPU (used by benchmarks/gpu_check.sh).

    python benchmarks/gpu_bench.py env
    python benchmarks/gpu_bench.py crosscheck [--nx 32] [--steps 100] [--json FILE]
    python benchmarks/gpu_bench.py time [--sizes 316 1000 auto] [--json FILE]

``crosscheck``: Taylor-Green (perturbed lattice, so that B and the neighbour sets
are not trivial), both schemes, the variable time step, ``--steps`` steps on the
numba reference and on the GPU in float64 and float32; prints the largest relative
difference of x, z (minimum image), u, w, rho against the reference. Exit status 1
if float64 exceeds 1e-10.

``time``: particle-steps per second of the GPU backend on Taylor-Green at each
nx (N = nx^2; "auto" = the largest nx whose arrays fit in 80 % of the free GPU
memory, capped by --max-nx), float32 and float64, fixed time step, steps timed
after warm-up steps (which also compile the kernels), with the phase split from
CUDA events. The initial lattice is ordered by column, which is also a cell-friendly
order; a long run disorders the particles (the backend does not re-sort them).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FIELDS = ("x", "z", "u", "w", "rho")
#: device bytes per particle (float arrays, int32 arrays, neighbour table of stride 32)
BYTES = {"float64": 34 * 8 + 4 * 4 + 32 * 4, "float32": 34 * 4 + 4 * 4 + 32 * 4}


def _spec(scheme, nx, precision, steps, **extra):
    from harness.resolve import make_spec

    ov = {"max_steps": steps, "precision": precision, **extra}
    return make_spec("taylor_green", scheme, nx=nx, t_end=1.0, output_times=(1.0,),
                     probe_interval=1.0, overrides=ov)


def cmd_env(args) -> int:
    import numba

    from backends.cuda.device import implementation, status

    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")
    try:
        from importlib.metadata import version

        print(f"numba-cuda {version('numba-cuda')}")
    except Exception as exc:  # noqa: BLE001
        print(f"numba-cuda: not installed ({exc})")
    ok, why = status()
    print(f"cuda backend available: {ok}: {why}")
    if ok:
        print(f"implementation: {implementation()}")
    return 0 if ok else 2


def cmd_crosscheck(args) -> int:
    from harness.cases import get_case
    from harness.registry import get_backend

    case = get_case("taylor_green")
    rows, worst64 = [], 0.0
    for scheme in ("standard", "corrected"):
        extra = {"perturbation": 0.1}
        t0 = time.perf_counter()
        ref = get_backend("numba").run(case.build(_spec(scheme, args.nx, "float64", args.steps,
                                                        **extra)))
        t_ref = time.perf_counter() - t0
        for prec in ("float64", "float32"):
            t0 = time.perf_counter()
            got = get_backend("cuda").run(case.build(_spec(scheme, args.nx, prec, args.steps,
                                                           **extra)))
            t_gpu = time.perf_counter() - t0
            row = {"scheme": scheme, "precision": prec, "nx": args.nx, "steps": args.steps,
                   "status": got.attrs["status"], "ref_status": ref.attrs["status"],
                   "t_gpu": got.attrs["t_reached"], "t_ref": ref.attrs["t_reached"],
                   "wall_ref_s": t_ref, "wall_gpu_s": t_gpu}
            for f in FIELDS:
                a, b = got[f].values[-1], ref[f].values[-1]
                d = a - b
                if f in ("x", "z"):
                    d = d - np.round(d)  # length 1
                row[f] = float(np.abs(d).max() / np.abs(b).max())
            row["max"] = max(row[f] for f in FIELDS)
            if prec == "float64":
                worst64 = max(worst64, row["max"])
            rows.append(row)
            print(f"crosscheck {scheme:9s} {prec}: " + ", ".join(f"{f} {row[f]:.2e}"
                                                              for f in FIELDS)
                  + f"  (status {row['status']}, t {row['t_gpu']:.6g} vs {row['t_ref']:.6g})",
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    ok = worst64 <= 1e-10
    print(f"float64 agreement after {args.steps} steps: {worst64:.3g} "
          f"({'PASS' if ok else 'FAIL'} at 1e-10)")
    return 0 if ok else 1


def _largest_nx(precision: str, max_nx: int) -> int:
    from numba import cuda

    free, _total = cuda.current_context().get_memory_info()
    n = 0.8 * free / BYTES[precision]
    return int(min(max_nx, math.isqrt(int(n))))


def _problem(scheme, nx):
    from harness.cases import get_case

    spec = _spec(scheme, nx, "float64", 0, dt_fixed=0.01 / nx)  # ~ CFL 0.1
    return get_case("taylor_green").build(spec)


def _time_one(problem, precision, steps, warm):
    from numba import cuda

    from backends.cuda.solver import CudaSimulation

    t0 = time.perf_counter()
    sim = CudaSimulation(problem, precision)
    t_setup = time.perf_counter() - t0
    for _ in range(warm):
        sim.step(1.0)
    cuda.synchronize()
    before = dict(sim.times)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(1.0)
    cuda.synchronize()
    wall = time.perf_counter() - t0
    phases = {k: (sim.times[k] - before[k]) / steps * 1e3 for k in sim.times}
    try:
        free, total = cuda.current_context().get_memory_info()
        used = (total - free) / 2**30
    except Exception:  # noqa: BLE001 - the simulator has no memory info
        used = math.nan
    row = {"scheme": problem.spec.scheme, "precision": precision,
           "nx": int(round(math.sqrt(problem.n))), "particles": problem.n,
           "steps": steps, "ms_per_step": wall / steps * 1e3,
           "particle_steps_per_s": problem.n * steps / wall, "setup_s": t_setup,
           "phase_ms": phases, "stride": sim.nb.stride, "regrowths": sim.retries,
           "gpu_mem_used_gib": used}
    del sim
    return row


def _resources() -> None:
    """Registers per thread of the compiled hot kernels (spills show as local memory)."""
    from backends.cuda import solver

    for key, ks in solver._KERNELS.items():
        for name in ("neighbours", "moments", "interact"):
            try:
                regs = ks[name].get_regs_per_thread()
                local = ks[name].get_local_mem_per_thread()
            except Exception as exc:  # noqa: BLE001 - informative only
                regs, local = f"n/a ({type(exc).__name__})", "n/a"
            print(f"resources {key[0]} {name}: registers/thread {regs}, local bytes {local}")


def cmd_time(args) -> int:
    from numba import cuda

    rows = []
    for size in args.sizes:
        if size == "auto":  # the same nx for both precisions: the larger need decides
            nx = min(_largest_nx(p, args.max_nx) for p in args.precisions)
        else:
            nx = int(size)
        n = nx * nx
        steps = int(min(args.max_steps, max(args.min_steps, args.budget / n)))
        for scheme in (args.schemes if size != "auto" else args.schemes[:1]):
            t0 = time.perf_counter()
            problem = _problem(scheme, nx)
            t_build = time.perf_counter() - t0
            for precision in args.precisions:
                try:
                    row = _time_one(problem, precision, steps, args.warm)
                except Exception as exc:  # noqa: BLE001 - report and go on
                    print(f"time {scheme} {precision} nx={nx}: FAILED {type(exc).__name__}: "
                          f"{exc}", flush=True)
                    continue
                row.update(size=size, build_s=t_build)
                rows.append(row)
                ph = ", ".join(f"{k[:5]} {v:.3g}" for k, v in row["phase_ms"].items())
                print(f"time {scheme:9s} {precision} nx={nx:6d} N={n:.3e}: "
                      f"{row['particle_steps_per_s']:.3e} particle-steps/s, "
                      f"{row['ms_per_step']:.3g} ms/step ({steps} steps; ms: {ph}); "
                      f"GPU memory {row['gpu_mem_used_gib']:.1f} GiB; host build "
                      f"{t_build:.1f} s, device setup {row['setup_s']:.1f} s", flush=True)
                dealloc = getattr(cuda.current_context(), "deallocations", None)
                if dealloc is not None:  # free the last run's arrays now (not simulated)
                    dealloc.clear()
            del problem
    _resources()
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    print("\n| scheme | precision | nx | particles | particle-steps/s | ms/step |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['scheme']} | {r['precision']} | {r['nx']} | {r['particles']:.3e} | "
              f"{r['particle_steps_per_s']:.3e} | {r['ms_per_step']:.3g} |")
    return 0 if rows else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("env")
    c = sub.add_parser("crosscheck")
    c.add_argument("--nx", type=int, default=32)
    c.add_argument("--steps", type=int, default=100)
    c.add_argument("--json")
    t = sub.add_parser("time")
    t.add_argument("--sizes", nargs="+", default=["316", "1000", "auto"])
    t.add_argument("--precisions", nargs="+", default=["float32", "float64"])
    t.add_argument("--schemes", nargs="+", default=["standard", "corrected"],
                   help="schemes timed (only the first at the 'auto' size)")
    t.add_argument("--max-nx", type=int, default=12000)
    t.add_argument("--budget", type=float, default=5e8,
                   help="particle-steps per configuration (steps = budget / N, clamped)")
    t.add_argument("--min-steps", type=int, default=5)
    t.add_argument("--max-steps", type=int, default=200)
    t.add_argument("--warm", type=int, default=3)
    t.add_argument("--json")
    args = ap.parse_args(argv)
    return {"env": cmd_env, "crosscheck": cmd_crosscheck, "time": cmd_time}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
