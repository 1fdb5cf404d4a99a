"""The elastic (Jenkins) contact in two dimensions under a sampled force: the contact force a vector in the unit disc.

Nondimensional as :mod:`benchfit.simulate.jenkins` (Eq. 2 with the slider behind a tangential spring
kappa = kt / k1): with the relative displacement w = r1 - r2 of the inner conductor (u, v) and the tube
(y, x), and the slider z, the contact force is f = kappa (w - z) with |f| <= 1 (units of phi_d mu N).

- **Elastic stick** (|f| < 1, or |f| = 1 unloading): the slider holds, f' = kappa w'. The system is linear.
- **Slip** (|f| = 1 and f . w' > 0): the slider moves along f just fast enough to keep |f| = 1, so
  f' = kappa (w' - (f . w') f): f turns on the unit circle. Unlike the rigid contact nothing is singular at
  zero relative velocity: the contact spring carries the force through it.
- Events: |f|^2 reaches 1 while loading (stick -> slip), f . w' falls to 0 (slip -> stick), each located
  by bisection on the step length to 1e-12 of a sample interval.

Both pieces are integrated by the Dormand-Prince 5(4) pair at ``rtol`` (default 1e-10), steps ending on
the sample boundaries (the force is linear between samples); in slip f is put back on the unit circle
after each step (its drift is the step's error). The state is (u, v, y, x, u', v', y', x', fu, fv).

Checked (tests/test_jenkins.py): a force along one line gives the 1D Jenkins steady state of
:func:`benchfit.simulate.jenkins_steady.steady_state`; a sampled circular drive keeps the closed-form
elastic circle of :func:`benchfit.simulate.twod.circular_steady_state`; a stiff contact tends to the rigid
2D solver; the energy balances (the force's work = viscous + slider dissipation + stored energy).
"""

import math
import os
from dataclasses import dataclass

import numpy as np

from benchfit.errors import InputError
from benchfit.model.validation import check_params
from benchfit.simulate import kernel_ready
from benchfit.simulate.forced import _njit, numba

RTOL = 1e-10
MAX_STEPS_PER_SAMPLE = 100_000


@dataclass(frozen=True)
class ElasticResponse2D:
    """The response to a sampled 2D force with an elastic contact."""

    u: np.ndarray
    v: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    fu: np.ndarray  # the contact force (units of phi_d mu N) at every sample
    fv: np.ndarray
    slip_time: np.ndarray  # time the slider moved within each sample interval (units of 1/omega_1)
    slider_work: float  # energy the slider dissipated over the record, integral of f . z'
    dt: float
    n_events: int
    n_steps: int

    @property
    def slip_fraction(self):
        return float(np.sum(self.slip_time) / (self.dt * max(self.slip_time.size - 1, 1)))


@_njit
def _rhs(t, z, F0, Fs, xi1, c2, p, eps, kappa, slipping, out):
    Fu = F0[0] + Fs[0] * t
    Fv = F0[1] + Fs[1] * t
    fu, fv = z[8], z[9]
    out[0], out[1], out[2], out[3] = z[4], z[5], z[6], z[7]
    out[4] = Fu - 2.0 * xi1 * z[4] - z[0] - fu
    out[5] = Fv - 2.0 * xi1 * z[5] - z[1] - fv
    out[6] = (fu - c2 * z[6] - p * z[2]) / eps
    out[7] = (fv - c2 * z[7] - p * z[3]) / eps
    wu = z[4] - z[6]
    wv = z[5] - z[7]
    if slipping:
        n2 = fu * fu + fv * fv
        lam = (fu * wu + fv * wv) / n2
        out[8] = kappa * (wu - lam * fu)
        out[9] = kappa * (wv - lam * fv)
    else:
        out[8] = kappa * wu
        out[9] = kappa * wv


@_njit
def _step(z, h, k, tmp, y_new, F0, Fs, xi1, c2, p, eps, kappa, slipping, scale, rtol):
    """One Dormand-Prince 5(4) step from z (k[0] = its derivative): y_new and the error norm."""
    n = 10
    for i in range(n):
        tmp[i] = z[i] + h * (0.2 * k[0, i])
    _rhs(0.2 * h, tmp, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[1])
    for i in range(n):
        tmp[i] = z[i] + h * (3.0 / 40.0 * k[0, i] + 9.0 / 40.0 * k[1, i])
    _rhs(0.3 * h, tmp, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[2])
    for i in range(n):
        tmp[i] = z[i] + h * (44.0 / 45.0 * k[0, i] - 56.0 / 15.0 * k[1, i] + 32.0 / 9.0 * k[2, i])
    _rhs(0.8 * h, tmp, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[3])
    for i in range(n):
        tmp[i] = z[i] + h * (19372.0 / 6561.0 * k[0, i] - 25360.0 / 2187.0 * k[1, i] + 64448.0 / 6561.0 * k[2, i]
                             - 212.0 / 729.0 * k[3, i])
    _rhs(8.0 / 9.0 * h, tmp, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[4])
    for i in range(n):
        tmp[i] = z[i] + h * (9017.0 / 3168.0 * k[0, i] - 355.0 / 33.0 * k[1, i] + 46732.0 / 5247.0 * k[2, i]
                             + 49.0 / 176.0 * k[3, i] - 5103.0 / 18656.0 * k[4, i])
    _rhs(h, tmp, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[5])
    for i in range(n):
        y_new[i] = z[i] + h * (35.0 / 384.0 * k[0, i] + 500.0 / 1113.0 * k[2, i] + 125.0 / 192.0 * k[3, i]
                               - 2187.0 / 6784.0 * k[4, i] + 11.0 / 84.0 * k[5, i])
    _rhs(h, y_new, F0, Fs, xi1, c2, p, eps, kappa, slipping, k[6])
    err = 0.0
    for i in range(n):
        e = h * (71.0 / 57600.0 * k[0, i] - 71.0 / 16695.0 * k[2, i] + 71.0 / 1920.0 * k[3, i]
                 - 17253.0 / 339200.0 * k[4, i] + 22.0 / 525.0 * k[5, i] - 1.0 / 40.0 * k[6, i])
        sc = rtol * (scale + max(abs(z[i]), abs(y_new[i])))
        err = max(err, abs(e) / sc)
    return err


@_njit
def _event(y, slipping):
    """The event function: |f|^2 - 1 in stick (crosses upward), f . w' in slip (crosses downward)."""
    if slipping:
        return y[8] * (y[4] - y[6]) + y[9] * (y[5] - y[7])
    return y[8] * y[8] + y[9] * y[9] - 1.0


@_njit
def _kernel(F, dt, x0, slipping0, prm, u_out, v_out, du_out, dv_out, fu_out, fv_out, slip_out, counts, work):
    xi1, c2, p, eps, kappa, rtol = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    z = x0.copy()
    slipping = slipping0
    nS = F.shape[0]
    k_st = np.zeros((7, 10))
    k_ev = np.zeros((7, 10))
    y_new = np.zeros(10)
    y_ev = np.zeros(10)
    tmp = np.zeros(10)
    F0 = np.zeros(2)
    Fs = np.zeros(2)
    scale = 1e-12
    for i in range(nS):
        scale = max(scale, abs(F[i, 0]), abs(F[i, 1]))
    n_events = 0
    n_steps = 0
    h_try = dt
    slider = 0.0
    for k in range(nS):
        u_out[k] = z[0]
        v_out[k] = z[1]
        du_out[k] = z[4]
        dv_out[k] = z[5]
        fu_out[k] = z[8]
        fv_out[k] = z[9]
        slip_out[k] = 0.0
        if k == nS - 1:
            break
        Fs[0] = (F[k + 1, 0] - F[k, 0]) / dt
        Fs[1] = (F[k + 1, 1] - F[k, 1]) / dt
        tau = 0.0
        guard = 0
        while tau < dt * (1.0 - 1e-14):
            guard += 1
            if guard > MAX_STEPS_PER_SAMPLE:
                return -1
            F0[0] = F[k, 0] + Fs[0] * tau
            F0[1] = F[k, 1] + Fs[1] * tau
            h = dt - tau
            hs = min(h, h_try)
            _rhs(0.0, z, F0, Fs, xi1, c2, p, eps, kappa, slipping, k_st[0])
            err = _step(z, hs, k_st, tmp, y_new, F0, Fs, xi1, c2, p, eps, kappa, slipping, scale, rtol)
            if err > 1.0:
                h_try = hs * max(0.1, 0.9 * err ** -0.2)
                continue
            g0 = _event(z, slipping)
            g1 = _event(y_new, slipping)
            hit = (g1 < 0.0) if slipping else (g1 > 0.0)
            step = hs
            if hit:
                # the event inside the step: bisection on the step length (each trial a step from z)
                lo, hi = 0.0, hs
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    for i in range(10):
                        k_ev[0, i] = k_st[0, i]
                    _step(z, mid, k_ev, tmp, y_ev, F0, Fs, xi1, c2, p, eps, kappa, slipping, scale, rtol)
                    gm = _event(y_ev, slipping)
                    if (gm < 0.0) if slipping else (gm > 0.0):
                        hi = mid
                    else:
                        lo = mid
                    if hi - lo <= 1e-12 * dt:
                        break
                step = hi
                for i in range(10):
                    k_ev[0, i] = k_st[0, i]
                _step(z, step, k_ev, tmp, y_new, F0, Fs, xi1, c2, p, eps, kappa, slipping, scale, rtol)
            if slipping:
                # the slider's dissipation over the step, f . z' = f . w' (trapezoid), then f back on the circle
                slider += 0.5 * step * (max(g0, 0.0) + max(_event(y_new, slipping), 0.0))
                slip_out[k] += step
            for i in range(10):
                z[i] = y_new[i]
                scale = max(scale, abs(z[i]))
            if slipping:
                n = math.hypot(z[8], z[9])
                z[8] /= n
                z[9] /= n
            tau += step
            n_steps += 1
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
            h_try = max(step * fac, 1e-14 * dt) if not hit else max(hs, 1e-6 * dt)
            if hit:
                n_events += 1
                if slipping:
                    slipping = False
                else:
                    n = math.hypot(z[8], z[9])
                    z[8] /= n
                    z[9] /= n
                    slipping = True
    counts[0] = n_events
    counts[1] = n_steps
    work[0] = slider
    return 0


def needs_compiling():
    from benchfit.simulate.fast import kernel_needs_compiling

    return numba is not None and kernel_needs_compiling(_kernel)


def simulate_elastic_2d(eps, p, xi1, xi2, kappa_contact, force, dt, *, x0=None, compiled=None, rtol=RTOL):
    """The response of Eq. (11) with an elastic contact of stiffness ``kappa_contact`` (kt / k1) to the sampled
    force ``force`` (n, 2), the (u, v) components in units of phi_d mu N, every ``dt`` in 1/omega_1, linear
    between samples. ``x0`` = (u, v, y, x, u', v', y', x', fu, fv) (default at rest, no contact force)."""
    check_params(eps, p, xi1, xi2)
    kernel_ready.ready("elastic2d")  # the first run: compiled by a second process (compile_ahead)
    if not (kappa_contact > 0 and math.isfinite(kappa_contact)):
        raise InputError(f"kappa_contact must be a finite number > 0, got {kappa_contact}")
    if not (0 < rtol < 1e-3):
        raise InputError(f"rtol must be in (0, 1e-3), got {rtol}")
    F = np.ascontiguousarray(force, dtype=float)
    if F.ndim != 2 or F.shape[1] != 2 or F.shape[0] < 2 or not np.all(np.isfinite(F)):
        raise InputError("the 2D force must be an (n, 2) array of at least 2 finite samples")
    if not (dt > 0 and math.isfinite(dt)):
        raise InputError(f"dt must be > 0, got {dt}")
    z = np.zeros(10) if x0 is None else np.array(x0, dtype=float)
    if z.shape != (10,) or not np.all(np.isfinite(z)):
        raise InputError("x0 must be 10 finite numbers (u, v, y, x, u', v', y', x', fu, fv)")
    fn = math.hypot(z[8], z[9])
    if fn > 1.0 + 1e-9:
        raise InputError(f"the contact force of x0 is {fn:.6g} of mu N: it must be within 1")
    loading = z[8] * (z[4] - z[6]) + z[9] * (z[5] - z[7])
    slipping = fn >= 1.0 - 1e-12 and loading > 0
    if slipping:
        z[8:10] /= fn
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    n = F.shape[0]
    u, v, du, dv, fu, fv, slip = (np.empty(n) for _ in range(7))
    counts = np.zeros(2, np.int64)
    work = np.zeros(1)
    prm = np.array([xi1, c2, p, eps, float(kappa_contact), rtol])
    use_compiled = compiled if compiled is not None else (numba is not None and
                                                          os.environ.get("BENCHFIT_PURE_PYTHON") != "1")
    kernel = _kernel if use_compiled else getattr(_kernel, "py_func", _kernel)
    rc = kernel(F, float(dt), z, slipping, prm, u, v, du, dv, fu, fv, slip, counts, work)
    if rc < 0:
        raise InputError(f"more than {MAX_STEPS_PER_SAMPLE} steps within one sample interval: the force is "
                         "sampled too coarsely for the motion")
    return ElasticResponse2D(u=u, v=v, du=du, dv=dv, fu=fu, fv=fv, slip_time=slip, slider_work=float(work[0]),
                             dt=float(dt), n_events=int(counts[0]), n_steps=int(counts[1]))
