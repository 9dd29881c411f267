"""Identifiers and fixed numbers shared by the backends and their compiled code.

The particle kinds are ``harness.problem``'s (the contract with the harness); the rest
are the integer codes the compiled loops branch on, and the maps from the names a
spec uses to them.
"""

from __future__ import annotations

from harness.problem import FLUID, PISTON, WALL

#: the particle kinds a backend of this package runs
KINDS = (FLUID, WALL, PISTON)

#: smoothing kernels; both have the support radius SUPPORT h
WENDLAND, CUBIC = 0, 1
KERNEL_IDS = {"wendland": WENDLAND, "cubic": CUBIC}
SUPPORT = 2.0

#: viscosity models (``scheme_params["viscosity"]``)
VISC_NONE, VISC_ARTIFICIAL, VISC_LAMINAR, VISC_BOTH = 0, 1, 2, 3
VISC_IDS = {"none": VISC_NONE, "artificial": VISC_ARTIFICIAL, "laminar": VISC_LAMINAR,
            "laminar+artificial": VISC_BOTH}

#: density diffusion (``scheme_params["ddt"]``)
DDT_NONE, DDT_MOLTENI, DDT_FOURTAKAS = 0, 1, 2
DDT_IDS = {"none": DDT_NONE, "molteni": DDT_MOLTENI, "fourtakas": DDT_FOURTAKAS}
#: Fourtakas's term in a run where every pair's |eps| is below SERIES_EPS (the loops'
#: code only, from :func:`diffusion_form`; not a choice of ``ddt``)
DDT_FOURTAKAS_SERIES = 3

#: the laminar viscosity term the loops use (from ``viscosity`` and ``laminar_form``)
LAMINAR_NONE, LAMINAR_LO_SHAO, LAMINAR_CONSISTENT = 0, 1, 2
LAMINAR_FORMS = {"lo_shao": LAMINAR_LO_SHAO, "consistent": LAMINAR_CONSISTENT}

#: the continuity equation of a particle that takes the corrected operators
#: (``scheme_params["continuity_form"]``): eq. (16) (the scheme's own) or eq. (8)
CONTINUITY_SCHEME, CONTINUITY_STANDARD = 0, 1
CONTINUITY_FORMS = {"scheme": CONTINUITY_SCHEME, "standard": CONTINUITY_STANDARD}

#: per boundary particle, how its pressure was found (eq. (18) or its fallbacks)
WP_NONE, WP_EQ18, WP_EXTRAPOLATED, WP_NO_FLUID = 0, 1, 2, 3

#: below this |eps| Fourtakas's (1 + eps)^(1/gamma) - 1 is summed as its Taylor series
SERIES_EPS = 0.005
#: eq. (18) is used where its denominator times rho0 h exceeds this (else extrapolation)
WALL_DEN_MIN = 0.05
#: a consistent-Laplacian moment matrix with |det| at most this is singular (g_i = 0)
LAPLACIAN_DET_MIN = 1e-300


def has_artificial(visc: int) -> bool:
    return visc in (VISC_ARTIFICIAL, VISC_BOTH)


def has_laminar(visc: int) -> bool:
    return visc in (VISC_LAMINAR, VISC_BOTH)


def laminar_form(visc: int, form: str) -> int:
    """LAMINAR_NONE without laminar viscosity, else the code of ``laminar_form``."""
    return LAMINAR_FORMS[form] if has_laminar(visc) else LAMINAR_NONE


def diffusion_form(ddt: int, gx: float, gz: float, reach: float | None = None) -> int:
    """The density diffusion the loops compute: Fourtakas's hydrostatic part is zero
    without gravity, so Fourtakas without gravity is Molteni and Colagrossi. ``reach``,
    where given, bounds |eps| over the run's pairs (``equations.series_reach``): below
    SERIES_EPS no pair takes the power arm of the hydrostatic ratio, and the code is
    DDT_FOURTAKAS_SERIES (the same numbers, a loop without the power)."""
    if ddt == DDT_FOURTAKAS and gx == 0.0 and gz == 0.0:
        return DDT_MOLTENI
    if ddt == DDT_FOURTAKAS and reach is not None and reach < SERIES_EPS:
        return DDT_FOURTAKAS_SERIES
    return ddt


def scheme_settings(problem) -> dict:
    """What every solver reads from a problem, by the attribute name it keeps it under:
    ``sp`` (the scheme parameters), ``corrected``, ``kernel``, ``h``, ``radius`` (the
    support), ``c0``, ``gamma``, ``visc``, ``ddt``, ``laminar`` (LAMINAR_*)."""
    sp = problem.spec.scheme_params
    visc = VISC_IDS[sp["viscosity"]]
    return dict(sp=sp, corrected=problem.spec.scheme == "corrected",
                kernel=KERNEL_IDS[sp["kernel"]], h=problem.h, radius=SUPPORT * problem.h,
                c0=problem.c0, gamma=float(sp["gamma"]), visc=visc, ddt=DDT_IDS[sp["ddt"]],
                laminar=laminar_form(visc, sp["laminar_form"]))
