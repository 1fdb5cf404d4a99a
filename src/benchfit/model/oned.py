"""One-dimensional analytic model of the friction damper (paper Sec. II A, Eqs. 1-10).

All quantities are nondimensional (Eq. 1): drive q = F/(phi_d mu N), amplitude
u = k1 U/(phi_d mu N), frequency Omega = omega/omega1. Functions are pure and vectorised
over their arguments; scalars in, floats out.
"""

import numpy as np

from benchfit.model.validation import (
    check_mass_stiffness,
    check_nonnegative,
    check_params,
    check_positive,
    scalar_or_array,
)

FOUR_OVER_PI = 4.0 / np.pi


def stuck_resonance(eps, p):
    """Resonance of the stuck system, Omega1 = sqrt((1 + p)/(1 + eps))  (Eq. 3)."""
    eps, p = check_mass_stiffness(eps, p)
    return scalar_or_array(np.sqrt((1.0 + p) / (1.0 + eps)))


def combined_damping(eps, p, xi1, xi2):
    """Damping of the stuck system, zeta = xi1 + xi2 sqrt(eps p)  (Eq. 3)."""
    eps, p, xi1, xi2 = check_params(eps, p, xi1, xi2)
    return scalar_or_array(xi1 + xi2 * np.sqrt(eps * p))


def slip_onset_amplitude(eps, p, xi1, xi2):
    """Amplitude A1 at which static friction can no longer hold the damper (Eq. 5).

    A1 = 1 / sqrt((p - eps Omega1^2)^2 + (2 xi2 sqrt(eps p) Omega1)^2); xi1 enters only
    through the validation (it is accepted for a uniform signature).
    """
    eps, p, xi1, xi2 = check_params(eps, p, xi1, xi2)
    om1 = np.sqrt((1.0 + p) / (1.0 + eps))
    return scalar_or_array(
        1.0 / np.hypot(p - eps * om1**2, 2.0 * xi2 * np.sqrt(eps * p) * om1)
    )


def stick_resonant_response(q, eps, p, xi1, xi2):
    """Stick response at the stuck resonance, A = q / (2 zeta Omega1)  (Eq. 4)."""
    q = check_nonnegative("q", q)
    zeta = combined_damping(eps, p, xi1, xi2)
    return scalar_or_array(q / (2.0 * zeta * stuck_resonance(eps, p)))


def slip_onset_drive(eps, p, xi1, xi2):
    """Drive q1 = 2 zeta Omega1 A1 at which the damper starts to slip (Eqs. 4 and 5)."""
    a1 = slip_onset_amplitude(eps, p, xi1, xi2)
    zeta = combined_damping(eps, p, xi1, xi2)
    return scalar_or_array(2.0 * zeta * stuck_resonance(eps, p) * a1)


def full_slip_drive(eps, p, xi1, xi2):
    """Drive q2 = 4/pi + q1 at which the damper slips over the whole cycle (Eq. 7)."""
    return scalar_or_array(FOUR_OVER_PI + slip_onset_drive(eps, p, xi1, xi2))


def instability_drive(eps, p, xi1, xi2):
    """Conservative stability boundary q3 = 4/pi + 2 xi1 A1  (Eq. 10)."""
    xi1_a = check_params(eps, p, xi1, xi2)[2]
    return scalar_or_array(FOUR_OVER_PI + 2.0 * xi1_a * slip_onset_amplitude(eps, p, xi1, xi2))


def large_motion_response(q, xi1):
    """Free-slip response at Omega = 1, A = (q - 4/pi)/(2 xi1)  (Eq. 9); 0 below 4/pi."""
    q = check_nonnegative("q", q)
    xi1 = np.asarray(xi1, dtype=float)
    return scalar_or_array(np.maximum(q - FOUR_OVER_PI, 0.0) / (2.0 * xi1))


def reduced_slip_onset_amplitude(omega1, c):
    """A1 = 1 / hypot(Omega1^2 - 1, 2 c Omega1), Eq. 5 with p - eps Omega1^2 = Omega1^2 - 1 and
    c = xi2 sqrt(eps p): the two combinations of eps, p and xi2 a 1D bench curve determines."""
    return 1.0 / np.hypot(np.asarray(omega1, dtype=float) ** 2 - 1.0, 2.0 * np.asarray(c, dtype=float) * omega1)


def _branch_corners(zeta, omega1, a1, xi1):
    return 2.0 * zeta * omega1 * a1, FOUR_OVER_PI + 2.0 * xi1 * a1  # q1 (Eqs. 4, 5), q3 (Eq. 10)


def branch_response(q, zeta, omega1, a1, xi1):
    """Maximum response A(q) of Eq. 9 from its corners' parameters: the stick branch q/(2 zeta Omega1) up to
    q1 = 2 zeta Omega1 A1, the plateau A1 up to q3 = 4/pi + 2 xi1 A1, then (q - 4/pi)/(2 xi1).

    The parametrisation the bench fit uses (zeta, Omega1, A1, xi1 directly; no validation, it is the fit's
    inner loop); :func:`max_response` is the same in eps, p, xi1, xi2.
    """
    q = np.asarray(q, dtype=float)
    q1, q3 = _branch_corners(zeta, omega1, a1, xi1)
    stick = q / (2.0 * zeta * omega1)
    large = np.maximum(q - FOUR_OVER_PI, 0.0) / (2.0 * xi1)
    return np.where(q <= q1, stick, np.where(q <= q3, a1, large))


def branch_regime(q, zeta, omega1, a1, xi1):
    """The branch of Eq. 9 each drive falls on: "stick", "plateau" or "large_motion"."""
    q = np.asarray(q, dtype=float)
    q1, q3 = _branch_corners(zeta, omega1, a1, xi1)
    return np.where(q <= q1, "stick", np.where(q <= q3, "plateau", "large_motion"))


def max_response(q, eps, p, xi1, xi2):
    """Maximum response A(q) of the damped system in 1D (Eqs. 4, 5, 9 and 10).

    Stick branch q/(2 zeta Omega1) up to q1, the plateau A1 up to q3, then the
    large-motion branch (q - 4/pi)/(2 xi1). The branches meet at the corners (q1, A1)
    and (q3, A1).
    """
    q = check_nonnegative("q", q)
    a1 = slip_onset_amplitude(eps, p, xi1, xi2)
    zeta = combined_damping(eps, p, xi1, xi2)
    return scalar_or_array(branch_response(q, zeta, stuck_resonance(eps, p), a1, np.asarray(xi1, dtype=float)))


def stick_response(q, omega, eps, p, xi1, xi2):
    """Steady amplitude of the stuck system at any drive frequency Omega (Eq. 3).

    A = q / sqrt(((1 + p) - (1 + eps) Omega^2)^2 + (2 zeta Omega)^2).
    """
    q = check_nonnegative("q", q)
    omega = check_positive("omega", omega)
    zeta = combined_damping(eps, p, xi1, xi2)
    eps_a, p_a = check_mass_stiffness(eps, p)
    den = np.hypot((1.0 + p_a) - (1.0 + eps_a) * omega**2, 2.0 * zeta * omega)
    return scalar_or_array(q / den)
