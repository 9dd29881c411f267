"""The run specification: one value that fully describes one simulation.

A :class:`RunSpec` holds the case and every physical parameter, the scheme and
every numerical parameter, the resolution, end time, output times and seed, all
resolved to concrete values (no "use the default" left inside). This module is
the value only (fields, canonical JSON, hash); :func:`harness.resolve.make_spec`
builds and validates one from a case's and a scheme's declarations.
:meth:`RunSpec.content_hash` is stable across processes and machines and
identifies a run for caching and resuming.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from typing import Any, Mapping

from .schemes import EXECUTION_DEFAULTS

SPEC_VERSION = 1


@dataclass(frozen=True)
class RunSpec:
    case: str
    scheme: str
    dp: float
    t_end: float
    case_params: Mapping[str, Any]
    scheme_params: Mapping[str, Any]
    output_times: tuple[float, ...]
    probe_interval: float = 0.01
    seed: int = 0
    variant: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["case_params"] = dict(sorted(self.case_params.items()))
        d["scheme_params"] = {k: v for k, v in sorted(self.scheme_params.items())
                              if not _execution_default(k, v)}
        d["output_times"] = list(self.output_times)
        d["spec_version"] = SPEC_VERSION
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "RunSpec":
        d = json.loads(text)
        d.pop("spec_version", None)
        d["output_times"] = tuple(d["output_times"])
        d["scheme_params"] = {**_execution_defaults_of(d["scheme"]), **d["scheme_params"]}
        return cls(**d)

    def content_hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the canonical JSON of every field.

        Floats are written with ``repr`` precision by :mod:`json`, so equal specs
        hash equally on any machine.
        """
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def param(self, name: str) -> Any:
        if name in self.scheme_params:
            return self.scheme_params[name]
        return self.case_params[name]

    def replace(self, **changes: Any) -> "RunSpec":
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d.update(changes)
        return RunSpec(**d)


def _execution_defaults_of(scheme: str) -> dict[str, Any]:
    """The hash-neutral defaults of the parameters ``scheme`` has (a parameter of one
    scheme only, such as the corrected scheme's ``fs_blend``, is not given to the other)."""
    from .schemes import SCHEMES

    known = SCHEMES.get(scheme)
    if known is None:
        return dict(EXECUTION_DEFAULTS)
    return {k: v for k, v in EXECUTION_DEFAULTS.items() if k in known.params}


def _execution_default(name: str, value: Any) -> bool:
    """Whether ``name`` is an execution parameter at its hash-neutral default."""
    return name in EXECUTION_DEFAULTS and value == EXECUTION_DEFAULTS[name] \
        and type(value) is type(EXECUTION_DEFAULTS[name])
