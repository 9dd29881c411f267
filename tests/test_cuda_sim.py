"""The ``cuda`` backend against the numba reference, through numba's CUDA simulator.

No GPU is needed: ``tests/cuda_sim_driver.py`` runs in one subprocess with
NUMBA_ENABLE_CUDASIM=1 (numba reads it at the first import of numba.cuda, so it
cannot be switched on inside this process) and runs tiny Taylor-Green problems
(8 x 8 particles, 2-3 steps; the simulator runs every GPU thread as a Python
thread) on both backends. Skipped where neither numba-cuda nor numba's built-in
numba.cuda is importable.

Measured agreement after 3 steps (relative to the largest magnitude of the field;
positions by minimum image): float64 is bit-identical to the reference under the
simulator (difference 0 in x, z, u, w, rho, p, for both schemes, fixed and variable
time steps, the varied-options set); float32 differs by 0.7-2.1e-7 in x, z, u, w,
rho and by 4-6e-5 in p (p = B((rho/rho0)^7 - 1) amplifies the float32 rounding of
rho by 7 B / max|p| ~ 200). The bounds below leave room for the GPU's fused
multiply-adds, which the simulator does not model.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.errors import CapabilityError
from harness.spec import make_spec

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


def _env(sim: bool) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    if sim:
        env["NUMBA_ENABLE_CUDASIM"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


@pytest.fixture(scope="module")
def sim_results():
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "cuda_sim_driver.py")],
                          env=_env(True), cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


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


def test_wavemaker_is_refused_clearly():
    from backends.cuda import CudaBackend

    spec = make_spec("wavemaker", "standard")
    with pytest.raises(CapabilityError, match=r"does not support case 'wavemaker'.*walls"):
        CudaBackend().check(spec)


def test_capabilities_and_precision_choice():
    from backends.cuda import CudaBackend

    be = CudaBackend()
    caps = be.capabilities
    assert caps.cases == {"taylor_green"} and caps.devices == {"gpu"}
    assert caps.precisions == {"float32", "float64"}
    assert caps.schemes == {"standard", "corrected"}
    spec = make_spec("taylor_green", "corrected", nx=8, overrides={"precision": "float32"})
    be.check(spec)
    assert be.precision_of(spec) == "float32"
    with pytest.raises(ValueError, match="precision"):
        CudaBackend(precision="float16")


def test_gpu_check_script_parses():
    proc = subprocess.run(["bash", "-n", str(ROOT / "benchmarks" / "gpu_check.sh")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
