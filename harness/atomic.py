"""Atomic text files: a reader or a concurrent writer never sees a partial file.

:func:`write_text_atomic` writes through a temporary file in the same folder and a
rename (:func:`harness.storage.write_bytes_atomic`); the cache index, the comparison
tables and the nightly history, baseline and summary are written with it.
"""

from __future__ import annotations

import os
from pathlib import Path

from .storage import write_bytes_atomic

__all__ = ["write_text_atomic"]


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (temporary file, fsync, rename)."""
    return write_bytes_atomic(path, text)
