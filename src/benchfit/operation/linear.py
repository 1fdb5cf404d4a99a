"""The two linear limits of a candidate under a white tip force: the damper stuck, and the damper sliding freely.

With the damper stuck the inner conductor and the tube move as one (Eq. 2 with the friction inside the cone; with
the elastic contact, joined by its spring kappa = kt / k1, the slider at rest, the demand the spring's force):

    (1 + eps) u'' + 2 zeta u' + (1 + p) u = q,      zeta = xi1 + xi2 sqrt(eps p)     (Eqs. 1-3)

and the friction the damper must transmit is what the inner conductor's own equation leaves over,
f = q - u'' - 2 xi1 u' - u = (eps q + (p - eps) u + (2 zeta - 2 xi1 (1 + eps)) u') / (1 + eps); it stays stuck
while |f| <= 1. Sliding without friction the inner conductor is the damper-off oscillator u'' + 2 xi1 u' + u = q
(Eq. 2 with f_N = 0). Both are linear: a force linear between its samples (the first-order hold of the exact
solvers) gives a discrete linear system exactly (scipy's ``cont2discrete(..., method="foh")``), so a record's
response is one ``lfilter`` call and, under independent force samples, its stationary variance is the
discrete Lyapunov equation's, to rounding (not the continuous spectrum's integral: the hold's roll-off,
sinc^4(f / fs) in power, is 6 % at a tenth of the sample rate).

In physical units (:class:`benchfit.operation.montecarlo.ColdSystem`): q = F / (phi_d mu N) and the detuning
S phi_d mu N u / k1, so the detuning per newton of tip force, S / k1 times the nondimensional filter, does not
depend on mu N; nor does the friction demand f phi_d mu N / phi_d, compared with mu N itself. The Monte Carlo
uses both as control variates (their means are these closed forms), and the demand to tell which realisations
stay stuck, where the exact response is the stuck filter's.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal, special

#: the record before the kept one that the solvers run through so that it starts stationary: this many of the
#: stuck mode's amplitude decay times. The energy is then within e^-4 = 1.8 % of the stationary one at the kept
#: record's start and, that deficit decaying at twice the rate, 1.8 % / (2 rate T) on average over it: 0.02 % for
#: 60 s at a decay rate of 1/s (from rest it would be 0.8 %, a bias of the mean square the precision would see)
WARMUP_DECAYS = 2.0
#: |x| exceeds this many standard deviations of a zero-mean Gaussian 1 % of the time (the 99th percentile of |x|)
P99_SIGMAS = float(special.ndtri(0.995))


@dataclass(frozen=True)
class Filter:
    """One output of a discretised linear system: ``lfilter`` coefficients and the output's variance per unit
    variance of independent input samples (the stationary one)."""

    b: np.ndarray
    a: np.ndarray
    variance_per_input: float

    def __call__(self, x):
        return signal.lfilter(self.b, self.a, x)


def _discretise(A, B, C, D, dt):
    """Per output of the continuous system (A, B, C, D), the first-order-hold discretisation at ``dt``."""
    ad, bd, cd, dd, _ = signal.cont2discrete((A, B, C, D), dt, method="foh")
    p = linalg.solve_discrete_lyapunov(ad, bd @ bd.T)
    out = []
    for k in range(cd.shape[0]):
        b, a = signal.ss2tf(ad, bd, cd[k:k + 1], dd[k:k + 1])
        var = float(cd[k] @ p @ cd[k] + dd[k] @ dd[k])
        out.append(Filter(np.asarray(b, float).ravel(), np.asarray(a, float), var))
    return out


@dataclass(frozen=True)
class LinearLimits:
    """The stuck and the free-sliding responses of a cold system per newton of tip force, sampled at ``fs``."""

    stuck_detuning: Filter  # Hz per N
    stuck_demand: Filter  # the friction the stuck damper must transmit, N (of mu N) per N
    free_detuning: Filter  # Hz per N, the damper sliding without friction
    hz_per_u: float  # Hz per unit of nondimensional u, per N of mu N (S phi_d / k1)
    fs: float
    fastest_mode_hz: float  # the stuck system's highest natural frequency


def warmup_seconds(system):
    """The lead-in the solvers run before the kept record: WARMUP_DECAYS amplitude decay times of the stuck mode
    (rate zeta / (1 + eps) omega_1, from Eq. 2's stuck piece; the elastic contact's common mode's with one)."""
    if system.kappa_contact is not None:
        from benchfit.model.elastic import stuck_common_mode, stuck_common_mode_damping

        args = (system.eps, system.p, system.kappa_contact)
        rate = stuck_common_mode_damping(system.eps, system.p, system.xi1, system.xi2, system.kappa_contact) \
            * stuck_common_mode(*args)
    else:
        rate = (system.xi1 + system.xi2 * math.sqrt(system.eps * system.p)) / (1.0 + system.eps)
    return WARMUP_DECAYS / (rate * 2 * math.pi * system.f1_cold_hz)


def _stuck_elastic(eps, p, xi1, xi2, kappa):
    """The elastic (Jenkins) contact held: M x'' + C x' + K x = (q, 0) on x = (u, y) (model.elastic's matrices),
    the contact force kappa (u - y) the demand (its slider at rest, |f| <= 1 to stay stuck)."""
    from benchfit.model.elastic import _matrices

    K, M, Cm = _matrices(eps, p, xi1, xi2, kappa)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ Cm]])
    B = np.array([[0.0], [0.0], [Mi[0, 0]], [0.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [kappa, -kappa, 0.0, 0.0]])
    return A, B, C, np.zeros((2, 1))


def linear_limits(system, fs):
    """:class:`LinearLimits` of ``system`` (a :class:`~benchfit.operation.montecarlo.ColdSystem`; with its
    ``kappa_contact``, the elastic contact held)."""
    eps, p, xi1, xi2 = system.eps, system.p, system.xi1, system.xi2
    m = 1.0 + eps
    zeta = xi1 + xi2 * math.sqrt(eps * p)
    dt = 2 * math.pi * system.f1_cold_hz / fs  # time in 1/omega_1
    if system.kappa_contact is None:
        A = np.array([[0.0, 1.0], [-(1 + p) / m, -2 * zeta / m]])
        B = np.array([[0.0], [1.0 / m]])
        C = np.array([[1.0, 0.0], [(p - eps) / m, (2 * zeta - 2 * xi1 * m) / m]])
        D = np.array([[0.0], [eps / m]])
    else:
        A, B, C, D = _stuck_elastic(eps, p, xi1, xi2, system.kappa_contact)
    # the fastest stuck mode (the demand may peak between samples by up to 1 / cos(pi f / fs) of it)
    fastest = float(np.max(np.abs(np.linalg.eigvals(A)))) * system.f1_cold_hz  # |lambda| in units of omega_1
    u, f = _discretise(A, B, C, D, dt)
    (free,) = _discretise(np.array([[0.0, 1.0], [-1.0, -2 * xi1]]), np.array([[0.0], [1.0]]),
                          np.array([[1.0, 0.0]]), np.array([[0.0]]), dt)
    # q = F / (phi_d mu N): the detuning S phi_d mu N u / k1 per newton is S / k1 times the filter; the demand
    # f phi_d mu N, compared with phi_d mu N, is f per newton over phi_d
    hz = system.s_hz_per_m / system.k1_cold_n_per_m

    def scaled(flt, c):
        return Filter(flt.b * c, flt.a, flt.variance_per_input * c * c)

    return LinearLimits(scaled(u, hz), scaled(f, 1.0 / system.phi_d), scaled(free, hz),
                        hz_per_u=system.s_hz_per_m * system.phi_d / system.k1_cold_n_per_m, fs=float(fs),
                        fastest_mode_hz=fastest)


def gaussian_exceedance(level, sigma, dim=1):
    """P(|x| > level) for a zero-mean Gaussian x of standard deviation sigma (dim 1), or P(r > level) for the
    radius of two independent such components (dim 2: Rayleigh)."""
    level = np.asarray(level, float)
    if sigma <= 0:
        return np.where(level < 0, 1.0, 0.0)
    if dim == 1:
        return special.erfc(level / (sigma * math.sqrt(2.0)))
    return np.exp(-0.5 * (level / sigma) ** 2)
