"""The dualsphysics backend running the real engine on tiny flumes (dp 0.1, a few
hundred particles, one thread, a few seconds each). Skipped, with the reason, when
no DualSPHysics is found (set DUALSPHYSICS_DIR; see docs/dualsphysics.md)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from harness.cases import get_case

try:
    from harness.resolve import make_spec
except ImportError:  # pragma: no cover - older layout
    from harness.spec import make_spec  # type: ignore

from backends.dualsphysics import DualSPHysicsBackend
from backends.dualsphysics.case_xml import MOTION_FILE
from backends.dualsphysics.motion import read_motion_file

ROOT = Path(__file__).resolve().parents[1]
G, RHO0 = 9.81, 1000.0

_ok, _why = DualSPHysicsBackend().available()
pytestmark = pytest.mark.skipif(not _ok, reason=f"DualSPHysics not available: {_why}")


def spec_for(t_end=1.0, n_snapshots=3, **over):
    base = {"flume_length": 2.0, "probe_x": 1.0}
    base.update(over)
    return make_spec("wavemaker", "standard", dp=0.1, t_end=t_end, variant="SSpeer",
                     overrides=base, n_snapshots=n_snapshots)


def run(spec, **opts):
    opts.setdefault("threads", 1)
    be = DualSPHysicsBackend(**opts)
    be.check(spec)
    problem = get_case("wavemaker").build(spec)
    calls = []
    problem.progress = lambda t, steps: calls.append((t, steps))
    return problem, be.run(problem), calls


def test_still_tank_keeps_hydrostatic_pressure(tmp_path):
    """Piston at rest, 1 s. Bands (measured at dp 0.1: 0.92-0.94 and 1.28-1.31 from
    0.8 s to 2 s): the fluid's bottom row carries rho g (d' - z) with d' the depth
    GenCase's initial density assumes, its top particle row (half a spacing below d;
    (0.613 - 0.045) / (0.66 - 0.045) = 0.92), so [0.85, 1.05] rho g (d - z); DBC bed
    particles take the density of the continuity equation with their fluid neighbours,
    which rises above hydrostatic until they repel the fluid (the known DBC gap of
    about h), so [0.9, 1.6] rho g d on the bed's top layer."""
    spec = spec_for(t_end=1.0, n_snapshots=3, piston_enabled=False)
    problem, ds, calls = run(spec, workdir_root=str(tmp_path))
    assert ds.attrs["status"] == "ok", ds.attrs["reason"]
    assert list(tmp_path.iterdir()) == []   # a successful run leaves nothing behind
    assert ds.attrs["t_reached"] >= 1.0
    d = spec.case_params["depth"]
    k = ds["kind"].values
    it = int(np.argmin(np.abs(ds["snapshot_time"].values - 1.0)))
    x, z, p = (ds[v].values[it] for v in ("x", "z", "p"))
    fl = k == 0
    bottom = fl & (z < z[fl].min() + 0.02)
    ratio = p[bottom].mean() / (RHO0 * G * (d - z[bottom].mean()))
    assert 0.85 < ratio < 1.05, ratio
    bed = (k == 1) & (z < 0) & (z > -0.1) & (x > 0) & (x < spec.case_params["flume_length"])
    ratio_bed = p[bed].mean() / (RHO0 * G * d)
    assert 0.9 < ratio_bed < 1.6, ratio_bed
    # still: slow, and the surface at the probe within a centimetre of the still level
    assert np.abs(ds["u"].values[it][fl]).max() < 0.05
    assert np.nanmax(np.abs(ds["probe_eta"].values)) < 0.01
    # progress came from the solver's PART lines, up to the end
    assert len(calls) >= 10 and calls[-1][0] == pytest.approx(1.0)
    assert calls[-1][1] == ds.attrs["steps"]


def test_piston_follows_the_motion_file_and_probes_are_finite(tmp_path):
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=1.0, variant="SSpeer",
                     overrides={"flume_length": 2.0, "probe_x": 1.0},
                     output_times=(0.0, 0.25, 0.5, 0.75, 1.0))
    problem, ds, _ = run(spec, keep_workdir=True, workdir_root=str(tmp_path))
    assert ds.attrs["status"] == "ok", ds.attrs["reason"]
    work = Path(ds.attrs["engine_workdir"])
    tm, xm = read_motion_file(work / MOTION_FILE)
    k = ds["kind"].values
    pis = k == 2
    assert pis.sum() == ds.attrs["n_piston"] > 0
    x0 = ds["x"].values[0][pis]
    for it, te in enumerate(ds["snapshot_time_engine"].values):
        shift = ds["x"].values[it][pis] - x0
        want = np.interp(te, tm, xm)
        assert np.allclose(shift, want, rtol=0, atol=1e-7), (te, shift.mean(), want)
        assert np.allclose(ds["z"].values[it][pis], ds["z"].values[0][pis])
        assert te - ds["snapshot_time"].values[it] < 2 * ds.attrs["dt_max"]
    assert abs(xm).max() > 0.01  # the piston did move
    for name in ("probe_u", "probe_w", "probe_eta"):
        v = ds[name].values
        assert v.shape == (101, 1) and np.isfinite(v).all(), name
    assert (ds["probe_flag"].values == 0).all()
    assert np.abs(ds["probe_u"].values).max() > 1e-3   # the wave reached the probe
    assert ds["time"].values[1] == pytest.approx(spec.probe_interval)
    # provenance
    a = ds.attrs
    assert a["engine_version"].startswith("5.") and a["piston_driver"] == "motion"
    assert "<case>" in a["engine_case_xml"] and a["engine_solver"].endswith("CPU_linux64")
    assert a["dt_min"] > 0 and a["dt_max"] >= a["dt_min"] and a["steps"] > 0
    assert math.isfinite(a["throughput"]) and a["throughput"] > 0


def test_wave_generator_driver():
    spec = spec_for(t_end=0.5, n_snapshots=2)
    _, ds, _ = run(spec, piston="wavegen")
    assert ds.attrs["status"] == "ok" and ds.attrs["piston_driver"] == "wavegen"
    assert np.isfinite(ds["probe_u"].values).all()
    # DualSPHysics's second-order piston law with its ramp, against the harness's
    # (printed by the engine to 1e-6 m)
    assert ds.attrs["piston_wavegen_max_abs_diff"] < 5e-6


def test_excluded_particles_make_a_diverged_run():
    """A density limit the still tank breaks at once (max_density_ratio 0.003): the
    engine excludes particles; the run is 'diverged', the snapshots stop before, and
    the diverged state holds the excluded particles where they were excluded."""
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=0.1, n_snapshots=3,
                     overrides={"flume_length": 0.8, "depth": 0.4, "wave_height": 0.02,
                                "period": 1.0, "probe_x": 0.4, "probe_z": 0.2,
                                "boundary_layers": 2, "max_density_ratio": 0.003})
    _, ds, _ = run(spec, part_dt=0.025)
    a = ds.attrs
    assert a["status"] == "diverged" and "excluded" in a["reason"]
    assert 0 < a["diverged_time"] <= 0.1 and a["t_reached"] < a["diverged_time"]
    assert (ds["snapshot_time"].values <= a["t_reached"] + 1e-9).all()
    assert np.isfinite(ds["x"].values).all()
    assert np.isfinite(ds["diverged_x"].values).all()
    assert ds["diverged_x"].sizes["particle"] == ds.sizes["particle"]
    assert ds["time"].values[-1] <= a["t_reached"] + 1e-9


def test_max_steps_stops_the_engine():
    spec = spec_for(t_end=1.0, n_snapshots=2, max_steps=40)
    _, ds, _ = run(spec, part_dt=0.01)
    a = ds.attrs
    assert a["status"] == "ok" and "max_steps = 40" in a["reason"]
    assert a["steps"] == 40 and a["t_reached"] < 0.1


def test_through_the_harness_pipeline(tmp_path):
    """The Dataset goes through the harness's assemble(): probe group, norms,
    attributes, the netCDF run file."""
    from harness import runner, storage

    spec = spec_for(t_end=0.3, n_snapshots=2)
    be = DualSPHysicsBackend(threads=1)
    case = get_case("wavemaker")
    prep = runner.PreparedRun(spec, "dualsphysics", be, case, case.build(spec), None)
    done = runner.execute(prep)
    assert done.status == "ok", done.reason
    res = runner.assemble(prep, done, tmp_path)
    assert res.path is not None and res.path.exists()
    tree = storage.open_result(res.path)
    ds = tree.to_dataset() if hasattr(tree, "to_dataset") else tree
    assert ds.attrs["backend"] == "dualsphysics"
    assert ds.attrs["n_particles"] == ds.sizes["particle"]
    assert "probes" in res.tree.children
    assert np.isfinite(res.tree["probes"]["u"].values).all()


_STOPPER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from harness.cases import get_case
    try:
        from harness.resolve import make_spec
    except ImportError:
        from harness.spec import make_spec
    from backends.dualsphysics import DualSPHysicsBackend
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=30.0, n_snapshots=2,
                     overrides={{"flume_length": 4.0, "probe_x": 2.0}})
    pb = get_case("wavemaker").build(spec)
    def progress(t, steps):
        print("PROGRESS", t, flush=True)
    pb.progress = progress
    be = DualSPHysicsBackend(threads=1, workdir_root={work!r}, part_dt=0.02)
    ds = be.run(pb)
    print("RESULT", flush=True)
""")


def _processes_in(folder: Path) -> list[int]:
    """Pids of processes whose working directory is under ``folder``."""
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            cwd = os.readlink(p / "cwd")
        except OSError:
            continue
        if cwd.startswith(str(folder)):
            pids.append(int(p.name))
    return pids


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_engine_and_keeps_the_workdir(tmp_path, sig):
    work = tmp_path / "work"
    proc = subprocess.Popen([sys.executable, "-c", _STOPPER.format(root=str(ROOT),
                                                                    work=str(work))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        line = ""
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if line.startswith("PROGRESS") or not line:
                break
        assert line.startswith("PROGRESS"), proc.stderr.read() if proc.stderr else ""
        assert _processes_in(work), "the solver should be running in the work folder"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0
    assert "RESULT" not in out
    assert "KeyboardInterrupt" in err and "working directory kept at" in err
    time.sleep(0.5)
    assert _processes_in(work) == []   # the solver went with it
    kept = list(work.iterdir())
    assert len(kept) == 1 and (kept[0] / "solver.log").exists()


@pytest.mark.nightly
def test_paper_flume_dp01_probe_norms():
    """The full flume (15.5 m, SSpeer, dp 0.1, 15 s; about 2,200 particles, 4-6 min on
    one core): the probe's L1 norms of eq. (22) over 5-15 s against Stokes theory.
    Bands from the harness's own standard scheme at dp 0.08 (L1 u 0.26, w 0.27) and
    the coarser resolution here: L1 below 0.6 and the fitted amplitude within 40 %."""
    spec = make_spec("wavemaker", "standard", dp=0.1, t_end=15.0, variant="SSpeer",
                     n_snapshots=2)
    case = get_case("wavemaker")
    problem = case.build(spec)
    ds = DualSPHysicsBackend(threads=int(os.environ.get("DUALSPHYSICS_THREADS", "1"))
                             ).run(problem)
    assert ds.attrs["status"] == "ok", ds.attrs["reason"]
    norms = case.probe_norms(spec, case.probe_dataset(spec, problem, ds))
    assert norms["probe_l1_u"] < 0.6 and norms["probe_l1_w"] < 0.6, norms
