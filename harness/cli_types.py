"""Argument types of the command line (argparse ``type=`` callables).

Each turns one command-line string into a value or raises
:class:`argparse.ArgumentTypeError` with a one-line message; the subcommands of
:mod:`harness.cli`, :mod:`harness.crosscheck` and :mod:`harness.perf` share them.
"""

from __future__ import annotations

import argparse
from typing import Callable, TypeVar

__all__ = ["assignment", "comma_list", "positive_int"]

T = TypeVar("T")


def comma_list(kind: Callable[[str], T]) -> Callable[[str], list[T]]:
    """A parser of ``"a,b,c"`` into ``[kind(a), kind(b), kind(c)]`` (empty items dropped)."""
    def parse(text: str) -> list[T]:
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return parse


def assignment(text: str) -> tuple[str, str]:
    """``NAME=VALUE`` (``--set``) as ``(name, value)``, both stripped."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set expects NAME=VALUE, got {text!r}")
    name, value = text.split("=", 1)
    return name.strip(), value.strip()


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v
