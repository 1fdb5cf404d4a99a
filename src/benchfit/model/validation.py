"""Parameter checks shared by the model functions.

Each check raises :class:`benchfit.errors.ParameterError` (a ``ValueError``) that names the
parameter and the offending value, so that a CLI or a config loader can pass it on verbatim.
"""

import math

import numpy as np

from benchfit.errors import ParameterError

_SCALARS = (float, int, np.floating, np.integer)


def _as_array(name, value):
    if isinstance(value, _SCALARS) and not isinstance(value, bool):
        # a plain number (the simulator's inner loops check thousands): no array reductions
        if not math.isfinite(value):
            raise ParameterError(f"{name} must be finite, got {value!r}")
        return np.asarray(value, dtype=float)
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return arr


def _holds(arr, ok):
    """``ok`` (elementwise) holds everywhere in arr."""
    return bool(ok(float(arr))) if arr.ndim == 0 else bool(np.all(ok(arr)))


def check_positive(name, value):
    """Return ``value`` as a float array after checking it is finite and > 0."""
    arr = _as_array(name, value)
    if not _holds(arr, lambda x: x > 0):
        raise ParameterError(f"{name} must be > 0, got {value!r}")
    return arr


def check_nonnegative(name, value):
    """Return ``value`` as a float array after checking it is finite and >= 0."""
    arr = _as_array(name, value)
    if not _holds(arr, lambda x: x >= 0):
        raise ParameterError(f"{name} must be >= 0, got {value!r}")
    return arr


def check_damping_ratio(name, value):
    """Damping ratios are physical only in the open interval (0, 1)."""
    arr = _as_array(name, value)
    if not _holds(arr, lambda x: (x > 0) & (x < 1)):
        raise ParameterError(f"{name} must lie in (0, 1), got {value!r}")
    return arr


def check_mass_stiffness(eps, p):
    """Check the ratios eps = m2/m1 and p = k2/k1 (Eq. 1).

    p must exceed eps: otherwise p - eps*Omega1**2 = (p - eps)/(1 + eps) <= 0 and the
    slip-onset amplitude of Eq. (5) has no physical value.
    """
    eps_a = check_positive("eps", eps)
    p_a = check_positive("p", p)
    if (float(p_a) <= float(eps_a)) if p_a.ndim == 0 and eps_a.ndim == 0 else np.any(p_a <= eps_a):
        raise ParameterError(f"p must exceed eps (no physical A1 otherwise), got p={p!r}, eps={eps!r}")
    return eps_a, p_a


def check_params(eps, p, xi1, xi2):
    """Check the full nondimensional parameter set of Eq. (2)."""
    eps_a, p_a = check_mass_stiffness(eps, p)
    return eps_a, p_a, check_damping_ratio("xi1", xi1), check_damping_ratio("xi2", xi2)


def scalar_or_array(x):
    """Return a Python float for 0-d results, the array otherwise."""
    x = np.asarray(x)
    return float(x) if x.ndim == 0 else x
