"""Stick-slip in two dimensions under a sampled force: vector Coulomb friction (Eq. 11 with two arbitrary drives).

The inner conductor r1 = (u, v) and the reinforcing tube r2 = (y, x) move in the plane; the friction
between them is a vector of modulus 1 (units of phi_d mu N, Eq. 14) along the relative velocity while
they slip, and whatever keeps them together (within the unit disc) while they stick. The force is
linear in time between samples (first-order hold), in both components. Time in 1/omega_1.

- **Stick** is linear, and the same in each direction (Eq. 2's stuck piece with the offset r1 - r2
  frozen): each component is the closed form of :mod:`benchfit.simulate.forced`, exactly. The event
  is |f|^2 = 1 on the two closed-form components, found at sub-points and at every extremum of |f|^2
  between them (on its derivative), refined by bisection to 1e-13; a piece whose bound on |f| stays
  below 1 needs no search.
- **Slip** is nonlinear (the slip direction turns with the relative velocity): an embedded Runge-Kutta
  pair of order 5(4) (Dormand-Prince) with local error control (``rtol``, default 1e-9 of the motion's
  scale), every step ending on the sample boundaries where the force's slope changes. No regularisation.
- **Near zero relative velocity** the direction is stiff: with s the relative speed and g the friction
  that would keep the masses together, the direction w obeys s w' = (1 + 1/eps)(g - (g.w) w), relaxing
  onto g at the rate (1 + 1/eps)|g|/s. Below ``slaved_below`` (default 1e-2) of the velocity scale, and
  while the lag below is under 1e-2 rad, the direction is taken on that slow manifold to first order:
  g's direction lagging by theta = s (rate of turn of g) / ((1 + 1/eps)|g|) (error O(theta^2)). Otherwise
  the exact direction.
- **Slip -> stick** when |relative velocity| itself reaches 0 (not its square, whose root is double):
  while it falls, steps stop short of the linear estimate of the zero (0.9 of it), so no stage crosses
  the kink; below 1e-10 of the velocity scale the rest is one Taylor step. Then the damper sticks if the
  friction needed is within 1, else it slips on along it. **Stick -> slip** starts along the friction
  that reached 1 (the relative velocity grows like tau^2 from 0, on the slow manifold).

Checked (tests/test_forced2d.py): a force along one line gives the exact 1D solver's motion (1e-7); a weak
force, two independent stuck responses; a sampled circular drive, the closed-form circle; an elliptical
drive, the adaptive DOP853 reference of :mod:`benchfit.simulate.twod`; the defaults against rtol 1e-12 with
the exact direction down to 1e-5 (convergence); the energy balance of white-noise forcing.
"""

import math
import os
from dataclasses import dataclass

import numpy as np

from benchfit.errors import InputError
from benchfit.model.validation import check_params
from benchfit.simulate import kernel_ready
from benchfit.simulate.forced import SUB, _coeffs, _g, _njit, _pieces, numba

FRICTION_LAW = ("vector Coulomb: stick in closed form, slip by Dormand-Prince 5(4) at 1e-9, the direction on its slow "
                "manifold near zero relative velocity (no regularisation)")
RTOL = 1e-9
#: below this share of the velocity scale, |relative velocity| counts as zero (the stop is reached)
STOP_TOL = 1e-10
#: below this share of the velocity scale the slip direction is the friction needed (see the module docstring)
S_SLAVED = 1e-2
#: ... while the slaved direction's lag behind the friction needed stays below this (rad; its error ~ its square)
THETA_MAX = 1e-2
MAX_STEPS_PER_SAMPLE = 100_000


@dataclass(frozen=True)
class ForcedResponse2D:
    """The response to a sampled 2D force: the inner conductor (u, v) at every sample, and the slipping time."""

    u: np.ndarray
    v: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    slip_time: np.ndarray  # time spent slipping within each sample interval (units of 1/omega_1)
    dt: float
    n_events: int
    n_steps: int  # Runge-Kutta steps taken in slip
    n_rejected: int = 0  # steps refused (error, or across the zero of the relative velocity)
    n_slaved: int = 0  # of the steps, those with the direction on its slow manifold
    friction_law: str = FRICTION_LAW

    @property
    def slip_fraction(self):
        # the last sample ends the record: there is no interval after it
        return float(np.sum(self.slip_time) / (self.dt * max(self.slip_time.size - 1, 1)))

    @property
    def radius(self):
        return np.hypot(self.u - self.u.mean(), self.v - self.v.mean())


@_njit
def _needed(z, Fu, Fv, xi1, c2, p, eps):
    """The friction that would keep the masses moving together from this state (the relative acceleration is
    (1 + 1/eps) (needed - f) for a friction f): per component (F - 2 xi1 r1' - r1 + (c2 r2' + p r2)/eps) eps/(1+eps)."""
    k = eps / (1.0 + eps)
    gu = (Fu - 2.0 * xi1 * z[4] - z[0] + (c2 * z[6] + p * z[2]) / eps) * k
    gv = (Fv - 2.0 * xi1 * z[5] - z[1] + (c2 * z[7] + p * z[3]) / eps) * k
    return gu, gv


@_njit
def _slaved_direction(z, t, F0, Fs, xi1, c2, p, eps):
    """The slip direction while the relative velocity is small (below S_SLAVED of its scale).

    With the relative velocity s w (|w| = 1), s w' = (1 + 1/eps) (g - (g.w) w) for the friction needed g:
    w relaxes onto g at the rate (1 + 1/eps)|g|/s, fast for small s, and then lags g's own turning by
    theta = s (d angle(g)/dt) / ((1 + 1/eps)|g|) (the slow manifold to first order; the neglected terms are
    O(theta^2)). Returned: that direction, g's modulus, and the lag."""
    Fu = F0[0] + Fs[0] * t
    Fv = F0[1] + Fs[1] * t
    gu, gv = _needed(z, Fu, Fv, xi1, c2, p, eps)
    gn = math.hypot(gu, gv)
    if gn == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    eu, ev = gu / gn, gv / gn
    # dg/dt with the friction along g (first order is all the lag needs)
    a1u = Fu - 2.0 * xi1 * z[4] - z[0] - eu
    a1v = Fv - 2.0 * xi1 * z[5] - z[1] - ev
    a2u = (eu - c2 * z[6] - p * z[2]) / eps
    a2v = (ev - c2 * z[7] - p * z[3]) / eps
    k = eps / (1.0 + eps)
    dgu = (Fs[0] - 2.0 * xi1 * a1u - z[4] + (c2 * a2u + p * z[6]) / eps) * k
    dgv = (Fs[1] - 2.0 * xi1 * a1v - z[5] + (c2 * a2v + p * z[7]) / eps) * k
    turn = (gu * dgv - gv * dgu) / (gn * gn)
    s = math.hypot(z[4] - z[6], z[5] - z[7])
    theta = s * turn / ((1.0 + 1.0 / eps) * gn)
    c, sn = math.cos(theta), math.sin(theta)
    # w lags g: rotated by -theta
    return c * eu + sn * ev, -sn * eu + c * ev, gn, theta


@_njit
def _rhs(t, z, F0, Fs, xi1, c2, p, eps, slaved, out):
    """Slip: z = (u, v, y, x, u', v', y', x'); the friction along the relative velocity, or (``slaved``) along
    :func:`_slaved_direction`."""
    Fu = F0[0] + Fs[0] * t
    Fv = F0[1] + Fs[1] * t
    fu, fv = 0.0, 0.0
    if slaved:
        fu, fv, _, _ = _slaved_direction(z, t, F0, Fs, xi1, c2, p, eps)
    else:
        ru = z[4] - z[6]
        rv = z[5] - z[7]
        n = math.hypot(ru, rv)
        if n > 0.0:
            fu, fv = ru / n, rv / n
    out[0], out[1], out[2], out[3] = z[4], z[5], z[6], z[7]
    out[4] = Fu - 2.0 * xi1 * z[4] - z[0] - fu
    out[5] = Fv - 2.0 * xi1 * z[5] - z[1] - fv
    out[6] = (fu - c2 * z[6] - p * z[2]) / eps
    out[7] = (fv - c2 * z[7] - p * z[3]) / eps


@_njit
def _align(z, eu, ev, eps):
    """Turn the relative velocity onto the unit vector (eu, ev), keeping the momentum r1' + eps r2' and the
    component along it (never below 0): the slaved slip. Returns that component."""
    sig = max((z[4] - z[6]) * eu + (z[5] - z[7]) * ev, 0.0)
    pu = z[4] + eps * z[6]
    pv = z[5] + eps * z[7]
    z[4] = (pu + eps * sig * eu) / (1.0 + eps)
    z[5] = (pv + eps * sig * ev) / (1.0 + eps)
    z[6] = z[4] - sig * eu
    z[7] = z[5] - sig * ev
    return sig


@_njit
def _G(h, gu0, gu1, au, gv0, gv1, av, lam, deriv):
    fu = _g(h, gu0, gu1, au, lam, 2, 0)
    fv = _g(h, gv0, gv1, av, lam, 2, 0)
    if deriv == 0:
        return fu * fu + fv * fv - 1.0
    return 2.0 * (fu * _g(h, gu0, gu1, au, lam, 2, 1) + fv * _g(h, gv0, gv1, av, lam, 2, 1))


@_njit
def _stick_bound(h, gu0, gu1, au, gv0, gv1, av, lam):
    """An upper bound of |f| on [0, h] in stick: |f(0) + f'(0) t| is largest at an end, and the rest is at most
    h^2/2 max|f''| with |f''| <= sum |a_k| |lam_k|^2 per component (the stuck modes decay: |exp(lam t)| <= 1)."""
    fu, fv, du, dv, mu, mv = gu0, gv0, gu1, gv1, 0.0, 0.0
    for k in range(2):
        fu += au[k].real
        fv += av[k].real
        du += (au[k] * lam[k]).real
        dv += (av[k] * lam[k]).real
        l2 = abs(lam[k]) ** 2
        mu += abs(au[k]) * l2
        mv += abs(av[k]) * l2
    end = math.hypot(fu + du * h, fv + dv * h)
    return max(math.hypot(fu, fv), end) + 0.5 * h * h * math.hypot(mu, mv)


@_njit
def _stick_event(h, gu0, gu1, au, gv0, gv1, av, lam):
    """The first time in (0, h] where |f| reaches 1 in stick (-1.0 if none)."""
    prev_t = 0.0
    prev_d = _G(0.0, gu0, gu1, au, gv0, gv1, av, lam, 1)
    for j in range(1, 2 * SUB + 1):
        t = h * j / (2 * SUB)
        v = _G(t, gu0, gu1, au, gv0, gv1, av, lam, 0)
        dv = _G(t, gu0, gu1, au, gv0, gv1, av, lam, 1)
        cand_t, cand_v = t, v
        if (prev_d > 0.0) != (dv > 0.0):
            lo, hi, dlo = prev_t, t, prev_d
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                dm = _G(mid, gu0, gu1, au, gv0, gv1, av, lam, 1)
                if (dm > 0.0) == (dlo > 0.0):
                    lo, dlo = mid, dm
                else:
                    hi = mid
                if hi - lo <= 1e-12 * (1.0 + hi):
                    break
            ve = _G(0.5 * (lo + hi), gu0, gu1, au, gv0, gv1, av, lam, 0)
            if ve >= 0.0:
                cand_t, cand_v = 0.5 * (lo + hi), ve
        if cand_v >= 0.0:
            lo, hi = prev_t, cand_t
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                if _G(mid, gu0, gu1, au, gv0, gv1, av, lam, 0) >= 0.0:
                    hi = mid
                else:
                    lo = mid
                if hi - lo <= 1e-13 * (1.0 + hi):
                    break
            return hi
        prev_t, prev_d = t, dv
    return -1.0


@_njit
def _stick_state(h, z, c0, c1, lam, V):
    """(u, u') of one stuck component at h from its modal amplitudes."""
    r = c0[0] + c1[0] * h
    w = c0[1] + c1[1] * h
    for k in range(2):
        ek = z[k] * np.exp(lam[0, k] * h)
        r += (V[0, 0, k] * ek).real
        w += (V[0, 1, k] * ek).real
    return r, w


@_njit
def _dp5_step(z, h, k, tmp, y_new, F0, Fs, xi1, c2, p, eps, slaved, scale, rtol):
    """One Dormand-Prince 5(4) step of the slip from z (its first stage k[0] given): y_new, and the error norm."""
    for i in range(8):
        tmp[i] = z[i] + h * (0.2 * k[0, i])
    _rhs(0.2 * h, tmp, F0, Fs, xi1, c2, p, eps, slaved, k[1])
    for i in range(8):
        tmp[i] = z[i] + h * (3.0 / 40.0 * k[0, i] + 9.0 / 40.0 * k[1, i])
    _rhs(0.3 * h, tmp, F0, Fs, xi1, c2, p, eps, slaved, k[2])
    for i in range(8):
        tmp[i] = z[i] + h * (44.0 / 45.0 * k[0, i] - 56.0 / 15.0 * k[1, i] + 32.0 / 9.0 * k[2, i])
    _rhs(0.8 * h, tmp, F0, Fs, xi1, c2, p, eps, slaved, k[3])
    for i in range(8):
        tmp[i] = z[i] + h * (19372.0 / 6561.0 * k[0, i] - 25360.0 / 2187.0 * k[1, i] + 64448.0 / 6561.0 * k[2, i]
                             - 212.0 / 729.0 * k[3, i])
    _rhs(8.0 / 9.0 * h, tmp, F0, Fs, xi1, c2, p, eps, slaved, k[4])
    for i in range(8):
        tmp[i] = z[i] + h * (9017.0 / 3168.0 * k[0, i] - 355.0 / 33.0 * k[1, i] + 46732.0 / 5247.0 * k[2, i]
                             + 49.0 / 176.0 * k[3, i] - 5103.0 / 18656.0 * k[4, i])
    _rhs(h, tmp, F0, Fs, xi1, c2, p, eps, slaved, k[5])
    for i in range(8):
        y_new[i] = z[i] + h * (35.0 / 384.0 * k[0, i] + 500.0 / 1113.0 * k[2, i] + 125.0 / 192.0 * k[3, i]
                               - 2187.0 / 6784.0 * k[4, i] + 11.0 / 84.0 * k[5, i])
    _rhs(h, y_new, F0, Fs, xi1, c2, p, eps, slaved, k[6])
    err = 0.0
    for i in range(8):
        e = h * (71.0 / 57600.0 * k[0, i] - 71.0 / 16695.0 * k[2, i] + 71.0 / 1920.0 * k[3, i]
                 - 17253.0 / 339200.0 * k[4, i] + 22.0 / 525.0 * k[5, i] - 1.0 / 40.0 * k[6, i])
        sc = rtol * (scale + max(abs(z[i]), abs(y_new[i])))
        err = max(err, abs(e) / sc)
    return err


@_njit
def _kernel(F, dt, x0, slipping0, prm, lam, V, Vi, Ai, bF, b0, fuc, f_d, f_F, u_out, v_out, du_out, dv_out, slip_out,
            counts):
    xi1, c2, p, eps = prm[0], prm[1], prm[2], prm[3]
    rtol, s_slaved, theta_max = prm[4], prm[5], prm[6]
    z = x0.copy()
    slipping = slipping0
    nS = F.shape[0]
    k_st = np.zeros((7, 8))
    y_new = np.zeros(8)
    tmp = np.zeros(8)
    F0 = np.zeros(2)
    Fs = np.zeros(2)
    e = np.zeros(4)
    zu = np.zeros(4, np.complex128)
    zv = np.zeros(4, np.complex128)
    au = np.zeros(4, np.complex128)
    av = np.zeros(4, np.complex128)
    c0u, c1u, c0v, c1v = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    xs = np.zeros(4)
    e[0], e[1] = fuc[0], fuc[1]
    # the motion's scale, for the error control: the largest force (a static response) or the start
    scale = 1e-12
    for i in range(nS):
        scale = max(scale, abs(F[i, 0]), abs(F[i, 1]))
    for i in range(8):
        scale = max(scale, abs(z[i]))
    kf = 1.0 + 1.0 / eps
    # the velocity scale of the motion (the largest conductor speed so far), for the stop and the slaved direction
    vmax = math.hypot(z[4], z[5])
    n_events = 0
    n_steps = 0
    # k_st[0] already holds the derivative at z (first-same-as-last after an accepted free step, or a refused one)
    have_k0 = False
    h_try = dt
    # the approach to a stop: the relative speed's curvature seen on the last step (|s - linear prediction| / h^2),
    # and the prediction of that step; -1 when not approaching
    curv = -1.0
    pred = -1.0
    for k in range(nS):
        u_out[k] = z[0]
        v_out[k] = z[1]
        du_out[k] = z[4]
        dv_out[k] = z[5]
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
            if not slipping:
                du, dv_ = z[0] - z[2], z[1] - z[3]
                xs[0], xs[1] = z[0], z[4]
                gu0, gu1 = _coeffs(0, xs, du, F0[0], Fs[0], Ai, bF, b0, Vi, e, f_F, f_d * du, zu, c0u, c1u)
                xs[0], xs[1] = z[1], z[5]
                gv0, gv1 = _coeffs(0, xs, dv_, F0[1], Fs[1], Ai, bF, b0, Vi, e, f_F, f_d * dv_, zv, c0v, c1v)
                for i in range(2):
                    wsum = e[0] * V[0, 0, i] + e[1] * V[0, 1, i]
                    au[i] = wsum * zu[i]
                    av[i] = wsum * zv[i]
                # |f| cannot reach 1 in this piece when a bound says so (the common case); else the search
                if _stick_bound(h, gu0, gu1, au, gv0, gv1, av, lam[0]) < 1.0:
                    t_ev = -1.0
                else:
                    t_ev = _stick_event(h, gu0, gu1, au, gv0, gv1, av, lam[0])
                step = h if t_ev < 0.0 else t_ev
                r, w = _stick_state(step, zu, c0u, c1u, lam, V)
                z[0], z[4] = r, w
                z[2], z[6] = r - du, w
                r, w = _stick_state(step, zv, c0v, c1v, lam, V)
                z[1], z[5] = r, w
                z[3], z[7] = r - dv_, w
                tau += step
                if t_ev >= 0.0:
                    n_events += 1
                    slipping = True
                    h_try = min(h_try, 1e-3 * dt)
                continue
            # slip: one Runge-Kutta step, short of the relative velocity's zero while it falls
            ru, rv = z[4] - z[6], z[5] - z[7]
            sr = math.hypot(ru, rv)
            vscale = 1e-12 + max(math.hypot(z[4], z[5]), vmax)
            slaved = sr < s_slaved * vscale or sr == 0.0
            gn, theta = 0.0, 0.0
            if slaved:
                eu, ev, gn, theta = _slaved_direction(z, 0.0, F0, Fs, xi1, c2, p, eps)
                if sr > 0.0 and (abs(theta) > theta_max or ru * eu + rv * ev <= 0.0):
                    # not on the slow manifold: the direction relaxes too slowly (a small friction needed), or the
                    # relative velocity opposes it (it falls to a reversal first): the exact ODE
                    slaved = False
                elif gn > 0.0:
                    sr = _align(z, eu, ev, eps)
                ru, rv = z[4] - z[6], z[5] - z[7]
            if slaved or not have_k0:
                _rhs(0.0, z, F0, Fs, xi1, c2, p, eps, slaved, k_st[0])
            have_k0 = False
            if slaved:
                ds = kf * (gn * math.cos(theta) - 1.0)
            else:
                ds = (ru * (k_st[0, 4] - k_st[0, 6]) + rv * (k_st[0, 5] - k_st[0, 7])) / sr
            hs = min(h, h_try)
            if ds < 0.0:
                t_zero = sr / (-ds)
                if sr <= STOP_TOL * vscale:
                    # the last hair to the zero, by one Taylor step (error ~ (1e-10)^2 of the scale)
                    hs = min(t_zero, h)
                    for i in range(8):
                        z[i] += hs * k_st[0, i]
                    slip_out[k] += hs
                    tau += hs
                    n_events += 1
                    curv = -1.0
                    # both at their common velocity; stuck if the friction needed is within 1, else slip on along it
                    pu = (z[4] + eps * z[6]) / (1.0 + eps)
                    pv = (z[5] + eps * z[7]) / (1.0 + eps)
                    z[4], z[6], z[5], z[7] = pu, pu, pv, pv
                    gu, gv = _needed(z, F[k, 0] + Fs[0] * tau, F[k, 1] + Fs[1] * tau, xi1, c2, p, eps)
                    if math.hypot(gu, gv) <= 1.0:
                        slipping = False
                    else:
                        n_events += 1
                        h_try = min(h_try, 1e-3 * dt)
                    continue
                # the step stops short of the linear estimate of the zero by what the curvature seen on the last
                # step would put beyond it twice over (0.9 .. 0.999 of it): the estimate's error shrinks like the
                # square of the distance, so a few steps reach STOP_TOL where a fixed 0.9 took ten
                frac = 0.9 if curv < 0.0 else min(0.999, max(0.9, 1.0 - 2.0 * curv * t_zero * t_zero / sr))
                if frac * t_zero < hs:
                    hs = frac * t_zero
                    pred = sr + ds * hs
                else:
                    pred = -1.0
            else:
                curv = -1.0
                pred = -1.0
            err = _dp5_step(z, hs, k_st, tmp, y_new, F0, Fs, xi1, c2, p, eps, slaved, scale, rtol)
            # a step across the zero of the relative velocity (it reversed) is refused
            nru, nrv = y_new[4] - y_new[6], y_new[5] - y_new[7]
            if slaved:
                g2u, g2v = _needed(y_new, F0[0] + Fs[0] * hs, F0[1] + Fs[1] * hs, xi1, c2, p, eps)
                crossed = ds < 0.0 and (nru * g2u + nrv * g2v) < 0.0
            else:
                crossed = (nru * ru + nrv * rv) < 0.0
            if err <= 1.0 and not crossed:
                if pred >= 0.0:
                    curv = abs(math.hypot(nru, nrv) - pred) / (hs * hs)
                    pred = -1.0
                for i in range(8):
                    z[i] = y_new[i]
                    scale = max(scale, abs(z[i]))
                vmax = max(vmax, math.hypot(z[4], z[5]))
                slip_out[k] += hs
                tau += hs
                n_steps += 1
                if slaved:
                    counts[3] += 1
                else:
                    # the last stage is the derivative at the new state (the force is continuous across samples)
                    for i in range(8):
                        k_st[0, i] = k_st[6, i]
                    have_k0 = True
                fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
                h_try = max(hs * fac, 1e-14 * dt)
            elif crossed and hs <= 1e-12 * dt:
                # a reversal through zero too close to resolve: taken as it is
                for i in range(8):
                    z[i] = y_new[i]
                slip_out[k] += hs
                tau += hs
                n_steps += 1
            else:
                counts[2] += 1
                have_k0 = not slaved
                h_try = hs * (0.5 if crossed else max(0.1, 0.9 * err ** -0.2))
        if not slipping:
            h_try = dt
    counts[0] = n_events
    counts[1] = n_steps
    return 0


def needs_compiling():
    """True when the 2D forced kernel is compiled neither in this process nor in numba's on-disk cache."""
    from benchfit.simulate.fast import kernel_needs_compiling

    return numba is not None and kernel_needs_compiling(_kernel)


def simulate_forced_2d(eps, p, xi1, xi2, force, dt, *, x0=None, compiled=None, rtol=RTOL, slaved_below=S_SLAVED):
    """The response of Eq. (11) to the sampled force ``force`` (n, 2): the (u, v) components in units of
    phi_d mu N, every ``dt`` in 1/omega_1, linear between samples; exact in stick, Runge-Kutta 5(4) at ``rtol`` in
    slip, the slaved direction below ``slaved_below`` of the velocity scale (the module docstring). ``x0`` =
    (u, v, y, x, u', v', y', x') (default at rest, stuck)."""
    if not (0 < rtol < 1e-3 and 0 <= slaved_below < 1):
        raise InputError(f"rtol must be in (0, 1e-3) and slaved_below in [0, 1), got {rtol}, {slaved_below}")
    check_params(eps, p, xi1, xi2)
    kernel_ready.ready("forced2d")  # the first run: compiled by a second process (compile_ahead)
    F = np.ascontiguousarray(force, dtype=float)
    if F.ndim != 2 or F.shape[1] != 2 or F.shape[0] < 2 or not np.all(np.isfinite(F)):
        raise InputError("the 2D force must be an (n, 2) array of at least 2 finite samples")
    if not (dt > 0 and math.isfinite(dt)):
        raise InputError(f"dt must be > 0, got {dt}")
    z = np.zeros(8) if x0 is None else np.array(x0, dtype=float)
    if z.shape != (8,) or not np.all(np.isfinite(z)):
        raise InputError("x0 must be 8 finite numbers (u, v, y, x, u', v', y', x')")
    lam, V, Vi, Ai, bF, b0, fuc, f_d, f_F = _pieces(eps, p, xi1, xi2)
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    rel = math.hypot(z[4] - z[6], z[5] - z[7])
    if rel > 0:
        slipping = True
    else:
        slipping = math.hypot(*getattr(_needed, "py_func", _needed)(z, F[0, 0], F[0, 1], xi1, c2, p, eps)) > 1.0
    u, v, du, dv, slip = (np.empty(F.shape[0]) for _ in range(5))
    counts = np.zeros(4, np.int64)
    prm = np.array([xi1, c2, p, eps, rtol, slaved_below, THETA_MAX])
    use_compiled = compiled if compiled is not None else (numba is not None and
                                                          os.environ.get("BENCHFIT_PURE_PYTHON") != "1")
    kernel = _kernel if use_compiled else getattr(_kernel, "py_func", _kernel)
    rc = kernel(F, float(dt), z, slipping, prm, lam, V, Vi, Ai, bF, b0, fuc, f_d, f_F, u, v, du, dv, slip, counts)
    if rc < 0:
        raise InputError(f"more than {MAX_STEPS_PER_SAMPLE} steps within one sample interval: the force is "
                         "sampled too coarsely for the motion")
    return ForcedResponse2D(u=u, v=v, du=du, dv=dv, slip_time=slip, dt=float(dt), n_events=int(counts[0]),
                            n_steps=int(counts[1]), n_rejected=int(counts[2]), n_slaved=int(counts[3]))
