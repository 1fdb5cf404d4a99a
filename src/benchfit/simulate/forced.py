"""Exact 1D stick-slip under a sampled force (Eq. 2 with an arbitrary drive instead of q cos Omega t).

Between samples the force is linear in time (first-order hold), so each piece of the motion
(stick, slip +1, slip -1; :mod:`benchfit.simulate.pieces`) is still a linear system with a
polynomial input and the closed-form solution

    x(t) = c0 + c1 t + V exp(Lambda t) V^-1 (x(0) - c0),   c1 = -A^-1 b_F F',  c0 = A^-1 (c1 - b_F F(0) - b0),

with the same eigen-decomposition (Lambda, V) as the harmonic pieces. The event functions (the
relative velocity in slip, the friction the stuck damper must transmit in stick) are therefore a
constant, a linear term and a few exponentials in t, and the events are found on them exactly:
each sample interval is checked at sub-points and at every extremum of the event function between
them (found on its derivative, also closed form), and a crossing is refined to 1e-13. Nothing is
regularised. Units are those of Eq. (1): time in 1/omega_1, the force in units of phi_d mu N (the
drive q of the harmonic case).

The loop is compiled with numba; the same function runs uncompiled as the readable reference
(``BENCHFIT_PURE_PYTHON=1``, or :func:`simulate_forced` with ``compiled=False``).
"""

import math
import os
from dataclasses import dataclass

import numpy as np

from benchfit.errors import InputError
from benchfit.model.validation import check_params
from benchfit.simulate import kernel_ready

try:
    import numba
except ImportError:  # pragma: no cover
    numba = None

if numba is not None:
    from benchfit.simulate import kernel_cache

    kernel_cache.configure(numba)  # before the kernels are decorated: a cache folder per version of the sources

STICK, SLIP_UP, SLIP_DOWN = 0, 1, 2
#: sub-points per sample interval at which the event functions are checked (plus their extrema between)
SUB = 2


def _njit(f):
    if numba is None:
        return f
    return numba.njit(cache=True, nogil=True)(f)


@dataclass(frozen=True)
class ForcedResponse:
    """The response to a sampled force: u and u' at every sample, and where the damper slipped."""

    u: np.ndarray
    du: np.ndarray
    y: np.ndarray
    slip_time: np.ndarray  # time spent slipping within each sample interval (units of 1/omega_1)
    dt: float
    n_events: int

    @property
    def slip_fraction(self):
        # the last sample ends the record: there is no interval after it
        return float(np.sum(self.slip_time) / (self.dt * max(self.slip_time.size - 1, 1)))


def _pieces(eps, p, xi1, xi2):
    """Per mode (stick, slip +1, slip -1): eigenvalues, eigenvectors, A^-1, b_F and b0 (padded to 4)."""
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    m = 1.0 + eps
    zeta = xi1 + xi2 * math.sqrt(eps * p)
    lam = np.zeros((3, 4), complex)
    V = np.zeros((3, 4, 4), complex)
    Vi = np.zeros((3, 4, 4), complex)
    Ai = np.zeros((3, 4, 4))
    bF = np.zeros((3, 4))
    b0 = np.zeros((3, 4))
    # stick, in (u, u') with the offset d = u - y frozen: b0 is per unit d
    A2 = np.array([[0.0, 1.0], [-(1 + p) / m, -2 * zeta / m]])
    w, v = np.linalg.eig(A2)
    lam[0, :2], V[0, :2, :2], Vi[0, :2, :2] = w, v, np.linalg.inv(v)
    Ai[0, :2, :2] = np.linalg.inv(A2)
    bF[0, :2] = [0.0, 1.0 / m]
    b0[0, :2] = [0.0, p / m]
    for k, s in ((1, 1.0), (2, -1.0)):
        A = np.array([[0, 1, 0, 0], [-1, -2 * xi1, 0, 0], [0, 0, 0, 1], [0, 0, -p / eps, -c2 / eps]], float)
        w, v = np.linalg.eig(A)
        lam[k], V[k], Vi[k] = w, v, np.linalg.inv(v)
        Ai[k] = np.linalg.inv(A)
        bF[k] = [0.0, 1.0, 0.0, 0.0]
        b0[k] = [0.0, -s, 0.0, s / eps]
    # the friction the stuck damper transmits: f = fu . (u, u') + f_d d + f_F F (Eq. 2 in stick)
    k_v = c2 - 2 * zeta * eps / m
    fu = np.array([(p - eps) / m, k_v])
    return lam, V, Vi, Ai, bF, b0, fu, -p / m, eps / m


@_njit
def _coeffs(mode, x, d, F0, Fs, Ai, bF, b0, Vi, e, eF, e00, out_z, out_c0, out_c1):
    """Closed-form pieces from state x at the start: c0, c1, modal z, and the event function's
    constant and slope terms (returned); e (4,) weights the state, eF the force, e00 a constant."""
    n = 2 if mode == 0 else 4
    for i in range(4):
        out_c0[i] = 0.0
        out_c1[i] = 0.0
    # c1 = -A^-1 bF Fs ; c0 = A^-1 (c1 - bF F0 - b0)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= Ai[mode, i, j] * bF[mode, j] * Fs
        out_c1[i] = acc
    for i in range(n):
        acc = 0.0
        for j in range(n):
            b0j = b0[mode, j] * (d if mode == 0 else 1.0)
            acc += Ai[mode, i, j] * (out_c1[j] - bF[mode, j] * F0 - b0j)
        out_c0[i] = acc
    for i in range(n):
        acc = 0.0 + 0.0j
        for j in range(n):
            acc += Vi[mode, i, j] * (x[j] - out_c0[j])
        out_z[i] = acc
    g0 = e00 + eF * F0
    g1 = eF * Fs
    for i in range(n):
        g0 += e[i] * out_c0[i]
        g1 += e[i] * out_c1[i]
    return g0, g1


@_njit
def _g(h, g0, g1, a, lam, n, deriv):
    """The event function (deriv=0) or its derivative (deriv=1) at h: g0 + g1 h + Re sum a_k exp(lam_k h)."""
    val = g1 if deriv else g0 + g1 * h
    for k in range(n):
        t = a[k] * np.exp(lam[k] * h)
        if deriv:
            t = t * lam[k]
        val += t.real
    return val


@_njit
def _g_pre_both(h, g0, g1, a, lam, n, E):
    """Value and derivative of the event function at h, with exp(lam_k h) given, in one pass."""
    val = g0 + g1 * h
    der = g1
    for k in range(n):
        t = a[k] * E[k]
        val += t.real
        der += (t * lam[k]).real
    return val, der


@_njit
def _hit(val, mode):
    """The event condition: |f| >= 1 in stick; the relative velocity reaching 0 (or reversing) in slip."""
    if mode == 0:
        return abs(val) >= 1.0
    if mode == 1:
        return val <= 0.0
    return val >= 0.0


@_njit
def _root(lo, hi, g0, g1, a, lam, n, target):
    """Bisection-safeguarded secant for g = target on [lo, hi] (a bracket)."""
    flo = _g(lo, g0, g1, a, lam, n, 0) - target
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        fm = _g(mid, g0, g1, a, lam, n, 0) - target
        if (fm < 0.0) == (flo < 0.0):
            lo, flo = mid, fm
        else:
            hi = mid
        if hi - lo <= 1e-13 * (1.0 + abs(hi)):
            break
    return hi


@_njit
def _first_event(h, g0, g1, a, lam, n, mode, skip_start, E, full):
    """The first time in (0, h] where the event condition holds (-1.0 if none), with the threshold it met.
    ``full``: h is the whole sample interval, whose sub-point exponentials are ``E`` (SUB + 1, 4)."""
    prev_t = 0.0
    prev_d = g1
    for k in range(n):
        prev_d += (a[k] * lam[k]).real
    if skip_start:
        # a slip that just began: the relative velocity starts at 0 (to rounding) and grows like t^2, so the
        # search starts a hair later (a slip shorter than 1e-5 of a sample interval is not resolved)
        prev_t = 1e-5 * h
        prev_d = _g(prev_t, g0, g1, a, lam, n, 1)
    for j in range(1, SUB + 1):
        t = h * j / SUB
        if full:
            v, dv = _g_pre_both(t, g0, g1, a, lam, n, E[j])
        else:
            v = _g(t, g0, g1, a, lam, n, 0)
            dv = _g(t, g0, g1, a, lam, n, 1)
        cand_t, cand_v = t, v
        if (prev_d > 0.0) != (dv > 0.0):
            # an extremum between: find it on the derivative and test it too
            lo, hi, dlo = prev_t, t, prev_d
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                dm = _g(mid, g0, g1, a, lam, n, 1)
                if (dm > 0.0) == (dlo > 0.0):
                    lo, dlo = mid, dm
                else:
                    hi = mid
                if hi - lo <= 1e-12 * (1.0 + hi):
                    break
            ve = _g(0.5 * (lo + hi), g0, g1, a, lam, n, 0)
            if _hit(ve, mode):
                cand_t, cand_v = 0.5 * (lo + hi), ve
        if _hit(cand_v, mode):
            if mode == 0:
                target = 1.0 if cand_v > 0 else -1.0
            else:
                target = 0.0
            return _root(prev_t, cand_t, g0, g1, a, lam, n, target), target
        prev_t, prev_d = t, dv
    return -1.0, 0.0


@_njit
def _state(h, mode, z, c0, c1, lam, V, out, E, full):
    n = 2 if mode == 0 else 4
    for i in range(n):
        acc = 0.0 + 0.0j
        for k in range(n):
            ek = E[SUB, k] if full else np.exp(lam[mode, k] * h)
            acc += V[mode, i, k] * z[k] * ek
        out[i] = c0[i] + c1[i] * h + acc.real


@_njit
def _stick_bound(h, g0, g1, a, lam):
    """An upper bound of |f| on [0, h] in stick: |f(0) + f'(0) t| is largest at an end, and the rest is at most
    h^2/2 max|f''| with |f''| <= sum |a_k| |lam_k|^2 (the stuck modes decay: |exp(lam t)| <= 1)."""
    f0, d0, m2 = g0, g1, 0.0
    for k in range(2):
        f0 += a[k].real
        d0 += (a[k] * lam[k]).real
        m2 += abs(a[k]) * abs(lam[k]) ** 2
    return max(abs(f0), abs(f0 + d0 * h)) + 0.5 * h * h * m2


@_njit
def _kernel(F, dt, x0, mode0, lam, V, Vi, Ai, bF, b0, fu, f_d, f_F, u_out, du_out, y_out, slip_out):
    x = x0.copy()
    mode = mode0
    d = x[0] - x[2]
    z = np.zeros(4, np.complex128)
    a = np.zeros(4, np.complex128)
    c0 = np.zeros(4)
    c1 = np.zeros(4)
    xs = np.zeros(4)
    e = np.zeros(4)
    n_events = 0
    skip = False
    nS = F.size
    # exp(lam h) at the sub-points of a whole sample interval, per mode: the common case needs no other
    E = np.empty((3, SUB + 1, 4), np.complex128)
    for m in range(3):
        for j in range(SUB + 1):
            for kk in range(4):
                E[m, j, kk] = np.exp(lam[m, kk] * (dt * j / SUB))
    for k in range(nS):
        u_out[k] = x[0]
        du_out[k] = x[1]
        y_out[k] = x[0] - d if mode == 0 else x[2]
        slip_out[k] = 0.0
        if k == nS - 1:
            break
        Fs = (F[k + 1] - F[k]) / dt
        tau = 0.0
        guard = 0
        while tau < dt:
            guard += 1
            if guard > 10000:
                return -1
            h = dt - tau
            F0 = F[k] + Fs * tau
            if mode == 0:
                # stick: (u, u') with the offset frozen; the event function is the transmitted friction
                e[0], e[1], e[2], e[3] = fu[0], fu[1], 0.0, 0.0
                xs[0], xs[1] = x[0], x[1]
                g0, g1 = _coeffs(0, xs, d, F0, Fs, Ai, bF, b0, Vi, e, f_F, f_d * d, z, c0, c1)
                n = 2
            else:
                e[0], e[1], e[2], e[3] = 0.0, 1.0, 0.0, -1.0  # relative velocity u' - y'
                g0, g1 = _coeffs(mode, x, 0.0, F0, Fs, Ai, bF, b0, Vi, e, 0.0, 0.0, z, c0, c1)
                n = 4
            for i in range(4):
                acc = 0.0 + 0.0j
                for j in range(n):
                    acc += e[j] * V[mode, j, i]
                a[i] = acc * z[i] if i < n else 0.0
            full = tau == 0.0
            if mode == 0 and _stick_bound(h, g0, g1, a, lam[0]) < 1.0:
                # the friction cannot reach 1 in this piece: no search
                t_ev, target = -1.0, 0.0
            else:
                t_ev, target = _first_event(h, g0, g1, a, lam[mode], n, mode, skip and mode != 0, E[mode], full)
            skip = False
            step = h if t_ev < 0.0 else t_ev
            _state(step, mode, z, c0, c1, lam, V, xs, E[mode], full and t_ev < 0.0)
            if mode == 0:
                x[0], x[1] = xs[0], xs[1]
                x[2], x[3] = xs[0] - d, xs[1]
            else:
                for i in range(4):
                    x[i] = xs[i]
                slip_out[k] += step
            tau += step
            if t_ev < 0.0:
                break
            n_events += 1
            if mode == 0:
                mode = 1 if target > 0 else 2
                skip = True
            else:
                # the relative velocity is zero: stuck if the friction it needs is within 1, else slip back
                x[3] = x[1]
                d = x[0] - x[2]
                Fn = F[k] + Fs * tau
                f = fu[0] * x[0] + fu[1] * x[1] + f_d * d + f_F * Fn
                if abs(f) <= 1.0:
                    mode = 0
                else:
                    mode = 1 if f > 0 else 2
                    skip = True
        if mode == 0:
            d = x[0] - x[2]
    return n_events


def needs_compiling():
    """True when the forced kernel is compiled neither in this process nor in numba's on-disk cache."""
    from benchfit.simulate.fast import kernel_needs_compiling

    return numba is not None and kernel_needs_compiling(_kernel)


def simulate_forced(eps, p, xi1, xi2, force, dt, *, x0=None, compiled=None):
    """Exact response of Eq. (2) to the sampled force ``force`` (units of phi_d mu N, every ``dt`` in 1/omega_1),
    linear between samples, from ``x0`` = (u, u', y, y') (default at rest, stuck)."""
    check_params(eps, p, xi1, xi2)
    kernel_ready.ready("forced")  # the first run: compiled by a second process (compile_ahead)
    F = np.ascontiguousarray(force, dtype=float)
    if F.ndim != 1 or F.size < 2 or not np.all(np.isfinite(F)):
        raise InputError("the force must be a 1D array of at least 2 finite samples")
    if not (dt > 0 and math.isfinite(dt)):
        raise InputError(f"dt must be > 0, got {dt}")
    x = np.zeros(4) if x0 is None else np.array(x0, dtype=float)
    lam, V, Vi, Ai, bF, b0, fu, f_d, f_F = _pieces(eps, p, xi1, xi2)
    rel = x[1] - x[3]
    if rel > 0:
        mode = SLIP_UP
    elif rel < 0:
        mode = SLIP_DOWN
    else:
        f = fu[0] * x[0] + fu[1] * x[1] + f_d * (x[0] - x[2]) + f_F * F[0]
        mode = STICK if abs(f) <= 1 else (SLIP_UP if f > 0 else SLIP_DOWN)
    u, du, y, slip = (np.empty(F.size) for _ in range(4))
    use_compiled = compiled if compiled is not None else (numba is not None and
                                                          os.environ.get("BENCHFIT_PURE_PYTHON") != "1")
    kernel = _kernel if use_compiled else getattr(_kernel, "py_func", _kernel)
    n = kernel(F, float(dt), x, mode, lam, V, Vi, Ai, bF, b0, fu, f_d, f_F, u, du, y, slip)
    if n < 0:
        raise InputError("more than 10000 stick-slip events within one sample interval: the force is "
                         "sampled too coarsely for the motion")
    return ForcedResponse(u=u, du=du, y=y, slip_time=slip, dt=float(dt), n_events=int(n))
