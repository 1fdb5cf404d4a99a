"""Exact 1D stick-slip with an elastic (Jenkins) contact: a spring kappa = kt / k1 in series with the slider.

The contact transmits f = kappa (u - y - z), |f| <= 1 (units of phi_d mu N); the slider z moves only
while |f| = 1 and the relative motion loads it. Every piece is linear (:class:`~benchfit.simulate.
pieces.LinearPiece`), so it is solved in closed form and its events are found on closed-form event
functions, as for the rigid contact (:mod:`benchfit.simulate.oned`):

- elastic stick (z frozen): Eq. (2) with f in place of the friction, a linear 4-state system whose
  static part is proportional to z; it ends when |f| reaches 1 (transversally: f' = kappa (u' - y'));
- slip with f = s = +-1: the rigid contact's slip piece, z = u - y - s / kappa slaved to it; it ends when
  u' - y' reaches zero, and the contact then holds elastically (f moves back inside the limit).

No "does it stick?" test is needed and there is no tangential stick -> slip start: the elastic contact is
the regular one. A stiff contact adds a lightly damped contact mode near sqrt(kappa (1 + eps) / eps); the
search grid is refined to resolve it (16 points per period of the fastest mode).

The state a caller sees is w = (u, u', y, y', z). :func:`propagate` runs the compiled loop and, on
request, the exact Jacobian of the end state with respect to w0 (flows times saltation matrices: at
stick -> slip z's row becomes that of u - y, at slip -> stick the fields agree). :meth:`ElasticSystem.steady`
runs a whole steady state (Newton on the period map, the orbit's summary, the periodicity check) in one compiled
call for :mod:`benchfit.simulate.jenkins_steady`; the pieces' eigen-decompositions are computed once per shape.
"""

import math
from typing import NamedTuple

import numpy as np

from benchfit.errors import ComputationError
from benchfit.simulate import kernel_ready
from benchfit.simulate.fast import FLAGS, NO, YES, drive_particular, matmul, njit, njit_inline, search_grid
from benchfit.simulate.pieces import SystemParams, eigen, floquet_radius, slip_piece
from benchfit.simulate.trajectory import GRID_PER_PERIOD, SEARCH_LEAD

#: a stick piece that starts on the friction limit (after a slip) leaves it inwards; crossing back must
#: exceed the limit by the rounding of kappa (u - y - z), LIMIT_SLACK + ROUNDING kappa |state|, so that
#: rounding at the start does not end the piece at once (the event is still placed on |f| = 1 exactly)
LIMIT_SLACK = 1e-11
ROUNDING = 64 * 2.2e-16
MAX_SEGMENTS = 1 << 16


class Arrays(NamedTuple):
    """The three pieces (0 elastic stick, 1 slip +1, 2 slip -1) for the compiled loop."""

    lam: np.ndarray  # (3, 4)
    V: np.ndarray  # (3, 4, 4)
    Vi: np.ndarray  # (3, 4, 4)
    X: np.ndarray  # (3, 4) harmonic particular solution
    xs: np.ndarray  # (3, 4) static part (per unit z for the stick piece)
    eV: np.ndarray  # (3, 4) event functional times V: kappa (u - y) in stick, u' - y' in slip
    eX: np.ndarray  # (3,) event functional of X
    exs: np.ndarray  # (3,) event functional of xs
    E_uni: np.ndarray  # (3, n, 4)
    E_lead: np.ndarray  # (3, n_lead, 4)
    E_span: np.ndarray  # (3, 4)
    W_uni: np.ndarray
    W_lead: np.ndarray
    h_uni: np.ndarray
    h_lead: np.ndarray
    real: np.ndarray  # omega, period, kappa, span


class _Pieces(NamedTuple):
    """What the three pieces (0 elastic stick, 1 slip +1, 2 slip -1) share at every drive and frequency: their
    matrices' eigen-decompositions, static parts and event functionals (a peak search solves hundreds of
    frequencies with one set)."""

    lam: np.ndarray  # (3, 4)
    V: np.ndarray  # (3, 4, 4)
    Vi: np.ndarray  # (3, 4, 4)
    xs: np.ndarray  # (3, 4) static part (per unit z for the stick piece)
    eV: np.ndarray  # (3, 4) event functional times V
    exs: np.ndarray  # (3,) event functional of xs
    rows: np.ndarray  # (3, 4) the event functionals: kappa (u - y) in stick, u' - y' in slip
    fastest: float  # the largest modal frequency


_PIECES = {}


def _pieces(prm: SystemParams, kappa):
    """The drive- and frequency-independent part of the system (:class:`_Pieces`), computed once per shape."""
    key = (prm.eps, prm.p, prm.xi1, prm.xi2, kappa)
    got = _PIECES.get(key)
    if got is not None:
        return got
    e, k = prm.eps, kappa
    # elastic stick (z frozen; its static part per unit z), then the rigid contact's slip pieces (f = +-1, Eq. 2)
    stick = ([[0, 1, 0, 0], [-(1 + k), -2 * prm.xi1, k, 0], [0, 0, 0, 1], [k / e, 0, -(prm.p + k) / e, -prm.c2 / e]],
             [0, k, 0, -k / e])
    mats = [stick, *((pc.A, pc.b0) for pc in (slip_piece(prm, +1), slip_piece(prm, -1)))]
    rows = np.array([[k, 0.0, -k, 0.0], [0.0, 1.0, 0.0, -1.0], [0.0, 1.0, 0.0, -1.0]])
    lam, V, Vi, xs = (np.zeros((3, 4), complex), np.zeros((3, 4, 4), complex), np.zeros((3, 4, 4), complex),
                      np.zeros((3, 4)))
    for i, (A, b0) in enumerate(mats):
        A = np.array(A, dtype=float)
        lam[i], V[i], Vi[i] = eigen(A)
        xs[i] = -np.linalg.solve(A, np.array(b0, dtype=float))
    got = _Pieces(lam=lam, V=V, Vi=Vi, xs=xs, eV=np.einsum("kj,kjm->km", rows, V), exs=np.einsum("kj,kj->k", rows, xs),
                  rows=rows, fastest=float(np.max(np.abs(lam.imag))))
    if len(_PIECES) >= 64:
        _PIECES.clear()
    _PIECES[key] = got
    return got


_ELASTIC_MODES = np.array([4, 4, 4])


@njit
def _drive_arrays(lam, V, Vi, rows, q, omega, n_grid, lead):
    """The drive's harmonic particular solution X of every piece (the drive q cos(Omega t) acts on u'), its event
    functional and the search grid's tables, for one (q, Omega)."""
    X = np.zeros((3, 4), np.complex128)
    eX = np.zeros(3, np.complex128)
    for k in range(3):
        X[k] = drive_particular(lam, V, Vi, k, 4, q, omega)
        for i in range(4):
            eX[k] += rows[k, i] * X[k, i]
    return (X, eX, *search_grid(lam, _ELASTIC_MODES, omega, n_grid, lead))


class ElasticSystem:
    """The 1D system with an elastic contact at fixed (eps, p, xi1, xi2, q, Omega, kappa)."""

    def __init__(self, prm: SystemParams, kappa):
        if not (kappa > 0 and math.isfinite(kappa)):
            raise ValueError(f"kappa_contact must be positive and finite, got {kappa!r}")
        kernel_ready.ready("elastic")  # the first run: compiled by a second process (compile_ahead)
        self.prm = prm
        self.kappa = float(kappa)
        pc = _pieces(prm, self.kappa)
        # a stiff contact's mode is resolved by the event search: 16 points per period of the fastest mode
        self.n_grid = max(GRID_PER_PERIOD, int(math.ceil(16 * pc.fastest / prm.omega)))
        X, eX, E_uni, E_lead, E_span, W_uni, W_lead, h_uni, h_lead, span = _drive_arrays(
            pc.lam, pc.V, pc.Vi, pc.rows, float(prm.q), float(prm.omega), self.n_grid, SEARCH_LEAD)
        self.arrays = Arrays(lam=pc.lam, V=pc.V, Vi=pc.Vi, X=X, xs=pc.xs, eV=pc.eV, eX=eX, exs=pc.exs, E_uni=E_uni,
                             E_lead=E_lead, E_span=E_span, W_uni=W_uni, W_lead=W_lead, h_uni=h_uni, h_lead=h_lead,
                             real=np.array([prm.omega, prm.period, self.kappa, span]))

    def contact_force(self, w):
        return self.kappa * (w[0] - w[2] - w[4])

    def consistent(self, w):
        """(mode, w, dw/dw0) with the slider put on the limit when |f| >= 1: mode 0 elastic stick, +-1 slip
        (:func:`_consistent`)."""
        code, w, J = _consistent(np.array(w, dtype=float), self.kappa)
        return _mode(code), w, J

    def propagate(self, t0, w0, t_end, jacobian=False, summary=False, max_segments=None, trace=0):
        """Exact propagation of w = (u, u', y, y', z) from t0 to t_end; a :class:`ElasticRun`.

        ``trace``: record the first that many segments (mode, start, duration) in ``ElasticRun.segments``."""
        mode, w, J0 = self.consistent(w0)
        if max_segments is None:
            max_segments = max(MAX_SEGMENTS, int(64 * (t_end - t0) / self.prm.period))
        log = np.zeros((int(trace), 3))
        out = _run(float(t0), w, _code(mode), float(t_end), bool(jacobian), bool(summary), self.arrays,
                   max_segments, log)
        wx, m, t, J, nev, ok, harm, umin, umax, t_slip, dissip = out
        if trace:
            self.last_trace = log[: min(int(trace), nev + 1)]
        if not ok:
            raise ComputationError(f"elastic contact: more than {max_segments} stick-slip segments, or pieces of no "
                                   f"length in a row, before t = {t_end}")
        return ElasticRun(w=wx, mode=_mode(m), t=t, jacobian=(J @ J0) if jacobian else None, n_events=nev,
                          harmonic=harm, u_min=umin, u_max=umax, slip_time=t_slip, dissipated=dissip)


    def steady(self, t_section, w, tol, max_iter, verify_periods):
        """Newton on the period map from w at t_section, the orbit's summary and the periodicity check over
        ``verify_periods`` more periods in one compiled call (:func:`_steady`), and the Floquet multiplier of the
        last accepted period; a dict."""
        out = _steady(np.asarray(w, dtype=float), float(t_section), self.prm.period, float(tol), int(max_iter),
                      int(verify_periods), self.arrays, MAX_SEGMENTS)
        w, residual, iterations, status, J, drift, harm, umin, umax, t_slip, nev = out
        if status == 3:
            raise ComputationError(f"elastic contact: more than {MAX_SEGMENTS} stick-slip segments, or pieces of "
                                   f"no length in a row, in a period from t = {t_section}")
        floquet = floquet_radius(J) if iterations else math.nan
        return {"w": w, "residual": float(residual), "iterations": int(iterations), "status": int(status),
                "floquet": floquet, "drift": float(drift), "harmonic": complex(harm), "u_min": float(umin),
                "u_max": float(umax), "slip_time": float(t_slip), "n_events": int(nev)}


class ElasticRun(NamedTuple):
    """End state, mode and time; Jacobian (5x5) on request; along the way: events, the integral
    int u e^{-i Omega t} dt, the range of u, the time spent slipping and the energy the slider dissipated
    (sum of |Delta z| over slips, units of phi_d mu N times the displacement unit)."""

    w: np.ndarray
    mode: int
    t: float
    jacobian: np.ndarray | None
    n_events: int
    harmonic: complex
    u_min: float
    u_max: float
    slip_time: float
    dissipated: float


def _code(mode):
    return 0 if mode == 0 else (1 if mode > 0 else 2)


def _mode(code):
    return 0 if code == 0 else (1 if code == 1 else -1)


@njit
def _value(h, Gp, g0, a, lam_k, omega):
    w = Gp * np.exp(1j * omega * h)
    val = w.real + g0
    slope = (1j * omega * w).real
    for j in range(4):
        e = a[j] * np.exp(lam_k[j] * h)
        val += e.real
        slope += (lam_k[j] * e).real
    return val, slope


@njit
def _crossed(val, k, s, slack):
    if k == 0:
        return abs(val) >= 1.0 + slack
    return val * s <= 0.0


@njit
def _refine(lo, hi, target, Gp, g0, a, lam_k, omega):
    flo = _value(lo, Gp, g0, a, lam_k, omega)[0] - target
    fhi = _value(hi, Gp, g0, a, lam_k, omega)[0] - target
    if flo == 0.0:
        return lo
    if fhi == 0.0 or flo * fhi > 0.0:
        return hi if abs(fhi) <= abs(flo) else lo
    x = lo - flo * (hi - lo) / (fhi - flo)
    for _ in range(80):
        fx, dfx = _value(x, Gp, g0, a, lam_k, omega)
        fx -= target
        if fx == 0.0:
            return x
        if (fx < 0.0) == (flo < 0.0):
            lo = x
            flo = fx
        else:
            hi = x
        xn = x - fx / dfx if dfx != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-15 * (1.0 + abs(x)) or hi - lo <= 1e-15 * (1.0 + abs(x)):
            return xn
        x = xn
    return x


@njit
def _search(k, s, hmax, Gp, g0, a, ar, slack):
    """First grid bracket (found, lo, hi) in (0, hmax] where piece k's event function crosses."""
    omega, span = ar.real[0], ar.real[3]
    last = 0.0
    for i in range(ar.h_lead.size):
        h = ar.h_lead[i]
        if h >= hmax:
            break
        val = (Gp * ar.W_lead[i]).real + g0
        for j in range(4):
            val += (ar.E_lead[k, i, j] * a[j]).real
        if _crossed(val, k, s, slack):
            return True, last, h
        last = h
    aj = a.copy()
    gpj = Gp
    wspan = np.exp(1j * omega * span)
    n = ar.h_uni.size
    jw = 0
    while jw * span < hmax:
        base = jw * span
        for i in range(n):
            h = base + ar.h_uni[i]
            if h >= hmax:
                break
            val = (gpj * ar.W_uni[i]).real + g0
            for j in range(4):
                val += (ar.E_uni[k, i, j] * aj[j]).real
            if _crossed(val, k, s, slack):
                return True, last, h
            last = h
        for j in range(4):
            aj[j] *= ar.E_span[k, j]
        gpj *= wspan
        jw += 1
    val = _value(hmax, Gp, g0, a, ar.lam[k], omega)[0]
    if _crossed(val, k, s, slack):
        return True, last, hmax
    return False, 0.0, hmax


@njit
def _flow(k, h, ar):
    phi = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            acc = 0.0j
            for m in range(4):
                acc += ar.V[k, i, m] * np.exp(ar.lam[k, m] * h) * ar.Vi[k, m, j]
            phi[i, j] = acc.real
    return phi


@njit
def _u_harmonic(k, t0, h, z0, zoff, ar):
    """int_{t0}^{t0+h} u e^{-i Omega t} dt along piece k (u = Re(X e^{i Omega t}) + xs + transient)."""
    omega = ar.real[0]
    X = ar.X[k, 0]
    xs = ar.xs[k, 0] * zoff
    e0 = np.exp(-1j * omega * t0)
    e1 = np.exp(-1j * omega * (t0 + h))
    total = 0.5 * X * h + 0.5 * np.conj(X) * (e1 * e1 - e0 * e0) / (-2j * omega) + xs * (e1 - e0) / (-1j * omega)
    for m in range(4):
        mu = ar.lam[k, m] - 1j * omega
        total += ar.V[k, 0, m] * z0[m] * e0 * (np.exp(mu * h) - 1.0) / mu
    return total


@njit
def _state(k, t, zoff, ar, out):
    """The particular part (harmonic and static) of piece k's state at t; the caller adds the transient."""
    ph = np.exp(1j * ar.real[0] * t)
    for i in range(4):
        acc = (ar.X[k, i] * ph).real + ar.xs[k, i] * zoff
        out[i] = acc


@njit
def _run(t0, w0, mode0, t_end, want_jac, summary, ar, max_segments, log):
    """The event-driven loop: returns (w, mode, t, J, events, ok, harmonic, u_min, u_max, slip time, dissipated).

    ``log`` (rows: mode, start, duration) records the first len(log) segments (an empty array: none)."""
    omega, period, kappa = ar.real[0], ar.real[1], ar.real[2]
    x = w0[:4].copy()
    z = w0[4]
    t = t0
    k = mode0
    J = np.eye(5)
    nseg = 0
    nev = 0
    zero_run = 0
    harm = 0.0j
    umin = np.inf
    umax = -np.inf
    t_slip = 0.0
    dissip = 0.0
    xn = np.zeros(4)
    r = np.zeros(4)
    z0 = np.zeros(4, np.complex128)
    while t < t_end:
        if nseg >= max_segments:
            return np.append(x, z), k, t, J, nev, False, harm, umin, umax, t_slip, dissip
        zoff = z if k == 0 else 1.0
        s = 1.0 if k == 1 else -1.0
        _state(k, t, zoff, ar, r)
        for m in range(4):
            acc = 0.0j
            for i in range(4):
                acc += ar.Vi[k, m, i] * (x[i] - r[i])
            z0[m] = acc
        Gp = ar.eX[k] * np.exp(1j * omega * t)
        g0 = ar.exs[k] * zoff - (kappa * z if k == 0 else 0.0)
        a = ar.eV[k] * z0
        hmax = t_end - t
        slack = LIMIT_SLACK + ROUNDING * kappa * (abs(x[0]) + abs(x[2]) + abs(z))
        found, lo, hi = _search(k, s, hmax, Gp, g0, a, ar, slack)
        h = hmax
        sign = 0.0
        if found:
            target = 0.0
            if k == 0:
                sign = 1.0 if _value(hi, Gp, g0, a, ar.lam[k], omega)[0] > 0 else -1.0
                target = sign
            if lo == 0.0:
                # a piece that ends before the first lead point (or starts on its own event, as a stick
                # does on the friction limit): step down towards the start for a bracket that excludes it
                lo = hi * 1e-3
                while lo > 1e-14 and _crossed(_value(lo, Gp, g0, a, ar.lam[k], omega)[0], k, s, slack):
                    lo *= 1e-3
                if _crossed(_value(lo, Gp, g0, a, ar.lam[k], omega)[0], k, s, slack):
                    lo = 0.0
            h = _refine(lo, hi, target, Gp, g0, a, ar.lam[k], omega) if lo > 0.0 else 0.0
            zero_run = zero_run + 1 if h == 0.0 else 0
            if zero_run > 4:  # pieces of no length in a row: the event logic is stuck, say so
                return np.append(x, z), k, t, J, nev, False, harm, umin, umax, t_slip, dissip
        if nseg < log.shape[0]:
            log[nseg, 0] = k
            log[nseg, 1] = t
            log[nseg, 2] = h
        nseg += 1
        # end state of the piece
        _state(k, t + h, zoff, ar, xn)
        for i in range(4):
            acc = 0.0
            for m in range(4):
                acc += (ar.V[k, i, m] * z0[m] * np.exp(ar.lam[k, m] * h)).real
            xn[i] += acc
        if summary and h > 0.0:
            harm += _u_harmonic(k, t, h, z0, zoff, ar)
            npts = max(2, int(math.ceil(128.0 * h / period)) + 1)
            for j in range(npts):
                tau = h * j / (npts - 1)
                u = (ar.X[k, 0] * np.exp(1j * omega * (t + tau))).real + ar.xs[k, 0] * zoff
                for m in range(4):
                    u += (ar.V[k, 0, m] * z0[m] * np.exp(ar.lam[k, m] * tau)).real
                umin = min(umin, u)
                umax = max(umax, u)
            if k != 0:
                t_slip += h
                dissip += abs((xn[0] - xn[2]) - (x[0] - x[2]))
        if want_jac:
            phi = _flow(k, h, ar)
            F = np.zeros((5, 5))
            F[:4, :4] = phi
            F[4, 4] = 1.0
            if k == 0:
                for i in range(4):
                    acc = ar.xs[0, i]
                    for j in range(4):
                        acc -= phi[i, j] * ar.xs[0, j]
                    F[i, 4] = acc
            else:
                for j in range(4):
                    F[4, j] = phi[0, j] - phi[2, j]
                F[4, 0] -= 1.0
                F[4, 2] += 1.0
            J = matmul(F, J)
        if k != 0:
            z = z + (xn[0] - xn[2]) - (x[0] - x[2])
        x = xn.copy()
        t = t + h
        if not found:
            t = t_end
            break
        nev += 1
        if k == 0:
            k = 1 if sign > 0 else 2
            z = x[0] - x[2] - sign / kappa
            if want_jac:  # saltation at stick -> slip: z's row becomes that of u - y
                for j in range(5):
                    J[4, j] = J[0, j] - J[2, j]
        else:
            k = 0
            z = x[0] - x[2] - s / kappa
    return np.append(x, z), k, t, J, nev, True, harm, umin, umax, t_slip, dissip


@njit
def _consistent(w, kappa):
    """(mode code, w, dw/dw0) of a state: the slider put on the limit when the contact force |kappa (u - y - z)|
    >= 1, then slipping if the relative motion loads it, else held (code 0 elastic stick, 1 slip +1, 2 slip -1)."""
    w = w.copy()
    J = np.eye(5)
    f = kappa * (w[0] - w[2] - w[4])
    if abs(f) < 1.0:
        return 0, w, J
    s = 1.0 if f > 0 else -1.0
    w[4] = w[0] - w[2] - s / kappa
    J[4, 0], J[4, 1], J[4, 2], J[4, 3], J[4, 4] = 1.0, 0.0, -1.0, 0.0, 0.0
    code = (1 if s > 0 else 2) if (w[1] - w[3]) * s > 0 else 0
    return code, w, J


#: numpy's lstsq cut-off (rcond=None: machine epsilon times the larger dimension), for the compiled Newton step
_RCOND = 5 * 2.220446049250313e-16
#: a Newton period is propagated with the orbit's summary (harmonic, range of u, slip time) once the residual before
#: it is below this: the period that converges is then the orbit, with no separate one (a summary is wasted on the
#: rare period that does not converge after all)
SUMMARY_BELOW = 1e-5


@njit_inline
def _shoot(w, t_section, period, tol, max_iter, ar, max_segments):
    """Newton on the period map w -> w(T) from w at t_section, compiled (same steps as the rigid contact's; a
    step that raised the residual is halved, at most three times in a row). Returns (w, residual, iterations,
    status, J, the last period's run, whether that run has the orbit's summary): status 0 converged, 1 not within
    max_iter, 3 out of segments."""
    kappa = ar.real[2]
    log = np.zeros((0, 3))
    iterations, residual, status = 0, np.inf, 1
    J = np.zeros((5, 5))
    out = (w.copy(), 0, t_section, np.zeros((5, 5)), 0, False, 0.0j, 0.0, 0.0, 0.0, 0.0)
    summarised = residual < SUMMARY_BELOW
    step = np.zeros(5)
    w_prev = w.copy()
    halvings = 0
    eye = np.eye(5)
    while iterations < max_iter:
        code, wc, J0 = _consistent(w, kappa)
        summarised = residual < SUMMARY_BELOW
        out = _run(t_section, wc, code, t_section + period, FLAGS[YES], summarised, ar, max_segments, log)
        if not out[5]:
            return w, residual, iterations, 3, J, out, False
        iterations += 1
        r = out[0] - w
        new_res = np.max(np.abs(r)) / max(1.0, np.max(np.abs(w)))
        if new_res <= tol:
            residual, J, status = new_res, matmul(out[3], J0), 0
            break
        if new_res > residual and halvings < 3:
            # the full Newton step increased the residual: go back part of the way (a few times at most; the
            # period map is only piecewise smooth, and a worse point is often on the way)
            step = 0.5 * step
            w = w_prev + step
            halvings += 1
            continue
        halvings = 0
        residual, J = new_res, matmul(out[3], J0)
        # least squares: near the slip onset the slider's direction is nearly neutral (a multiplier close to 1),
        # and an LU step there lost the orbit (2.5 % low peaks at kappa 3)
        step = np.linalg.lstsq(J - eye, -r, rcond=_RCOND)[0]
        w_prev = w
        w = w + step
    return w, residual, iterations, status, J, out, summarised and status == 0


@njit
def _steady(w, t_section, period, tol, max_iter, verify_periods, ar, max_segments):
    """:func:`_shoot`, then the orbit from the consistent state (its harmonic, range of u, slip time, events)
    and, when Newton converged, the drift over ``verify_periods`` more periods. Returns (w, residual,
    iterations, status, J, drift, harmonic, u_min, u_max, slip time, events); the Floquet check is the
    caller's."""
    kappa = ar.real[2]
    log = np.zeros((0, 3))
    w, residual, iterations, status, J, orbit, summarised = _shoot(w, t_section, period, tol, max_iter, ar,
                                                                  max_segments)
    if status == 3:
        return w, residual, iterations, status, J, np.nan, 0.0j, 0.0, 0.0, 0.0, 0
    code, wc, _ = _consistent(w, kappa)
    if not summarised:  # else Newton's converged period, from this same consistent state, is the orbit
        orbit = _run(t_section, wc, code, t_section + period, FLAGS[NO], FLAGS[YES], ar, max_segments, log)
    if not orbit[5]:
        return wc, residual, iterations, 3, J, np.nan, 0.0j, 0.0, 0.0, 0.0, 0
    drift = np.nan
    if status == 0 and verify_periods > 0:
        code2, w2, _ = _consistent(orbit[0], kappa)
        check = _run(orbit[2], w2, code2, orbit[2] + verify_periods * period, FLAGS[NO], FLAGS[NO], ar,
                     max(max_segments, 64 * verify_periods), log)
        if not check[5]:
            return wc, residual, iterations, 3, J, np.nan, 0.0j, 0.0, 0.0, 0.0, 0
        drift = np.max(np.abs(check[0] - wc)) / max(1.0, np.max(np.abs(wc)))
    return wc, residual, iterations, status, J, drift, orbit[6], orbit[7], orbit[8], orbit[9], orbit[4]
