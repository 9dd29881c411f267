"""Scheme variants and every numerical parameter they take, with defaults.

Two schemes, as in the paper (Ravanbakhsh, Faghih Khorasani, Fatehi 2024):

* ``standard`` -- the DualSPHysics-style standard solver ("SS"): continuity
  eq. (8) with optional density diffusion eq. (11)-(15), momentum eq. (9) with
  the artificial viscosity of eq. (10) and/or laminar viscosity (Lo and Shao).
* ``corrected`` -- the improved solver: the renormalisation matrix B of eq. (4)
  in the continuity eq. (16) and the momentum eq. (17); on walls the pressure of
  eq. (18) and on the free surface the standard eqs. (9) and (11), with the
  free-surface criteria of eq. (19).

Schemes never know which case runs; a case may only suggest physically
motivated defaults (for example laminar viscosity for Taylor-Green).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from .params import Param, table

SCHEME_NAMES = ("standard", "corrected")

_COMMON = (
    Param("kernel", "wendland", "", "smoothing kernel", kind="choice",
          choices=("wendland", "cubic")),
    Param("coefh", 0.866025, "1", "h = coefh * sqrt(2) * dp in 2-D (DualSPHysics coefh)",
          lo=0.5, hi=2.0),
    Param("c0", 0.0, "m s-1",
          "numerical speed of sound; 0 takes the case's default (Taylor-Green: 10 U; "
          "wavemaker: coefsound * sqrt(g d))", lo=0.0, hi=1e4),
    Param("gamma", 7.0, "1", "exponent of the Tait equation of state, eq. (7)", lo=1.0, hi=10.0),
    Param("cfl", 0.2, "1", "Courant number of the variable time step", lo=0.0, hi=1.0,
          lo_open=True),
    Param("dt_fixed", 0.0, "s", "fixed time step; 0 uses the variable CFL time step",
          lo=0.0, hi=1.0),
    Param("viscosity", "artificial", "", "viscosity model", kind="choice",
          choices=("artificial", "laminar", "laminar+artificial", "none")),
    Param("laminar_form", "lo_shao", "", "laminar viscosity operator: Lo and Shao (DualSPHysics) "
          "or the consistent (normalised, gradient-corrected) Laplacian", kind="choice",
          choices=("lo_shao", "consistent")),
    Param("alpha", 0.01, "1", "artificial viscosity coefficient of eq. (10)", lo=0.0, hi=10.0),
    Param("ddt", "fourtakas", "", "density diffusion term", kind="choice",
          choices=("none", "molteni", "fourtakas")),
    Param("ddt_coefficient", 0.1, "1", "density diffusion coefficient delta of eq. (11)",
          lo=0.0, hi=2.0),
    Param("shifting", 0.0, "1",
          "particle shifting coefficient A (DualSPHysics sign: negative moves particles "
          "down concentration gradients); 0 turns shifting off", lo=-100.0, hi=0.0),
    Param("shift_velocity", False, "",
          "after shifting a particle by dr, carry its velocity to the new position, "
          "v += (dr . grad) v with the corrected gradient (a first-order ALE correction; "
          "DualSPHysics does not)", kind="bool"),
    Param("background_pressure", 0.0, "Pa", "constant added to the equation of state",
          lo=0.0, hi=1e9),
    Param("max_density_ratio", 0.5, "1",
          "a run is declared diverged when |rho/rho0 - 1| exceeds this", lo=0.0, hi=10.0,
          lo_open=True),
    Param("wall_guard", "none", "", "keeping fluid out of the walls and the piston: "
          "'kinematic' puts a fluid particle that crossed a wall's face back onto it and "
          "removes its velocity into the wall, at the end of every step; 'none' leaves it "
          "to the boundary pressure. Either way a run fails as diverged at the first fluid "
          "particle behind the piston or past a wall's first particle layer "
          "(docs/free-surface.md)", kind="choice", choices=("none", "kinematic")),
    Param("shift_density", False, "", "after shifting, each fluid particle's density "
          "follows the volume change its shift gives it (eq. (8) with the shifts in place "
          "of v dt), so that shifting does not spread the particles unseen by their "
          "density (docs/wavemaker-window.md); false: DualSPHysics's shifting, density "
          "unchanged; the numba backends only", kind="bool"),
    Param("continuity_form", "scheme", "", "density rate of a particle that takes the "
          "corrected operators: 'scheme' is the scheme's own (eq. (16) in the corrected "
          "scheme), 'standard' takes eq. (8) there too and keeps the corrected momentum "
          "eq. (17) (on the flume the particles spread apart unseen by their density "
          "with either form: docs/wavemaker-window.md); the standard scheme takes eq. (8) "
          "either way", kind="choice", choices=("scheme", "standard")),
    Param("damping_form", "velocity", "", "what the wavemaker's damping zone damps: "
          "'velocity' the whole velocity (eq. (21), DualSPHysics), which also stops a slow "
          "flow through the zone; 'wave' only the part of each fluid particle's velocity "
          "about its running mean over one wave period, so a slow flow passes the zone "
          "(not in the paper; on the flume it did not remove the flow the far end sends "
          "back to the probe; numba backends only; docs/wavemaker-window.md)",
          kind="choice", choices=("velocity", "wave")),
    # -- how a backend executes the scheme (see EXECUTION_DEFAULTS)
    Param("max_steps", 0, "1", "stop after this many time steps, with a snapshot of the "
          "state reached (0: run to t_end)", kind="int", lo=0, hi=10**9),
    Param("precision", "float64", "", "floating type of the particle fields (positions stay "
          "float64); a backend runs only the precisions it declares (numba, numba_parallel, "
          "cuda: both)",
          kind="choice", choices=("float64", "float32")),
    Param("threads", 0, "1", "threads of a multi-threaded backend (numba_parallel); 0 takes "
          "NUMBA_NUM_THREADS (all cores); single-threaded backends ignore it",
          kind="int", lo=0, hi=4096),
    Param("sort_every", 100, "1", "numba_parallel re-sorts the particles by cell every this "
          "many steps for memory locality (0: never); results do not depend on it beyond "
          "round-off", kind="int", lo=0, hi=10**9),
    Param("neighbour_skin", 0.15, "1", "Verlet skin of the CPU backends' neighbour list, "
          "as a fraction of the kernel support radius: the cell search is redone only when "
          "a particle has moved half of it (0: at every force evaluation); the neighbour "
          "table is exact either way and results do not depend on it at all",
          lo=0.0, hi=2.0),
    Param("specialise", "auto", "", "the CPU backends compile their interaction and "
          "neighbour-table loops with this run's switches fixed (faster, the same numbers "
          "in float64 with fastmath=off; a first run compiles them, 10-80 s each on a "
          "2-core machine, cached after): on, off, or "
          "auto (on when particles x the steps CFL h / c0 allows reach 2e7); perf runs on",
          kind="choice", choices=("auto", "on", "off")),
    Param("fastmath", "on", "", "the numba backends compile their loops with LLVM's "
          "fast-math flags but nnan and ninf (sums may be reassociated, multiply-adds "
          "fused; NaN and inf still mean divergence) and numpy's error model: about a "
          "quarter off the interaction's time, results equal to 'off' within round-off "
          "(docs/performance.md); 'off': the exact loops, bit for bit the source's order "
          "of operations (the cuda backend's cross-check and the bit-identity tests run so)",
          kind="choice", choices=("on", "off")),
    Param("pair_loop", "auto", "", "how the numba backends' interaction visits a "
          "particle's pairs: 'gather' (one loop, a branch per pair), 'lanes' (the row's "
          "pairs staged first, then run four at a time in vector registers; round-off "
          "differences from 'gather'), or auto: lanes for the fast-math loops of the "
          "standard scheme (1.14-1.26x there, none for the corrected scheme's stored "
          "table) unless a pair can reach the power of Fourtakas's hydrostatic ratio; "
          "each run records which (pair_loop)", kind="choice",
          choices=("auto", "gather", "lanes")),
    Param("max_memory_gib", 0.0, "GiB", "a spec whose particles would need more memory "
          "than this (estimated from dp before they are built) is refused; 0 takes 80 % "
          "of this machine's memory", lo=0.0, hi=1e9),
)

#: Parameters added after run hashes were in use. At these values a parameter is left out
#: of RunSpec.to_dict (hence of spec_json and of content_hash), so every spec written
#: before they existed keeps its hash and its cached runs; RunSpec.from_json fills them in.
EXECUTION_DEFAULTS = {"max_steps": 0, "precision": "float64", "threads": 0, "sort_every": 100,
                      "max_memory_gib": 0.0, "neighbour_skin": 0.15, "wall_guard": "none",
                      "continuity_form": "scheme", "shift_density": False,
                      "specialise": "auto", "fs_blend": 0.0, "damping_form": "velocity",
                      "fastmath": "on", "pair_loop": "auto"}

# Eq. (19)'s free-surface criteria (docs/free-surface.md has the measurements).
# Readings: "det(B_i) <= 0.65" is det of the moment matrix A_i = B_i^-1 (det(B_i) itself
# is >= 1 at a free surface, so the printed form never holds): top row 0.25-0.54,
# interior >= 0.67 on a still lattice and on lattices disordered by up to 0.2 dp at
# coefh 0.85. "sum_j W_ij < 0.18 / omega_i" as the Shepard sum omega_i sum_j W_ij (self
# term included): top row of a still lattice 0.83-0.87, inside ~1.02, so 0.18 flags no
# free surface; 0.95 is the working substitute. "|sum_j grad W_ij e_ij| > 0.13" as
# h |sum_j V_j grad_i W_ij|; "|B_i| > 2" as the Frobenius norm. The paper requires all
# four at once (the literal reading: fs_kernel_sum=0.95, fs_grad_sum=0.13,
# fs_norm_b=2.0, variant case4_eq19). That AND is what fails here: ANDed, a criterion
# can only unflag particles, and every particle the last three unflag is a surface
# particle that det A_i alone flags; a surface particle squeezed between its neighbours
# has a Shepard sum above 0.95, keeps the corrected operators with |B_i| ~ 3 and blows
# up (case4 at dp 0.066 at 2.5 s), and at 0.2 dp disorder the four miss 16 % of the top
# row. The default is therefore the first criterion alone, det A_i <= 0.65, which flags
# the whole top row and no interior particle in every state measured; a threshold of 0
# leaves its criterion out.
_CORRECTED = (
    Param("fs_det_b", 0.65, "1", "eq. (19), first criterion, the default rule on its own: "
          "free surface where det(A_i) <= this, A_i = B_i^-1 the moment matrix of eq. (4) "
          "(paper: det(B_i) <= 0.65); the other three are ANDed only where their threshold "
          "is > 0 (all four, the literal reading: variant case4_eq19, which diverges in "
          "the flume; docs/free-surface.md)", lo=0.0, hi=2.0),
    Param("fs_kernel_sum", 0.0, "1", "eq. (19), second criterion, ANDed when > 0: free "
          "surface where omega_i sum_j W_ij (self term included) < this (the printed 0.18 "
          "flags no free surface; the literal reading uses 0.95); default 0, left out: it "
          "misses surface particles squeezed between their neighbours "
          "(docs/free-surface.md)", lo=0.0, hi=10.0),
    Param("fs_grad_sum", 0.0, "1", "eq. (19), third criterion, ANDed when > 0: free surface "
          "where h |sum_j V_j grad_i W_ij| > this (paper: 0.13); default 0, left out",
          lo=0.0, hi=10.0),
    Param("fs_norm_b", 0.0, "1", "eq. (19), fourth criterion, ANDed when > 0: free surface "
          "where the Frobenius norm |B_i| > this (paper: 2); default 0, left out",
          lo=0.0, hi=100.0),
    Param("fs_det_release", 0.0, "1", "hysteresis of the free-surface flag: a particle "
          "flagged at the previous force evaluation stays flagged while det(A_i) <= this "
          "(<= fs_det_b: none, the flag is eq. (19)'s alone); docs/free-surface.md",
          lo=0.0, hi=2.0),
    Param("fs_blend", 0.1, "1", "a continuous switch of the operators at the free surface "
          "(not in the paper): a fluid particle with fs_det_b < det(A_i) < fs_det_b + this "
          "takes the corrected operators' forces and density rate with the weight "
          "(det(A_i) - fs_det_b) / this and the standard ones' with the rest, so that its "
          "forces do not jump when det(A_i) crosses fs_det_b; with it all eleven corrected "
          "Table 3 cases run to 15 s at dp 0.08, case3 included (0: the plain switch of "
          "Table 2 step 7, under which case3 diverges there; numba backends only; "
          "docs/free-surface.md)", lo=0.0, hi=1.0),
    Param("min_det", 0.05, "1", "B_i is used only where det of its inverse exceeds this; "
          "otherwise the particle falls back to the standard gradient", lo=0.0, hi=1.0),
)


#: the corrected scheme's own defaults of common parameters: the paper's neighbourhood
#: coefficient 0.85 and shifting coefficient -20 (section 3; without shifting the
#: non-conservative corrected operator lets the particles cluster within a few tenths
#: of a second, det B^-1 -> 0), and the no-penetration guard (at the free surface
#: eq. (18) gives the piston and the walls nearly no pressure, so nothing else keeps the
#: fluid out of them there; docs/free-surface.md)
_CORRECTED_DEFAULTS = {"coefh": 0.85, "shifting": -20.0, "laminar_form": "consistent",
                       "shift_velocity": True, "wall_guard": "kinematic"}


@dataclass(frozen=True)
class SchemeDef:
    """A scheme variant: its name, its parameters and their defaults."""

    name: str
    doc: str
    params: dict[str, Param]


SCHEMES: dict[str, SchemeDef] = {
    "standard": SchemeDef(
        "standard",
        "DualSPHysics-style standard solver (SS): eqs. (8)-(11)",
        table(_COMMON),
    ),
    "corrected": SchemeDef(
        "corrected",
        "improved solver with the renormalised first derivative: eqs. (4), (16)-(19)",
        table(tuple(replace(p, default=_CORRECTED_DEFAULTS.get(p.name, p.default))
                    for p in _COMMON) + _CORRECTED),
    ),
}
