"""Exceptions the harness raises for bad input.

Every error a user can cause derives from :class:`HarnessError`; the command line
prints its message on one line and exits with status 2.
"""

from __future__ import annotations


class HarnessError(Exception):
    """Bad input: an unknown name, an out-of-range value, an unreadable file."""


class SpecError(HarnessError, ValueError):
    """A run specification field is missing, unknown or out of range."""


class UnknownBackendError(HarnessError, KeyError):
    """A backend name that no installed plugin provides."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class CapabilityError(HarnessError):
    """A backend was asked for a feature it does not declare."""


class StorageError(HarnessError):
    """A file is not a readable sph-harness run, study or comparison."""


class MissingRunsError(HarnessError):
    """``cache="only"`` (``--cached-only``) was asked for runs that are not stored.

    ``missing`` holds the tasks (spec and backend) that would have had to run.
    """

    def __init__(self, missing, total: int, out_dir) -> None:
        self.missing = list(missing)
        names = [f"{t.spec.variant or t.spec.scheme} dp={t.spec.dp:g}" for t in self.missing]
        shown = ", ".join(names[:6]) + (f", ... ({len(names) - 6} more)" if len(names) > 6 else "")
        where = f"under {out_dir}" if out_dir is not None else "(no output folder given)"
        super().__init__(f"--cached-only: {len(names)} of {total} runs are not stored {where}: "
                         f"{shown} (leave out --cached-only to run them)")
