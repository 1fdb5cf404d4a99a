"""Fits: the result type, the damper-off and common-mode fits (and the global damper fit)."""

from benchfit.fits.damper_off import (
    common_mode,
    compare_damping,
    fit_drive_linearity,
    fit_resonance,
    fit_ringdown,
    oscillator_amplitude,
    weighted_xi,
)
from benchfit.fits.result import FitResult, Parameter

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
