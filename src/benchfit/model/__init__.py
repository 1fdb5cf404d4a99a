"""The paper's analytic maximum-response model, 1D and 2D (Eqs. 1-23), as pure functions.

Functions take the nondimensional parameters of Eq. (1) by name: ``eps`` = m2/m1,
``p`` = k2/k1, ``xi1`` and ``xi2`` (damping ratios), and drives ``q`` / frequencies ``omega``.
:func:`thresholds` collects the characteristic numbers in one dictionary.
"""

from benchfit.errors import ParameterError
from benchfit.model.linear import (
    damper_off_resonant_response,
    damper_off_response,
    damping_ratio,
    quality_factor,
)
from benchfit.model.oned import (
    FOUR_OVER_PI,
    branch_regime,
    branch_response,
    combined_damping,
    full_slip_drive,
    instability_drive,
    large_motion_response,
    max_response,
    reduced_slip_onset_amplitude,
    slip_onset_amplitude,
    slip_onset_drive,
    stick_resonant_response,
    stick_response,
    stuck_resonance,
)
from benchfit.model.twod import (
    ellipse_amplitude,
    ellipse_phase,
    friction_phase,
    full_slip_drive_2d,
    instability_drive_2d,
    large_motion_response_2d,
    max_response_2d,
)
from benchfit.model.units import (
    STANDARD_GRAVITY,
    amplitude_from_displacement,
    displacement_m,
    drive_from_force,
    force_n,
    natural_frequency_hz,
    stability_boundary_force_n,
)


def thresholds(eps, p, xi1, xi2, dim=1):
    """Characteristic numbers of the model: omega1, zeta, A1, q1, q2, q3 (and delta in 2D)."""
    if dim not in (1, 2):
        raise ParameterError(f"dim must be 1 or 2, got {dim!r}")
    out = {
        "omega1": stuck_resonance(eps, p),
        "zeta": combined_damping(eps, p, xi1, xi2),
        "A1": slip_onset_amplitude(eps, p, xi1, xi2),
        "q1": slip_onset_drive(eps, p, xi1, xi2),
    }
    if dim == 1:
        out["q2"] = full_slip_drive(eps, p, xi1, xi2)
        out["q3"] = instability_drive(eps, p, xi1, xi2)
    else:
        out["delta"] = friction_phase(eps, p, xi1, xi2)
        out["q2"] = full_slip_drive_2d(eps, p, xi1, xi2)
        out["q3"] = instability_drive_2d(eps, p, xi1, xi2)
    return out


def response(q, eps, p, xi1, xi2, dim=1):
    """Maximum response A(q), 1D (Eq. 9 family) or 2D circular drive (Eq. 20 family)."""
    if dim not in (1, 2):
        raise ParameterError(f"dim must be 1 or 2, got {dim!r}")
    fn = max_response if dim == 1 else max_response_2d
    return fn(q, eps, p, xi1, xi2)


__all__ = [
    "FOUR_OVER_PI",
    "STANDARD_GRAVITY",
    "branch_regime",
    "branch_response",
    "reduced_slip_onset_amplitude",
    "amplitude_from_displacement",
    "combined_damping",
    "damper_off_resonant_response",
    "damper_off_response",
    "damping_ratio",
    "displacement_m",
    "drive_from_force",
    "ellipse_amplitude",
    "ellipse_phase",
    "force_n",
    "friction_phase",
    "full_slip_drive",
    "full_slip_drive_2d",
    "instability_drive",
    "instability_drive_2d",
    "large_motion_response",
    "large_motion_response_2d",
    "max_response",
    "max_response_2d",
    "natural_frequency_hz",
    "quality_factor",
    "response",
    "slip_onset_amplitude",
    "slip_onset_drive",
    "stability_boundary_force_n",
    "stick_resonant_response",
    "stick_response",
    "stuck_resonance",
    "thresholds",
]
