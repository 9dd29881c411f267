"""Driver of tests/test_cuda_sim.py, run in a subprocess with NUMBA_ENABLE_CUDASIM=1.

numba reads NUMBA_ENABLE_CUDASIM once, when numba.cuda is first imported, so the
simulator runs need a process of their own. This script runs every case below on
the ``cuda`` backend (in the simulator) and on the ``numba`` reference, and prints
one JSON object: per case, the largest relative difference of each field after the
same steps, and facts about the cuda result (attrs, variables, dims).

    NUMBA_ENABLE_CUDASIM=1 python tests/cuda_sim_driver.py [CASE ...]
"""

from __future__ import annotations

import json
import sys

import numpy as np

from harness.cases import get_case
from harness.registry import get_backend
from harness.spec import make_spec

FIELDS = ("x", "z", "u", "w", "rho", "p")
VARIED = {"viscosity": "laminar+artificial", "alpha": 0.1, "ddt": "molteni",
          "kernel": "cubic", "shifting": -2.0, "shift_velocity": True,
          "laminar_form": "consistent", "perturbation": 0.1}

#: name -> (scheme, nx, steps, precision, overrides). dt_fixed > 0: fixed step.
CASES = {
    "standard_f64": ("standard", 8, 3, "float64", {"dt_fixed": 1e-3}),
    "corrected_f64": ("corrected", 8, 3, "float64", {"perturbation": 0.1}),
    "varied_f64": ("standard", 8, 3, "float64", VARIED),
    "standard_f32": ("standard", 8, 3, "float32", {"dt_fixed": 1e-3}),
    "corrected_f32": ("corrected", 8, 3, "float32", {"dt_fixed": 1e-3, "perturbation": 0.1}),
    "regrow_f64": ("corrected", 8, 2, "float64", {"perturbation": 0.1}),
    "diverge_f64": ("standard", 8, 2, "float64", {"max_density_ratio": 1e-9}),
}


def spec_of(scheme, nx, steps, precision, overrides):
    ov = {"max_steps": steps, "precision": precision, **overrides}
    return make_spec("taylor_green", scheme, nx=nx, t_end=1.0, output_times=(0.0, 1.0),
                     probe_interval=1.0, overrides=ov)


def rel_diff(got, ref, length: float) -> dict[str, float]:
    out = {}
    for f in FIELDS:
        a, b = got[f].values[-1], ref[f].values[-1]
        d = a - b
        if f in ("x", "z"):  # periodic: the minimum image of the difference
            d = d - length * np.round(d / length)
        out[f] = float(np.abs(d).max() / np.abs(b).max())
    return out


def run_case(name: str) -> dict:
    scheme, nx, steps, precision, ov = CASES[name]
    case = get_case("taylor_green")
    spec = spec_of(scheme, nx, steps, precision, ov)
    ref_spec = spec_of(scheme, nx, steps, "float64", ov)
    ref = get_backend("numba").run(case.build(ref_spec))
    if name == "regrow_f64":  # start from a table far too small: the step must regrow it
        from backends.cuda.solver import CudaSimulation

        sim = CudaSimulation(case.build(spec), precision)
        sim.nb.alloc(3)
        got = sim.run()
    else:
        got = get_backend("cuda").run(case.build(spec))
    res = {
        "attrs": {k: (v if isinstance(v, (int, float, str)) else str(v))
                  for k, v in got.attrs.items()},
        "ref_attrs": {k: ref.attrs[k] for k in ("status", "steps", "t_reached")},
        "vars": sorted(map(str, got.data_vars)),
        "ref_vars": sorted(map(str, ref.data_vars)),
        "dims": {str(k): list(v.dims) for k, v in got.data_vars.items()},
        "snapshot_time": got["snapshot_time"].values.tolist(),
        "ref_snapshot_time": ref["snapshot_time"].values.tolist(),
        "dtypes": {str(k): str(v.dtype) for k, v in got.data_vars.items()},
    }
    if got.attrs["status"] == "ok":
        res["diff"] = rel_diff(got, ref, spec.case_params["length"])
    return res


def main(names) -> None:
    from backends.cuda.device import status

    out = {"available": status(), "cases": {n: run_case(n) for n in (names or CASES)}}
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
