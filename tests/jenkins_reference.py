"""An independent integrator of Eq. (2) with an elastic (Jenkins) contact, for the tests: it shares no code with
benchfit's event-driven solver (:mod:`benchfit.simulate.jenkins`) and no idea with it beyond the equations.

    u'' + 2 xi1 u' + u = q cos(Omega t) - f,    eps y'' + 2 xi2 sqrt(eps p) y' + p y = f,
    f = kappa (u - y - z), |f| <= 1, the slider z moving only while |f| = 1 (nondimensional, paper Eq. 1).

Fixed steps of the trapezoidal rule (unconditionally stable, no numerical damping) on (u, u', y, y'), the contact
force by the return mapping of elastoplasticity: the elastic trial f + kappa d(u - y), clipped to the friction
limit, solved together with the step (both are linear in the new state, so the implicit step is exact for the
discrete equations). Steady states by plain settling, as a bench does: the drive is held at each frequency until
the first harmonic of u over a block of periods stops changing, the frequencies swept upwards from below the
resonance, each starting from the last one's state. The peak over frequency is the largest settled amplitude,
refined by golden sections about the best swept frequency. Slow (about a second per drive) and simple: a
reference, not a tool.
"""

import math

import numpy as np
from numba import njit

#: steps per drive period (the contact mode near sqrt(kappa (1 + eps) / eps) gets 512 / 11 of its periods at kappa 10)
STEPS = 512
#: periods per settling block, the blocks' change in amplitude that ends the settling, and the longest settling
BLOCK = 10
SETTLED = 1e-6
MAX_PERIODS = 20000


@njit(cache=True)
def _settle(eps, p, xi1, xi2, kappa, q, omega, state, steps, block, settled, max_periods):
    """Run the drive q cos(omega t) from ``state`` (u, u', y, y', f; t = 0 at a period's start) until the first
    harmonic of u changes by less than ``settled`` (relative) between blocks of ``block`` periods; returns the
    amplitude, the end state and the periods run."""
    h = 2.0 * math.pi / omega / steps
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    # x' = A x + b(t) + e f with x = (u, v, y, w)
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 0] = -1.0
    A[1, 1] = -2.0 * xi1
    A[2, 3] = 1.0
    A[3, 2] = -p / eps
    A[3, 3] = -c2 / eps
    e = np.array([0.0, -1.0, 0.0, 1.0 / eps])
    eye = np.eye(4)
    M = np.linalg.inv(eye - 0.5 * h * A)
    P = M @ (eye + 0.5 * h * A)
    g = 0.5 * h * (M @ e)
    mb = 0.5 * h * M[:, 1]  # the drive enters u' only
    cg = g[0] - g[2]  # d(u - y) per unit of the new contact force
    cos_t = np.cos(2.0 * math.pi * np.arange(steps + 1) / steps)
    sin_t = np.sin(2.0 * math.pi * np.arange(steps) / steps)
    u, v, y, w = state[0], state[1], state[2], state[3]
    f = state[4]
    prev = -1.0
    amp = 0.0
    periods = 0
    while periods < max_periods:
        a_c = 0.0
        a_s = 0.0
        for _ in range(block):
            for n in range(steps):
                a_c += u * cos_t[n]
                a_s += u * sin_t[n]
                d0 = u - y
                drive = q * (cos_t[n] + cos_t[n + 1])
                r0 = P[0, 0] * u + P[0, 1] * v + P[0, 2] * y + P[0, 3] * w + mb[0] * drive + g[0] * f
                r1 = P[1, 0] * u + P[1, 1] * v + P[1, 2] * y + P[1, 3] * w + mb[1] * drive + g[1] * f
                r2 = P[2, 0] * u + P[2, 1] * v + P[2, 2] * y + P[2, 3] * w + mb[2] * drive + g[2] * f
                r3 = P[3, 0] * u + P[3, 1] * v + P[3, 2] * y + P[3, 3] * w + mb[3] * drive + g[3] * f
                # the elastic trial with the new force on both sides: f1 = f + kappa (d1 - d0), d1 = r_d + cg f1
                f1 = (f + kappa * (r0 - r2 - d0)) / (1.0 - kappa * cg)
                if f1 > 1.0:
                    f1 = 1.0
                elif f1 < -1.0:
                    f1 = -1.0
                u, v, y, w = r0 + g[0] * f1, r1 + g[1] * f1, r2 + g[2] * f1, r3 + g[3] * f1
                f = f1
            periods += 1
        amp = 2.0 * math.hypot(a_c, a_s) / (block * steps)
        if prev > 0.0 and abs(amp - prev) <= settled * amp:
            break
        prev = amp
    out = np.empty(5)
    out[0], out[1], out[2], out[3], out[4] = u, v, y, w, f
    return amp, out, periods


def settle(shape, kappa, q, omega, state=None):
    """(amplitude, end state, periods) of the settled response at one frequency, from ``state`` or from rest."""
    eps, p, xi1, xi2 = shape
    st = np.zeros(5) if state is None else np.asarray(state, float)
    return _settle(eps, p, xi1, xi2, float(kappa), float(q), float(omega), st, STEPS, BLOCK, SETTLED, MAX_PERIODS)


def stuck_modes(shape, kappa):
    """The undamped modal frequencies of the stuck system (the contact a spring kappa between u and y)."""
    eps, p = shape[0], shape[1]
    k = np.array([[1.0 + kappa, -kappa], [-kappa, p + kappa]])
    m = np.diag([1.0, eps])
    return np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real))


def peak(shape, kappa, q, lo=0.985, step=3e-3, hi_pad=0.02, golden=14):
    """The largest settled first-harmonic amplitude of u over frequency at drive q, and its frequency: an upward
    sweep from ``lo`` to the stuck lower mode + ``hi_pad`` in steps of ``step`` (each frequency settled from the
    last), then golden sections between the best frequency's neighbours, each settled from the lower one's state."""
    top = stuck_modes(shape, kappa)[0] + hi_pad
    oms = np.arange(lo, top + step, step)
    state = None
    amps, states = [], []
    for om in oms:
        a, state, _ = settle(shape, kappa, q, om, state)
        amps.append(a)
        states.append(state.copy())
    k = int(np.argmax(amps))
    k0, k1 = max(k - 1, 0), min(k + 1, oms.size - 1)
    start = states[k0 - 1] if k0 > 0 else None
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a_, b_ = oms[k0], oms[k1]
    cache = {}

    def at(om):
        if om not in cache:
            cache[om] = settle(shape, kappa, q, om, start)[0]
        return cache[om]

    c_, d_ = b_ - ratio * (b_ - a_), a_ + ratio * (b_ - a_)
    for _ in range(golden):
        if at(c_) > at(d_):
            b_, d_ = d_, c_
            c_ = b_ - ratio * (b_ - a_)
        else:
            a_, c_ = c_, d_
            d_ = a_ + ratio * (b_ - a_)
    best = max([(amps[k], oms[k]), *((v, om) for om, v in cache.items())])
    return best[0], best[1]
