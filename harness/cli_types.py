"""Argument types of the command line (argparse ``type=`` callables).

Each turns one command-line string into a value or raises
:class:`argparse.ArgumentTypeError` with a one-line message; the subcommands of
:mod:`harness.cli`, :mod:`harness.crosscheck` and :mod:`harness.perf` share them.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable, TypeVar

__all__ = ["SetAction", "assignment", "comma_list", "nonnegative_float", "positive_int"]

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


class SetAction(argparse.Action):
    """``--set NAME=VALUE`` (repeatable, with :func:`assignment` as its type): collects
    the pairs and refuses one name given twice with different values (the same value
    twice is kept once)."""

    def __call__(self, parser, namespace, values, option_string=None):
        items = list(getattr(namespace, self.dest, None) or [])
        name, value = values
        for old_name, old_value in items:
            if old_name == name and old_value != value:
                parser.error(f"{option_string or '--set'} {name} given twice with different "
                             f"values: {old_value!r} and {value!r}")
        if (name, value) not in items:
            items.append((name, value))
        setattr(namespace, self.dest, items)


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (a tolerance, an interval)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v
