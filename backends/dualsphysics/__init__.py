"""``dualsphysics``: the harness's wavemaker run on an external DualSPHysics 5.x.

The backend writes the run as a DualSPHysics case (GenCase XML, and the piston's
motion file), runs GenCase and the solver as child processes, and reads their
outputs back into the harness's result Dataset. The user brings the engine
(its option ``install_dir``, ``DUALSPHYSICS_DIR``, or the executables on PATH;
:mod:`.locate`). Its options (threads, device, GPU id, working directory, piston
driver, ...) are declared as Params and given in a backend label,
``dualsphysics:threads=4:piston=wavegen``, each falling back to an environment
variable and then to its default (:mod:`.options`). The flume is built from the case's
geometry (``problem.geometry``), not from the case's parameters.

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
from .options import OPTIONS, Options, check_overrides, fallbacks

__all__ = ["DualSPHysicsBackend", "EngineNotFound", "ENV_DIR"]


class DualSPHysicsBackend(Backend):
    """DualSPHysics 5.x (external) for the wavemaker with the standard scheme.

    Options (:data:`.options.OPTIONS`): ``install_dir``, ``threads``, ``keep_workdir``,
    ``workdir``, ``piston`` ("motion" or "wavegen"), ``device`` ("cpu" or "gpu"),
    ``gpu_id``, ``motion_dt``, ``part_dt``. Given in a label (the command line's
    ``--backend dualsphysics:threads=4``) or as constructor arguments (the Python API;
    ``workdir_root`` is accepted for ``workdir``); what neither gives comes from the
    environment, then the default (:mod:`.options`).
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

    options = OPTIONS

    def __init__(self, **overrides: Any):
        self._overrides = check_overrides(overrides)

    # -- options --------------------------------------------------------------------
    def option_fallbacks(self, spec=None) -> dict[str, Any]:
        """Constructor arguments, the spec's ``threads``, the environment variables."""
        return fallbacks(self._overrides, getattr(spec, "scheme_params", None))

    def run_options(self, spec=None, values=None) -> Options:
        """The typed options of a run of ``spec``: ``values`` (a run's
        ``problem.backend_options``) when given, else this instance's."""
        return Options(**(values if values else self.option_values(spec)))

    # -- the engine -----------------------------------------------------------------
    def _env(self, install_dir: str | None = None) -> dict:
        import os

        env = dict(os.environ)
        if install_dir is None:  # the label's, else the constructor's (locate reads the
            # environment's DUALSPHYSICS_DIR itself; the other variables play no part)
            install_dir = ((self._label_options or {}).get("install_dir")
                           or self._overrides.get("install_dir") or "")
        d = install_dir
        if d:
            env[ENV_DIR] = str(d)
        return env

    def engine(self, install_dir: str | None = None) -> Engine:
        """The located installation (:class:`EngineNotFound` if none): ``install_dir``,
        else this instance's option, else ``DUALSPHYSICS_DIR``, else PATH."""
        return _locate(self._env(install_dir))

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
        from backends.sph.capabilities import refuse_damping_wave, refuse_shift_density

        from .case_xml import scheme_settings

        refuse_shift_density(self.name, spec)
        refuse_damping_wave(self.name, spec)

        opts = self.run_options(spec)
        if opts.gpu_id >= 0 and opts.device != "gpu":
            raise CapabilityError(f"backend 'dualsphysics' option gpu_id = {opts.gpu_id} "
                                  "needs device=gpu")
        if opts.device == "gpu":
            try:
                e = self.engine()
            except EngineNotFound:  # available() reports that
                e = None
            if e is not None and e.solver_gpu is None:
                raise CapabilityError(f"backend 'dualsphysics' has no GPU solver next to "
                                      f"{e.solver}; choose device=cpu")

        scheme_settings(spec.scheme_params, float(spec.case_params.get("rho0", 1000.0)))

    def run(self, problem) -> xr.Dataset:
        from .simulate import run_case

        opts = self.run_options(problem.spec, getattr(problem, "backend_options", None))
        return run_case(problem, self.engine(opts.install_dir), opts)
