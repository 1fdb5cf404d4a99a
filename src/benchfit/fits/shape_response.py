"""The exact response as a function of the shape: the full-shape exact fit's model.

Eq. 2's steady states depend on the drive q and the nondimensional shape only: (eps, p, xi1, xi2), and
kappa_contact for an elastic contact. The fit's shape parameters are theta = (xi1, c, Omega1[, log
kappa_contact]) with eps from the configuration (:func:`shape_of`: p = Omega1^2 (1 + eps) - 1 and xi2 = c /
sqrt(eps p) for the rigid slider; for an elastic contact Omega1 is its stuck common mode and p, xi2 follow
from it and the stuck peak, :func:`shape_at`).

A :class:`Tables` is every response the fit needs at one shape, solved by the event-driven simulator: the
master curve (peak over frequency) on a grid of q and each other sweep's tabulated response
(:mod:`benchfit.fits.exact_sweeps`). Every shape shares the same grids (they follow from the start g, D_w),
so log A is a vector per shape. :class:`LinearResponse` is log A linear in theta about a centre, its slopes
by forward differences (one :class:`Tables` per shape parameter, steps :data:`STEPS`): a function
evaluation of the fit costs an interpolation, not a master curve. The fit re-centres it at the fitted shape
until the direct solve there agrees with it within :data:`CHECK_TOL` in log A over the data's drives
(:func:`benchfit.fits.exact_fit.refit_exact`), so the reported model is the simulator's, and the covariance
is that of the linearised model at the optimum (Gauss-Newton).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import brentq

from benchfit.errors import ComputationError
from benchfit.fits import exact_sweeps
from benchfit.model import elastic
from benchfit.pools import process_pool
from benchfit.simulate.cache import cached

#: forward-difference steps: relative for xi1 and c, on (Omega1 - 1) for Omega1, absolute for log kappa
STEPS = {"xi1": 0.05, "c": 0.05, "omega1": 0.02, "log_kappa": 0.05}
#: the largest |log A| difference between the linear response and the direct solve at the fitted shape that
#: is accepted (the bench's noise is about 2e-2 in log A)
CHECK_TOL = 2e-3
#: the fit may move each shape parameter this many steps from the response's centre (then it is re-centred)
TRUST_STEPS = 10.0
#: the slopes are recomputed when the centre has moved by more than this many steps in any parameter
SLOPE_REUSE_STEPS = 3.0


def shape_of(theta, eps):
    """(eps, p, xi1, xi2) and kappa_contact (None: rigid) of the shape parameters ``theta`` (a dict)."""
    xi1, c, om = theta["xi1"], theta["c"], theta["omega1"]
    if "log_kappa" in theta:
        kappa = math.exp(theta["log_kappa"])
        return tuple(float(x) for x in shape_at(kappa, eps, om, xi1, c)), kappa
    p = om**2 * (1 + eps) - 1
    if p <= eps:
        raise ComputationError(f"Omega1 = {om:.5g} with eps = {eps:g} gives p = {p:.4g} <= eps")
    xi2 = min(max(c / math.sqrt(eps * p), 1e-9), 0.99)
    return (float(eps), float(p), float(xi1), float(xi2)), None


def shape_at(kappa, eps, omega_c, xi1, c):
    """(eps, p, xi1, xi2) of the contact kappa that keep what the stuck regime measured: the common mode at
    omega_c (p from it) and the stuck peak's height (xi2 from it; the rigid model's peak with damping c)."""
    p = elastic.p_for_common_mode(omega_c, eps, kappa)
    if p <= eps:
        raise ComputationError(f"kappa_contact {kappa:g}: the common mode {omega_c:.5g} needs p = {p:.4g} <= eps")
    p_rigid = elastic.p_for_common_mode(omega_c, eps, math.inf)
    xi2_rigid = min(max(c / math.sqrt(eps * p_rigid), 1e-9), 0.99)
    if math.isinf(kappa):
        return eps, p, xi1, xi2_rigid
    target = elastic.stuck_peak(eps, p_rigid, xi1, xi2_rigid, 1e12)[1]

    def gap(log_xi2):
        return math.log(elastic.stuck_peak(eps, p, xi1, math.exp(log_xi2), kappa)[1] / target)

    lo, hi = math.log(1e-6), math.log(0.9)
    if gap(lo) * gap(hi) > 0:
        raise ComputationError(f"kappa_contact {kappa:g}: no tube damping reproduces the stuck peak")
    return eps, p, xi1, math.exp(brentq(gap, lo, hi, xtol=1e-10))


def step_of(name, theta):
    """The forward-difference step of one shape parameter at ``theta``."""
    if name == "omega1":
        return STEPS[name] * (theta["omega1"] - 1.0)
    if name == "log_kappa":
        return STEPS[name]
    scale = theta[name] if name == "xi1" else max(theta["c"], 0.2 * theta["xi1"])
    return STEPS[name] * scale


@dataclass
class Tables:
    """The exact responses at one shape: the master curve's log A on the q grid (NaN where a level did not
    converge) and peak frequency, and each other sweep's log A table."""

    theta: dict
    shape: tuple
    kappa: float | None
    log_q: np.ndarray
    master_la: np.ndarray
    master_omega: np.ndarray
    sweeps: list  # [((weight index, sweep index), Tabulated)]


@dataclass
class ShapeModel:
    """Solves :class:`Tables` at any shape for one campaign (kept in memory; each solve is cached on disk)."""

    data: object
    eps: float
    q_grid: np.ndarray
    g0: float
    d0: list
    workers: int | None = None
    solved: dict = field(default_factory=dict)

    @staticmethod
    def _key(theta):
        return tuple(sorted((k, round(float(v), 12)) for k, v in theta.items()))

    def tables(self, theta) -> Tables:
        key = self._key(theta)
        if key not in self.solved:
            self.solved[key] = _solve((self.data, self.eps, self.q_grid, self.g0, self.d0, dict(theta)))
        return self.solved[key]

    def tables_many(self, thetas):
        """Several shapes at once: the missing ones solved in parallel processes (``workers``; every core by
        default), each a master curve and its sweep tables."""
        todo = list({self._key(t): t for t in thetas if self._key(t) not in self.solved}.values())
        # shapes already on the disk cache are read here: a process pool only for what must be simulated
        todo = [t for t in todo if not _on_disk(self.eps, self.q_grid, t)]
        workers = self.workers
        if workers is None:
            from benchfit.cpus import available_cpus

            workers = available_cpus()
        if workers > 1 and len(todo) > 1:
            jobs = [(self.data, self.eps, self.q_grid, self.g0, self.d0, dict(t)) for t in todo]
            with process_pool(min(workers, len(todo))) as pool:
                for t, tab in zip(todo, pool.map(_solve, jobs), strict=True):
                    self.solved[self._key(t)] = tab
        return [self.tables(t) for t in thetas]


def _master_key(shape, kappa, q_grid):
    method = "track" if kappa is None else "search"
    key = {"shape": shape, "q": q_grid, "method": method}
    return method, (key if kappa is None else {**key, "kappa_contact": float(kappa)})


def _on_disk(eps, q_grid, theta):
    """Whether the master curve at ``theta`` is in the disk cache already."""
    from benchfit.simulate.cache import lookup

    shape, kappa = shape_of(theta, eps)
    return lookup("master_curve", _master_key(shape, kappa, q_grid)[1]) is not None


def _solve(job):
    """:class:`Tables` at one shape (a process pool's job)."""
    from benchfit.simulate import master_curve

    data, eps, q_grid, g0, d0, theta = job
    shape, kappa = shape_of(theta, eps)

    # tracked for the rigid contact; searched at every level for an elastic one, where a second peak can
    # overtake the tracked one in partial slip (benchfit.fits.contact_curves._row_method)
    method, key = _master_key(shape, kappa, q_grid)

    def solve():
        curve = master_curve(*shape, q_grid, workers=1, method=method, kappa_contact=kappa)
        return {"amplitude": [r.amplitude if r.converged else math.nan for r in curve],
                "omega": [r.omega for r in curve]}

    curve = cached("master_curve", key, solve)
    amp = np.asarray(curve["amplitude"], float)
    la = np.where(np.isfinite(amp) & (amp > 0), np.log(np.where(amp > 0, amp, 1.0)), np.nan)
    sweeps = exact_sweeps.sweep_tables(data, shape, g0, d0, kappa_contact=kappa)
    return Tables(theta=theta, shape=shape, kappa=kappa, log_q=np.log(q_grid), master_la=la,
                  master_omega=np.asarray(curve["omega"], float), sweeps=sweeps)


def _on_levels(log_q, values, new_log_q):
    """``values`` given on the levels ``log_q`` (rows), read on ``new_log_q`` (PCHIP; the same levels: as is)."""
    if log_q.shape == new_log_q.shape and np.array_equal(log_q, new_log_q):
        return values
    return PchipInterpolator(log_q, values, axis=0, extrapolate=True)(new_log_q)


class LinearResponse:
    """log A linear in the shape parameters about ``centre`` (slopes from ``slopes``: {name: (step, Tables at
    centre + step)}); :meth:`at` gives the amplitude functions the fit's residual takes."""

    def __init__(self, centre: Tables, slopes: dict, names):
        self.centre = centre
        self.names = list(names)
        self.slope_tables = slopes
        ok = np.isfinite(centre.master_la)
        self.d_master = {}
        self.d_sweeps = {}
        for n in self.names:
            h, tab = slopes[n]
            ok &= np.isfinite(tab.master_la)
            self.d_master[n] = (tab.master_la - centre.master_la) / h
            # each shape's table has its own refined grid: the stepped one is read on the centre's levels
            self.d_sweeps[n] = [(b.log_at(a.log_q) - a.log_a) / h for (_, a), (_, b) in
                                zip(centre.sweeps, tab.sweeps, strict=True)]
        if ok.sum() < 10:
            raise ComputationError("exact master curve: too few converged levels for the full-shape fit "
                                   f"({int(ok.sum())} of {ok.size})")
        self.ok = ok
        self._last = None

    @classmethod
    def about(cls, model: ShapeModel, theta, names, reuse=None):
        """The linear response centred at ``theta``: its slopes solved there, or those of ``reuse`` (a
        LinearResponse) when its centre is within SLOPE_REUSE_STEPS steps of ``theta`` (a chord update)."""
        reusable = reuse is not None and all(abs(theta[n] - reuse.centre.theta[n]) <= SLOPE_REUSE_STEPS
                                             * abs(step_of(n, reuse.centre.theta)) for n in names)
        if reusable:
            centre = model.tables(theta)
            out = cls.__new__(cls)
            out.centre, out.names, out.slope_tables = centre, list(names), reuse.slope_tables
            out.d_master = reuse.d_master
            # each shape's sweep tables have their own refined levels: the slopes read on the new centre's
            out.d_sweeps = {n: [_on_levels(old.log_q, dj, new.log_q) for (_, old), (_, new), dj in
                                zip(reuse.centre.sweeps, centre.sweeps, d, strict=True)]
                            for n, d in reuse.d_sweeps.items()}
            out.ok = reuse.ok & np.isfinite(centre.master_la)
            out._last = None
            return out
        # the centre and its forward steps together (in parallel)
        centre = model.tables_many([theta, *({**theta, n: theta[n] + step_of(n, theta)} for n in names)])[0]
        slopes = {}
        for n in names:
            h = step_of(n, theta)
            slopes[n] = (h, model.tables({**theta, n: theta[n] + h}))
        return cls(centre, slopes, names)

    def offsets(self, theta):
        return {n: theta[n] - self.centre.theta[n] for n in self.names}

    def master_log_a(self, theta):
        """log A of the master curve on the converged grid levels at ``theta``."""
        dt = self.offsets(theta)
        la = self.centre.master_la + sum(self.d_master[n] * dt[n] for n in self.names)
        return la[self.ok]

    def peak_amplitude(self, theta):
        """The master curve A(q) at ``theta`` (monotone cubic in log-log, extrapolated)."""
        lq = self.centre.log_q[self.ok]
        interp = PchipInterpolator(lq, self.master_log_a(theta), extrapolate=True)
        return lambda q: np.exp(interp(np.log(q)))

    def sweep_tables(self, theta):
        dt = self.offsets(theta)
        out = []
        for j, (key, tab) in enumerate(self.centre.sweeps):
            la = tab.log_a + sum(self.d_sweeps[n][j] * dt[n] for n in self.names)
            out.append((key, exact_sweeps.Tabulated(tab.log_q, la, tab.kind, tab.label,
                                                    interval_error=tab.interval_error, filled=tab.filled)))
        return out

    def at(self, data, theta):
        """(per-weight amplitude functions, master curve function, sweep tables) at ``theta``; the last
        shape asked for is kept (the fit's finite differences in g, D_w ask for it many times)."""
        key = tuple(round(float(theta[n]), 15) for n in self.names)
        if self._last is None or self._last[0] != key:
            peak = self.peak_amplitude(theta)
            tables = self.sweep_tables(theta)
            self._last = (key, (exact_sweeps.assemble(data, peak, tables), peak, tables))
        return self._last[1]

    def error_against(self, direct: Tables, theta, q_lo, q_hi):
        """The largest |log A| difference between this response at ``theta`` and the direct solve ``direct``
        there: the master curve on the grid levels within the data's drives [q_lo, q_hi], every sweep table
        on its levels within them where the direct table's interval passed its refinement (the direct table is
        read there between its own levels, within a small fraction of CHECK_TOL)."""
        lq = self.centre.log_q
        ok = self.ok & np.isfinite(direct.master_la)
        inside = ok & (lq >= math.log(q_lo) - 0.25) & (lq <= math.log(q_hi) + 0.25)
        dt = self.offsets(theta)
        la = self.centre.master_la + sum(self.d_master[n] * dt[n] for n in self.names)
        err = float(np.max(np.abs(la[inside] - direct.master_la[inside]))) if inside.any() else 0.0
        for (_, a), (_, b) in zip(self.sweep_tables(theta), direct.sweeps, strict=True):
            near = (a.log_q >= math.log(q_lo) - 0.25) & (a.log_q <= math.log(q_hi) + 0.25)
            near &= b.error_at(np.exp(a.log_q)) <= exact_sweeps.REFINE_TOL
            diff = np.abs(a.log_a - b.log_at(a.log_q))
            if near.any():
                err = max(err, float(np.max(diff[near])))
        return err
