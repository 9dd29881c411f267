"""Finding a DualSPHysics installation and the version of its tools.

The user brings the engine: ``DUALSPHYSICS_DIR`` names a folder holding the
executables, directly or under ``bin/linux`` (the layout of the DualSPHysics
package), else the executables are looked up on PATH. Needed: GenCase
(``GenCase_linux64`` or ``GenCase``) and the CPU solver (``DualSPHysics*CPU_linux64``);
the GPU solver (``DualSPHysics*_linux64`` without ``CPU``) is optional. Versions come
from the tools themselves: the solver's ``-info`` (one JSON line: ``FullName``,
``Version``, ``Features``) or, failing that, the banner of ``-ver``
(``DualSPHysics5 v5.4.355 (08-04-2025)``); GenCase's ``-ver`` banner
(``GenCase v5.0.229 (29-01-2021)``).
"""

from __future__ import annotations

import functools
import json
import os
import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

ENV_DIR = "DUALSPHYSICS_DIR"
GENCASE_NAMES = ("GenCase_linux64", "GenCase")
CPU_PATTERN = re.compile(r"^DualSPHysics[0-9.]*CPU_linux64$")
GPU_PATTERN = re.compile(r"^DualSPHysics[0-9.]*_linux64$")
PREFERRED_CPU = "DualSPHysics5.4CPU_linux64"
PREFERRED_GPU = "DualSPHysics5.4_linux64"
_BANNER = re.compile(r"(DualSPHysics\d*|GenCase|MeasureTool)\s+v(\d+(?:\.\d+)+)\s*(\([^)]*\))?")
_TIMEOUT = 30.0


class EngineNotFound(RuntimeError):
    """No usable installation; the message says what was looked for and how to fix it."""


@dataclass(frozen=True)
class ToolVersion:
    name: str        #: e.g. "DualSPHysics5"
    version: str     #: e.g. "5.4.355"
    date: str = ""   #: e.g. "08-04-2025"
    full: str = ""   #: the banner line as printed

    def __str__(self) -> str:
        return self.full or f"{self.name} v{self.version}"


@dataclass(frozen=True)
class Engine:
    """A located installation."""

    bindir: Path
    gencase: Path
    solver: Path
    solver_gpu: Path | None
    solver_version: ToolVersion
    gencase_version: ToolVersion
    features: dict = field(default_factory=dict)
    found_by: str = ""

    @property
    def version(self) -> str:
        """``5.4.355`` (the solver's version; the harness's ``backend_version``)."""
        return self.solver_version.version

    def env(self) -> dict[str, str]:
        """The environment for the tools: the bin folder on LD_LIBRARY_PATH, as the
        package's own run scripts do (for its shared libraries)."""
        env = dict(os.environ)
        old = env.get("LD_LIBRARY_PATH", "")
        env["LD_LIBRARY_PATH"] = f"{self.bindir}:{old}" if old else str(self.bindir)
        return env

    def as_attrs(self) -> dict[str, str]:
        return {
            "engine": "DualSPHysics",
            "engine_version": self.solver_version.version,
            "engine_banner": str(self.solver_version),
            "engine_solver": str(self.solver),
            "engine_gencase": str(self.gencase),
            "engine_gencase_version": self.gencase_version.version,
            "engine_gencase_banner": str(self.gencase_version),
            "engine_found_by": self.found_by,
        }


def parse_banner(text: str, tool: str | None = None) -> ToolVersion | None:
    """The first ``<Tool> v<version> (<date>)`` line in ``text`` (a tool's ``-ver`` or
    ``-h`` output), optionally of the named tool; None if there is none."""
    for m in _BANNER.finditer(text):
        if tool is None or m.group(1).startswith(tool):
            date = (m.group(3) or "").strip("()")
            return ToolVersion(m.group(1), m.group(2), date, m.group(0).strip())
    return None


def parse_info(text: str) -> tuple[ToolVersion, dict] | None:
    """(version, features) from the solver's ``-info`` JSON line; None if absent."""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{") and "Version" in line:
            try:
                d = json.loads(line)
            except ValueError:
                continue
            ver = str(d.get("Version", "")).lstrip("v")
            if not ver:
                continue
            return (ToolVersion(str(d.get("ShortName", "DualSPHysics")), ver,
                                str(d.get("Date", "")), str(d.get("FullName", ""))),
                    dict(d.get("Features", {})))
    return None


def _run(exe: Path, arg: str, env: Mapping[str, str]) -> str:
    try:
        cp = subprocess.run([str(exe), arg], capture_output=True, text=True, errors="replace",
                            timeout=_TIMEOUT, env=dict(env), stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        raise EngineNotFound(f"{exe} does not run ({type(exc).__name__}: {exc})") from None
    return cp.stdout + cp.stderr


def _executable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def _pick(folder: Path, pattern: re.Pattern, preferred: str) -> Path | None:
    if _executable(folder / preferred):
        return folder / preferred
    try:
        names = sorted((q.name for q in folder.iterdir() if pattern.match(q.name)), reverse=True)
    except OSError:
        return None
    for name in names:
        if _executable(folder / name):
            return folder / name
    return None


def _in_folder(folder: Path) -> tuple[Path | None, Path | None, Path | None]:
    gencase = next((folder / n for n in GENCASE_NAMES if _executable(folder / n)), None)
    return gencase, _pick(folder, CPU_PATTERN, PREFERRED_CPU), _pick(folder, GPU_PATTERN,
                                                                    PREFERRED_GPU)


def _on_path(path: str) -> tuple[Path | None, Path | None, Path | None]:
    gencase = cpu = gpu = None
    for d in path.split(os.pathsep):
        if not d:
            continue
        g, c, u = _in_folder(Path(d))
        gencase, cpu, gpu = gencase or g, cpu or c, gpu or u
    return gencase, cpu, gpu


def locate(env: Mapping[str, str] | None = None) -> Engine:
    """The installation named by ``DUALSPHYSICS_DIR``, else found on PATH; raises
    :class:`EngineNotFound` with what was looked for and how to point at one."""
    env = dict(os.environ if env is None else env)
    root = env.get(ENV_DIR, "").strip()
    how = ("set DUALSPHYSICS_DIR to a DualSPHysics 5.x installation (the folder holding "
           "bin/linux/, or the executables), or put GenCase_linux64 and "
           "DualSPHysics5.4CPU_linux64 on PATH")
    if root:
        base = Path(root).expanduser()
        if not base.is_dir():
            raise EngineNotFound(f"DUALSPHYSICS_DIR={root} is not a folder; {how}")
        folders = [base, base / "bin" / "linux", base / "bin"]
        gencase = cpu = gpu = None
        for f in folders:
            g, c, u = _in_folder(f)
            if g and c:
                gencase, cpu, gpu = g, c, u
                break
        if not (gencase and cpu):
            looked = ", ".join(str(f) for f in folders)
            raise EngineNotFound(
                f"DUALSPHYSICS_DIR={root} holds no GenCase_linux64 and DualSPHysics*CPU_linux64 "
                f"side by side (looked in {looked}); {how}")
        found_by = f"{ENV_DIR}={root}"
    else:
        gencase, cpu, gpu = _on_path(env.get("PATH", ""))
        if not (gencase and cpu):
            missing = [n for n, v in (("GenCase_linux64", gencase),
                                      ("DualSPHysics*CPU_linux64", cpu)) if not v]
            verb = "is" if len(missing) == 1 else "are"
            raise EngineNotFound(f"DualSPHysics not found: DUALSPHYSICS_DIR is not set and "
                                 f"{' and '.join(missing)} {verb} not on PATH; {how}")
        found_by = "PATH"
    return _probe(cpu.parent, gencase, cpu, gpu, found_by, env)


@functools.lru_cache(maxsize=8)
def _probe_cached(bindir: str, gencase: str, cpu: str, gpu: str | None, found_by: str,
                  ld_path: str) -> Engine:
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = f"{bindir}:{ld_path}" if ld_path else bindir
    info = parse_info(_run(Path(cpu), "-info", env))
    if info is None:
        out = _run(Path(cpu), "-ver", env)
        ver = parse_banner(out, "DualSPHysics")
        if ver is None:
            raise EngineNotFound(f"{cpu} printed no version (neither -info nor -ver): "
                                 f"{out.strip()[-200:]!r}")
        info = (ver, {})
    out = _run(Path(gencase), "-ver", env)
    gver = parse_banner(out, "GenCase")
    if gver is None:
        raise EngineNotFound(f"{gencase} printed no version on -ver: {out.strip()[-200:]!r}")
    return Engine(Path(bindir), Path(gencase), Path(cpu), Path(gpu) if gpu else None,
                  info[0], gver, info[1], found_by)


def _probe(bindir: Path, gencase: Path, cpu: Path, gpu: Path | None, found_by: str,
           env: Mapping[str, str]) -> Engine:
    return _probe_cached(str(bindir), str(gencase), str(cpu), str(gpu) if gpu else None,
                         found_by, env.get("LD_LIBRARY_PATH", ""))
