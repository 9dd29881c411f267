"""A/B of one scheme parameter in one process: two simulations of the same spec, one per
value, stepped alternately in blocks; thread CPU time per step (median over the rounds),
each one's phase split, and how far their states drifted apart.

Alternating whole processes did not work on the 2-core development machine (the same
loop took 1.9-4.0 ms from one process to the next, the host's load); within one process
the two sides see the same machine state, so their ratio is what to read. Usage::

    python3 benchmarks/param_ab.py wavemaker --variant case4 --dp 0.04 --param fastmath=off,on
    python3 benchmarks/param_ab.py taylor_green --scheme corrected --nx 128 \\
        --param fastmath=off,on --rounds 10 --block 10 --warmup 20

Extra fixed parameters: ``--set NAME=VALUE`` (repeatable). The numba reference's
Simulation only (``backends.numba_ref``); it is a measuring tool, not part of the
harness.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from backends.numba_ref.solver import PhaseTimes, Simulation
from harness.cases import get_case
from harness.cli_types import assignment
from harness.resolve import make_spec


def _simulation(args, name: str, value) -> Simulation:
    over = {**dict(args.set), name: value}
    over.setdefault("specialise", "on")
    spec = make_spec(args.case, args.scheme, dp=args.dp, nx=args.nx, t_end=1e3,
                     variant=args.variant, overrides=over)
    # the precision is the backend's choice of field type, not a Simulation parameter
    dtype = np.float32 if over.get("precision") == "float32" else np.float64
    return Simulation(get_case(args.case).build(spec), dtype=dtype)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case")
    ap.add_argument("--scheme", default=None)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--dp", type=float, default=None)
    ap.add_argument("--nx", type=int, default=None)
    ap.add_argument("--param", required=True, help="NAME=A,B: the parameter and its two values")
    ap.add_argument("--set", type=assignment, action="append", default=[])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--block", type=int, default=10, help="steps per side per round")
    ap.add_argument("--warmup", type=int, default=20, help="steps before timing (compiles)")
    ap.add_argument("--advance", type=float, default=0.0,
                    help="first run the A side to this time and give its state to B, so "
                         "the steps timed are of a developed flow (default: from rest)")
    args = ap.parse_args(argv)
    name, values = args.param.split("=", 1)
    va, vb = values.split(",")
    sims = [_simulation(args, name, v) for v in (va, vb)]
    if args.advance > 0.0:  # a developed state, the same on both sides
        a = sims[0]
        while a.t < args.advance:
            a.step(args.advance - a.t)
        for b in sims[1:]:
            b.load_fields(a.host_fields())
            b.load_extra_fields(a.extra_fields())
            b.t, b.steps = a.t, a.steps
    for s in sims:
        for _ in range(args.warmup):
            s.step(1e3)
        s.times = PhaseTimes()  # the split of the timed steps only (no compilation)
    start = [s.steps for s in sims]
    times: list[list[float]] = [[], []]
    for _ in range(args.rounds):
        for s, acc in zip(sims, times):
            t0 = time.thread_time()
            for _ in range(args.block):
                s.step(1e3)
            acc.append((time.thread_time() - t0) / args.block)
    a, b = (statistics.median(t) for t in times)
    print(f"{args.case} {args.variant or args.scheme} "
          f"{'dp ' + format(args.dp, 'g') if args.dp else 'nx ' + str(args.nx)}, "
          f"{sims[0].pb.n} particles: {name}={va} {1e3 * a:.3f} ms/step, "
          f"{name}={vb} {1e3 * b:.3f} ms/step, ratio {b / a:.3f}, speed-up {a / b:.3f}")
    for s, v, s0 in zip(sims, (va, vb), start):
        split = {k: round(1e3 * t / (s.steps - s0), 3) for k, t in s.phase_times().items()}
        print(f"  {name}={v}: {s.steps} steps to t = {s.t:.6g} s, flavour {s.k.flavour}, "
              f"wall ms/step by phase {split}")
    diffs = []
    for f in ("x", "z", "u", "w", "rho"):
        x, y = getattr(sims[0], f), getattr(sims[1], f)
        rel = float(np.max(np.abs(x - y))) / max(float(np.max(np.abs(x))), 1e-300)
        diffs.append(f"{f} {rel:.2e}")
    print("  max |a - b| / max |a|: " + ", ".join(diffs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
