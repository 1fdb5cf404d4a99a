"""Fits: the result type, the damper-off and common-mode fits (and the global damper fit)."""

from benchfit.fitresult import FitResult, Parameter
from benchfit.fits.damper_off import (
    common_mode,
    compare_damping,
    fit_drive_linearity,
    fit_resonance,
    fit_ringdown,
    oscillator_amplitude,
    weighted_xi,
)

__all__ = [
    "FitResult",
    "Parameter",
    "common_mode",
    "compare_damping",
    "fit_drive_linearity",
    "fit_resonance",
    "fit_ringdown",
    "oscillator_amplitude",
    "weighted_xi",
]
