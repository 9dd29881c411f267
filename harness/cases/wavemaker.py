"""Case ``wavemaker``: the paper's piston wave flume (its Table 1), second-order Stokes waves.

Geometry and coordinates
    x from the piston's rest position (the fluid-side face of the piston at rest is
    x = 0), z up from the bed, so the paper's probe point (6, 0, 0.4) is x = 6 m,
    z = 0.4 m. The analytical reference uses z measured from the still-water level,
    z_swl = z - depth (the convention of ``docs/conventions.md``).

Fluid
    A lattice of ``nx = round(L / dp)`` columns of spacing ``dx = L / nx`` and
    ``nz = round(d / dp)`` rows of spacing ``dz = d / nz``, at x = (i + 1/2) dx and
    z = (j + 1/2) dz: each particle stands for a dx x dz cell, so the column is
    filled to exactly the still-water depth d (0.66 m is not a whole number of rows
    at dp = 0.04; a 2 cm shallower column would shift the phase at the probe by about
    0.1 rad). The run file records ``depth_filled`` = nz dz and the spacings.
    Hydrostatic pressure p = rho0 g (d - z), the density the equation of state gives
    for it (the scheme's c0 and gamma), and mass = rho dx dz.

Boundaries
    The bed (kind WALL) lies at z = -(l + 1/2) dz, the piston (kind PISTON) at
    x = -(l + 1/2) dx + X(t), the right wall (WALL) at x = L + (l + 1/2) dx, each with
    ``boundary_layers`` layers (default ceil(2h/dp) + 1, so a fluid particle touching
    the boundary line still has a full kernel support), on the same lattice spacing.
    The bed runs under the right wall and, to the left, under the piston's whole
    travel plus one piston thickness. Boundary particles start with the hydrostatic
    density of their height (rho0 above the water) and mass rho dx dz. The side
    walls and the piston rise to ``piston_height`` (default d + 2H).

Piston
    X(t) = F(t) [(S0/2) sin(omega t) + a2 sin(2 omega t)] (Biesel first order, Madsen
    1971 second order; a2 = 0 for ``wave_order`` = 1), F the ramp of
    :func:`references.piston.ramp` over ``ramp_periods`` periods, so position and
    velocity start from zero with zero slope. Default one period: the end of the ramp
    travels with the group velocity (1.81 m/s for the paper's wave) and reaches the
    probe at 6 m at 2 + 3.3 = 5.3 s, the start of the paper's settled window; with two
    periods it would arrive at 7.3 s, inside the window, and the first 2 s of the window
    would see a wave still growing (40 % low at 5 s). The run records
    ``ramp_end_at_probe``. ``piston_enabled`` = false keeps the piston still (a still
    tank, for tests).

Damping
    Over the last ``damping_length`` of the flume (default one linear wavelength,
    4.52 m for the paper's wave, but at most half the flume):
    v <- v max(0, 1 - dt lam s^2), s = clamp((x - x0) / (x1 - x0), 0, 1),
    lam = ``damping_lambda`` (DualSPHysics's redumax, default 10), applied to fluid
    particles after each corrector. This is DualSPHysics's form
    (numerator x - x0, strongest at the far wall); the paper's eq. (21) prints
    x - x1, which would damp most where the zone starts and not at all at the wall
    (``docs/conventions.md``, "Damping zone").

Validity
    A wave steeper than Miche's breaking limit (H/L > 0.142 tanh(kd)) or with an
    Ursell number H L^2/d^3 not below 8 pi^2/3 (second-order Stokes theory gives a
    secondary crest) is refused unless ``allow_invalid_wave`` is true; the run records
    ``steepness``, ``steepness_limit``, ``ursell``, ``ursell_limit``, which hold
    (``steepness_valid``, ``ursell_valid``, ``stokes_valid`` both) and
    ``wave_validity_overridden``. Before a run whose norms are reported (the command
    line, ``verify``, ``compare``, nightly suites) a damping zone starting within 2h of
    the probe is refused (:meth:`WavemakerCase.check_norms`).

Probes and reference
    A velocity probe at (probe_x, probe_z) (Shepard-normalised kernel interpolation
    of the fluid particles, NaN with a flag where the support is too thin) and a
    free-surface elevation probe at probe_x, sampled every ``spec.probe_interval``
    (default 0.01 s). The reference is second-order Stokes theory
    (:class:`references.StokesWave2`) with theta = k x - omega t at the probe, for the
    same wave order. The velocity compared is the Eulerian velocity at the fixed
    point: the theory has no return current, which a closed flume carries (about
    -0.017 m/s for the paper's flume); the L1 norm contains it, the fitted
    amplitude ratio and phase lag do not (they fit a mean separately), and
    ``probe_mean_u`` records it. Norms (eq. (22)) are taken over the settled window
    [window_start, window_end] (default 5 s to 15 s, five periods after the
    transient). Beside them, ``probe_l1_wave_*`` is eq. (22) with the running
    one-period mean of the error removed
    (:func:`harness.cases.wave_signal.l1_relative_wave_band`): the error of the wave
    itself, without the return current and the slow seiche of the closed flume (its
    round trip 2 L / sqrt(g d) is about 12 s here), whose size ``probe_slow_rms_*``
    gives (root mean square of that running mean). ``probe_reflection`` splits the
    first harmonic of eta and u at the probe into waves travelling in +x and -x
    (linear theory, :func:`harness.cases.wave_signal.incident_reflected`): an
    apparent reflection (what the damping zone and the far wall send back, but
    also any velocity-to-elevation ratio that differs from linear theory);
    ``probe_incident_ratio`` is the incident wave's amplitude against the theory's.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import xarray as xr

from references import StokesWave2, paddle_amplitudes, stroke, validity, wavenumber
from references.stokes import MICHE_COEFFICIENT
from references.longwave import startup_long_wave

from ..errors import SpecError
from ..params import Param, table
from ..problem import (FLAG_ETA_NONE, FLAG_VELOCITY_THIN, FLUID, PISTON, WALL, Box, CaseGeometry,
                       DampingZone, Domain, PistonMotion, Problem, WaveTarget)
from ..spec import RunSpec
from .base import Case
from .wave_probes import wave_probe_norms

#: bits of the ``flag`` probe variable

Z_CONVENTION = ("z up from the bed (x from the piston's rest position); the Stokes "
                "reference is evaluated at z_swl = z - depth")
VELOCITY_COMPARED = ("Eulerian velocity at the fixed probe point (Shepard-normalised kernel "
                     "interpolation of fluid particles) against second-order Stokes theory, "
                     "which has no return current")


def wave(p: Mapping[str, Any]) -> StokesWave2:
    return StokesWave2(p["wave_height"], p["period"], p["depth"], p["gravity"],
                       int(p["wave_order"]))


def damping_length(p: Mapping[str, Any]) -> float:
    """The damping zone's length: the parameter, or, when it is 0, one linear wavelength
    but at most half the flume (a short test flume keeps room for the probe)."""
    if p["damping_length"] > 0.0:
        return float(p["damping_length"])
    wl = 2.0 * math.pi / wavenumber(p["period"], p["depth"], p["gravity"])
    return min(wl, 0.5 * p["flume_length"])


def check_wave(p: Mapping[str, Any]) -> None:
    """Refuse a wave that breaks (Miche) or lies outside second-order Stokes theory
    (Ursell), naming the number and its limit."""
    h, t, d = p["wave_height"], p["period"], p["depth"]
    wl = 2.0 * math.pi / wavenumber(t, d, p["gravity"])
    v = validity(h, wl, d)
    where = f"at H = {h:g} m, d = {d:g} m, T = {t:g} s"
    hint = "set allow_invalid_wave=true to run it anyway"
    if not v.steepness_ok:
        raise SpecError(f"H/L = {v.steepness:.3g} exceeds the Miche breaking limit "
                        f"{MICHE_COEFFICIENT:g} tanh(kd) = {v.steepness_limit:.3g} {where}; "
                        f"{hint}")
    if not v.ursell_ok:
        raise SpecError(f"Ursell number H L^2/d^3 = {v.ursell:.3g} exceeds the second-order "
                        f"Stokes limit 8 pi^2/3 = {v.limit:.3g} {where}; {hint}")


def piston_height(p: Mapping[str, Any]) -> float:
    if p["piston_height"] > 0.0:
        return float(p["piston_height"])
    return float(p["depth"] + 2.0 * p["wave_height"])


class WavemakerCase(Case):
    name = "wavemaker"
    doc = "2-D piston wave flume of the paper's Table 1 against second-order Stokes theory"
    params = table((
        Param("flume_length", 15.5, "m", "length of the fluid from the piston at rest to the "
              "right wall", lo=0.0, hi=1e3, lo_open=True),
        Param("depth", 0.66, "m", "still-water depth d", lo=0.0, hi=100.0, lo_open=True),
        Param("wave_height", 0.15, "m", "target wave height H", lo=0.0, hi=100.0,
              lo_open=True),
        Param("period", 2.0, "s", "wave period T", lo=0.0, hi=1e3, lo_open=True),
        Param("wave_order", 2, "1", "Stokes order of the paddle law and of the reference "
              "(1: Biesel, 2: Madsen 1971)", kind="int", lo=1, hi=2),
        Param("probe_x", 6.0, "m", "velocity and elevation probe, distance from the piston",
              lo=0.0, hi=1e3, lo_open=True),
        Param("probe_z", 0.4, "m", "velocity probe height above the bed", lo=0.0, hi=100.0,
              lo_open=True),
        Param("damping_length", 0.0, "m", "length of the damping zone at the right end; "
              "0 takes one linear wavelength (4.52 m for the default wave), at most half "
              "the flume", lo=0.0, hi=1e3),
        Param("damping_lambda", 10.0, "s-1", "damping coefficient lambda of eq. (21) "
              "(DualSPHysics redumax); 0 turns damping off", lo=0.0, hi=1e4),
        Param("ramp_periods", 1.0, "1", "the paddle motion is ramped in over this many "
              "periods (references.piston.ramp); 0: no ramp", lo=0.0, hi=100.0),
        Param("piston_enabled", True, "", "false keeps the piston still (still tank)",
              kind="bool"),
        Param("piston_height", 0.0, "m", "height of the piston and of the right wall; "
              "0 takes depth + 2 wave_height", lo=0.0, hi=100.0),
        Param("boundary_layers", 0, "1", "layers of boundary particles; 0 takes "
              "ceil(2h/dp) + 1", kind="int", lo=0, hi=20),
        Param("coefsound", 20.0, "1", "c0 = coefsound sqrt(g d) when the scheme's c0 is 0 "
              "(DualSPHysics coefsound)", lo=0.0, hi=1e3, lo_open=True),
        Param("rho0", 1000.0, "kg m-3", "reference density", lo=0.0, hi=1e5, lo_open=True),
        Param("gravity", 9.81, "m s-2", "gravitational acceleration (downwards)",
              lo=0.0, hi=100.0, lo_open=True),
        Param("window_start", 5.0, "s", "start of the settled window of the error norms",
              lo=0.0, hi=1e4),
        Param("window_end", 15.0, "s", "end of the settled window of the error norms",
              lo=0.0, hi=1e4, lo_open=True),
        Param("allow_invalid_wave", False, "", "true runs a wave that breaks (H/L above "
              "Miche's 0.142 tanh(kd)) or lies outside second-order Stokes theory (Ursell "
              "number above 8 pi^2/3); the run file records the override", kind="bool"),
    ))
    # DualSPHysics's standard setup (SS): artificial viscosity, Fourtakas density diffusion
    scheme_defaults = {"viscosity": "artificial", "ddt": "fourtakas"}
    norms = ("probe_l1_u", "probe_l1_w")
    # eq. (22) without the closed flume's return current and seiche (module doc)
    diagnostic_norms = ("probe_l1_wave_u", "probe_l1_wave_w")

    def default_c0(self, p):
        return p["coefsound"] * math.sqrt(p["gravity"] * p["depth"])

    def default_dp(self, p):
        return 0.04

    def default_t_end(self, p):
        return 15.0

    def check_resolution(self, p, dp):
        d, length = p["depth"], p["flume_length"]
        if round(d / dp) < 4:
            raise SpecError(f"'dp' = {dp:g} leaves fewer than 4 particle rows in depth = {d:g}")
        if round(length / dp) < 8:
            raise SpecError(f"'dp' = {dp:g} leaves fewer than 8 particle columns in "
                            f"flume_length = {length:g}")
        if not p["probe_x"] < length:
            raise SpecError(f"parameter 'probe_x' = {p['probe_x']:g} must lie inside the "
                            f"flume, below flume_length = {length:g}")
        if not p["probe_z"] < d:
            raise SpecError(f"parameter 'probe_z' = {p['probe_z']:g} must lie below the "
                            f"still-water level, depth = {d:g}")
        if not p["window_end"] > p["window_start"]:
            raise SpecError(f"parameter 'window_end' = {p['window_end']:g} must exceed "
                            f"window_start = {p['window_start']:g}")
        if damping_length(p) >= length:
            raise SpecError(f"the damping zone ({damping_length(p):g} m) must be shorter than "
                            f"flume_length = {length:g}")
        if piston_height(p) <= d:
            raise SpecError(f"parameter 'piston_height' = {piston_height(p):g} must exceed "
                            f"depth = {d:g}")
        if p["piston_enabled"] and not p["allow_invalid_wave"]:
            check_wave(p)

    def check_norms(self, spec: RunSpec) -> None:
        """Refuse (before a run whose norms are reported) a damping zone that starts
        within one kernel support 2h of the probe: it would damp the wave measured."""
        p = spec.case_params
        if not p["damping_lambda"] > 0.0:
            return
        x0 = p["flume_length"] - damping_length(p)
        support = 2.0 * spec.scheme_params["coefh"] * math.sqrt(2.0) * spec.dp
        if x0 <= p["probe_x"] + support:
            raise SpecError(f"the damping zone starts at x0 = {x0:g} m, within one kernel "
                            f"support (2h = {support:.3g} m) of the probe at probe_x = "
                            f"{p['probe_x']:g} m; shorten damping_length, lengthen "
                            "flume_length or move the probe")

    # -- particles ------------------------------------------------------------
    def estimate_particles(self, spec: RunSpec) -> int:
        """Fluid nx x nz, the bed under the flume and the piston's travel, the piston and
        the right wall (the counts :meth:`build` makes, without allocating them)."""
        p, dp = spec.case_params, spec.dp
        length, d = p["flume_length"], p["depth"]
        nx, nz = round(length / dp), round(d / dp)
        if nx < 1 or nz < 1:
            return 0
        h = spec.scheme_params["coefh"] * math.sqrt(2.0) * dp
        nl = int(p["boundary_layers"]) or int(math.ceil(2.0 * h / dp)) + 1
        nzw = math.ceil(piston_height(p) / (d / nz))
        travel = 0.0
        if p["piston_enabled"]:
            a1, a2 = paddle_amplitudes(p["wave_height"], p["period"], d, int(p["wave_order"]),
                                       p["gravity"])
            travel = abs(a1) + abs(a2)
        left = nl + math.ceil(travel / (length / nx)) + nl
        return int(nx * nz + (left + nx + nl) * nl + 2 * nl * nzw)

    def build(self, spec: RunSpec) -> Problem:
        p, sp, dp = spec.case_params, spec.scheme_params, spec.dp
        length, d, g, rho0 = p["flume_length"], p["depth"], p["gravity"], p["rho0"]
        nx, nz = int(round(length / dp)), int(round(d / dp))
        dx, dz = length / nx, d / nz
        h = sp["coefh"] * math.sqrt(2.0) * dp
        nl = int(p["boundary_layers"]) or int(math.ceil(2.0 * h / dp)) + 1
        top = piston_height(p)
        nzw = int(math.ceil(top / dz))

        order = int(p["wave_order"])
        omega = 2.0 * math.pi / p["period"]
        k = wavenumber(p["period"], d, g)
        a1, a2 = paddle_amplitudes(p["wave_height"], p["period"], d, order, g)
        amps = (a1, a2) if p["piston_enabled"] else (0.0, 0.0)
        travel = abs(amps[0]) + abs(amps[1])
        motion = PistonMotion(amplitudes=amps, omega=omega, phase=0.0,
                              ramp_time=p["ramp_periods"] * p["period"])

        # fluid: nx columns x nz rows, filling [0, L] x [0, d] exactly
        i, j = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
        xf, zf = (i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dz
        # bed: under the right wall and, to the left, under the piston's travel
        left = nl + int(math.ceil(travel / dx)) + nl
        i, j = np.meshgrid(np.arange(-left, nx + nl), np.arange(nl), indexing="ij")
        xb, zb = (i.ravel() + 0.5) * dx, -(j.ravel() + 0.5) * dz
        # piston and right wall: nl columns, up to the wall top
        i, j = np.meshgrid(np.arange(nl), np.arange(nzw), indexing="ij")
        xp, zp = -(i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dz
        xw, zw = length + (i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dz

        x = np.concatenate([xf, xb, xp, xw])
        z = np.concatenate([zf, zb, zp, zw])
        kind = np.concatenate([np.full(xf.size, FLUID), np.full(xb.size, WALL),
                               np.full(xp.size, PISTON), np.full(xw.size, WALL)]).astype(np.int8)
        normal = np.zeros((x.size, 2))
        sl = np.cumsum([0, xf.size, xb.size, xp.size, xw.size])
        normal[sl[1]:sl[2]] = (0.0, 1.0)
        corner = np.arange(sl[1], sl[2])[xb > length]
        normal[corner] = (-math.sqrt(0.5), math.sqrt(0.5))
        normal[sl[2]:sl[3]] = (1.0, 0.0)
        normal[sl[3]:sl[4]] = (-1.0, 0.0)

        c0, gamma = sp["c0"], sp["gamma"]
        b = c0 * c0 * rho0 / gamma
        pres = rho0 * g * np.maximum(d - z, 0.0)   # boundary above the water: rho0
        rho = rho0 * (1.0 + pres / b) ** (1.0 / gamma)
        mass = rho * dx * dz

        wl = 2.0 * math.pi / k
        lw = startup_long_wave(p["wave_height"], p["period"], d, g, rho0)
        cg = lw.group_velocity
        ld = damping_length(p)
        damping = (DampingZone(x0=length - ld, x1=length, lam=p["damping_lambda"],
                               period=p["period"])
                   if p["damping_lambda"] > 0.0 else None)
        val = validity(p["wave_height"], wl, d)
        lw_return = lw.return_time(p["probe_x"], length, 0.5 * motion.ramp_time)
        lw_zone = (lw.return_time(p["probe_x"], length - ld, 0.5 * motion.ramp_time)
                   if damping else math.nan)
        domain = Domain(xmin=float(xb.min()) - dx, xmax=float(xw.max()) + dx,
                        zmin=float(zb.min()) - dz, zmax=2.0 * top)
        attrs = {
            "depth_filled": nz * dz,
            "fluid_rows": nz,
            "fluid_columns": nx,
            "dx_fluid": dx,
            "dz_fluid": dz,
            "boundary_layers_used": nl,
            "piston_height_used": top,
            "wavelength": wl,
            "wavenumber": k,
            "kd": k * d,
            "stroke": float(stroke(p["wave_height"], k, d)),
            "paddle_amplitude_1": amps[0],
            "paddle_amplitude_2": amps[1],
            "ramp_time": motion.ramp_time,
            "group_velocity": cg,
            "ramp_end_at_probe": motion.ramp_time + p["probe_x"] / cg,
            # the free long wave the train's start sheds, back from the far wall
            # (references.longwave; docs/wavemaker-window.md)
            "long_wave_u": lw.free_u,
            "return_current": lw.return_current,
            "long_wave_return_at_probe": lw_return,
            "long_wave_zone_return_at_probe": lw_zone,
            "window_has_long_wave_return": int(
                any(p["window_start"] <= t <= p["window_end"] for t in (lw_return, lw_zone)
                    if math.isfinite(t))),
            "damping_x0": length - ld if damping else math.nan,
            "damping_x1": length if damping else math.nan,
            "damping_form": (
                "DualSPHysics: v *= max(0, 1 - dt lam ((x - x0)/(x1 - x0))^2)"
                if sp.get("damping_form", "velocity") == "velocity" else
                "about the period mean m (m += dt / T (v - m)): v = m + (v - m) max(0, "
                "1 - dt lam ((x - x0)/(x1 - x0))^2)"),
            "ursell": val.ursell,
            "ursell_limit": val.limit,
            "ursell_valid": int(val.ursell_ok),
            "steepness": val.steepness,
            "steepness_limit": val.steepness_limit,
            "steepness_valid": int(val.steepness_ok),
            "stokes_valid": int(val.valid),
            "stokes_validity": val.message,
            "allow_invalid_wave": int(bool(p["allow_invalid_wave"])),
            "wave_validity_overridden": int(bool(p["allow_invalid_wave"]) and not val.valid
                                            and bool(p["piston_enabled"])),
            "probe_x": p["probe_x"],
            "probe_z": p["probe_z"],
            "z_convention": Z_CONVENTION,
            "velocity_compared": VELOCITY_COMPARED,
        }
        probes = ((float(p["probe_x"]), float(p["probe_z"])),)
        geometry = CaseGeometry(
            domain=domain, fluid=Box(0.0, length, 0.0, d), rho0=rho0, gravity=(0.0, -g),
            still_water_depth=d, walls=("bed", "piston", "far_wall"), wall_top=top,
            piston=motion, wave=WaveTarget(p["wave_height"], p["period"], order),
            damping=damping, probes=probes, eta_probes=(float(p["probe_x"]),))
        return Problem(
            spec=spec, x=x, z=z, u=np.zeros(x.size), w=np.zeros(x.size), rho=rho, mass=mass,
            kind=kind, domain=domain, dp=dp, h=h, rho0=rho0, c0=c0,
            gravity=(0.0, -g), free_surface=True, still_level=d, piston=motion,
            damping=damping, probes=np.array(probes),
            eta_probes=np.array(geometry.eta_probes), probe_interval=spec.probe_interval,
            normal=normal, attrs=attrs, geometry=geometry,
        )

    # -- probes -----------------------------------------------------------------
    def reference_probes(self, spec, problem, t):
        p = spec.case_params
        t = np.asarray(t, float)
        nprobe = problem.probes.shape[0]
        shape = (t.size, nprobe)
        if not p["piston_enabled"]:
            zero = np.zeros(shape)
            return {"u_ref": zero, "w_ref": zero.copy(), "eta_ref": zero.copy()}
        wv = wave(p)
        px, pz = problem.probes[:, 0], problem.probes[:, 1]
        u, w = wv.velocity(px[None, :], pz[None, :] - p["depth"], t[:, None])
        eta = wv.eta(px[None, :], t[:, None])
        return {"u_ref": np.broadcast_to(u, shape).copy(),
                "w_ref": np.broadcast_to(w, shape).copy(),
                "eta_ref": np.broadcast_to(eta, shape).copy()}

    def probe_dataset(self, spec: RunSpec, problem: Problem, ds: xr.Dataset) -> xr.Dataset:
        """The ``probes`` group: simulated u, w, eta and their Stokes references on
        (time, probe)."""
        t = ds["time"].values
        dims = ("time", "probe")
        out = xr.Dataset(coords={
            "time": t,
            "probe": np.arange(problem.probes.shape[0]),
            "probe_x": (("probe",), problem.probes[:, 0],
                        {"units": "m", "long_name": "probe distance from the piston at rest"}),
            "probe_z": (("probe",), problem.probes[:, 1],
                        {"units": "m", "long_name": "probe height above the bed"}),
        })
        for name in ("u", "w", "eta"):
            if f"probe_{name}" in ds:
                out[name] = (dims, ds[f"probe_{name}"].values)
        if "probe_flag" in ds:
            out["flag"] = (dims, ds["probe_flag"].values.astype(np.int8), {
                "long_name": "probe quality flag",
                "flag_masks": [FLAG_VELOCITY_THIN, FLAG_ETA_NONE],
                "flag_meanings": "velocity_support_too_thin no_free_surface_found",
            })
        for name, v in self.reference_probes(spec, problem, t).items():
            out[name] = (dims, v)
        out.attrs.update(z_convention=Z_CONVENTION, velocity_compared=VELOCITY_COMPARED,
                         reference="second-order Stokes theory, theta = k x - omega t "
                                   f"(order {int(spec.case_params['wave_order'])})",
                         window_start=spec.case_params["window_start"],
                         window_end=spec.case_params["window_end"])
        return out

    def probe_norms(self, spec: RunSpec, probes: xr.Dataset) -> dict[str, float]:
        """L1 (eq. (22)), amplitude ratio, phase lag, the wave-band L1, the slow part and
        the apparent reflection at the first probe over the settled window
        (:func:`harness.cases.wave_probes.wave_probe_norms`)."""
        return wave_probe_norms(spec.case_params, probes)
