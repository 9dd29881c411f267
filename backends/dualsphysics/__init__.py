"""``dualsphysics``: the harness's wavemaker run on an external DualSPHysics 5.x.

The backend writes the run as a DualSPHysics case (GenCase XML, and the piston's
motion file), runs GenCase and the solver as child processes, and reads their
outputs back into the harness's result Dataset. The user brings the engine
(``DUALSPHYSICS_DIR``, or the executables on PATH; :mod:`.locate`); its options are
environment variables until the harness carries backend options (:mod:`.options`).

Modules, one job each: :mod:`.locate` (finding the engine and its version),
:mod:`.options`, :mod:`.layout` (the flume on the engine's lattice),
:mod:`.case_xml` (the case definition), :mod:`.motion` (the piston's motion file),
:mod:`.process` (child processes, Ctrl-C/SIGTERM), :mod:`.bi4` and :mod:`.outputs`
(reading the engine's files), :mod:`.dataset` (the result schema),
:mod:`.simulate` (one run from start to end). See ``docs/dualsphysics.md``.
"""

from __future__ import annotations

from typing import Any

import xarray as xr

from harness.errors import CapabilityError
from harness.registry import Backend, Capabilities

from .locate import ENV_DIR, Engine, EngineNotFound
from .locate import locate as _locate
from .options import Options, resolve

__all__ = ["DualSPHysicsBackend", "EngineNotFound", "ENV_DIR"]


class DualSPHysicsBackend(Backend):
    """DualSPHysics 5.x (external) for the wavemaker with the standard scheme.

    Constructor arguments override the environment: ``install_dir``, ``threads``,
    ``keep_workdir``, ``workdir_root``, ``piston`` ("motion" or "wavegen"), ``device``
    ("cpu" or "gpu"), ``motion_dt``, ``part_dt`` (see :mod:`.options`).
    """

    name = "dualsphysics"
    capabilities = Capabilities(
        cases=frozenset({"wavemaker"}),
        schemes=frozenset({"standard"}),
        boundaries=frozenset({"dynamic", "piston", "free_surface"}),
        # DualSPHysics computes in single precision with double-precision positions;
        # both requests are accepted and the run records engine_precision
        precisions=frozenset({"float64", "float32"}),
        devices=frozenset({"cpu", "gpu"}),
    )

    def __init__(self, **overrides: Any):
        unknown = set(overrides) - set(Options.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown dualsphysics option(s): {', '.join(sorted(unknown))}")
        self._overrides = dict(overrides)

    # -- the engine -----------------------------------------------------------------
    def options(self, scheme_params=None) -> Options:
        return resolve(self._overrides, scheme_params)

    def _env(self) -> dict:
        import os

        env = dict(os.environ)
        d = self._overrides.get("install_dir")
        if d:
            env[ENV_DIR] = str(d)
        return env

    def engine(self) -> Engine:
        """The located installation (:class:`EngineNotFound` if none)."""
        return _locate(self._env())

    def available(self) -> tuple[bool, str]:
        try:
            self.engine()
        except EngineNotFound as exc:
            return False, str(exc)
        return True, ""

    @property
    def version(self) -> str:  # type: ignore[override]
        try:
            return self.engine().version
        except EngineNotFound:
            return "(engine not found)"

    @property
    def description(self) -> str:  # type: ignore[override]
        try:
            e = self.engine()
        except EngineNotFound:
            return "external DualSPHysics 5.x (not found: set DUALSPHYSICS_DIR)"
        gpu = f", GPU {e.solver_gpu.name}" if e.solver_gpu else ""
        return (f"external {e.solver_version} + {e.gencase_version} at {e.bindir} "
                f"(DBC, symplectic, single precision{gpu})")

    # -- the contract ---------------------------------------------------------------
    def check(self, spec) -> None:
        super().check(spec)
        from .case_xml import scheme_settings

        opts = self.options(getattr(spec, "scheme_params", None))
        if opts.device == "gpu":
            try:
                e = self.engine()
            except EngineNotFound:  # available() reports that
                e = None
            if e is not None and e.solver_gpu is None:
                raise CapabilityError(f"backend 'dualsphysics' has no GPU solver next to "
                                      f"{e.solver}; set DUALSPHYSICS_DEVICE=cpu")

        scheme_settings(spec.scheme_params, float(spec.case_params.get("rho0", 1000.0)))

    def run(self, problem) -> xr.Dataset:
        from .simulate import run_case

        opts = self.options(problem.spec.scheme_params)
        return run_case(problem, self.engine(), opts)
