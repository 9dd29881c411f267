"""The ``cuda`` backend stopped by a checkpoint and resumed equals its straight run.

The time loop (backends.driver) saves and restores the state of every in-process
backend the same way; for cuda the state lives on the device and is copied to the
host as float64 (float32 values are exact in float64, so float32 resumes exactly
too). Runs in numba's CUDA simulator (``tests/cuda_sim_checkpoint.py`` in a
subprocess, as tests/test_cuda_sim.py does): a tiny Taylor-Green in float64 and
float32, the 250-particle corrected-scheme flume (piston, eq. (18), eq. (19), the
probes), each 4 steps, Ctrl-C at the third; and a run whose neighbour table regrew
before the checkpoint, which must not regrow again after it.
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

ROOT = Path(__file__).resolve().parents[1]


def _have_cuda_target() -> bool:
    try:
        return (importlib.util.find_spec("numba_cuda") is not None
                or importlib.util.find_spec("numba.cuda") is not None)
    except (ImportError, ValueError):
        return False


pytestmark = pytest.mark.skipif(not _have_cuda_target(), reason="no numba CUDA target")


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "WM_STEPS"}
    env["NUMBA_ENABLE_CUDASIM"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


@functools.cache
def _results(*names: str) -> dict:
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "cuda_sim_checkpoint.py"),
                           *names], env=_env(), cwd=ROOT, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])["cases"]


def _assert_identical(res, name):
    cmp = res["compare"]
    bad = [k for k, ok in cmp["fields"].items() if not ok]
    assert not bad, f"{name}: {bad} differ after the resume"
    bad = {k: v for k, v in cmp["attrs"].items() if not v["equal"]}
    assert not bad, f"{name}: attributes differ after the resume: {bad}"


#: each simulator case costs ~30 s here: the default suite runs the float64 Taylor-Green
#: one, the nightly suite the rest
SLOW = pytest.mark.nightly


@pytest.mark.parametrize("name", ["tg_f64", pytest.param("tg_f32", marks=SLOW),
                                  pytest.param("wm_f64", marks=SLOW)])
def test_a_killed_cuda_run_resumes_bit_identically(name):
    res = _results(name)[name]
    assert res["interrupted"] and res["checkpoints"] == 1
    assert res["checkpoint"]["steps"] == 2 and res["checkpoint"]["t"] > 0
    assert res["resumed_steps"] == 2 and res["resumed_from"].endswith(".ckpt.nc")
    assert not res["checkpoint_left"]  # the finished run file replaced it
    assert res["straight_status"] == "ok"
    _assert_identical(res, name)
    assert res["compare"]["attrs"]["steps"]["resumed"] == 4
    if name == "wm_f64":  # the probes, the piston and the boundary statistics too
        assert res["checkpoint"]["probe_samples"] == 1  # t = 0; 1 ms is after the resume
        assert {"probes/u", "probes/eta", "probes/flag"} <= set(res["compare"]["fields"])
        assert res["compare"]["attrs"]["wall_eq18_fraction"]["straight"] > 0


@SLOW
def test_a_resumed_cuda_run_keeps_its_grown_neighbour_table():
    res = _results("regrow")["regrow"]
    assert res["states"] == 4 and res["checkpoint"]["steps"] == 2
    assert res["checkpoint"]["stats"]["retries"] >= 1
    _assert_identical(res, "regrow")
    assert res["compare"]["attrs"]["neighbour_table_regrowths"]["resumed"] >= 1
