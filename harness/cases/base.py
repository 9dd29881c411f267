"""The case interface: initial particles plus documented defaults.

A case never branches on the scheme. It declares its physical parameters, may
suggest physically motivated scheme defaults (for example laminar viscosity for
Taylor-Green), builds the :class:`~harness.problem.Problem`, and evaluates its
analytical reference at particle positions and probe points.
"""

from __future__ import annotations

from typing import Any, ClassVar, Mapping

import numpy as np

from ..errors import SpecError
from ..params import Param
from ..problem import Problem
from ..spec import RunSpec


class Case:
    name: ClassVar[str]
    doc: ClassVar[str]
    params: ClassVar[dict[str, Param]]
    scheme_defaults: ClassVar[dict[str, Any]] = {}
    #: which error norms a verification study of this case reports
    norms: ClassVar[tuple[str, ...]] = ()
    #: further norms a study fits and prints beside them, to show where the error
    #: comes from (nightly thresholds and comparisons use ``norms``)
    diagnostic_norms: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def study_norms(cls) -> tuple[str, ...]:
        """``norms`` then ``diagnostic_norms``: what a verification study fits."""
        return tuple(cls.norms) + tuple(n for n in cls.diagnostic_norms if n not in cls.norms)

    def default_c0(self, p: Mapping[str, Any]) -> float:
        raise NotImplementedError

    def default_dp(self, p: Mapping[str, Any]) -> float:
        raise NotImplementedError

    def default_t_end(self, p: Mapping[str, Any]) -> float:
        raise NotImplementedError

    def dp_from_nx(self, p: Mapping[str, Any], nx: int) -> float:
        raise SpecError(f"case '{self.name}' takes its resolution as 'dp', not 'nx'")

    def nx_of(self, p: Mapping[str, Any], dp: float) -> int | None:
        return None

    def check_resolution(self, p: Mapping[str, Any], dp: float) -> None:
        return None

    def build(self, spec: RunSpec) -> Problem:
        raise NotImplementedError

    def reference_particles(self, spec: RunSpec, t: float, x: np.ndarray,
                            z: np.ndarray) -> dict[str, np.ndarray]:
        """Analytical u, w, p (keys ``u_ref``, ``w_ref``, ``p_ref``) at particles."""
        return {}

    def reference_probes(self, spec: RunSpec, problem: Problem,
                         t: np.ndarray) -> dict[str, np.ndarray]:
        return {}
