"""Two-dimensional analytic model: drives in quadrature (paper Sec. II B, Eqs. 11-23).

Below q1 the motion is the stuck circle of Eq. (12); above it the damper slips over the
whole cycle with |f_N| = 1 (Eq. 14), the response stays at A1 up to q3 = 1 + 2 xi1 A1,
then the inner conductor's large motion (q - 1)/(2 xi1) takes over (Eq. 20).
"""

import numpy as np

from benchfit.model.oned import (
    slip_onset_amplitude,
    slip_onset_drive,
    stick_resonant_response,
    stuck_resonance,
)
from benchfit.model.validation import check_nonnegative, check_params, scalar_or_array


def friction_phase(eps, p, xi1, xi2):
    """Phase delta of the friction force in stick, tan(delta) = 2 xi2 sqrt(eps p) Omega1/(Omega1^2 - 1)
    (Eq. 13). Omega1 > 1 whenever p > eps, so delta lies in (0, pi/2)."""
    eps, p, _, xi2 = check_params(eps, p, xi1, xi2)
    om1 = np.sqrt((1.0 + p) / (1.0 + eps))
    return scalar_or_array(np.arctan2(2.0 * xi2 * np.sqrt(eps * p) * om1, om1**2 - 1.0))


def full_slip_drive_2d(eps, p, xi1, xi2):
    """Upper end of the damping-effective range, q2 = cos(delta) - sin(delta) + q1 (Eq. 17)."""
    delta = friction_phase(eps, p, xi1, xi2)
    return scalar_or_array(np.cos(delta) - np.sin(delta) + slip_onset_drive(eps, p, xi1, xi2))


def instability_drive_2d(eps, p, xi1, xi2):
    """Conservative stability boundary in 2D, q3 = 1 + 2 xi1 A1  (Eq. 21)."""
    xi1_a = check_params(eps, p, xi1, xi2)[2]
    return scalar_or_array(1.0 + 2.0 * xi1_a * slip_onset_amplitude(eps, p, xi1, xi2))


def large_motion_response_2d(q, xi1):
    """Large circular motion at Omega = 1, A = (q - 1)/(2 xi1)  (Eq. 20); 0 below q = 1."""
    q = check_nonnegative("q", q)
    return scalar_or_array(np.maximum(q - 1.0, 0.0) / (2.0 * np.asarray(xi1, dtype=float)))


def max_response_2d(q, eps, p, xi1, xi2):
    """Maximum response for a circular drive (Eqs. 4, 12, 15 and 20), corners (q1, A1), (q3, A1)."""
    q = check_nonnegative("q", q)
    a1 = slip_onset_amplitude(eps, p, xi1, xi2)
    q1 = slip_onset_drive(eps, p, xi1, xi2)
    q3 = instability_drive_2d(eps, p, xi1, xi2)
    stick = stick_resonant_response(q, eps, p, xi1, xi2)
    large = large_motion_response_2d(q, xi1)
    return scalar_or_array(np.where(q <= q1, stick, np.where(q <= q3, a1, large)))


def ellipse_amplitude(dq, eps, p, xi1, xi2):
    """Extra linear amplitude for unequal drives (q, q - dq):
    dA = dq / sqrt((1 - Omega1^2)^2 + (2 xi1 Omega1)^2)  (Eq. 23)."""
    dq = check_nonnegative("dq", dq)
    om1 = stuck_resonance(eps, p)
    xi1_a = check_params(eps, p, xi1, xi2)[2]
    return scalar_or_array(dq / np.hypot(1.0 - om1**2, 2.0 * xi1_a * om1))


def ellipse_phase(eps, p, xi1, xi2):
    """Phase theta of the linear part of the elliptical path, tan(theta) = (1 - Omega1^2)/(2 xi1 Omega1)
    (Eq. 22); principal value, so theta lies in (-pi/2, 0) for Omega1 > 1."""
    om1 = stuck_resonance(eps, p)
    xi1_a = check_params(eps, p, xi1, xi2)[2]
    return scalar_or_array(np.arctan((1.0 - om1**2) / (2.0 * xi1_a * om1)))
