"""The exact simulator's response for every kind of damper-on sweep, as functions of the drive q.

The global exact fit models each point by the steady state the bench measured (Eq. 2, solved by
the event-driven simulator of :mod:`benchfit.simulate`), at the fit's fixed shape (eps, p, xi1,
xi2), so that only q = g V / D_w moves with the fitted parameters:

- a **peak-tracked** drive sweep: the largest response over frequency at q (the master curve);
- a **fixed-frequency** drive sweep at Omega = f / f0: the steady state at (q, Omega), continued in q
  upwards or downwards;
- a **frequency sweep at one drive**: the steady states at its frequencies at one q, continued in
  the sweep's direction.

With viscous damping on both masses the steady state is unique (rigid and elastic contact alike), so the
direction changes only the continuation's seeds, not the curve (tests/test_steady_fallback.py).

Each response is tabulated once on a grid in q and interpolated monotonically in log-log
(PCHIP); the grid spans a factor of 3 either side of the start values, and a fitted q outside it
is reported (:func:`outside_grid`). The grid is refined where the response is steep in q
(:func:`refine`): each interval's midpoint is solved and compared with the interpolation without it,
and an interval whose error is above REFINE_TOL in log A is halved again, until every interval passes,
is narrower than MIN_LOG_STEP or MAX_LEVELS are spent (near the stability boundary q3 the response
rises by orders of magnitude within a few percent of q; 17 fixed levels missed the direct solve there
by up to a factor 2). Each interval keeps its last error estimate (:attr:`Tabulated.interval_error`), so a point read
from an interval that never passed is known. The tables are cached on disk by their inputs
(:mod:`benchfit.simulate.cache`).
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from benchfit.errors import ComputationError
from benchfit.simulate.cache import cached

#: the tabulated grid spans this factor either side of the starting q
GRID_SPAN = 3.0
#: an interval is halved while its midpoint misses the interpolation through the levels without it by more than
#: this in log A (0.5 %); the halves' error is far smaller (on issue 32's light tube at a partial-slip drive and at
#: 0.9 and 0.94 q3: at most 0.04 % at the true drive, benchmarks/bench_sweeps.py)
REFINE_TOL = 5e-3
#: intervals narrower than this in log q are not refined further
MIN_LOG_STEP = 2e-3
#: at most this many levels in one table
MAX_LEVELS = 96
#: only intervals within this factor of the start drives are refined (a fitted drive rarely moves further from
#: the analytic start; above the stability boundary the response rises by orders of magnitude at every frequency,
#: and refining there would spend the levels where no point lies)
REFINE_SPAN = 1.6
#: refinement passes at most
MAX_PASSES = 12


@dataclass
class Tabulated:
    """log A(q) on a grid of log q (one column per point when the sweep has several frequencies).

    ``interval_error``: for each interval of the grid, the refinement's last estimate of the interpolation's
    error in log A there (inf: never estimated); ``filled``: levels where the simulator did not converge and
    log A was interpolated from its neighbours (per column)."""

    log_q: np.ndarray
    log_a: np.ndarray  # (n_q,) or (n_q, n_points)
    kind: str
    label: str
    interval_error: np.ndarray | None = None
    filled: np.ndarray | None = None

    def __post_init__(self):
        self._f = PchipInterpolator(self.log_q, self.log_a, axis=0, extrapolate=True)

    def log_at(self, log_q):
        """log A at the levels ``log_q`` (rows), by this table's interpolation."""
        return self._f(np.asarray(log_q, float))

    def error_at(self, q):
        """The interpolation error estimate (log A) of the interval holding each q; inf outside the grid."""
        lq = np.log(np.atleast_1d(np.asarray(q, float)))
        if self.interval_error is None:
            return np.full(lq.size, np.nan)
        i = np.clip(np.searchsorted(self.log_q, lq) - 1, 0, self.log_q.size - 2)
        out = np.asarray(self.interval_error, float)[i]
        return np.where((lq < self.log_q[0] - 1e-9) | (lq > self.log_q[-1] + 1e-9), np.inf, out)

    def __call__(self, q):
        q = np.asarray(q, float)
        if self.log_a.ndim == 1:
            return np.exp(self._f(np.log(q)))
        # a frequency sweep: every point has the same drive, so the same q
        return np.exp(self._f(np.log(float(q.flat[0]))))

    def outside(self, q):
        lq = np.log(np.asarray(q, float))
        return bool(np.any(lq < self.log_q[0] - 1e-9) or np.any(lq > self.log_q[-1] + 1e-9))


def _fill(log_q, amps, label):
    """Non-converged entries interpolated along q from the converged ones; too few converged is an error.
    Returns (log A, the mask of filled entries)."""
    a = np.array(amps, float)
    cols = a.reshape(a.shape[0], -1)
    bad = ~(np.isfinite(cols) & (cols > 0))
    for j in range(cols.shape[1]):
        ok = ~bad[:, j]
        if ok.sum() < 4:
            raise ComputationError(f"exact steady states did not converge for the {label} "
                                   f"({int(ok.sum())} of {ok.size} drive levels)")
        if not ok.all():
            cols[~ok, j] = np.exp(np.interp(log_q[~ok], log_q[ok], np.log(cols[ok, j])))
    return np.log(cols.reshape(a.shape)), bad.reshape(a.shape)


def _log_or_nan(a):
    a = np.asarray(a, float)
    return np.where(np.isfinite(a) & (a > 0), np.log(np.where(a > 0, a, 1.0)), np.nan)


def refine(grid, solve, span=None, tol=None, min_log_step=None, max_levels=None):
    """Levels q and amplitudes A (one row per level) of a response tabulated on ``grid`` and refined where
    PCHIP in log-log misses it: ``solve(qs)`` gives the amplitudes at drives qs (rows; NaN where a level did not
    converge); ``span`` (lo, hi): only intervals overlapping it are refined, the others keep an infinite estimate.
    Each pass solves the midpoint (in log q) of every interval still open, compares it with the
    interpolation through the levels without it (the error estimate of that interval) and closes the
    intervals whose estimate is at most ``tol``; an open interval is halved. Returns (q, A, the last error
    estimate of each interval of the final grid: a closed one's, or for an interval narrower than
    ``min_log_step`` or left when ``max_levels`` was reached, its parent's). The defaults are REFINE_TOL,
    MIN_LOG_STEP and MAX_LEVELS."""
    tol = REFINE_TOL if tol is None else tol
    min_log_step = MIN_LOG_STEP if min_log_step is None else min_log_step
    max_levels = MAX_LEVELS if max_levels is None else max_levels
    lq = np.log(np.asarray(grid, float))
    la = _log_or_nan(solve(np.exp(lq)))
    la = la.reshape(lq.size, -1)
    err = np.full(lq.size - 1, np.inf)
    open_ = np.ones(lq.size - 1, bool)
    if span is not None:
        open_ = (lq[1:] > math.log(span[0])) & (lq[:-1] < math.log(span[1]))
    for _ in range(MAX_PASSES):
        todo = np.flatnonzero(open_ & (np.diff(lq) > 2 * min_log_step))
        if todo.size > max_levels - lq.size:  # the worst first, within the budget
            todo = np.sort(todo[np.argsort(-err[todo], kind="stable")][:max(max_levels - lq.size, 0)])
        if todo.size == 0:
            break
        mids = 0.5 * (lq[todo] + lq[todo + 1])
        got = _log_or_nan(solve(np.exp(mids))).reshape(mids.size, -1)
        pred = np.full_like(got, np.nan)
        for j in range(la.shape[1]):
            ok = np.isfinite(la[:, j])
            if ok.sum() >= 2:
                pred[:, j] = PchipInterpolator(lq[ok], la[ok, j], extrapolate=True)(mids)
        diff = np.abs(pred - got)
        e = np.where(np.isfinite(diff).all(axis=1), np.nanmax(np.where(np.isfinite(diff), diff, 0), axis=1), np.inf)
        # each interval tested splits in two; both halves inherit its estimate and stay open while it is above tol
        tested = dict(zip(todo.tolist(), e.tolist(), strict=True))
        child_err, child_open = [], []
        for i in range(lq.size - 1):
            if i in tested:
                child_err += [tested[i]] * 2
                child_open += [tested[i] > tol] * 2
            else:
                child_err.append(err[i])
                child_open.append(open_[i])
        new_lq = np.concatenate([lq, mids])
        order = np.argsort(new_lq, kind="stable")
        lq, la = new_lq[order], np.concatenate([la, got])[order]
        err, open_ = np.array(child_err), np.array(child_open, bool)
    return np.exp(lq), np.exp(la), err


def _amp(r):
    return r.amplitude if (r is not None and r.converged and np.isfinite(r.amplitude)) else np.nan


def _contact_key(inputs, kappa_contact):
    """Cache inputs with the refinement's settings, and the contact when it is elastic."""
    inputs = {**inputs, "refine": [REFINE_TOL, MIN_LOG_STEP, MAX_LEVELS, MAX_PASSES, REFINE_SPAN]}
    return inputs if kappa_contact is None else {**inputs, "kappa_contact": float(kappa_contact)}


def fixed_frequency_curve(shape, q_points, omega, direction, label, per_decade=16, kappa_contact=None):
    """A(q) of a drive sweep held at ``omega``, followed in ``direction`` (Eq. 2, exact; ``kappa_contact``
    for an elastic contact)."""
    from benchfit.simulate import drive_sweep_at_frequency

    q_points = np.asarray(q_points, float)
    lo, hi = q_points.min() / GRID_SPAN, q_points.max() * GRID_SPAN
    grid = np.geomspace(lo, hi, max(int(per_decade * np.log10(hi / lo)) + 1, 8))

    def levels(qs):
        return np.array([_amp(r) for r in drive_sweep_at_frequency(*shape, qs, omega, direction=direction,
                                                                   kappa_contact=kappa_contact)])

    def solve():
        q, a, err = refine(grid, levels, span=(q_points.min() / REFINE_SPAN, q_points.max() * REFINE_SPAN))
        return {"q": q, "amplitude": a[:, 0], "interval_error": err}

    got = cached("fixed_frequency", _contact_key({"shape": shape, "q": grid, "omega": omega, "direction": direction},
                                                 kappa_contact), solve)
    return _tabulated(got, "fixed", label)


def _tabulated(got, kind, label):
    lq = np.log(np.asarray(got["q"], float))
    la, filled = _fill(lq, got["amplitude"], label)
    return Tabulated(lq, la, kind, label, interval_error=np.asarray(got["interval_error"], float), filled=filled)


def frequency_sweep_table(shape, q0, omegas, direction, label, n=17, kappa_contact=None):
    """A at each of ``omegas`` for drives q0 / 3 .. 3 q0, each level swept in ``direction`` (Eq. 2, exact)."""
    from benchfit.simulate import frequency_sweep

    grid = q0 * np.geomspace(1.0 / GRID_SPAN, GRID_SPAN, n)

    def levels(qs):
        return np.array([[_amp(r) for r in frequency_sweep(*shape, float(q), omegas, direction=direction,
                                                           kappa_contact=kappa_contact)] for q in qs])

    def solve():
        q, a, err = refine(grid, levels, span=(q0 / REFINE_SPAN, q0 * REFINE_SPAN))
        return {"q": q, "amplitude": a, "interval_error": err}

    got = cached("frequency_sweep", _contact_key({"shape": shape, "q": grid, "omega": np.asarray(omegas, float),
                                                  "direction": direction}, kappa_contact), solve)
    return _tabulated(got, "frequency", label)


def weight_models(data, shape, peak_amp, g0, d0, kappa_contact=None):
    """One amplitude function per weight, A of every point of the weight at its q, and the tables built.

    ``peak_amp(q)`` is the master curve (peak over frequency) for peak-tracked points; the other
    sweeps get their own tabulated exact responses, keyed in the returned list by
    ``(weight index, sweep index)``.
    """
    tables = sweep_tables(data, shape, g0, d0, kappa_contact=kappa_contact)
    return assemble(data, peak_amp, tables), tables


def sweep_tables(data, shape, g0, d0, kappa_contact=None):
    """The tabulated exact response of every sweep that is not peak-tracked, as ``[((weight index, sweep index),
    Tabulated)]``; their drive grids follow from the start values g0, D_w only, so every shape has the same."""
    tables = []
    for k, (w, dw) in enumerate(zip(data.weights, d0, strict=True)):
        of_point = w.sweep_of_point()
        v = np.asarray(w.drive_v, float)
        om = np.asarray(w.omega, float) if w.omega is not None else np.full(v.size, np.nan)
        for s_idx, s in enumerate(w.sweep_list()):
            idx = np.flatnonzero(of_point == s_idx)
            if idx.size == 0 or s.kind == "peak":
                continue
            label = f"{s.table or w.table} ({w.weight_g:g} g)"
            q = g0 * v[idx] / dw
            if s.kind == "fixed":
                tab = fixed_frequency_curve(shape, q, float(np.median(om[idx])), s.direction, label,
                                            kappa_contact=kappa_contact)
            else:
                tab = frequency_sweep_table(shape, float(q[0]), om[idx], s.direction, label,
                                            kappa_contact=kappa_contact)
            tables.append(((k, s_idx), tab))
    return tables


def assemble(data, peak_amp, tables):
    """One amplitude function per weight from the master curve ``peak_amp`` and the sweeps' ``tables``."""
    by_key = dict(tables)
    functions = []
    for k, w in enumerate(data.weights):
        sweeps = w.sweep_list()
        if all(s.kind == "peak" for s in sweeps):
            functions.append(peak_amp)
            continue
        of_point = w.sweep_of_point()
        pieces = []
        for s_idx, s in enumerate(sweeps):
            idx = np.flatnonzero(of_point == s_idx)
            if idx.size:
                pieces.append((idx, peak_amp if s.kind == "peak" else by_key[(k, s_idx)]))

        def amplitude(q, pieces=pieces, size=of_point.size):
            q = np.asarray(q, float)
            out = np.empty(size)
            for idx, f in pieces:
                out[idx] = f(q[idx])
            return out

        functions.append(amplitude)
    return functions


def outside_grid(data, tables, g, d_w):
    """Labels of the tabulated sweeps whose fitted q left the tabulated range (extrapolated)."""
    out = []
    for (k, s_idx), tab in tables:
        w = data.weights[k]
        idx = np.flatnonzero(w.sweep_of_point() == s_idx)
        if tab.outside(g * np.asarray(w.drive_v, float)[idx] / d_w[k]):
            out.append(tab.label)
    return out


#: a model value read from an interval whose error estimate is above this (log A, 0.5 %), or next to a level
#: that did not converge, is solved directly after the fit (:func:`account_points`)
POINT_TOL = 5e-3


def _suspect(tab, q):
    """Per point of a table read at drive(s) q: (suspect, the interval's error estimate, next to a level that did
    not converge). A frequency sweep's points share one q (one column each); outside the grid the estimate is
    inf, so an extrapolated point is suspect too."""
    lq = np.log(np.atleast_1d(np.asarray(q, float)))
    est = tab.error_at(np.exp(lq))
    i = np.clip(np.searchsorted(tab.log_q, lq) - 1, 0, tab.log_q.size - 2)
    if tab.kind == "frequency":
        n = tab.log_a.shape[1]
        est = np.full(n, est[0])
        filled = (tab.filled[i[0]] | tab.filled[i[0] + 1]) if tab.filled is not None else np.zeros(n, bool)
    else:
        filled = (tab.filled[i] | tab.filled[i + 1]) if tab.filled is not None else np.zeros(lq.size, bool)
    return (est > POINT_TOL) | filled, est, filled


def account_points(data, tables, shape, g, d_w, kappa_contact=None):
    """Every tabulated model value at the fitted drives accounted for: a point read from an interval whose
    error estimate is above POINT_TOL or next to a level that did not converge is solved directly at the
    fitted shape ``shape`` and drive. Returns (the points that still cannot be trusted, as
    ``{"table", "line", "x", "reason"}``: the direct solve did not converge, or differs from the model value
    by more than POINT_TOL; the number of points solved directly)."""
    from benchfit.simulate import drive_sweep_at_frequency, frequency_sweep

    bad, solved = [], 0
    for (k, s_idx), tab in tables:
        w = data.weights[k]
        idx = np.flatnonzero(w.sweep_of_point() == s_idx)
        if idx.size == 0:
            continue
        q = g * np.asarray(w.drive_v, float)[idx] / d_w[k]
        suspect, est, filled = _suspect(tab, q)
        if not suspect.any():
            continue
        model = np.atleast_1d(tab(q))
        sweep = w.sweep_list()[s_idx]
        om = np.asarray(w.omega, float)[idx] if w.omega is not None else None
        if tab.kind == "frequency":
            res = frequency_sweep(*shape, float(q[0]), om, direction=sweep.direction, kappa_contact=kappa_contact)
        else:
            res = drive_sweep_at_frequency(*shape, q, float(np.median(om)), direction=sweep.direction,
                                           kappa_contact=kappa_contact)
        solved += int(suspect.sum())
        lines = w.lines[idx] if w.lines is not None else idx + 1
        xs = (np.asarray(w.freq_hz, float)[idx] if (tab.kind == "frequency" and w.freq_hz is not None)
              else np.asarray(w.drive_v, float)[idx])
        for j in np.flatnonzero(suspect):
            why = ("next to a drive level where the simulator did not converge" if filled[j] else
                   f"interpolated across drive with an error estimate of {est[j]:.2%}")
            a = _amp(res[j])
            if not np.isfinite(a):
                reason = f"{why}; the direct solve did not converge either ({res[j].message})"
            elif abs(math.log(model[j] / a)) > POINT_TOL:
                reason = f"{why}; the direct solve differs from the model value by {model[j] / a - 1:+.2%}"
            else:
                continue
            line = int(lines[j]) if np.isfinite(lines[j]) and lines[j] >= 0 else None
            bad.append({"table": sweep.table or w.table, "line": line, "x": float(xs[j]),
                        "x_unit": "Hz" if tab.kind == "frequency" else "V", "reason": reason})
    return bad, solved
