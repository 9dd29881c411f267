"""What the shared scheme cannot do, checked before a run by every backend built on it."""

from __future__ import annotations

from harness.errors import CapabilityError


def refuse_standard_shifting(backend: str, spec) -> None:
    """Shifting near a free surface needs the corrected scheme's eq. (19) detection; the
    standard scheme has none, so a wavemaker run that asks for both is refused."""
    if (spec.case == "wavemaker" and spec.scheme == "standard"
            and spec.scheme_params.get("shifting", 0.0) != 0.0):
        raise CapabilityError(
            f"backend '{backend}' does not shift particles near a free surface with the "
            "standard scheme (it has no free-surface detection; the corrected scheme's "
            "eq. (19) provides one): set shifting=0 or use --scheme corrected")


def refuse_shift_density(backend: str, spec) -> None:
    """``shift_density`` (the density following the shift's volume change) is built in the
    numba backends only."""
    if spec.scheme_params.get("shift_density", False):
        raise CapabilityError(
            f"backend '{backend}' has no shift_density (the numba and numba_parallel "
            "backends have it): leave shift_density=false or use --backend numba")


def refuse_damping_wave(backend: str, spec) -> None:
    """``damping_form = wave`` (the zone damps the waves, not the slow flow) is built in the
    numba backends only."""
    if spec.scheme_params.get("damping_form", "velocity") != "velocity":
        raise CapabilityError(
            f"backend '{backend}' has no damping_form={spec.scheme_params['damping_form']} "
            "(the numba and numba_parallel backends have it): leave damping_form=velocity "
            "or use --backend numba")
