"""Readers of what DualSPHysics writes: its log, its CSV files, its PART files.

Formats (DualSPHysics 5.4, from its source and from real runs; examples under
``tests/data/dualsphysics``):

* **progress lines** on stdout and in ``Run.out``, one per PART file:
  ``00012   0.240407          358       30          694           75  ...``
  (PART number, its time, total steps, steps since the last PART, particles, cells,
  seconds per simulated second, estimated finish); counts may carry thousands
  separators (``1,501``);
* **summary** at the end of the log: ``Steps of simulation....: 1,501``,
  ``Simulation Runtime....: 5.25 sec.``, ``Excluded particles....: 0``, ...;
  an error is a line starting with ``*** Exception`` or containing ``Exception``;
* ``RunPARTs.csv``: one ``;``-separated row per PART (``TimeStep [s]``, ``Steps``,
  ``NpOut``, ``DtMin [s]``, ``DtMax [s]``, ...), then ``#`` comment lines;
* gauges (``Gauges<Type>_<name>.csv``, ``;``-separated, one row per measurement):
  velocity ``time;velx;vely;velz;posx;posy;posz``, SWL
  ``time;swlx;swly;swlz;pos0x;...;pos2z``; a mesh gauge writes three header lines
  (format, data names, column names) then ``time;v(0:0:0).x;...``;
* ``data/Part_XXXX.bi4`` (:mod:`.bi4`): item ``PART_XXXX`` with values ``TimeStep``,
  ``Step``, ``Npok``, ``Nout``, ``dtmin``, ``dtmax`` and arrays ``Idp``, ``Posd`` (or
  ``Pos``), ``Vel``, ``Rhop`` of the particles still in the simulation;
  ``data/Part_Head.ibi4``: the constants and the mk blocks (type and count, in Idp
  order: fixed boundaries, moving boundaries, floating, fluid).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bi4 import Item, read_bi4

_PROGRESS = re.compile(r"^\s*(\d{4,})\s+(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s+([\d,]+)\s+([\d,]+)"
                       r"\s+([\d,]+)\s+([\d,]+)")
_SUMMARY = {
    "steps": r"Steps of simulation\.*:\s*([\d,]+)",
    "total_runtime": r"Total Runtime\.*:\s*([\d.eE+-]+)",
    "simulation_runtime": r"Simulation Runtime\.*:\s*([\d.eE+-]+)",
    "runtime_per_physical_second": r"Runtime per physical second\.*:\s*([\d.eE+-]+)",
    "steps_per_second": r"Steps per second\.*:\s*([\d.eE+-]+)",
    "excluded_particles": r"Excluded particles\.*:\s*([\d,]+)",
    "dts_adjusted_to_dtmin": r"DTs adjusted to DtMin\.*:\s*([\d,]+)",
    "part_files": r"PART files\.*:\s*([\d,]+)",
    "particles_initial": r"Particles of simulation \(initial\)\.*:\s*([\d,]+)",
}


def _int(text: str) -> int:
    return int(text.replace(",", ""))


def _float(text: str) -> float:
    text = text.strip().replace(",", "")
    return float(text) if text else math.nan


# -- log --------------------------------------------------------------------------
@dataclass(frozen=True)
class Progress:
    part: int
    time: float
    steps: int


def parse_progress_line(line: str) -> Progress | None:
    """The PART line of the solver's log, or None for any other line."""
    m = _PROGRESS.match(line)
    if not m:
        return None
    return Progress(int(m.group(1)), float(m.group(2)), _int(m.group(3)))


def parse_log(text: str) -> dict:
    """The end-of-run summary of a solver log (``Run.out`` or its stdout): the keys of
    ``_SUMMARY`` that are present, plus ``finished`` (the log says the simulation
    finished), ``error`` (the first exception line, or "") and ``last_progress``."""
    out: dict = {}
    for key, pat in _SUMMARY.items():
        m = re.search(pat, text)
        if m:
            out[key] = _int(m.group(1)) if key in ("steps", "excluded_particles",
                                                   "dts_adjusted_to_dtmin", "part_files",
                                                   "particles_initial") \
                else float(m.group(1))
    out["finished"] = "[Simulation finished" in text
    err = ""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if "Exception" in line and not line.lstrip().startswith("- "):
            err = " ".join(s.strip() for s in lines[i:i + 3] if s.strip())
            break
    out["error"] = err
    last = None
    for line in lines:
        p = parse_progress_line(line)
        if p is not None:
            last = p
    out["last_progress"] = last
    return out


# -- CSV --------------------------------------------------------------------------
def _rows(path: str | Path) -> tuple[list[str], list[list[str]]]:
    """(header, data rows) of a ``;`` CSV, skipping blank and ``#`` lines."""
    lines = [ln for ln in Path(path).read_text(errors="replace").splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        return [], []
    head = [h.strip() for h in lines[0].split(";")]
    return head, [[c.strip() for c in ln.split(";")] for ln in lines[1:]]


def _col(head: list[str], name: str) -> int:
    for i, h in enumerate(head):
        if h == name or h.split(" [")[0] == name:
            return i
    raise KeyError(f"no column '{name}' (columns: {', '.join(head)})")


def read_parts_csv(path: str | Path) -> dict[str, np.ndarray]:
    """``RunPARTs.csv`` as arrays by column name (units dropped: ``TimeStep``,
    ``Steps``, ``NpOut``, ``NpOutPos``, ``NpOutRho``, ``NpOutMov``, ``DtMin``,
    ``DtMax``, ``SimRuntime``, ...)."""
    head, rows = _rows(path)
    out = {}
    for i, h in enumerate(head):
        key = h.split(" [")[0]
        out[key] = np.array([_float(r[i]) if i < len(r) else math.nan for r in rows])
    return out


def read_velocity_gauge(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, w) of a ``GaugesVel_*.csv``."""
    head, rows = _rows(path)
    it, iu, iw = _col(head, "time"), _col(head, "velx"), _col(head, "velz")
    a = np.array([[_float(r[it]), _float(r[iu]), _float(r[iw])] for r in rows]).reshape(-1, 3)
    return a[:, 0], a[:, 1], a[:, 2]


def read_swl_gauge(path: str | Path) -> dict[str, np.ndarray]:
    """``GaugesSWL_*.csv``: t, the surface's z (``swlz``) and the z of the gauge's
    lower and upper points (``pos0z``, ``pos2z``)."""
    head, rows = _rows(path)
    cols = {k: _col(head, k) for k in ("time", "swlz", "pos0z", "pos2z")}
    a = np.array([[_float(r[i]) for i in cols.values()] for r in rows]).reshape(-1, 4)
    return {"t": a[:, 0], "swlz": a[:, 1], "z0": a[:, 2], "z2": a[:, 3]}


def read_mesh_velocity(path: str | Path, dummy: float | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, w) of a one-point mesh gauge's ``GaugesMesh_*_Vel.csv`` (its first point);
    values equal to ``dummy`` (the gauge's ``kcdummy``: kernel sum below its limit) are
    NaN."""
    lines = [ln for ln in Path(path).read_text(errors="replace").splitlines() if ln.strip()]
    start = next((i for i, ln in enumerate(lines) if ln.strip().startswith("time")), None)
    if start is None:
        raise ValueError(f"{path}: no 'time' column header; not a mesh gauge CSV")
    head = [h.strip() for h in lines[start].split(";")]
    iu, iw = head.index("v(0:0:0).x"), head.index("v(0:0:0).z")
    a = np.array([[_float(c) for c in (r.split(";")[0], r.split(";")[iu], r.split(";")[iw])]
                  for r in lines[start + 1:]]).reshape(-1, 3)
    t, u, w = a[:, 0], a[:, 1], a[:, 2]
    if dummy is not None:
        bad = np.isclose(u, dummy, rtol=0, atol=1e-3 * abs(dummy)) & \
            np.isclose(w, dummy, rtol=0, atol=1e-3 * abs(dummy))
        u, w = np.where(bad, np.nan, u), np.where(bad, np.nan, w)
    return t, u, w


# -- binary ----------------------------------------------------------------------
#: mk block type -> harness kind (0 fluid, 1 wall, 2 piston/moving)
BLOCK_KIND = {"Fixed": 1, "Moving": 2, "Floating": 1, "Fluid": 0}


@dataclass
class Head:
    """``Part_Head.ibi4``: the constants and the particle kinds by Idp."""

    values: dict
    blocks: list[dict] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.values["CaseNp"])

    def kinds(self) -> np.ndarray:
        """Harness kind (0 fluid, 1 wall, 2 piston) of Idp 0 .. n-1."""
        out = np.empty(self.n, np.int8)
        at = 0
        for b in self.blocks:
            c = int(b["Count"])
            out[at:at + c] = BLOCK_KIND.get(str(b["Type"]), 1)
            at += c
        if at != self.n:
            raise ValueError(f"mk blocks hold {at} particles, the case {self.n}")
        return out


def read_head(path: str | Path) -> Head:
    _, root = read_bi4(path)
    blocks = []
    mk = root.find("MkBlocks")
    if mk is not None:
        blocks = [dict(b.values) for b in mk.items]
    else:  # no block list: types from the counts, in Idp order
        v = root.values
        for typ, key in (("Fixed", "CaseNfixed"), ("Moving", "CaseNmoving"),
                         ("Floating", "CaseNfloat"), ("Fluid", "CaseNfluid")):
            if int(v.get(key, 0)):
                blocks.append({"Type": typ, "Count": int(v[key])})
    return Head(dict(root.values), blocks)


@dataclass
class Part:
    """One PART file: its time and the particles still in the simulation."""

    time: float
    step: int
    idp: np.ndarray
    pos: np.ndarray   #: (n, 3) float64
    vel: np.ndarray   #: (n, 3) float32
    rho: np.ndarray   #: (n,) float32
    values: dict = field(default_factory=dict)


def _part_item(root: Item) -> Item:
    for it in root.items:
        if it.name.startswith("PART"):
            return it
    raise ValueError(f"no PART item in '{root.name}'")


def read_part(path: str | Path) -> Part:
    _, root = read_bi4(path)
    it = _part_item(root)
    a = it.arrays
    idp = a["Idp"] if "Idp" in a else a["Idpd"]
    pos = np.asarray(a["Posd"] if "Posd" in a else a["Pos"], np.float64)
    return Part(float(it.values["TimeStep"]), int(it.values.get("Step", 0)),
                np.asarray(idp, np.int64), pos, a["Vel"], a["Rhop"], dict(it.values))


def part_number(path: str | Path) -> int:
    """The number of a ``Part_XXXX.bi4`` file (``RunPARTs.csv``'s ``Part`` column)."""
    return int(Path(path).stem[5:])


def part_files(data_dir: str | Path) -> list[Path]:
    """``Part_XXXX.bi4`` under ``data_dir``, by number."""
    files = [p for p in Path(data_dir).glob("Part_*.bi4") if p.stem[5:].isdigit()]
    return sorted(files, key=part_number)


def part_time(path: str | Path) -> float:
    """The time of a PART file (its ``TimeStep`` value), read from its header only."""
    with open(path, "rb") as f:
        head = f.read(4096)
    i = head.find(b"TimeStep")
    if i < 0:
        return read_part(path).time
    # name, then int32 type (12 = double), then the double
    return float(np.frombuffer(head[i + 8 + 4:i + 8 + 12], "<f8")[0])


def read_wavepaddle(path: str | Path) -> dict[str, np.ndarray]:
    """``WavePaddle_mkbXXXX.csv`` (the wave generator's ``savemotion``): its settings
    lines (``Key: value``) are skipped; returns the table's columns by name without
    units (``Time``, ``Position``, ``Elevation_o1``, ``Elevation_o2``, ...)."""
    lines = Path(path).read_text(errors="replace").splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.startswith("Time")), None)
    if start is None:
        raise ValueError(f"{path}: no 'Time' table header; not a wave paddle motion file")
    head = [h.split(" [")[0].strip() for h in lines[start].split(";")]
    rows = [[_float(c) for c in ln.split(";")] for ln in lines[start + 1:] if ln.strip()]
    a = np.array(rows, float).reshape(-1, len(head))
    return {h: a[:, i] for i, h in enumerate(head)}


#: PartOut ``Motive`` codes (JPartOutBi4Save): why a particle was excluded
EXCLUSION_MOTIVE = {1: "position", 2: "density", 3: "movement"}


def read_excluded(path: str | Path) -> list[Part]:
    """The particles excluded at each PART, from a ``PartOut_XXX.obi4`` list file (one
    :class:`Part` per PART with exclusions; its values hold the ``Motive`` codes)."""
    from .bi4 import read_bi4_list

    _, items = read_bi4_list(path)
    out = []
    for it in items:
        if not it.name.startswith("PART") or "TimeStep" not in it.values:
            continue
        a = it.arrays
        idp = a["Idp"] if "Idp" in a else a["Idpd"]
        pos = np.asarray(a["Posd"] if "Posd" in a else a["Pos"], np.float64)
        values = dict(it.values)
        values["Motive"] = np.asarray(a.get("Motive", np.zeros(len(idp), np.uint8)))
        out.append(Part(float(it.values["TimeStep"]), int(it.values.get("Step", 0)),
                        np.asarray(idp, np.int64), pos.reshape(-1, 3), a["Vel"], a["Rhop"],
                        values))
    return out
