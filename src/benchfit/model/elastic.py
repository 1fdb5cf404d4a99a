"""The stuck regime of a 1D damper whose contact is elastic (a Jenkins element), in closed form.

The paper's contact is rigid: stuck, y = u - d and the system is Eq. (3), one oscillator at
Omega1 = sqrt((1 + p)/(1 + eps)). A contact of tangential stiffness kt in series with the slider
transmits f = kappa (u - y - z) (units of phi_d mu N, kappa = kt / k1, z the slider, |f| <= 1).
While the slider holds, Eq. (2) with f in place of the friction is a linear 2-DOF system:

    u'' + 2 xi1 u' + u + kappa (u - y) = q cos(Omega t) + kappa z
    eps y'' + 2 xi2 sqrt(eps p) y' + p y - kappa (u - y) = -kappa z

Its lower mode (the stuck common mode the bench measures) lies below Omega1 and tends to it as
kappa -> infinity; the slider starts to slip when |f| first reaches 1. There is no closed-form
plateau: past the slip onset the exact simulator (:mod:`benchfit.simulate.jenkins`) is the model.
"""

import math

import numpy as np

from benchfit.model.validation import check_params, check_positive


def _matrices(eps, p, xi1, xi2, kappa):
    K = np.array([[1.0 + kappa, -kappa], [-kappa, p + kappa]])
    M = np.diag([1.0, eps])
    C = np.diag([2.0 * xi1, 2.0 * xi2 * math.sqrt(eps * p)])
    return K, M, C


def stuck_modes(eps, p, kappa):
    """Undamped frequencies (lower, upper) of the elastically stuck system, in units of the inner
    conductor's frequency: the roots of det(K - Omega^2 M) = 0 with K = [[1+kappa, -kappa],
    [-kappa, p+kappa]], M = diag(1, eps)."""
    check_positive("kappa_contact", kappa)
    a = eps
    b = -(eps * (1.0 + kappa) + p + kappa)
    c = p + kappa + p * kappa
    disc = math.sqrt(b * b - 4 * a * c)
    hi = (-b + disc) / (2 * a)
    lo = c / (a * hi)  # the smaller root without cancellation
    return math.sqrt(lo), math.sqrt(hi)


def stuck_common_mode(eps, p, kappa):
    """The lower stuck mode (what the bench reads as the common mode); -> sqrt((1+p)/(1+eps)) (Eq. 3)
    as kappa -> infinity."""
    if math.isinf(kappa):
        return math.sqrt((1.0 + p) / (1.0 + eps))
    return stuck_modes(eps, p, kappa)[0]


def stuck_common_mode_damping(eps, p, xi1, xi2, kappa):
    """Damping ratio of the lower (common) stuck mode: -Re(lambda)/|lambda| of the lower pair of eigenvalues of
    the damped 2-DOF system M x'' + C x' + K x = 0 (K, M as :func:`stuck_modes`, C = diag(2 xi1,
    2 xi2 sqrt(eps p))); (xi1 + xi2 sqrt(eps p)) / sqrt((1+eps)(1+p)) (Eq. 3) as kappa -> infinity."""
    if math.isinf(kappa):
        return (xi1 + xi2 * math.sqrt(eps * p)) / math.sqrt((1.0 + eps) * (1.0 + p))
    K, M, C = _matrices(eps, p, xi1, xi2, kappa)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
    lam = np.linalg.eigvals(A)
    low = lam[np.argmin(np.abs(lam))]
    return float(-low.real / abs(low))


def p_for_common_mode(omega_c, eps, kappa):
    """The p that puts the elastic stuck common mode at ``omega_c`` (the inverse of
    :func:`stuck_common_mode` in p; the rigid value (1 + eps) omega_c^2 - 1 when kappa is infinite).

    det(K - w^2 M) = (1 + kappa - w^2)(p + kappa - eps w^2) - kappa^2 = 0 is linear in p."""
    w2 = omega_c**2
    if math.isinf(kappa):
        return (1.0 + eps) * w2 - 1.0
    a = 1.0 + kappa - w2
    if a <= 0:
        raise ValueError(f"no p puts the stuck mode at {omega_c:g} with kappa_contact = {kappa:g}")
    return kappa**2 / a - kappa + eps * w2


def stuck_amplitudes(q, omega, eps, p, xi1, xi2, kappa):
    """Complex amplitudes (U, Y) of the stuck steady state under q cos(Omega t), and the contact
    force's F = kappa (U - Y): the 2-DOF linear frequency response."""
    check_params(eps, p, xi1, xi2)
    omega = np.asarray(omega, dtype=float)
    out_u = np.empty(omega.shape, complex)
    out_y = np.empty(omega.shape, complex)
    for idx, w in np.ndenumerate(omega):
        out_u[idx], out_y[idx] = stuck_response(q, float(w), eps, p, xi1, xi2, kappa)
    return out_u, out_y, kappa * (out_u - out_y)


def stuck_response(q, omega, eps, p, xi1, xi2, kappa):
    """(U, Y) at one frequency, unchecked (the simulator's inner loop): (K - Omega^2 M + i Omega C)(U, Y) =
    (q, 0) with K, M, C of :func:`stuck_modes` and C = diag(2 xi1, 2 xi2 sqrt(eps p)), by Cramer's rule."""
    w2 = omega * omega
    z00 = complex(1.0 + kappa - w2, 2.0 * xi1 * omega)
    z11 = complex(p + kappa - eps * w2, 2.0 * xi2 * math.sqrt(eps * p) * omega)
    det = z00 * z11 - kappa * kappa
    return q * z11 / det, q * kappa / det


def stuck_peak(eps, p, xi1, xi2, kappa):
    """(Omega, |U| per unit q, |F| per unit q) at the peak of the stuck response over frequency."""
    from scipy.optimize import minimize_scalar

    w0 = stuck_common_mode(eps, p, kappa)

    def neg(w):
        return -abs(stuck_amplitudes(1.0, w, eps, p, xi1, xi2, kappa)[0])

    opt = minimize_scalar(neg, bounds=(0.95 * w0, 1.05 * w0), method="bounded", options={"xatol": 1e-10})
    U, _, F = stuck_amplitudes(1.0, opt.x, eps, p, xi1, xi2, kappa)
    return float(opt.x), float(abs(U)), float(abs(F))


def slip_onset(eps, p, xi1, xi2, kappa):
    """Drive q1 and stuck amplitude A1 at which the contact force at the stuck peak first reaches
    mu N (|F| = 1): the elastic counterpart of Eq. (5)."""
    w, u, f = stuck_peak(eps, p, xi1, xi2, kappa)
    return {"q1": 1.0 / f, "a1": u / f, "omega": w}
