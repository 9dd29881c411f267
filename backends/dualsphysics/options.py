"""The backend's options, until the harness carries backend options itself.

A :class:`~harness.problem.Problem` and its :class:`~harness.spec.RunSpec` have no
place for options of one backend, so they are read, in this order of precedence,
from the backend object's constructor arguments, from ``spec.scheme_params`` where
the harness already has a key (``threads``; ``device`` when a spec carries it), and
from environment variables:

========================== ========================================================
``DUALSPHYSICS_DIR``        installation: a folder holding ``bin/linux/...`` or the
                            executables themselves (else they are looked up on PATH)
``DUALSPHYSICS_THREADS``    OpenMP threads of the CPU solver (``-ompthreads``) when
                            the spec's ``threads`` is 0; 0 or unset: all cores
``DUALSPHYSICS_KEEP``       1: keep the working directory of a successful run too
                            (a failed or interrupted run always keeps it)
``DUALSPHYSICS_WORKDIR``    where working directories are made (default: the
                            system's temporary folder)
``DUALSPHYSICS_PISTON``     ``motion`` (default): the harness's piston law, sampled
                            into a motion file; ``wavegen``: DualSPHysics's own
                            second-order piston wave generator
``DUALSPHYSICS_DEVICE``     ``cpu`` (default) or ``gpu`` (the GPU executable
                            ``DualSPHysics5.4_linux64``, ``-gpu``)
``DUALSPHYSICS_MOTION_DT``  sampling interval of the motion file (s); default
                            min(1 ms, T / 2000)
``DUALSPHYSICS_PART_DT``    interval between the engine's PART files, which is also
                            how often progress is reported (s); default t_end / 50,
                            at most 0.5 s (the requested snapshot times are always
                            written)
========================== ========================================================
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any, Mapping

from harness.errors import SpecError

PISTON_DRIVERS = ("motion", "wavegen")
DEVICES = ("cpu", "gpu")
ENV = {
    "install_dir": "DUALSPHYSICS_DIR",
    "threads": "DUALSPHYSICS_THREADS",
    "keep_workdir": "DUALSPHYSICS_KEEP",
    "workdir_root": "DUALSPHYSICS_WORKDIR",
    "piston": "DUALSPHYSICS_PISTON",
    "device": "DUALSPHYSICS_DEVICE",
    "motion_dt": "DUALSPHYSICS_MOTION_DT",
    "part_dt": "DUALSPHYSICS_PART_DT",
}


@dataclass(frozen=True)
class Options:
    install_dir: str | None = None
    threads: int = 0
    keep_workdir: bool = False
    workdir_root: str | None = None
    piston: str = "motion"
    device: str = "cpu"
    motion_dt: float = 0.0   #: 0: the default
    part_dt: float = 0.0     #: 0: the default

    def __post_init__(self) -> None:
        if self.piston not in PISTON_DRIVERS:
            raise SpecError(f"dualsphysics piston driver '{self.piston}' is unknown; "
                            f"choose one of {', '.join(PISTON_DRIVERS)} "
                            f"({ENV['piston']})")
        if self.device not in DEVICES:
            raise SpecError(f"dualsphysics device '{self.device}' is unknown; choose one of "
                            f"{', '.join(DEVICES)} ({ENV['device']})")
        if self.threads < 0:
            raise SpecError(f"dualsphysics threads = {self.threads} must be >= 0")
        if self.motion_dt < 0 or self.part_dt < 0:
            raise SpecError("dualsphysics motion_dt and part_dt must be >= 0")


def _bool(text: str) -> bool:
    return text.strip().lower() in ("1", "true", "yes", "on")


def _parse(name: str, text: str) -> Any:
    var = ENV[name]
    try:
        if name == "threads":
            return int(text)
        if name in ("motion_dt", "part_dt"):
            return float(text)
    except ValueError:
        raise SpecError(f"{var}={text!r} is not a number") from None
    if name == "keep_workdir":
        return _bool(text)
    if name in ("piston", "device"):
        return text.strip().lower()
    return text


def from_environment(env: Mapping[str, str] | None = None) -> Options:
    """Options from the environment variables (unset ones keep the defaults)."""
    env = os.environ if env is None else env
    values = {name: _parse(name, env[var]) for name, var in ENV.items()
              if env.get(var, "").strip()}
    return Options(**values)


def resolve(overrides: Mapping[str, Any] | None = None,
            scheme_params: Mapping[str, Any] | None = None,
            env: Mapping[str, str] | None = None) -> Options:
    """The options of one run: constructor ``overrides`` (non-None values) over the
    spec's ``threads`` / ``device`` over the environment."""
    opts = from_environment(env)
    sp = scheme_params or {}
    if int(sp.get("threads", 0) or 0) > 0:
        opts = replace(opts, threads=int(sp["threads"]))
    if sp.get("device") in DEVICES:
        opts = replace(opts, device=str(sp["device"]))
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    return replace(opts, **given) if given else opts
