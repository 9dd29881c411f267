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
