"""Conversion between the nondimensional variables of Eq. (1) and physical units.

Physical displacement U = u phi_d mu N / k1, physical force F = q phi_d mu N.
"""

import numpy as np

from benchfit.model.validation import check_positive, scalar_or_array

#: standard gravity (m/s^2): the default of a campaign's constants.g0_m_per_s2, for mu = mu N / (m g0)
STANDARD_GRAVITY = 9.80665


def _scales(k1_n_per_m, phi_d, mu_n):
    k1 = check_positive("k1", k1_n_per_m)
    phi = check_positive("phi_d", phi_d)
    mun = check_positive("mu_n", mu_n)
    return k1, phi * mun


def displacement_m(u, k1_n_per_m, phi_d, mu_n):
    """Physical displacement in metres of a nondimensional amplitude u (Eq. 1)."""
    k1, f = _scales(k1_n_per_m, phi_d, mu_n)
    return scalar_or_array(np.asarray(u, dtype=float) * f / k1)


def amplitude_from_displacement(displacement, k1_n_per_m, phi_d, mu_n):
    """Nondimensional amplitude u = k1 U / (phi_d mu N) (Eq. 1)."""
    k1, f = _scales(k1_n_per_m, phi_d, mu_n)
    return scalar_or_array(np.asarray(displacement, dtype=float) * k1 / f)


def force_n(q, phi_d, mu_n):
    """Physical drive force in newtons of a nondimensional drive q (Eq. 1)."""
    _, f = _scales(1.0, phi_d, mu_n)
    return scalar_or_array(np.asarray(q, dtype=float) * f)


def drive_from_force(force, phi_d, mu_n):
    """Nondimensional drive q = F/(phi_d mu N) (Eq. 1)."""
    _, f = _scales(1.0, phi_d, mu_n)
    return scalar_or_array(np.asarray(force, dtype=float) / f)


def stability_boundary_force_n(phi_d, mu_n):
    """The 1D stability boundary in force, 4 phi_d mu N / pi (Sec. II C)."""
    return force_n(4.0 / np.pi, phi_d, mu_n)


def natural_frequency_hz(k1_n_per_m, m1_kg):
    """omega1/(2 pi) = sqrt(k1/m1)/(2 pi) (Eq. 1)."""
    k1 = check_positive("k1", k1_n_per_m)
    m1 = check_positive("m1", m1_kg)
    return scalar_or_array(np.sqrt(k1 / m1) / (2.0 * np.pi))
