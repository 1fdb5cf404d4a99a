"""The rigid contact's periodic steady state in compiled code: the counterpart of the reference flow in
:func:`benchfit.simulate.steady.steady_state` (which dispatches here when the compiled backend is on).

A peak search solves hundreds of frequencies at one shape, so nothing here builds the reference loop's piece
objects: :func:`kernel_arrays` assembles the kernel's arrays (:class:`~benchfit.simulate.fast.KernelArrays`)
from the shape's eigen-decompositions (computed once per shape) and one compiled call for the drive's
particular solutions and the search grid. :func:`solve` then settles a cold start, moves the section into a
slip, runs Newton on the period map (:func:`_shoot`, the reference's steps), reads the orbit's first harmonic,
range of u and slip time from the kernel's segment log, and checks periodicity over more periods, in two
compiled calls. The reference loop stays the ground truth (``BENCHFIT_PURE_PYTHON=1``); the tests hold the two
to 1e-9 (tests/test_simulate.py).
"""

import math
import threading

import numpy as np

from benchfit.errors import ComputationError
from benchfit.simulate.fast import (
    FLAGS,
    MAX_SEGMENTS,
    NO,
    YES,
    KernelArrays,
    SegmentLog,
    _kernel,
    drive_particular,
    njit,
    njit_inline,
    search_grid,
    solve_small,
)
from benchfit.simulate.pieces import StickPiece, SystemParams, eigen, floquet_radius, slip_piece
from benchfit.simulate.trajectory import GRID_PER_PERIOD, SEARCH_LEAD

_SHAPES = {}


def _shape(eps, p, xi1, xi2):
    """What the three pieces (0 stick, 1 slip +1, 2 slip -1) share at every drive and frequency: eigen-
    decompositions, the slip pieces' static parts and matrices, the stick's friction functional; once per shape."""
    key = (eps, p, xi1, xi2)
    got = _SHAPES.get(key)
    if got is not None:
        return got
    prm = SystemParams(eps, p, xi1, xi2, 1.0, 1.0)  # the drive and frequency enter none of these
    st = StickPiece(prm)
    sp, sm = slip_piece(prm, +1), slip_piece(prm, -1)
    lam, V, Vi = np.zeros((3, 4), complex), np.zeros((3, 4, 4), complex), np.zeros((3, 4, 4), complex)
    lam[0, :2], V[0, :2, :2], Vi[0, :2, :2] = eigen(st.A2)
    for k, pc in ((1, sp), (2, sm)):
        lam[k], V[k], Vi[k] = pc.lam, pc.V, pc.Vinv
    xs = np.zeros((3, 4))
    xs[1], xs[2] = sp.xs, sm.xs
    got = {"lam": lam, "V": V, "Vi": Vi, "xs": xs, "A_slip": np.array([sp.A, sm.A]), "b0": np.array([sp.b0, sm.b0]),
           "row": st.A4[1].copy(), "f_state": st.f_state.copy(), "f2": st.f2.copy(), "m": 1.0 + eps}
    if len(_SHAPES) >= 64:
        _SHAPES.clear()
    _SHAPES[key] = got
    return got


_RIGID_MODES = np.array([2, 4, 4])  # stick (u, u'), slip +1 and -1 (u, u', y, y')


@njit
def _drive(lam, V, Vi, q, m, omega, n_grid, lead):
    """The particular solutions of the drive q cos(Omega t), bc = (0, q, 0, 0) in slip and (0, q / (1 + eps)) in
    stick (Eq. 3), and the search grid's tables."""
    X = np.zeros((3, 4), np.complex128)
    X[0] = drive_particular(lam, V, Vi, 0, 2, q / m, omega)
    X[1] = drive_particular(lam, V, Vi, 1, 4, q, omega)
    X[2] = drive_particular(lam, V, Vi, 2, 4, q, omega)
    return (X, *search_grid(lam, _RIGID_MODES, omega, n_grid, lead))


def kernel_arrays(prm: SystemParams) -> KernelArrays:
    """The compiled kernel's arrays at (eps, p, xi1, xi2, q, Omega), without the reference loop's objects."""
    sh = _shape(prm.eps, prm.p, prm.xi1, prm.xi2)
    X, E_uni, E_lead, E_span, W_uni, W_lead, h_uni, h_lead, span = _drive(
        sh["lam"], sh["V"], sh["Vi"], float(prm.q), sh["m"], float(prm.omega), GRID_PER_PERIOD, SEARCH_LEAD)
    m = sh["m"]
    real = np.array([prm.omega, prm.period, prm.p, m, prm.q, prm.eps * prm.q / m, prm.eps])
    return KernelArrays(lam=sh["lam"], V=sh["V"], Vi=sh["Vi"], X=X, xs=sh["xs"], E_uni=E_uni, E_lead=E_lead,
                        E_span=E_span, W_uni=W_uni, W_lead=W_lead, span=span, h_uni=h_uni, h_lead=h_lead,
                        A_slip=sh["A_slip"], bc=np.array([0.0, prm.q, 0.0, 0.0]), b0=sh["b0"], row=sh["row"],
                        f_state=sh["f_state"], f2=sh["f2"], real=real)


def stuck(k: KernelArrays):
    """(X, required friction amplitude) of the stuck periodic solution (Eq. 3): X the complex (u, u') amplitudes,
    the friction it needs f2 . X + eps q / (1 + eps) (:meth:`StickPiece.friction_functional` at zero offset)."""
    X = k.X[0, :2]
    return X, abs(complex(k.f2 @ X) + k.real[5])


@njit
def _initial_code(x, t, k):
    """The kernel's mode code for a state: slip by the sign of the relative velocity, else stick if the friction
    can hold (:meth:`System1D.initial_mode`)."""
    vrel = x[1] - x[3]
    if vrel != 0.0:
        return 1 if vrel > 0 else 2
    f = k.real[5] * math.cos(k.real[0] * t)
    for i in range(4):
        f += k.f_state[i] * x[i]
    if abs(f) <= 1.0:
        return 0
    return 1 if f > 0 else 2


@njit_inline
def _shoot(x, t_section, period, tol, max_iter, k, log):
    """Newton on the period map x -> x(T) from x at t_section, compiled: the loop of
    :func:`benchfit.simulate.steady.steady_state` (the same steps, the same halving of a step that raised the
    residual, at most 8 times in a row). Returns (x, residual, iterations, status, J, whether J was set, and the
    last period propagated: its end state, end time, segments and events): status 0 converged (that last period is
    the orbit from x, and ``log`` holds its segments), 1 not converged, 2 singular Newton matrix, 3 out of
    segments."""
    iterations, residual, status = 0, np.inf, 1
    J = np.zeros((4, 4))
    have_J = False
    xe, te, nseg, nev = x.copy(), t_section, 0, 0
    step = np.zeros(4)
    x_prev = x.copy()
    damping = 0
    eye = np.eye(4)
    while iterations < max_iter:
        xe, _m, te, Je, nseg, nev, ok = _kernel(t_section, x, _initial_code(x, t_section, k), t_section + period,
                                                FLAGS[YES], k, log)
        if not ok:
            return x, residual, iterations, 3, J, have_J, xe, te, nseg, nev
        r = xe - x
        new_res = np.max(np.abs(r)) / max(1.0, np.max(np.abs(x)))
        if new_res > residual and damping < 8 and iterations > 0:
            step = 0.5 * step
            x = x_prev + step
            damping += 1
            iterations += 1
            continue
        damping = 0
        residual, J, have_J = new_res, Je, True
        if residual <= tol:
            status = 0
            break
        step, regular = solve_small(J - eye, -r)
        if not regular:
            status = 2
            break
        x_prev = x
        x = x + step
        iterations += 1
    return x, residual, iterations, status, J, have_J, xe, te, nseg, nev


@njit
def _segment_u(mode, t0, h, z0, d, k, n_samples, period):
    """Along one logged segment: int u e^{-i Omega t} dt (closed form, as
    :func:`benchfit.simulate.oned.first_harmonic`) and the range of u on the samples
    :func:`benchfit.simulate.oned.sample` takes (about ``n_samples`` per period)."""
    omega, p = k.real[0], k.real[2]
    n = 2 if mode == 0 else 4
    X = k.X[mode, 0]
    xs = p * d / (1.0 + p) if mode == 0 else k.xs[mode, 0]
    e0 = np.exp(-1j * omega * t0)
    e1 = np.exp(-1j * omega * (t0 + h))
    total = 0.5 * X * h + 0.5 * np.conj(X) * (e1 * e1 - e0 * e0) / (-2j * omega) + xs * (e1 - e0) / (-1j * omega)
    for m in range(n):
        mu = k.lam[mode, m] - 1j * omega
        total += k.V[mode, 0, m] * z0[m] * e0 * (np.exp(mu * h) - 1.0) / mu
    npts = max(2, int(math.ceil(n_samples * h / period)) + 1)
    umin, umax = np.inf, -np.inf
    for j in range(npts):
        tau = h * j / (npts - 1)
        u = (X * np.exp(1j * omega * (t0 + tau))).real + xs
        for m in range(n):
            u += (k.V[mode, 0, m] * z0[m] * np.exp(k.lam[mode, m] * tau)).real
        umin = min(umin, u)
        umax = max(umax, u)
    return total, umin, umax


@njit
def _steady(x, t_section, period, tol, max_iter, verify_periods, k, log):
    """:func:`_shoot`, then the orbit's first harmonic, range of u, slip time and stuck segments from its logged
    segments (what :func:`benchfit.simulate.steady._summarise` reads from the segment list), and, when Newton
    converged, the drift over ``verify_periods`` more periods. Returns (x, residual, iterations, status, the
    Jacobian of the last accepted period, whether it was set, drift, harmonic coefficient, half the range of u,
    slip time, stuck segments, events, ok); the Floquet check is the caller's."""
    x, residual, iterations, status, J, have_J, xe, te, nseg, nev = _shoot(x, t_section, period, tol, max_iter, k,
                                                                          log)
    if status == 3:
        return x, residual, iterations, status, J, have_J, np.nan, 0.0j, 0.0, 0.0, 0, 0, False
    # converged: Newton's last period is the orbit from x (the same trajectory, its log kept); else propagate it
    if status != 0:
        xe, _m, te, _J, nseg, nev, ok = _kernel(t_section, x, _initial_code(x, t_section, k), t_section + period,
                                                FLAGS[NO], k, log)
        if not ok:
            return x, residual, iterations, 3, J, have_J, np.nan, 0.0j, 0.0, 0.0, 0, 0, False
    harm = 0.0j
    umin, umax = np.inf, -np.inf
    slip_time = 0.0
    n_stick = 0
    for i in range(nseg):
        md, h = log.mode[i], log.h[i]
        seg_h, lo, hi = _segment_u(md, log.t0[i], h, log.z0[i], log.d[i], k, 256, period)
        if h > 0.0:
            harm += seg_h
            if md != 0:
                slip_time += h
            else:
                n_stick += 1
        umin = min(umin, lo)
        umax = max(umax, hi)
    drift = np.nan
    if status == 0 and verify_periods > 0:
        xv, _m, _t, _J, _n, _e, okv = _kernel(te, xe, _initial_code(xe, te, k), te + verify_periods * period,
                                             FLAGS[NO], k, log)
        if not okv:
            return x, residual, iterations, 3, J, have_J, np.nan, 0.0j, 0.0, 0.0, 0, 0, False
        drift = np.max(np.abs(xv - x)) / max(1.0, np.max(np.abs(x)))
    return x, residual, iterations, status, J, have_J, drift, 2.0 * harm / period, 0.5 * (umax - umin), \
        slip_time, n_stick, nev, True


@njit
def _prepare(x, t_section, cold, settle_periods, period, k, log):
    """The reference's start: a cold start settles for settle_periods - 1 periods; then, from a cold start or a
    stuck section state, the section moves to the middle of the longest slip of the next period (so that the
    section state is unconstrained), or to the period's end when it does not slip. Returns (x, t, ok)."""
    t = t_section
    if cold and settle_periods > 1:
        x, _m, t, _J, _n, _e, ok = _kernel(0.0, x, _initial_code(x, 0.0, k), (settle_periods - 1) * period,
                                           FLAGS[NO], k, log)
        if not ok:
            return x, t, False
    if cold or abs(x[1] - x[3]) < 1e-9 * max(1.0, np.max(np.abs(x))):
        xe, _m, te, _J, nseg, _e, ok = _kernel(t, x, _initial_code(x, t, k), t + period, FLAGS[NO], k, log)
        if not ok:
            return x, t, False
        best = -1
        for i in range(nseg):
            if log.mode[i] != 0 and log.h[i] > 0 and (best < 0 or log.h[i] > log.h[best]):
                best = i
        if best < 0:
            return xe, te, True
        ts = log.t0[best] + 0.5 * log.h[best]
        xh, _m, _t, _J, _n, _e, ok = _kernel(t, x, _initial_code(x, t, k), ts, FLAGS[NO], k, log)
        return xh, ts, ok
    return x, t, True


def solve(k: KernelArrays, x0, t_section, tol, max_iter, settle_periods, verify_periods, amplitude_guess):
    """The steady state from ``x0`` at ``t_section`` (None: the stuck solution scaled to ``amplitude_guess``,
    settled), as :func:`benchfit.simulate.steady.steady_state` solves it; a dict of the orbit and its checks."""
    log = _log()
    period = float(k.real[1])
    cold = x0 is None
    if cold:
        X, _ = stuck(k)
        scale = min(1.0, amplitude_guess / abs(X[0])) if amplitude_guess else 1.0
        u, v = X.real * scale
        x, t_section = np.array([u, v, u, v]), 0.0
    else:
        x = np.array(x0, dtype=float)
    x, t_section, ok = _prepare(x, float(t_section), cold, int(settle_periods), period, k, log)
    if ok:
        out = _steady(x, float(t_section), period, float(tol), int(max_iter), int(verify_periods), k, log)
        x, res, it, status, J, have_J, drift, C, peak, slip_time, n_stick, nev, ok = out
    if not ok:
        raise ComputationError(f"more than {MAX_SEGMENTS} stick-slip segments in a period from t = {t_section}")
    floquet = floquet_radius(J) if have_J else math.nan
    return {"x": x, "t_section": float(t_section), "residual": float(res), "iterations": int(it),
            "status": int(status), "floquet": floquet, "drift": float(drift), "harmonic": complex(C),
            "peak": float(peak), "slip_time": float(slip_time), "n_stick": int(n_stick), "n_events": int(nev)}


_LOGS = threading.local()


def _log():
    """This thread's segment log (about 400 kB, written by the kernel before it is read): allocating and zeroing
    one per steady state cost more than a warm Newton step."""
    log = getattr(_LOGS, "log", None)
    if log is None:
        log = SegmentLog.empty(MAX_SEGMENTS)
        _LOGS.log = log
    return log
