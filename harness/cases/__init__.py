"""Verification cases, by name."""

from __future__ import annotations

from ..errors import SpecError
from .base import Case
from .taylor_green import TaylorGreenCase
from .wavemaker import WavemakerCase

CASES: dict[str, Case] = {c.name: c for c in (TaylorGreenCase(), WavemakerCase())}


def get_case(name: str) -> Case:
    if name not in CASES:
        raise SpecError(f"unknown case '{name}'; known: {', '.join(CASES)}")
    return CASES[name]


__all__ = ["CASES", "Case", "get_case"]
