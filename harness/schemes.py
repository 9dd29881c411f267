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
    Param("background_pressure", 0.0, "Pa", "constant added to the equation of state",
          lo=0.0, hi=1e9),
    Param("max_density_ratio", 0.5, "1",
          "a run is declared diverged when |rho/rho0 - 1| exceeds this", lo=0.0, hi=10.0,
          lo_open=True),
)

_CORRECTED = (
    Param("fs_det_b", 0.65, "1", "eq. (19): free surface where det(B_i) <= this "
          "(DualSPHysics-style: det of the unrenormalised moment matrix)", lo=0.0, hi=2.0),
    Param("fs_kernel_sum", 0.18, "1", "eq. (19): free surface where sum_j W_ij < this / omega_i",
          lo=0.0, hi=10.0),
    Param("fs_grad_sum", 0.13, "1", "eq. (19): free surface where |sum_j grad W_ij e_ij| * h > "
          "this (made dimensionless with h)", lo=0.0, hi=10.0),
    Param("fs_norm_b", 2.0, "1", "eq. (19): free surface where the Frobenius norm |B_i| > this",
          lo=0.0, hi=100.0),
    Param("min_det", 0.05, "1", "B_i is used only where det of its inverse exceeds this; "
          "otherwise the particle falls back to the standard gradient", lo=0.0, hi=1.0),
)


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
        # the paper's neighbourhood coefficient 0.85 and shifting coefficient -20
        # (section 3); without shifting the non-conservative corrected operator lets
        # the particles cluster within a few tenths of a second (det B^-1 -> 0)
        table(tuple(replace(p, default={"coefh": 0.85, "shifting": -20.0,
                                                       "laminar_form": "consistent"}.get(p.name, p.default))
                    for p in _COMMON) + _CORRECTED),
    ),
}
