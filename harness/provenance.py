"""Provenance: where, with what and from which source a result was produced.

:func:`collect` gathers the harness version, the git commit of the harness
checkout (and whether it has uncommitted changes), the host, platform, Python,
CPU and the versions of the scientific packages a run depends on. It never
raises: a value that cannot be determined gets a neutral placeholder ("" /
False / 0 / "missing"), so a run on a machine without git or outside a checkout
still records everything else.

:meth:`Provenance.as_attrs` flattens the record into netCDF-safe attributes
(``str``/``int``/``float`` only).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform as _platform
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Provenance", "collect", "dist_version", "TRACKED_PACKAGES"]

#: Distribution names whose versions every run records.
TRACKED_PACKAGES: tuple[str, ...] = ("numpy", "numba", "xarray", "netCDF4", "scipy", "pandas")

_GIT_TIMEOUT_S = 5.0
_UNKNOWN_VERSION = "0+unknown"
_MISSING = "missing"


@dataclass(frozen=True)
class Provenance:
    """An immutable provenance record; build it with :func:`collect`."""

    harness_version: str
    git_commit: str  # "" when not a git checkout or git is unavailable
    git_dirty: bool  # False when not a git checkout or git is unavailable
    host: str
    platform: str
    python: str
    cpu_model: str
    n_cpus: int  # 0 when unknown
    packages: tuple[tuple[str, str], ...]  # (distribution, version or "missing")

    @property
    def package_versions(self) -> dict[str, str]:
        return dict(self.packages)

    def as_attrs(self, prefix: str = "") -> dict[str, str | int | float]:
        """Flat netCDF-safe attributes; bools become 0/1, package versions
        become ``{prefix}version_{package}``."""
        attrs: dict[str, str | int | float] = {
            f"{prefix}harness_version": self.harness_version,
            f"{prefix}git_commit": self.git_commit,
            f"{prefix}git_dirty": int(bool(self.git_dirty)),
            f"{prefix}host": self.host,
            f"{prefix}platform": self.platform,
            f"{prefix}python": self.python,
            f"{prefix}cpu_model": self.cpu_model,
            f"{prefix}n_cpus": int(self.n_cpus),
        }
        for name, version in self.packages:
            attrs[f"{prefix}version_{name}"] = str(version)
        return attrs


def dist_version(name: str, default: str) -> str:
    """The installed version of distribution ``name``, or ``default`` when unknown."""
    try:
        return str(importlib.metadata.version(name))
    except Exception:  # PackageNotFoundError, broken metadata
        return default


def _run_git(repo_dir: Path, *args: str) -> tuple[bool, str]:
    """Run ``git args`` in *repo_dir*; (succeeded, stdout). Never raises."""
    env = dict(os.environ)
    env.setdefault("GIT_TERMINAL_PROMPT", "0")
    env["LC_ALL"] = "C"
    try:
        proc = subprocess.run(
            ["git", *args],
            cwd=str(repo_dir),
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=_GIT_TIMEOUT_S,
            env=env,
            check=False,
        )
    except (OSError, subprocess.SubprocessError, ValueError):
        return False, ""
    if proc.returncode != 0:
        return False, ""
    return True, proc.stdout


def _git_state(repo_dir: Path) -> tuple[str, bool]:
    ok, out = _run_git(repo_dir, "rev-parse", "HEAD")
    commit = out.strip() if ok else ""
    if not commit:
        return "", False
    ok, out = _run_git(repo_dir, "status", "--porcelain")
    return commit, bool(ok and out.strip())


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, sep, value = line.partition(":")
                if sep and key.strip() == "model name" and value.strip():
                    return value.strip()
    except OSError:
        pass
    try:
        return _platform.processor() or _platform.machine() or "unknown"
    except Exception:
        return "unknown"


def _safe(fn, default: str) -> str:
    try:
        value = fn()
    except Exception:
        return default
    return str(value) if value else default


def _default_repo_dir() -> Path:
    # The directory that holds the ``harness`` package (the checkout root).
    return Path(__file__).resolve().parent.parent


def collect(repo_dir: str | os.PathLike[str] | None = None) -> Provenance:
    """Collect provenance of the current process; never raises.

    *repo_dir* is where git is asked for the commit; by default the parent of
    the ``harness`` package directory (the checkout the code runs from), so the
    result does not depend on the current working directory.
    """
    repo = Path(repo_dir) if repo_dir is not None else _default_repo_dir()
    commit, dirty = _git_state(repo)
    try:
        n_cpus = int(os.cpu_count() or 0)
    except Exception:
        n_cpus = 0
    return Provenance(
        harness_version=dist_version("sph-harness", _UNKNOWN_VERSION),
        git_commit=commit,
        git_dirty=dirty,
        host=_safe(socket.gethostname, "unknown"),
        platform=_safe(_platform.platform, "unknown"),
        python=_safe(_platform.python_version, "unknown"),
        cpu_model=_safe(_cpu_model, "unknown"),
        n_cpus=n_cpus,
        packages=tuple((name, dist_version(name, _MISSING)) for name in TRACKED_PACKAGES),
    )
