"""Driver of tests/test_cuda_sim.py, run in a subprocess with NUMBA_ENABLE_CUDASIM=1.

numba reads NUMBA_ENABLE_CUDASIM once, when numba.cuda is first imported, so the
simulator runs need a process of their own. This script runs the cases named (by
default every Taylor-Green case of ``CASES``; the wavemaker cases of ``WAVEMAKER``
only when named) on the ``cuda`` backend and on the ``numba`` reference, and prints
one JSON object: per case, the largest relative difference of each field after the
same steps, and facts about the cuda result (attrs, variables, dims).

    NUMBA_ENABLE_CUDASIM=1 python tests/cuda_sim_driver.py [CASE ...]

Without NUMBA_ENABLE_CUDASIM it runs the same comparisons on a real GPU
(benchmarks/gpu_check.sh does, for the wavemaker cases, with ``WM_STEPS`` in the
environment: that many steps instead of the table's, t_end = 1 ms per step).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from harness.cases import get_case
from harness.problem import PISTON
from harness.registry import get_backend
from harness.resolve import make_spec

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


#: name -> (variant, steps, precision, particles moved outside the domain box). A tiny
#: flume (dp 0.1, 1 m: 70 fluid, 180 boundary particles), no ramp (the piston starts
#: at full speed, 0.27 m/s), probes every 1 ms: 3 steps of ~0.48 ms, the third clamped
#: to land on the sample at t = 1 ms, so the run ends with two probe samples.
WAVEMAKER = {
    "wm_standard_f64": ("SS", 3, "float64", ()),
    # the continuous switch over a band so wide that every unflagged fluid particle of
    # the tiny flume is blended (at the default 0.1 few or none are)
    "wm_corrected_f64": ("case4", 3, "float64", (), {"fs_blend": 0.5}),
    "wm_standard_f32": ("SS", 3, "float32", ()),
    "wm_corrected_f32": ("case4", 3, "float32", ()),
    "wm_outside_f64": ("SS", 2, "float64", (7, 3)),
}
WM_PARAMS = {"flume_length": 1.0, "probe_x": 0.5, "ramp_periods": 0.0}


#: the reference's exact loops (``fastmath=off``: the device kernels' order of operations;
#: the cuda backend ignores the parameter)
EXACT = {"fastmath": "off"}


def spec_of(scheme, nx, steps, precision, overrides):
    ov = {"max_steps": steps, "precision": precision, **EXACT, **overrides}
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


def wm_spec(variant, steps, precision, extra=None):
    t_end = max(0.01, 1e-3 * steps)  # dt < 0.5 ms here: max_steps ends the run first
    return make_spec("wavemaker", None, variant=variant, dp=0.1, t_end=t_end,
                     output_times=(0.0, t_end), probe_interval=1e-3,
                     overrides={**WM_PARAMS, **EXACT, "max_steps": steps,
                                "precision": precision,
                                **(extra or {})})


def wm_problem(spec, moved):
    """The tiny flume; the fluid particles ``moved`` start beyond the right end of the
    domain box (to check that the first of them is named)."""
    pb = get_case("wavemaker").build(spec)
    for i in moved:
        pb.x[i] = pb.domain.xmax + 0.05 * (1 + i)
    return pb


def plain(v):
    return v if isinstance(v, (int, float, str)) else str(v)


def run_wavemaker(name: str) -> dict:
    variant, steps, precision, moved, *extra = WAVEMAKER[name]
    extra = extra[0] if extra else None
    if not moved and os.environ.get("WM_STEPS"):
        steps = int(os.environ["WM_STEPS"])
    ref = get_backend("numba").run(wm_problem(wm_spec(variant, steps, "float64", extra),
                                              moved))
    pb = wm_problem(wm_spec(variant, steps, precision, extra), moved)
    got = get_backend("cuda").run(pb)
    res = {
        "attrs": {k: plain(v) for k, v in got.attrs.items()},
        "ref_attrs": {k: plain(v) for k, v in ref.attrs.items()},
        "vars": sorted(map(str, got.data_vars)),
        "ref_vars": sorted(map(str, ref.data_vars)),
        "dims": {str(k): list(v.dims) for k, v in got.data_vars.items()},
        "snapshot_time": got["snapshot_time"].values.tolist(),
        "ref_snapshot_time": ref["snapshot_time"].values.tolist(),
        "n": pb.n, "kinds": np.bincount(pb.kind).tolist(),
    }
    if got.attrs["status"] != "ok":
        return res
    if extra:  # how much the extra parameters change the reference's run
        plain_ref = get_backend("numba").run(wm_problem(wm_spec(variant, steps, "float64"),
                                                        moved))
        res["extra_vs_plain"] = max(
            float(np.abs(plain_ref[f].values[-1] - ref[f].values[-1]).max()
                  / np.abs(ref[f].values[-1]).max()) for f in ("u", "w"))
    res["diff"] = {f: float(np.abs(got[f].values[-1] - ref[f].values[-1]).max()
                            / np.abs(ref[f].values[-1]).max()) for f in FIELDS}
    res["abs"] = {f: float(np.abs(got[f].values[-1] - ref[f].values[-1]).max())
                  for f in ("u", "w")}
    # the piston really moved, to x0 + X(t) with u = X'(t)
    piston = pb.kind == PISTON
    xp, up, _ = pb.piston.state(float(got["snapshot_time"].values[-1]))
    res["piston"] = {"X": xp, "u": up,
                     "x_err": float(np.abs(got["x"].values[-1][piston]
                                           - (got["x"].values[0][piston] + xp)).max()),
                     "u_err": float(np.abs(got["u"].values[-1][piston] - up).max())}
    res["time"] = got["time"].values.tolist()
    res["ref_time"] = ref["time"].values.tolist()
    res["probes"] = {}
    for f in ("probe_u", "probe_w", "probe_eta"):
        a, b = got[f].values, ref[f].values
        res["probes"][f] = {"abs": float(np.nanmax(np.abs(a - b))),
                            "rel": float(np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(b))),
                            "same_nan": bool(np.array_equal(np.isnan(a), np.isnan(b)))}
    res["probe_flags_equal"] = bool(np.array_equal(got["probe_flag"].values,
                                                   ref["probe_flag"].values))
    return res


def main(names) -> None:
    from backends.cuda.device import status

    cases = {n: (run_wavemaker(n) if n in WAVEMAKER else run_case(n)) for n in (names or CASES)}
    out = {"available": status(), "cases": cases}
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
