"""The inner conductor alone (damper off): a linear oscillator (Eq. 2 with f_N = 0)."""

import numpy as np

from benchfit.model.validation import (
    check_damping_ratio,
    check_nonnegative,
    check_positive,
    scalar_or_array,
)


def damper_off_response(q, omega, xi1):
    """Steady amplitude q / sqrt((1 - Omega^2)^2 + (2 xi1 Omega)^2) of the bare inner conductor."""
    q = check_nonnegative("q", q)
    omega = check_positive("omega", omega)
    xi1 = check_damping_ratio("xi1", xi1)
    return scalar_or_array(q / np.hypot(1.0 - omega**2, 2.0 * xi1 * omega))


def damper_off_resonant_response(q, xi1):
    """Damper-off response at resonance, q / (2 xi1): the 'q/2xi1' line of Fig. 4."""
    q = check_nonnegative("q", q)
    xi1 = check_damping_ratio("xi1", xi1)
    return scalar_or_array(q / (2.0 * xi1))


def quality_factor(xi):
    """Mechanical quality factor Q = 1/(2 xi) of a mode with damping ratio xi."""
    return scalar_or_array(1.0 / (2.0 * check_damping_ratio("xi", xi)))


def damping_ratio(quality):
    """Damping ratio xi = 1/(2 Q)."""
    return scalar_or_array(1.0 / (2.0 * check_positive("Q", quality)))
