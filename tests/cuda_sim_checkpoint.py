"""Driver of tests/test_cuda_checkpoint.py, run in a subprocess with NUMBA_ENABLE_CUDASIM=1.

Each case runs the ``cuda`` backend three ways: straight through, stopped by a
Ctrl-C part-way (the runner saves a checkpoint) and then started again (it resumes
from that checkpoint); the ``regrow`` case does the same in-process, from a table
far too small, with every step's state kept in memory. It prints one JSON object:
per case, whether the resumed run equals the straight one bit for bit (every
snapshot, probe sample and attribute of the run) and what the checkpoint held.

    NUMBA_ENABLE_CUDASIM=1 python tests/cuda_sim_checkpoint.py [CASE ...]
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from harness import checkpoint
from harness.cases import get_case
from harness.resolve import make_spec
from harness.runner import run_spec

#: attributes a resumed run must share with the straight one
ATTRS = ("status", "reason", "steps", "t_reached", "dt_min", "dt_max", "precision",
         "neighbour_table_regrowths", "wall_eq18_fraction", "wall_extrapolated_fraction",
         "free_surface_particles_mean")
SNAPSHOT_FIELDS = ("x", "z", "u", "w", "p", "rho")
WM_PARAMS = {"flume_length": 1.0, "probe_x": 0.5, "ramp_periods": 0.0}


def tg_spec(precision, steps=4):
    over = {"perturbation": 0.1, "max_steps": steps, "precision": precision}
    if precision == "float32":
        over["dt_fixed"] = 1e-3
    return make_spec("taylor_green", "corrected", nx=8, t_end=1.0, output_times=(0.0, 1.0),
                     overrides=over)


def wm_spec(steps=4):
    # steps of ~0.48 ms, probes every 1 ms: the third step is clamped onto the sample
    # at 1 ms, the run is stopped after step 2 and resumed there
    return make_spec("wavemaker", None, variant="case4", dp=0.1, t_end=0.01,
                     output_times=(0.0, 0.01), probe_interval=1e-3,
                     overrides={**WM_PARAMS, "max_steps": steps, "precision": "float64"})


#: name -> (spec, the step call that is interrupted)
CASES = {
    "tg_f64": (lambda: tg_spec("float64"), 3),
    "tg_f32": (lambda: tg_spec("float32"), 3),
    "wm_f64": (wm_spec, 3),
}


def plain(v):
    if isinstance(v, (np.integer, np.floating)):
        v = v.item()
    return v if isinstance(v, (int, float, str)) else str(v)


def same_attr(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare(straight, resumed) -> dict:
    """Differences between two run Datasets (root snapshots and the probe variables)."""
    out = {"fields": {}, "attrs": {}}
    for k in SNAPSHOT_FIELDS:
        a, b = straight[k].values, resumed[k].values
        out["fields"][k] = bool(a.shape == b.shape and np.array_equal(a, b, equal_nan=True))
    for k in ("snapshot_time", "time"):
        if k in straight.coords:
            out["fields"][k] = bool(np.array_equal(straight[k].values, resumed[k].values))
    for k in ("probe_u", "probe_w", "probe_eta", "probe_flag"):
        if k in straight:
            out["fields"][k] = bool(np.array_equal(straight[k].values, resumed[k].values,
                                                   equal_nan=k != "probe_flag"))
    for k in ATTRS:
        if k in straight.attrs or k in resumed.attrs:
            a, b = plain(straight.attrs.get(k)), plain(resumed.attrs.get(k))
            out["attrs"][k] = {"straight": a, "resumed": b, "equal": same_attr(a, b)}
    return out


def interrupting(n_call: int):
    """CudaSimulation.step, raising KeyboardInterrupt at its ``n_call``-th call."""
    from backends.cuda.solver import CudaSimulation

    real, calls = CudaSimulation.step, {"n": 0}

    def step(self, dt_limit):
        calls["n"] += 1
        if calls["n"] == n_call:
            raise KeyboardInterrupt
        return real(self, dt_limit)

    return real, step


def run_case(name: str, tmp: Path) -> dict:
    from backends.cuda.solver import CudaSimulation

    make, n_call = CASES[name]
    spec = make()
    straight = run_spec(spec, "cuda", tmp / name / "straight")
    real, dying = interrupting(n_call)
    out = tmp / name / "killed"
    CudaSimulation.step = dying
    try:
        run_spec(spec, "cuda", out, checkpoint_every=1e9)  # only the Ctrl-C save
        interrupted = False
    except KeyboardInterrupt:
        interrupted = True
    finally:
        CudaSimulation.step = real
    cks = sorted(out.glob("*.ckpt.nc"))
    res = {"interrupted": interrupted, "checkpoints": len(cks)}
    if len(cks) != 1:
        return res
    st = checkpoint.read(cks[0]).state
    res["checkpoint"] = {"steps": st.steps, "t": st.t, "snapshots": len(st.snapshots),
                         "probe_samples": len(st.probe_samples)}
    resumed = run_spec(spec, "cuda", out)
    res["resumed_from"] = str(resumed.attrs.get("resumed_from", ""))
    res["resumed_steps"] = int(resumed.attrs.get("resumed_steps", -1))
    res["checkpoint_left"] = cks[0].exists()
    res["straight_status"] = straight.status
    res["compare"] = compare(straight.tree.to_dataset(), resumed.tree.to_dataset())
    for group in ("probes",):
        if group in straight.tree.children:
            a, b = straight.tree[group].to_dataset(), resumed.tree[group].to_dataset()
            res["compare"]["fields"].update(
                {f"{group}/{k}": bool(np.array_equal(a[k].values, b[k].values, equal_nan=True))
                 for k in a.data_vars})
    return res


def run_regrow() -> dict:
    """In-process: the neighbour table starts far too small and regrows in step 1; a
    run resumed after step 2 must neither regrow again nor differ."""
    from backends.cuda.solver import CudaSimulation

    spec = tg_spec("float64", steps=4)
    case = get_case("taylor_green")

    def sim(resume=None, keep=None):
        pb = case.build(spec)
        pb.resume = resume
        if keep is not None:
            pb.checkpoint = checkpoint.Checkpointer(keep.append, every=0.0)  # every step
        s = CudaSimulation(pb, "float64")
        s.nb.alloc(3)
        return s

    straight = sim().run()
    states: list = []
    sim(keep=states).run()
    st = states[1]  # after step 2
    resumed = sim(resume=st).run()
    return {"states": len(states), "checkpoint": {"steps": st.steps, "t": st.t,
                                                  "stats": st.stats},
            "compare": compare(straight, resumed)}


def main(names) -> None:
    with tempfile.TemporaryDirectory() as d:
        cases = {n: (run_regrow() if n == "regrow" else run_case(n, Path(d)))
                 for n in (names or [*CASES, "regrow"])}
    print(json.dumps({"cases": cases}))


if __name__ == "__main__":
    main(sys.argv[1:])
