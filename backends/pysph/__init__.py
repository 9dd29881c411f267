"""``pysph``: the harness's Taylor-Green vortex on PySPH's own schemes.

PySPH (https://pysph.readthedocs.io, ``pip install -e '.[pysph]'``) runs the
problem the harness builds -- its particles, lattice and seeded perturbation, its
viscosity, speed of sound, smoothing length and kernel -- with one of PySPH's
schemes, chosen by the backend option ``scheme`` (``wcsph``, ``edac``, ``tvf``), in
this process, with OpenMP threads (option ``threads``); the option ``kernel=quintic``
runs PySPH's own kernel choice for these schemes instead of the harness's. The result is the harness's
result Dataset, in the problem's particle order, so the harness's norms apply as to
any backend.

Modules: :mod:`.options` (the backend's options), :mod:`.schemes` (the harness's
parameters as a PySPH scheme, and what is taken from where), :mod:`.simulate` (the
PySPH application, the working directory, the snapshots and the Dataset). See
``docs/pysph.md``.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from typing import Any

from harness.registry import Backend, Capabilities

from . import options as _options
from .options import OPTIONS, SCHEMES, Options

__all__ = ["ADAPTER_VERSION", "PySPHBackend", "SCHEMES"]

#: bumped when this adapter changes its results (part of the backend's version)
ADAPTER_VERSION = 1
NOT_INSTALLED = "pysph is not installed: pip install -e '.[pysph]'"


def _pysph_found() -> bool:
    try:
        return importlib.util.find_spec("pysph") is not None
    except (ImportError, ValueError):
        return False


def _compiler() -> str | None:
    """The C++ compiler PySPH's generated code will be built with (None: none found)."""
    cxx = os.environ.get("CXX", "").split()
    for name in (cxx[:1] or []) + ["c++", "g++", "clang++"]:
        path = shutil.which(name)
        if path:
            return path
    return None


class PySPHBackend(Backend):
    """PySPH's WCSPH, EDAC and TVF schemes for the periodic Taylor-Green vortex.

    Keyword arguments are the backend's options (:mod:`.options`): ``scheme``,
    ``kernel``, ``threads``, ``workdir``, ``keep_workdir``; a bad one is a one-line
    SpecError.
    """

    name = "pysph"
    description = ("PySPH (in process, OpenMP): its own wcsph, edac or tvf scheme on the "
                   "harness's particles (option scheme, default edac)")
    options = OPTIONS
    capabilities = Capabilities(
        cases=frozenset({"taylor_green"}),
        schemes=frozenset({"standard"}),
        boundaries=frozenset({"periodic"}),
        precisions=frozenset({"float64"}),
        devices=frozenset({"cpu"}),
    )

    #: the options given to this instance (constructor or label), typed
    _label_options: dict[str, Any] | None = None

    def __init__(self, **options: Any):
        given = _options.check(options)
        if given:
            self._label_options = given

    def configured(self, label_options):
        """A copy of this backend with a label's options (checked), as the harness's
        label interface asks; also where the harness has no such interface yet."""
        if hasattr(Backend, "configured"):
            return super().configured(label_options)
        return type(self)(**{**(self._label_options or {}),  # pragma: no cover
                             **_options.check(dict(label_options))})

    # -- metadata ---------------------------------------------------------------
    @property
    def version(self) -> str:  # type: ignore[override]
        if not _pysph_found():
            return "(pysph not installed)"
        try:
            from .simulate import pysph_version

            return f"{pysph_version()}-h{ADAPTER_VERSION}"
        except Exception:  # noqa: BLE001 - a listing must not crash
            return "(pysph does not import)"

    def available(self) -> tuple[bool, str]:
        if not _pysph_found():
            return False, NOT_INSTALLED
        try:
            import pysph.solver.application  # noqa: F401
        except Exception as exc:  # noqa: BLE001
            return False, f"pysph is installed but does not import: {type(exc).__name__}: {exc}"
        if _compiler() is None:
            return False, ("PySPH compiles its equations at run time and needs a C++ "
                           "compiler; none found (set CXX or put g++ on PATH)")
        return True, ""

    # -- the contract -----------------------------------------------------------
    def check(self, spec) -> None:
        """The base checks, then refuse a spec that sets one of the harness's scheme
        parameters PySPH's schemes have no counterpart for (density diffusion,
        shifting, ...) away from its default: the run would not be what it asks."""
        super().check(spec)
        from backends.sph.capabilities import refuse_shift_density
        from harness.errors import CapabilityError

        refuse_shift_density(self.name, spec)

        from .schemes import NOT_APPLIED, set_away

        away = set_away(spec)
        if away:
            raise CapabilityError(
                f"backend 'pysph' runs PySPH's own scheme and cannot apply {', '.join(away)} "
                f"(it leaves {', '.join(NOT_APPLIED)} at the harness's defaults, unused)")

    def run_options(self, problem=None) -> Options:
        """This run's options: the defaults, this instance's (constructor or label),
        then ``problem.backend_options`` where the harness gives them."""
        return _options.resolve(self._label_options, problem)

    def run(self, problem):
        from .simulate import run_problem

        return run_problem(problem, self.run_options(problem))
