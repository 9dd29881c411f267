"""Named scheme-variant presets (the paper's Table 3), read from ``data/variants.toml``."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

from .errors import SpecError


@dataclass(frozen=True)
class Variant:
    name: str
    scheme: str
    params: tuple[tuple[str, Any], ...]
    doc: str = ""


@lru_cache(maxsize=1)
def variants() -> dict[str, Variant]:
    text = resources.files("harness").joinpath("data/variants.toml").read_text()
    raw = tomllib.loads(text)
    return {
        name: Variant(name, d["scheme"], tuple(sorted(d.get("params", {}).items())), d.get("doc", ""))
        for name, d in raw.items()
    }


TABLE3 = ("case1", "case2", "case3", "case4", "case5", "case6", "case7", "case8", "case9",
          "case10", "case11", "SS", "SSnew")


def get_variant(name: str) -> Variant:
    table = variants()
    if name not in table:
        raise SpecError(f"unknown variant '{name}'; known: {', '.join(table)}")
    return table[name]
