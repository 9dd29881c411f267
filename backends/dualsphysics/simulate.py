"""One run: working directory, case files, GenCase, the solver, the Dataset.

Working directory (``DUALSPHYSICS_WORKDIR`` or the system temporary folder), named
``dsph-<spec hash>-<random>``::

    Flume_Def.xml        the case definition (:mod:`.case_xml`)
    piston_motion.csv    the sampled piston law (motion driver only, :mod:`.motion`)
    Flume.xml, Flume.bi4 GenCase's case (initial particles)
    gencase.log          GenCase's output
    solver.log           the solver's output (progress lines, summary)
    out/                 the solver's outputs: Run.out, RunPARTs.csv, the gauge CSVs,
                         out/data/Part_XXXX.bi4, Part_Head.ibi4, ...

It is removed after a successful run (unless ``keep_workdir``) and kept after a
failure or an interruption, whose message names it.
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import xarray as xr

from harness.errors import HarnessError
from harness.problem import add_diverged_state

from . import dataset as dsm
from .case_xml import MOTION_FILE, build_case, scheme_settings
from .layout import flume_layout
from .locate import Engine
from .motion import write_motion_file
from .options import Options
from .outputs import (parse_log, parse_progress_line, read_head, read_parts_csv,
                      read_wavepaddle)
from .process import ToolError, line_buffered, run_tool, sigterm_as_interrupt, tail

CASE = "Flume"
PARTICLE_ORDER = ("DualSPHysics's particles, ordered by its id Idp (coordinate particle_id): "
                  "fixed boundaries (bed, far wall; kind 1), the piston (kind 2), the fluid "
                  "(kind 0); count and order differ from the harness's problem")
VELOCITY_SOURCE = ("DualSPHysics mesh gauge at the probe: Shepard-normalised kernel "
                   "interpolation of the fluid (kclimit 0.5; below it NaN and flag 1), "
                   "interpolated linearly onto multiples of the probe interval")
ETA_SOURCE = ("DualSPHysics SWL gauge on the probe's vertical: the height where the "
              "kernel-interpolated fluid mass falls to half a particle's (the harness's "
              "sigma = 1/2), minus the still-water level")
PISTON_DRIVER_DOC = {
    "motion": "the harness's PistonMotion X(t) sampled into a motion file (mvrectfile)",
    "wavegen": "DualSPHysics's built-in piston wave generator (wavepaddles/piston, "
               "its own paddle law and ramp)",
}


class DualSPHysicsError(RuntimeError):
    """GenCase or the solver failed; the message has the log's tail and the kept
    working directory."""


def _solver_cmd(engine: Engine, opts: Options, problem) -> list[str]:
    if opts.device == "gpu":
        if engine.solver_gpu is None:
            raise DualSPHysicsError(f"no GPU solver (DualSPHysics*_linux64) next to "
                                    f"{engine.solver}; choose device=cpu "
                                    f"(dualsphysics:device=cpu)")
        cmd = [str(engine.solver_gpu), CASE, "out",
               "-gpu" if opts.gpu_id < 0 else f"-gpu:{opts.gpu_id}"]
    else:
        cmd = [str(engine.solver), CASE, "out", "-cpu"]
        if opts.threads > 0:
            cmd.append(f"-ompthreads:{opts.threads}")
    max_steps = int(problem.spec.scheme_params.get("max_steps", 0) or 0)
    if max_steps:
        cmd.append(f"-nsteps:{max_steps}")
    return cmd


def _excluded(parts: dict) -> tuple[int, float, dict]:
    """(index of the first PART row after which particles were excluded (-1 if none),
    its time, counts by cause)."""
    npout = np.nan_to_num(parts.get("NpOut", np.zeros(0)))
    hit = np.nonzero(npout > 0)[0]
    if hit.size == 0:
        return -1, math.nan, {}
    k = int(hit[0])
    causes = {c: int(np.nansum(parts[f"NpOut{c}"])) for c in ("Pos", "Rho", "Mov")
              if f"NpOut{c}" in parts}
    return k, float(parts["TimeStep"][k]), causes


def run_case(problem, engine: Engine, opts: Options) -> xr.Dataset:
    """Run ``problem`` on ``engine``; the harness's result Dataset."""
    spec = problem.spec
    started = time.perf_counter()
    lay = flume_layout(problem)
    # a setting the engine lacks is refused here, before any file is written
    scheme_settings(spec.scheme_params, problem.rho0, problem.nu)
    root = Path(opts.workdir_root) if opts.workdir_root else None
    if root is not None:
        root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"dsph-{spec.content_hash()}-", dir=root))
    ok = False
    try:
        with sigterm_as_interrupt():
            ds = _run_in(problem, engine, opts, lay, work, started)
        ok = True
        ds.attrs["engine_workdir"] = str(work) if opts.keep_workdir else ""
        return ds
    except HarnessError:
        raise
    except KeyboardInterrupt:
        print(f"dualsphysics: interrupted; working directory kept at {work}", file=sys.stderr)
        raise
    except (ToolError, DualSPHysicsError) as exc:
        raise DualSPHysicsError(f"{exc} (working directory kept at {work})") from None
    except Exception as exc:
        raise DualSPHysicsError(f"{type(exc).__name__}: {exc} (working directory kept at "
                                f"{work})") from exc
    finally:
        if ok and not opts.keep_workdir:
            shutil.rmtree(work, ignore_errors=True)


def _run_in(problem, engine: Engine, opts: Options, lay, work: Path, started: float
            ) -> xr.Dataset:
    spec = problem.spec
    env = engine.env()
    if opts.piston == "wavegen" and not any(problem.piston.amplitudes if problem.piston
                                            else ()):
        # a piston at rest (piston_enabled = false): the generator would still make waves
        opts = replace(opts, piston="motion")
    motion_info = {}
    if opts.piston == "motion":
        motion_info = write_motion_file(work / MOTION_FILE, problem.piston, spec.t_end,
                                        opts.motion_dt or None)
    case = build_case(problem, lay, piston=opts.piston,
                      motion_duration=motion_info.get("duration"),
                      part_dt=opts.part_dt or None)
    (work / f"{CASE}_Def.xml").write_text(case.xml)

    t0 = time.perf_counter()
    threads = opts.threads if opts.threads > 0 else 0
    rc = run_tool([str(engine.gencase), f"{CASE}_Def", CASE, "-save:+bi",
                   f"-threads:{threads}"], work, work / "gencase.log", env)
    gencase_wall = time.perf_counter() - t0
    if rc != 0 or not (work / f"{CASE}.bi4").exists():
        raise ToolError(f"GenCase failed (exit {rc}): {tail(work / 'gencase.log')}", rc,
                        work / "gencase.log")

    progress = problem.progress

    def on_line(line: str) -> None:
        if progress is None:
            return
        p = parse_progress_line(line)
        if p is not None:
            progress(min(p.time, spec.t_end), p.steps)

    t0 = time.perf_counter()
    rc = run_tool(line_buffered(_solver_cmd(engine, opts, problem)), work,
                  work / "solver.log", env, on_line)
    solver_wall = time.perf_counter() - t0
    log_text = (work / "solver.log").read_text(errors="replace")
    summary = parse_log(log_text)
    if rc != 0:
        why = summary["error"] or tail(work / "solver.log")
        raise ToolError(f"DualSPHysics solver failed (exit {rc}): {why}", rc,
                        work / "solver.log")
    return _collect(problem, engine, opts, lay, case, motion_info, work, summary,
                    gencase_wall, solver_wall, started)


def _collect(problem, engine, opts, lay, case, motion_info, work: Path, summary: dict,
             gencase_wall: float, solver_wall: float, started: float) -> xr.Dataset:
    spec = problem.spec
    out = work / "out"
    head = read_head(out / "data" / "Part_Head.ibi4")
    parts = read_parts_csv(out / "RunPARTs.csv")
    times = parts.get("TimeStep", np.zeros(0))
    t_last = float(np.nanmax(times)) if times.size else 0.0
    k_out, t_out, causes = _excluded(parts)
    status, reason, t_fail = "ok", "", math.nan
    t_reached = t_last
    max_steps = int(spec.scheme_params.get("max_steps", 0) or 0)
    if k_out >= 0:
        status, t_fail = "diverged", t_out
        n_out = int(np.nansum(parts["NpOut"]))
        what = ", ".join(f"{v} by {k.lower()}" for k, v in causes.items() if v) or "cause n/a"
        reason = (f"DualSPHysics excluded {n_out} particle(s) from the simulation "
                  f"(first by t = {t_out:.6g} s; {what}; out of the domain or density "
                  f"outside [RhopOutMin, RhopOutMax])")
        t_reached = float(times[k_out - 1]) if k_out > 0 else 0.0
    elif max_steps and t_last < spec.t_end - 1e-9:
        reason = f"stopped by max_steps = {max_steps} at t = {t_last:.6g} s"
    elif not summary.get("finished", False):
        status, reason, t_fail = "diverged", "the solver's log does not report the end of " \
                                             "the simulation", t_last

    # snapshots: the completed ones (before any exclusion)
    chosen = dsm.select_parts(out / "data", spec.output_times, t_last=t_reached)
    ds = dsm.snapshot_dataset(head, chosen)
    # the engine's clock at each snapshot, as the harness's time loop records its own
    # (backends.driver.LoopTimes): what harness.perf --window times
    clock, clock_steps = dsm.part_clock(chosen, parts)
    if status == "diverged" and k_out >= 0:
        bad = dsm.select_parts(out / "data", [t_out])
        if bad:
            # the state the exclusion was detected in; the excluded particles where
            # they were excluded
            add_diverged_state(ds, dsm.fields_of(bad[0][1], head, out / "data"))

    # probes
    n_vel, n_eta = int(problem.probes.shape[0]), int(problem.eta_probes.size)
    if n_vel or n_eta:
        ptimes = dsm.probe_times(t_reached, spec.probe_interval)
        series = dsm.probe_series(out, case.gauges, n_vel, n_eta, problem.still_level, ptimes)
        ds.coords["time"] = ptimes
        ds.coords["probe"] = np.arange(max(n_vel, n_eta))
        for name, arr in series.items():
            ds[name] = (("time", "probe"), arr)

    steps = int(summary.get("steps") or (summary["last_progress"].steps
                                         if summary.get("last_progress") else 0))
    dtmin = parts.get("DtMin", np.zeros(0))
    dtmax = parts.get("DtMax", np.zeros(0))
    dtmin = dtmin[np.isfinite(dtmin) & (dtmin > 0)]
    dtmax = dtmax[np.isfinite(dtmax) & (dtmax > 0)]
    wall = time.perf_counter() - started
    sim_rt = float(summary.get("simulation_runtime", solver_wall))
    kinds = head.kinds()
    n = head.n
    attrs = {
        "status": status,
        "reason": reason,
        "diverged_time": t_fail,
        "t_reached": t_reached,
        "steps": steps,
        "dt_min": float(dtmin.min()) if dtmin.size else math.nan,
        "dt_max": float(dtmax.max()) if dtmax.size else math.nan,
        # the engine's own particle set replaces the harness problem's in these counts
        "n_particles": n,
        "n_fluid": int(np.count_nonzero(kinds == 0)),
        "n_wall": int(np.count_nonzero(kinds == 1)),
        "n_piston": int(np.count_nonzero(kinds == 2)),
        "harness_n_particles": int(problem.n),
        "throughput": n * steps / wall if wall > 0 else math.nan,
        "throughput_units": "particle-steps per second",
        "throughput_solver": n * steps / sim_rt if sim_rt > 0 else math.nan,
        "engine_wall_time": wall,
        "engine_gencase_wall_time": gencase_wall,
        "engine_solver_wall_time": solver_wall,
        "engine_simulation_runtime": sim_rt,
        **({"snapshot_wall_time": clock, "snapshot_steps": clock_steps} if clock else {}),
        "engine_total_runtime": float(summary.get("total_runtime", math.nan)),
        "engine_steps_per_second": float(summary.get("steps_per_second", math.nan)),
        "engine_t_end": t_last,
        "engine_excluded_particles": int(summary.get("excluded_particles", 0) or 0),
        "engine_dts_adjusted_to_dtmin": int(summary.get("dts_adjusted_to_dtmin", 0) or 0),
        "engine_part_files": int(summary.get("part_files", 0) or 0),
        "engine_precision": "single-precision particle arithmetic, double-precision "
                            "positions (DualSPHysics CPU/GPU)",
        "engine_device": opts.device,
        "engine_threads": opts.threads,
        "engine_boundary": "DBC",
        "engine_step_algorithm": "symplectic",
        "piston_driver": opts.piston,
        "piston_driver_doc": PISTON_DRIVER_DOC[opts.piston],
        "particle_order": PARTICLE_ORDER,
        "probe_velocity_source": VELOCITY_SOURCE,
        "probe_eta_source": ETA_SOURCE,
        "engine_case_xml": case.xml,
        **{f"engine_param_{k}": v for k, v in case.settings.items()},
        **engine.as_attrs(),
        **lay.as_attrs(),
    }
    paddle = sorted(out.glob("WavePaddle_mkb*.csv"))
    if paddle and problem.piston is not None:
        # the built-in generator's paddle law against the harness's, on its own samples
        wp = read_wavepaddle(paddle[0])
        ref = np.array([problem.piston.state(float(t))[0] for t in wp["Time"]])
        attrs["piston_wavegen_max_abs_diff"] = float(np.max(np.abs(wp["Position"] - ref))) \
            if ref.size else math.nan
        attrs["piston_wavegen_diff_doc"] = (
            "max |X_DualSPHysics(t) - X_harness(t)| (m) over the generator's savemotion "
            "table (printed to 1e-6 m)")
    if motion_info:
        attrs.update(engine_motion_file=motion_info["file"], engine_motion_dt=motion_info["dt"],
                     engine_motion_rows=motion_info["rows"])
    ds.attrs.update(attrs)
    return ds
