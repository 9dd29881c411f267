"""The ``cuda`` backend against the numba reference, through numba's CUDA simulator.

No GPU is needed: ``tests/cuda_sim_driver.py`` runs in a subprocess with
NUMBA_ENABLE_CUDASIM=1 (numba reads it at the first import of numba.cuda, so it
cannot be switched on inside this process) and runs tiny Taylor-Green problems
(8 x 8 particles, 2-3 steps; the simulator runs every GPU thread as a Python
thread) and a tiny wavemaker (dp 0.1, a 1 m flume: 70 fluid, 136 wall, 44 piston
particles; 3 steps, the last clamped to the probe sample at 1 ms; the piston
unramped, at 0.27 m/s) on both backends. Skipped where neither numba-cuda nor
numba's built-in numba.cuda is importable. The wavemaker runs take one subprocess
per group (``WM_GROUPS``), each under a minute on a busy 2-core machine (measured
27-40 s per run there).

Measured agreement after 3 steps (relative to the largest magnitude of the field;
positions by minimum image): float64 is bit-identical to the reference under the
simulator (difference 0 in x, z, u, w, rho, p, for both schemes, fixed and variable
time steps, the varied-options set); float32 differs by 0.7-2.1e-7 in x, z, u, w,
rho and by 4-6e-5 in p (p = B((rho/rho0)^7 - 1) amplifies the float32 rounding of
rho by 7 B / max|p| ~ 200). The bounds below leave room for the GPU's fused
multiply-adds, which the simulator does not model.

The wavemaker, both schemes (standard: variant SS, dynamic boundaries; corrected:
variant case4, include mask, eq. (18), eq. (19), shifting), after 3 steps: float64
bit-identical to the reference under the simulator (x, z, u, w, rho, p, the probes,
dt_min, dt_max, the eq. (18) / free-surface statistics). float32: x, z, rho within
0.4-1.9e-7 and p within 5-6e-5 relative to their largest magnitude; velocities
within 1.5e-6 m/s absolute (u is 2.8e-6 relative to the piston's 0.27 m/s; w, still
~1e-2 m/s, 1.4e-4 relative: float32 resolves the hydrostatic pressure, 6.5 kPa at
the bed, to ~0.16 Pa through the equation of state, an acceleration error of
~1.6e-3 m/s2 over dp = 0.1), probe u, w within 1.3e-7 m/s and eta within 3.4e-8 m.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.errors import CapabilityError
from harness.resolve import make_spec

ROOT = Path(__file__).resolve().parents[1]


def _have_cuda_target() -> bool:
    """numba-cuda, or the CUDA target still built into numba (<= 0.6x; its simulator runs
    these tests the same way)."""
    try:
        return (importlib.util.find_spec("numba_cuda") is not None
                or importlib.util.find_spec("numba.cuda") is not None)
    except (ImportError, ValueError):
        return False


needs_numba_cuda = pytest.mark.skipif(
    not _have_cuda_target(),
    reason="no numba CUDA target: numba-cuda is not installed (pip install numba-cuda) "
           "and this numba has no built-in numba.cuda")

#: float64: agreement to this relative difference (the issue's crosscheck bound)
TOL_F64 = 1e-10
#: float32, measured above: positions, velocities, density; and pressure
TOL_F32 = 1e-6
TOL_F32_P = 3e-4
#: float32 wavemaker, measured above: velocities (fields and probes, m/s) and eta (m)
TOL_F32_VELOCITY = 1e-5
TOL_F32_ETA = 1e-6
#: wavemaker runs of tests/cuda_sim_driver.py, one subprocess per group
WM_GROUPS = (("wm_standard_f64", "wm_outside_f64"), ("wm_corrected_f64",),
             ("wm_standard_f32",), ("wm_corrected_f32",))


def _env(sim: bool) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_ENABLE_CUDASIM", "WM_STEPS")}
    if sim:
        env["NUMBA_ENABLE_CUDASIM"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _drive(*names: str) -> dict:
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "cuda_sim_driver.py"), *names],
                          env=_env(True), cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def sim_results():
    return _drive()


@functools.cache
def _wm_group(group: tuple[str, ...]) -> dict:
    return _drive(*group)["cases"]


def wm_result(name: str) -> dict:
    """The driver's result for wavemaker run ``name`` (its group runs once per session)."""
    return _wm_group(next(g for g in WM_GROUPS if name in g))[name]


@needs_numba_cuda
def test_simulator_is_available_and_says_so(sim_results):
    ok, reason = sim_results["available"]
    assert ok and "simulator" in reason


@needs_numba_cuda
@pytest.mark.parametrize("name", ["standard_f64", "corrected_f64", "varied_f64", "regrow_f64"])
def test_float64_agrees_with_reference(sim_results, name):
    res = sim_results["cases"][name]
    assert res["attrs"]["status"] == "ok", res["attrs"]["reason"]
    assert res["attrs"]["steps"] == res["ref_attrs"]["steps"]
    assert res["snapshot_time"] == pytest.approx(res["ref_snapshot_time"], rel=1e-12)
    for field, d in res["diff"].items():
        assert d <= TOL_F64, f"{name}: {field} differs by {d:.3g}"


@needs_numba_cuda
@pytest.mark.parametrize("name", ["standard_f32", "corrected_f32"])
def test_float32_agrees_within_measured_tolerance(sim_results, name):
    res = sim_results["cases"][name]
    assert res["attrs"]["status"] == "ok", res["attrs"]["reason"]
    assert res["attrs"]["precision"] == "float32"
    for field, d in res["diff"].items():
        tol = TOL_F32_P if field == "p" else TOL_F32
        assert d <= tol, f"{name}: {field} differs by {d:.3g} (bound {tol:g})"
    # and it is float32 arithmetic, not float64 in disguise
    assert max(res["diff"][f] for f in ("u", "w", "rho")) > 1e-9


@needs_numba_cuda
def test_neighbour_table_overflow_regrows_and_repeats_the_step(sim_results):
    res = sim_results["cases"]["regrow_f64"]
    assert res["attrs"]["neighbour_table_regrowths"] >= 1
    assert max(res["diff"].values()) <= TOL_F64


@needs_numba_cuda
def test_result_schema_matches_reference(sim_results):
    res = sim_results["cases"]["standard_f64"]
    assert res["vars"] == res["ref_vars"]
    for v in ("x", "z", "u", "w", "p", "rho"):
        assert res["dims"][v] == ["snapshot_time", "particle"]
        assert res["dtypes"][v] == "float64"
    assert res["dims"]["kind"] == ["particle"]
    for key in ("status", "reason", "steps", "t_reached", "dt_min", "dt_max",
                "time_neighbours", "time_renormalisation", "time_forces", "time_integration"):
        assert key in res["attrs"]


@needs_numba_cuda
def test_divergence_is_reported_like_the_reference(sim_results):
    res = sim_results["cases"]["diverge_f64"]
    assert res["attrs"]["status"] == res["ref_attrs"]["status"] == "diverged"
    assert res["attrs"]["steps"] == res["ref_attrs"]["steps"]
    assert "density deviates" in res["attrs"]["reason"]


@needs_numba_cuda
def test_unavailable_without_gpu_or_simulator_says_why():
    code = ("from backends.cuda import CudaBackend; import json; "
            "print(json.dumps(CudaBackend().available()))")
    proc = subprocess.run([sys.executable, "-c", code], env=_env(False), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ok, reason = json.loads(proc.stdout.strip().splitlines()[-1])
    if ok:
        pytest.skip(f"a CUDA device is present here: {reason}")
    assert reason.startswith("no CUDA device: ") and len(reason) > len("no CUDA device: ")
    assert "\n" not in reason


@needs_numba_cuda
@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_wavemaker_float64_agrees_with_reference(scheme):
    res = wm_result(f"wm_{scheme}_f64")
    at, ref = res["attrs"], res["ref_attrs"]
    assert at["status"] == "ok", at["reason"]
    assert at["steps"] == ref["steps"] == 3
    assert res["snapshot_time"] == pytest.approx(res["ref_snapshot_time"], rel=1e-12)
    for field, d in res["diff"].items():
        assert d <= TOL_F64, f"{scheme}: {field} differs by {d:.3g}"
    for key in ("dt_min", "dt_max", "t_reached"):
        assert at[key] == pytest.approx(ref[key], rel=TOL_F64), key
    # the last step was clamped onto the probe sample at 1 ms, and sampled there
    assert res["time"] == res["ref_time"] == [0.0, 1e-3]
    assert at["dt_min"] < 0.5 * at["dt_max"]
    for name, p in res["probes"].items():
        assert p["same_nan"] and p["rel"] <= TOL_F64, f"{name}: {p}"
    assert res["probe_flags_equal"]
    # the piston moved, its particles at x0 + X(t) with u = X'(t)
    assert res["piston"]["X"] > 2e-4 and res["piston"]["u"] > 0.2
    assert res["piston"]["x_err"] <= 1e-12 and res["piston"]["u_err"] <= 1e-12
    if scheme == "corrected":  # eq. (18) and eq. (19) statistics as the reference's
        for key in ("wall_eq18_fraction", "wall_extrapolated_fraction",
                    "free_surface_particles_mean"):
            assert at[key] == pytest.approx(ref[key], rel=1e-12), key
        assert at["wall_eq18_fraction"] > 0 and at["free_surface_particles_mean"] > 0


@needs_numba_cuda
def test_wavemaker_blended_operators_agree_with_reference():
    """The corrected run above has the continuous switch (fs_blend) over a band that holds
    every unflagged fluid particle of the tiny flume, so the device's blend is held to the
    reference's there; and the band changed the run (else that agreement says nothing
    about it): the reference's velocities with and without it differ beyond round-off."""
    res = wm_result("wm_corrected_f64")
    assert res["attrs"]["status"] == "ok", res["attrs"]["reason"]
    assert res["extra_vs_plain"] > 1e-6


@needs_numba_cuda
@pytest.mark.nightly  # ~30-60 s each in the simulator; float32 is checked by default on TG
@pytest.mark.parametrize("scheme", ["standard", "corrected"])
def test_wavemaker_float32_agrees_within_measured_tolerance(scheme):
    res = wm_result(f"wm_{scheme}_f32")
    assert res["attrs"]["status"] == "ok", res["attrs"]["reason"]
    assert res["attrs"]["precision"] == "float32"
    assert res["attrs"]["steps"] == res["ref_attrs"]["steps"] == 3
    assert res["time"] == res["ref_time"]
    for field in ("x", "z", "rho", "p"):
        tol = TOL_F32_P if field == "p" else TOL_F32
        d = res["diff"][field]
        assert d <= tol, f"{scheme}: {field} differs by {d:.3g} (bound {tol:g})"
    for field, d in res["abs"].items():
        assert d <= TOL_F32_VELOCITY, f"{scheme}: {field} differs by {d:.3g} m/s"
    probes = res["probes"]
    assert probes["probe_u"]["abs"] <= TOL_F32_VELOCITY
    assert probes["probe_w"]["abs"] <= TOL_F32_VELOCITY
    assert probes["probe_eta"]["abs"] <= TOL_F32_ETA
    assert all(p["same_nan"] for p in probes.values()) and res["probe_flags_equal"]
    assert res["piston"]["x_err"] <= 1e-7 and res["piston"]["u_err"] <= 1e-6
    # and it is float32 arithmetic, not float64 in disguise
    assert max(res["diff"][f] for f in ("u", "w", "rho")) > 1e-9


@needs_numba_cuda
def test_wavemaker_particle_leaving_the_box_is_named_like_the_reference():
    res = wm_result("wm_outside_f64")
    at, ref = res["attrs"], res["ref_attrs"]
    assert at["status"] == ref["status"] == "diverged"
    assert at["steps"] == ref["steps"] == 1
    # particles 7 and 3 start outside: the first one, by index, is named
    assert at["reason"] == ref["reason"]
    assert at["reason"].startswith("fluid particle 3 left the domain at (x, z) = (")


@needs_numba_cuda
def test_wavemaker_result_schema_matches_reference():
    res = wm_result("wm_standard_f64")
    assert res["vars"] == res["ref_vars"]
    for v in ("probe_u", "probe_w", "probe_eta", "probe_flag"):
        assert res["dims"][v] == ["time", "probe"]
    assert res["n"] == 250 and res["kinds"] == [70, 136, 44]


def test_wavemaker_is_accepted_and_standard_shifting_refused_as_by_the_reference():
    from backends.cuda import CudaBackend

    be = CudaBackend()
    for scheme in ("standard", "corrected"):
        be.check(make_spec("wavemaker", scheme))
    with pytest.raises(CapabilityError, match=r"does not shift particles near a free surface"):
        be.check(make_spec("wavemaker", "standard", overrides={"shifting": -2.0}))
    with pytest.raises(CapabilityError, match=r"has no shift_density"):
        be.check(make_spec("wavemaker", "corrected", overrides={"shift_density": True}))


def test_unsupported_accepts_both_cases():
    from backends.cuda.solver import unsupported
    from harness.cases import get_case

    for scheme in ("standard", "corrected"):
        spec = make_spec("wavemaker", scheme, dp=0.1, overrides={"flume_length": 1.0,
                                                                  "probe_x": 0.5})
        assert unsupported(get_case("wavemaker").build(spec)) == ""
        spec = make_spec("taylor_green", scheme, nx=8)
        assert unsupported(get_case("taylor_green").build(spec)) == ""


def test_capabilities_and_precision_choice():
    from backends.cuda import CudaBackend

    be = CudaBackend()
    caps = be.capabilities
    assert caps.cases == {"taylor_green", "wavemaker"} and caps.devices == {"gpu"}
    assert caps.boundaries == {"periodic", "dynamic", "piston", "free_surface"}
    assert caps.precisions == {"float32", "float64"}
    assert caps.schemes == {"standard", "corrected"}
    spec = make_spec("taylor_green", "corrected", nx=8, overrides={"precision": "float32"})
    be.check(spec)
    assert be.precision_of(spec) == "float32"
    with pytest.raises(ValueError, match="precision"):
        CudaBackend(precision="float16")
