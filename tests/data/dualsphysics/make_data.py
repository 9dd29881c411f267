"""Regenerate the DualSPHysics output samples in this folder (real engine outputs,
trimmed to a few kB), for the parser tests of ``tests/test_dualsphysics_outputs.py``.

    DUALSPHYSICS_DIR=/path/to/dualsphysics-5.4 python tests/data/dualsphysics/make_data.py

Runs three tiny flumes (0.8 m x 0.4 m at dp 0.1, two boundary layers, 82 particles,
t_end 0.1 s, one thread, a second or two each): the harness's piston law
(``motion``), DualSPHysics's wave generator (``wavegen``), and one with
max_density_ratio 0.003 so that the engine excludes particles (``excluded``); the
first gets a second mesh gauge above the water, so its CSV holds the gauge's
"no fluid" dummy value. Also records the tools' version output.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from harness.cases import get_case  # noqa: E402

try:
    from harness.resolve import make_spec  # noqa: E402
except ImportError:  # older layout
    from harness.spec import make_spec  # type: ignore  # noqa: E402

from backends.dualsphysics import DualSPHysicsBackend, simulate  # noqa: E402
from backends.dualsphysics.locate import locate  # noqa: E402

TINY = {"flume_length": 0.8, "depth": 0.4, "wave_height": 0.02, "period": 1.0,
        "probe_x": 0.4, "probe_z": 0.2, "boundary_layers": 2}


def tiny_spec(**over):
    return make_spec("wavemaker", "standard", dp=0.1, t_end=0.1, n_snapshots=2,
                     overrides={**TINY, **over})


def run(piston: str, root: Path, extra_gauge: bool = False, **over) -> Path:
    spec = tiny_spec(**over)
    problem = get_case("wavemaker").build(spec)
    be = DualSPHysicsBackend(threads=1, keep_workdir=True, piston=piston, part_dt=0.05,
                             workdir_root=str(root))
    if extra_gauge:  # a mesh gauge above the water: its kernel sum is 0
        orig = simulate.build_case

        def with_gauge(*a, **k):
            case = orig(*a, **k)
            tree = ET.fromstring(case.xml)
            gauges = tree.find("execution/special/gauges")
            el = ET.SubElement(gauges, "mesh", name="Dry")
            ET.SubElement(el, "point", x="0.4", y="0", z="0.6")
            ET.SubElement(el, "outputdata", value="vel")
            ET.SubElement(el, "kclimit", value="0.5")
            ET.SubElement(el, "kcdummy", value="-99999")
            return type(case)(ET.tostring(tree, encoding="unicode"), case.gauges,
                              case.part_times, case.settings)
        simulate.build_case = with_gauge
        try:
            ds = be.run(problem)
        finally:
            simulate.build_case = orig
    else:
        ds = be.run(problem)
    return Path(ds.attrs["engine_workdir"])


def head_lines(path: Path, n: int) -> str:
    lines = path.read_text(errors="replace").splitlines()
    return "\n".join(lines[:n]) + "\n"


def trim_log(path: Path) -> str:
    """The version banner, the PART table's header and first lines, the summary."""
    lines = path.read_text(errors="replace").splitlines()
    keep = [ln for ln in lines if ln.startswith(("DualSPHysics5 v", "RunMode"))]
    i = next(i for i, ln in enumerate(lines) if ln.startswith("PART   PartTime"))
    keep += lines[i:i + 5]
    j = next(j for j, ln in enumerate(lines) if ln.startswith("[Simulation finished"))
    keep += [ln for ln in lines[j:j + 14]]
    keep += [ln for ln in lines if ln.startswith("Finished execution")]
    return "\n".join(keep) + "\n"


def main() -> None:
    eng = locate()
    root = Path(tempfile.mkdtemp(prefix="dsph-data-"))
    try:
        motion = run("motion", root, extra_gauge=True)
        out = motion / "out"
        shutil.copy(out / "data" / "Part_Head.ibi4", HERE / "Part_Head.ibi4")
        shutil.copy(out / "data" / "Part_0001.bi4", HERE / "Part_0001.bi4")
        for name in ("GaugesVel_ProbeVel_0.csv", "GaugesSWL_ProbeEta_0.csv",
                     "GaugesMesh_Probe_0_Vel.csv", "GaugesMesh_Dry_Vel.csv"):
            (HERE / name).write_text(head_lines(out / name, 10))
        (HERE / "solver.log").write_text(trim_log(motion / "solver.log"))
        (HERE / "piston_motion.csv").write_text(head_lines(motion / "piston_motion.csv", 12))

        wavegen = run("wavegen", root)
        (HERE / "WavePaddle_mkb0010.csv").write_text(
            head_lines(wavegen / "out" / "WavePaddle_mkb0010.csv", 24))

        excl = run("motion", root, max_density_ratio=0.003)
        shutil.copy(excl / "out" / "data" / "PartOut_000.obi4", HERE / "PartOut_000.obi4")
        lines = (excl / "out" / "RunPARTs.csv").read_text().splitlines()
        (HERE / "RunPARTs.csv").write_text("\n".join(
            [ln for ln in lines if not ln.startswith("#")][:4] + lines[-27:-24]) + "\n")

        env = eng.env()
        for exe, arg, name in ((eng.solver, "-info", "solver_info.txt"),
                               (eng.solver, "-ver", "solver_ver.txt"),
                               (eng.gencase, "-ver", "gencase_ver.txt")):
            cp = subprocess.run([str(exe), arg], capture_output=True, text=True, env=env)
            text = [ln for ln in (cp.stdout + cp.stderr).splitlines() if ln.strip()]
            keep = text[-1:] if arg == "-info" else text[:3]  # the JSON / the banner
            (HERE / name).write_text("\n".join(keep) + "\n")
        # an engine error: the solver on a case that does not exist
        cp = subprocess.run([str(eng.solver), "NoSuchCase", str(root / "x"), "-cpu"],
                            capture_output=True, text=True, env=env, cwd=root)
        text = [ln for ln in (cp.stdout + cp.stderr).splitlines() if ln.strip()]
        (HERE / "solver_error.log").write_text("\n".join(text[-6:]) + "\n")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    total = sum(p.stat().st_size for p in HERE.iterdir() if p.is_file())
    print(f"wrote {HERE} ({total} bytes)")


if __name__ == "__main__":
    main()
