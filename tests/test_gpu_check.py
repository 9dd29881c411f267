"""What ``benchmarks/gpu_check.sh`` does, without a GPU.

The script is run for real twice over:

* with CUDA switched off (``NUMBA_DISABLE_CUDA=1``, so also on a machine that has a
  GPU): its first step must find the backend unavailable, say so and stop with exit
  status 2 before any crosscheck or timing;
* with ``python3`` and ``nvidia-smi`` replaced on ``PATH`` by stubs that log their
  arguments: the order and arguments of its steps, the tunables, and the exit status
  it derives from its steps -- including its own float64 gate on the wavemaker
  crosscheck (the inline Python part runs on the real interpreter).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "gpu_check.sh"

pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")

FAKE_PYTHON = r"""#!/usr/bin/env bash
printf '%s\n' "python3 $*" >> "$FAKE_LOG"
case "$1" in
    -) exec "$REAL_PY" "$@" ;;
    benchmarks/gpu_bench.py)
        case "$2" in
            env) echo "cuda backend available: True: stub"; exit "${FAKE_ENV_RC:-0}" ;;
            crosscheck) exit "${FAKE_CROSS_RC:-0}" ;;
            time) echo "stub timings"; exit "${FAKE_TIME_RC:-0}" ;;
        esac ;;
    tests/cuda_sim_driver.py) cat "$FAKE_WM_JSON"; exit "${FAKE_WM_RC:-0}" ;;
esac
echo "unexpected call: python3 $*" >&2
exit 99
"""

FAKE_SMI = """#!/usr/bin/env bash
printf '%s\\n' "nvidia-smi $*" >> "$FAKE_LOG"
echo "name, memory.total [MiB]"
echo "Stub GPU, 1 MiB"
"""


def _wm_case(diff=1e-13, probe=1e-13, status="ok", steps=100):
    return {"attrs": {"status": status, "reason": "", "steps": steps},
            "ref_attrs": {"status": "ok", "reason": "", "steps": 100},
            "diff": {"x": diff, "z": 0.0, "u": diff, "w": 0.0, "rho": 0.0},
            "probes": {"u": {"rel": probe}, "w": {"rel": 0.0}, "eta": {"rel": 0.0}},
            "abs": {"u": 1e-12, "w": 1e-12}}


def _wm_json(**over):
    """A wavemaker.json as tests/cuda_sim_driver.py writes it, every case passing;
    ``over`` replaces whole cases."""
    out = {"wm_standard_f64": _wm_case(), "wm_corrected_f64": _wm_case(),
           "wm_corrected_f32": _wm_case(diff=3e-7, probe=1e-7),
           "wm_outside_f64": {"attrs": {"status": "diverged", "reason": "particle 7 left",
                                        "steps": 40},
                              "ref_attrs": {"status": "diverged", "reason": "particle 7 left",
                                            "steps": 40}}}
    out.update(over)
    return {"cases": out}


def _run_stubbed(tmp_path, wm=None, **env_over):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("python3", FAKE_PYTHON), ("nvidia-smi", FAKE_SMI)):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    wm_file = tmp_path / "wm_in.json"
    wm_file.write_text(json.dumps(_wm_json() if wm is None else wm))
    out = tmp_path / "out"
    log = tmp_path / "calls.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GPU_CHECK_", "FAKE_"))}
    env.update(PATH=f"{bin_dir}{os.pathsep}{env.get('PATH', '')}", OUT=str(out),
               FAKE_LOG=str(log), FAKE_WM_JSON=str(wm_file), REAL_PY=sys.executable)
    env.update(env_over)
    proc = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True, env=env,
                          timeout=120)
    calls = log.read_text().splitlines() if log.exists() else []
    return proc, calls, out


def test_without_a_usable_gpu_it_stops_at_step_one_with_exit_2(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "nvidia-smi").write_text(FAKE_SMI)
    (bin_dir / "nvidia-smi").chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    env.update(NUMBA_DISABLE_CUDA="1", OUT=str(tmp_path / "out"),
               FAKE_LOG=str(tmp_path / "calls.log"),
               PATH=f"{bin_dir}{os.pathsep}{os.path.dirname(sys.executable)}"
                    f"{os.pathsep}{env.get('PATH', '')}")
    proc = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True, env=env,
                          timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert "== 1. environment" in text
    assert "cuda backend available: False" in text
    assert "cuda backend not available: stop" in text
    assert "== 2." not in text and "== 3." not in text  # nothing after the first step
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == []
    assert "nvidia-smi --query-gpu=" in (tmp_path / "calls.log").read_text()


def test_steps_run_in_order_with_their_arguments_and_pass(tmp_path):
    proc, calls, out = _run_stubbed(tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert calls == [
        "nvidia-smi --query-gpu=name,memory.total,memory.used,driver_version --format=csv",
        "python3 benchmarks/gpu_bench.py env",
        f"python3 benchmarks/gpu_bench.py crosscheck --nx 32 --steps 100 --json "
        f"{out}/crosscheck.json",
        "python3 tests/cuda_sim_driver.py wm_standard_f64 wm_corrected_f64 wm_corrected_f32 "
        "wm_outside_f64",
        f"python3 - {out}/wavemaker.json",
        f"python3 benchmarks/gpu_bench.py time --sizes 316 1000 auto --max-nx 12000 --json "
        f"{out}/timings.json",
    ]
    assert json.loads((out / "wavemaker.json").read_text()) == _wm_json()
    assert (out / "timings.log").read_text() == "stub timings\n"
    assert "wm_outside_f64: ok " in proc.stdout
    assert "crosscheck exit 0, wavemaker exit 0, timing exit 0" in proc.stdout


def test_tunables_reach_the_steps(tmp_path):
    proc, calls, out = _run_stubbed(tmp_path, GPU_CHECK_STEPS="7", GPU_CHECK_WM_STEPS="0",
                                    GPU_CHECK_SIZES="100 200", GPU_CHECK_MAX_NX="500")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"python3 benchmarks/gpu_bench.py crosscheck --nx 32 --steps 7 --json " \
           f"{out}/crosscheck.json" in calls
    assert not any("cuda_sim_driver" in c or c.startswith("python3 - ") for c in calls)
    assert calls[-1] == (f"python3 benchmarks/gpu_bench.py time --sizes 100 200 --max-nx 500 "
                         f"--json {out}/timings.json")


@pytest.mark.parametrize("what, env, wm, message", [
    ("crosscheck", {"FAKE_CROSS_RC": "1"}, None, "crosscheck exit 1"),
    ("timing", {"FAKE_TIME_RC": "3"}, None, "timing exit 3"),
    ("driver", {"FAKE_WM_RC": "1"}, None, "wavemaker exit 1"),
    ("float64 gate", {}, _wm_json(wm_corrected_f64=_wm_case(probe=2e-10)),
     "wm_corrected_f64: BAD float64 differs by 2e-10 > 1e-10"),
    ("steps", {}, _wm_json(wm_standard_f64=_wm_case(steps=99)),
     "wm_standard_f64: BAD status ok (), steps 99 vs 100"),
    ("outside", {}, _wm_json(wm_outside_f64={
        "attrs": {"status": "diverged", "reason": "particle 8 left", "steps": 40},
        "ref_attrs": {"status": "diverged", "reason": "particle 7 left", "steps": 40}}),
     "wm_outside_f64: BAD particle 8 left"),
])
def test_any_failing_step_fails_the_check_and_the_rest_still_runs(tmp_path, what, env, wm,
                                                                   message):
    proc, calls, out = _run_stubbed(tmp_path, wm=wm, **env)
    assert proc.returncode == 1, (what, proc.stdout + proc.stderr)
    assert message in proc.stdout, (what, proc.stdout)
    assert calls[-1].startswith("python3 benchmarks/gpu_bench.py time "), what  # went on
    # the float32 case is not held to the float64 bound
    assert "wm_corrected_f32: BAD" not in proc.stdout
