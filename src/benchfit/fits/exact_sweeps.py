"""The exact simulator's response for every kind of damper-on sweep, as functions of the drive q.

The global exact fit models each point by the steady state the bench measured (Eq. 2, solved by
the event-driven simulator of :mod:`benchfit.simulate`), at the fit's fixed shape (eps, p, xi1,
xi2), so that only q = g V / D_w moves with the fitted parameters:

- a **peak-tracked** drive sweep: the largest response over frequency at q (the master curve);
- a **fixed-frequency** drive sweep at Omega = f / f0: the steady state at (q, Omega) on the branch
  the sweep direction follows (continuation in q upwards or downwards);
- a **frequency sweep at one drive**: the steady states at its frequencies at one q, continued in
  the sweep's direction (a jump appears where the bench would see it).

Each response is tabulated once on a grid in q and interpolated monotonically in log-log
(PCHIP); the grid spans a factor of 3 either side of the start values, and a fitted q outside it
is reported (:func:`outside_grid`). The tables are cached on disk by their inputs
(:mod:`benchfit.simulate.cache`).
"""

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from benchfit.errors import ComputationError
from benchfit.simulate.cache import cached

#: the tabulated grid spans this factor either side of the starting q
GRID_SPAN = 3.0


@dataclass
class Tabulated:
    """log A(q) on a grid of log q (one column per point when the sweep has several frequencies)."""

    log_q: np.ndarray
    log_a: np.ndarray  # (n_q,) or (n_q, n_points)
    kind: str
    label: str

    def __post_init__(self):
        self._f = PchipInterpolator(self.log_q, self.log_a, axis=0, extrapolate=True)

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
    """Non-converged entries interpolated along q from the converged ones; too few converged is an error."""
    a = np.array(amps, float)
    cols = a.reshape(a.shape[0], -1)
    for j in range(cols.shape[1]):
        ok = np.isfinite(cols[:, j]) & (cols[:, j] > 0)
        if ok.sum() < 4:
            raise ComputationError(f"exact steady states did not converge for the {label} "
                                   f"({int(ok.sum())} of {ok.size} drive levels)")
        if not ok.all():
            cols[~ok, j] = np.exp(np.interp(log_q[~ok], log_q[ok], np.log(cols[ok, j])))
    return np.log(cols.reshape(a.shape))


def _amp(r):
    return r.amplitude if (r is not None and r.converged and np.isfinite(r.amplitude)) else np.nan


def _contact_key(inputs, kappa_contact):
    """Cache inputs, with the contact only when it is elastic (so rigid keys stay what they were)."""
    return inputs if kappa_contact is None else {**inputs, "kappa_contact": float(kappa_contact)}


def fixed_frequency_curve(shape, q_points, omega, direction, label, per_decade=16, kappa_contact=None):
    """A(q) of a drive sweep held at ``omega``, followed in ``direction`` (Eq. 2, exact; ``kappa_contact``
    for an elastic contact)."""
    from benchfit.simulate import drive_sweep_at_frequency

    q_points = np.asarray(q_points, float)
    lo, hi = q_points.min() / GRID_SPAN, q_points.max() * GRID_SPAN
    grid = np.geomspace(lo, hi, max(int(per_decade * np.log10(hi / lo)) + 1, 8))
    def solve():
        return {"amplitude": [_amp(r) for r in drive_sweep_at_frequency(*shape, grid, omega, direction=direction,
                                                                        kappa_contact=kappa_contact)]}

    amps = cached("fixed_frequency", _contact_key({"shape": shape, "q": grid, "omega": omega, "direction": direction},
                                                  kappa_contact), solve)
    lq = np.log(grid)
    return Tabulated(lq, _fill(lq, amps["amplitude"], label), "fixed", label)


def frequency_sweep_table(shape, q0, omegas, direction, label, n=17, kappa_contact=None):
    """A at each of ``omegas`` for drives q0 / 3 .. 3 q0, each level swept in ``direction`` (Eq. 2, exact)."""
    from benchfit.simulate import frequency_sweep

    grid = q0 * np.geomspace(1.0 / GRID_SPAN, GRID_SPAN, n)

    def solve():
        return {"amplitude": [[_amp(r) for r in frequency_sweep(*shape, float(q), omegas, direction=direction,
                                                                kappa_contact=kappa_contact)]
                              for q in grid]}

    amps = cached("frequency_sweep", _contact_key({"shape": shape, "q": grid, "omega": np.asarray(omegas, float),
                                                   "direction": direction}, kappa_contact), solve)
    lq = np.log(grid)
    return Tabulated(lq, _fill(lq, amps["amplitude"], label), "frequency", label)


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
