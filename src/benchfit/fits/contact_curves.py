"""The elastic contact's exact master curves A(q; kappa) at any contact u = 1 / kappa (:class:`Curves`: solved on
demand, cached in memory and on disk, monotone cubic in log q between the solved drives) and their slopes in the
smooth shape (:class:`Slopes`), for the contact comparison (:mod:`benchfit.fits.contact`)."""

import math

import numpy as np
from scipy.interpolate import PchipInterpolator

from benchfit.errors import ComputationError
from benchfit.fits.shape_response import shape_at, step_of
from benchfit.model import elastic
from benchfit.pools import process_pool

#: the contacts u = 1 / kappa the profile starts from (0 is the rigid slider); it is refined about its minimum
U_GRID = (0.0, 1 / 60, 1 / 25, 1 / 12, 1 / 7, 1 / 4.5, 1 / 3.2, 1 / 2.4, 1 / 1.7, 1 / 1.2)
Q_LEVELS = 24


class Curves:
    """Exact master curves A(q) at any contact u = 1 / kappa, computed on demand (cached in memory and on
    disk): each on its own drives (:func:`_row_drives`), monotone cubic in log q between them and the stuck
    line below the slip onset. No interpolation across kappa: the curve's features (a steep rise where the
    slip pattern changes, near q ~ 0.1 for kappa ~ 3) move with kappa, so every kappa the fit evaluates is
    simulated. ``smooth`` (omega_c, xi1, c) solves a curve at another smooth shape than the reference one (for
    the slopes of :class:`Slopes`)."""

    def __init__(self, eps, omega_c, xi1, c, q_lo, q_hi, workers=None):
        self.args = (eps, omega_c, xi1, c)
        self.q_lo, self.q_hi = q_lo, q_hi
        self.workers = workers
        self._rows = {}
        self._funcs = {}
        self.solved = 0

    def _key(self, u, smooth=None):
        return (round(float(u), 10), None if smooth is None else tuple(round(float(x), 14) for x in smooth))

    def prefetch(self, us, smooth=None):
        """Solve the curves of several contacts at once (in parallel processes); ``us`` may hold (u, smooth)
        pairs."""
        from benchfit.simulate.cache import cached, lookup

        todo = []
        for item in us:
            u, sm = item if isinstance(item, tuple) else (item, smooth)
            k = self._key(u, sm)
            if k in self._rows or any(t[0] == k for t in todo):
                continue
            shape, kc, q, key = self._job(u, sm)
            got = lookup("master_curve_contact", key)
            if got is None:
                todo.append((k, shape, kc, q, key))
            else:
                self._rows[k] = (np.asarray(got["q"], float) if "q" in got else q, got)
        for (k, _shape, _kc, _q, key), curve in zip(todo, _solve_rows([(t[1], t[2], t[3]) for t in todo],
                                                                   self.workers), strict=True):
            got = cached("master_curve_contact", key, lambda curve=curve: curve)
            self._rows[k] = (np.asarray(got["q"], float), got)
            self.solved += 1

    def _job(self, u, smooth=None):
        kappa = math.inf if u <= 0 else 1.0 / u
        eps = self.args[0]
        shape = shape_at(kappa, eps, *(self.args[1:] if smooth is None else smooth))
        kc = None if math.isinf(kappa) else kappa
        q = _row_drives(shape, kc, self.q_lo, self.q_hi)
        return shape, kc, q, {"shape": shape, "kappa": str(kappa), "q": q, "method": _row_method(kc),
                              "jumps": "bisected" if kc is None else REFINED}

    def row(self, u, smooth=None):
        """log A as a function of log q for the contact u (built once per contact)."""
        k = self._key(u, smooth)
        if k in self._funcs:
            return self._funcs[k]
        if k not in self._rows:
            self.prefetch([(u, smooth)])
        q, got = self._rows[k]
        amp = np.asarray(got["amplitude"], float)
        if not np.all(np.isfinite(amp)):
            bad = q[~np.isfinite(amp)]
            kappa = math.inf if u <= 0 else 1.0 / u
            raise ComputationError(f"exact master curve at kappa_contact {kappa:g}: no converged peak at "
                                   f"q = {', '.join(f'{v:.3g}' for v in bad[:4])}")
        lq, la = np.log(q), np.log(amp)
        spline = PchipInterpolator(lq, la, extrapolate=True)

        def log_amp(x):
            return np.where(x < lq[0], la[0] + (x - lq[0]), spline(x))

        self._funcs[k] = log_amp
        return log_amp

    def amplitude(self, q, u):
        """A at drives q for the contact u = 1 / kappa (u = 0: rigid)."""
        return np.exp(self.row(u)(np.log(np.asarray(q, float))))


#: the smooth shape parameters the profile refits at every contact (kappa's correlations with them reach its
#: interval)
SMOOTH = ("omega1", "xi1", "c")


class Slopes:
    """d log A / d theta of the smooth shape parameters (omega_c, xi1, c) at the contact ``u_ref``, by forward
    differences (:data:`benchfit.fits.shape_response.STEPS`) about the curves' reference shape, as functions of
    log q; the profile borrows them at the contacts near ``u_ref``."""

    def __init__(self, curves: Curves, u_ref):
        eps, om, xi1, c = curves.args
        self.ref = {"omega1": om, "xi1": xi1, "c": c}
        self.u_ref = float(u_ref)
        self.steps = {n: step_of(n, self.ref) for n in SMOOTH}
        self.smooths = {n: tuple(self.ref[m] + (self.steps[n] if m == n else 0.0) for m in SMOOTH) for n in SMOOTH}
        self.curves = curves

    def jobs(self):
        return [(self.u_ref, sm) for sm in self.smooths.values()]

    def offset(self, log_q, theta):
        """log A(theta) - log A(reference) at log q, to first order."""
        base = self.curves.row(self.u_ref)(log_q)
        out = 0.0
        for n in SMOOTH:
            d = theta[n] - self.ref[n]
            if d != 0.0:
                out = out + (self.curves.row(self.u_ref, self.smooths[n])(log_q) - base) / self.steps[n] * d
        return out


#: levels just above the stability boundary q3, at q3 (1 + geomspace(ABOVE_Q3)): the large-motion branch rises from
#: the plateau there, steeply at first (on q3 * linspace(0.9, 1.1, 9) the rigid row was 5.6 % low at q = 1.30 and
#: 0.5-0.7 % low from 1.45 to 1.8)
ABOVE_Q3 = (0.003, 0.6, 12)
#: and below it, at q3 (1 - geomspace(BELOW_Q3)): the fold levels and the plateau's end about 4/pi
BELOW_Q3 = (0.003, 0.3, 10)


def _row_drives(shape, kappa, q_lo, q_hi):
    """Drives of one tabulated curve: its slip onset q1 (below it the stuck response is a straight line in
    log-log, used exactly), Q_LEVELS levels from q1 to q_hi, and more about the stability boundary q3, where
    the curve jumps to the large-motion branch, and along that branch's steep rise (ABOVE_Q3)."""
    from benchfit.model import instability_drive, slip_onset_drive

    q1 = slip_onset_drive(*shape) if kappa is None else elastic.slip_onset(*shape, kappa)["q1"]
    q1 = min(max(q1, q_lo), q_hi / 1.5)
    q = q1 * np.geomspace(1.0, q_hi / q1, Q_LEVELS + 1)
    q3 = instability_drive(*shape)
    near = q3 * np.concatenate([1.0 - np.geomspace(*BELOW_Q3), [1.0], 1.0 + np.geomspace(*ABOVE_Q3)])
    q = np.concatenate([q, near[(near > q1 * 1.01) & (near < q_hi)]])
    return np.unique(q)


#: a step of log A between two levels beyond this, and steeper than three times both neighbouring steps, is a
#: jump of the curve: it is located by bisection
JUMP_LOG_A = 0.01
JUMP_BISECTIONS = 7


def _jumps(q, amp):
    """Indices i where A jumps between levels i - 1 and i in partial slip (below 0.95 * 4/pi): log A rises by
    more than JUMP_LOG_A and its slope in log q is over three times both neighbouring steps'."""
    from benchfit.model import FOUR_OVER_PI

    lq, la = np.log(q), np.log(amp)
    slope = np.diff(la) / np.diff(lq)
    out = []
    for i in range(1, slope.size - 1):
        if q[i + 1] >= 0.95 * FOUR_OVER_PI or not np.all(np.isfinite(slope[i - 1:i + 2])):
            continue
        if la[i + 1] - la[i] > JUMP_LOG_A and slope[i] > 3 * max(slope[i - 1], slope[i + 1], 0.0):
            out.append(i + 1)
    return out


def _row_method(kappa):
    """The rigid contact's curve is tracked from level to level; an elastic contact's is searched at every
    level: in partial slip a second peak can overtake the tracked one without a fold the tracker would see
    (kappa ~ 5: the tracked curve was 4.6 % low over q 0.28-0.44 at kappa 4.97 and right at 5.01, which made
    the profile ragged there). The search costs about 1.7 times the tracking on these curves."""
    return "track" if kappa is None else "search"


def _solve_row(job):
    """One tabulated contact: the peak over frequency at every level, tracked for the rigid contact
    (:mod:`benchfit.simulate.tracking`) and searched for an elastic one (:func:`_row_method`).

    An elastic contact's curve has features between levels: it can jump in partial slip (about 5 % near q ~ 0.1
    at kappa 3: the slip pattern changes at the same frequency), and where a second peak over frequency
    overtakes the first the curve is the larger of two and has a kink (the peak's frequency jumps: at kappa
    4.78, 1.1175 at q = 0.152, 1.1084 at 0.191 and 1.1183 at 0.241). Interpolated across one level step, either
    puts an error of a few % on the points inside it (2 % at kappa 4.78, q = 0.208), which moves with kappa and
    made the profile ragged; so can a steep rise inside one step (at kappa 5.03, 1.7 % between q = 0.030 and
    0.038, just above the slip onset). So every step in partial slip (below 0.95 * 4/pi, where the jumps of
    :func:`_jumps` and the switches of peak of :func:`_switches` lie) is refined (:func:`_refine`): halved until the
    monotone cubic through the levels is within REFINE_LOG_A of the curve at each step's midpoint (and a switch
    is bracketed within SWITCH_OMEGA in the peak's frequency), or the step is 2 ** -REFINE_DEPTH of the level
    step."""
    from benchfit.simulate import master_curve
    from benchfit.simulate.sweep import peak_over_frequency

    shape, kappa, q = job
    curve = master_curve(*shape, q, method=_row_method(kappa), workers=1, kappa_contact=kappa)
    rows = [(float(qq), r.amplitude if r.converged else math.nan, r.omega) for qq, r in zip(q, curve, strict=True)]

    def peak(m):
        r = peak_over_frequency(*shape, m, kappa_contact=kappa)
        return (m, r.amplitude, r.omega) if r.converged else None

    q_arr, a_arr = np.asarray(q, float), np.array([t[1] for t in rows])
    if kappa is None:  # the rigid contact's tracked curve: its jumps bisected (its cached rows keep this rule)
        extra = []
        for i in _jumps(q_arr, a_arr):
            extra += _bisect_jump(rows[i - 1], rows[i], peak)
    else:
        from benchfit.model import FOUR_OVER_PI

        # the jumps and the switches lie in partial slip too: every step there is refined, a switch also bracketed
        partial = [i for i in range(1, len(rows)) if q_arr[i] < 0.95 * FOUR_OVER_PI]
        switches = set(_switches(q_arr, a_arr, np.array([t[2] for t in rows])))
        extra = _refine(rows, partial, switches, peak)
    rows = sorted(rows + extra)
    return {"q": [t[0] for t in rows], "amplitude": [t[1] for t in rows], "omega": [t[2] for t in rows]}


def _bisect_jump(lo, hi, peak):
    """A jump between the levels lo and hi located by JUMP_BISECTIONS bisections (the points solved)."""
    extra = []
    for _ in range(JUMP_BISECTIONS):
        mid = peak(math.sqrt(lo[0] * hi[0]))
        if mid is None:
            break
        extra.append(mid)
        # the jump is on the side whose log A differs more from the midpoint's
        if abs(math.log(mid[1] / lo[1])) < abs(math.log(hi[1] / mid[1])):
            lo = mid
        else:
            hi = mid
    return extra


#: where a second peak over frequency overtakes the first, the peak's frequency moves by more than this between
#: levels (the stuck peak's half-width zeta Omega_c is about 0.003 for the paper's cavity) ...
SWITCH_OMEGA = 2e-3
#: ... and by more than this many times as much as over either neighbouring step
SWITCH_RATIO = 2.0
#: a refined step is split until the monotone cubic through the levels solved so far is within this of the curve
#: at its midpoint
REFINE_LOG_A = 3e-3
#: or until it is 2 ** -REFINE_DEPTH of the level step; beyond every step's midpoint at most REFINE_BUDGET points are
#: solved, the worst steps first (the contact mode's resonances with odd harmonics of the drive put narrow features
#: about the stability boundary: at kappa 4.78 the unbounded refinement solved 85 points between q = 0.95 and 1.2)
REFINE_DEPTH = 7
REFINE_BUDGET = 32
#: the refinement rule, part of an elastic row's cache key
REFINED = (f"partial slip, jumps and peak switches refined against the monotone cubic to {REFINE_LOG_A:g} in log A, "
           f"depth {REFINE_DEPTH}, budget {REFINE_BUDGET}")


def _switches(q, amp, omega):
    """Indices i where the peak's frequency jumps between levels i - 1 and i in partial slip (below 0.95 *
    4/pi): by more than SWITCH_OMEGA and SWITCH_RATIO times both neighbouring steps' (a second peak overtakes,
    or gives way)."""
    from benchfit.model import FOUR_OVER_PI

    d = np.abs(np.diff(np.asarray(omega, float)))
    out = []
    for i in range(d.size):
        finite = np.isfinite(d[i]) and np.isfinite(amp[i]) and np.isfinite(amp[i + 1])
        if q[i + 1] >= 0.95 * FOUR_OVER_PI or not finite:
            continue
        if d[i] <= SWITCH_OMEGA:
            continue
        nb = [j for j in (i - 1, i + 1) if 0 <= j < d.size and np.isfinite(d[j])]
        # one level on the other peak: its frequency jumps there and back
        back = any(d[j] > SWITCH_OMEGA and (omega[j + 1] - omega[j]) * (omega[i + 1] - omega[i]) < 0 for j in nb)
        if back or d[i] > SWITCH_RATIO * max((d[j] for j in nb), default=0.0):
            out.append(i + 1)
    return out


def _refine(rows, steps, switches, peak):
    """Points solved in the steps ``rows[i - 1]``-``rows[i]`` (levels (q, A, omega)) for i in ``steps``: each
    step's midpoint (in log q), then the halves of every step whose midpoint is more than REFINE_LOG_A off the
    monotone cubic through the levels solved so far or, in the ``switches`` steps, across which the peak's
    frequency moves by more than SWITCH_OMEGA; the worst first, to REFINE_DEPTH halvings and REFINE_BUDGET
    points beyond the midpoints."""
    import heapq

    nodes = {t[0]: t for t in rows if np.isfinite(t[1])}
    extra = []
    work = [(-math.inf, k, rows[i - 1], rows[i], REFINE_DEPTH, i in switches) for k, i in enumerate(steps)
            if np.isfinite(rows[i - 1][1]) and np.isfinite(rows[i][1])]
    heapq.heapify(work)
    count, budget = len(work), len(work) + REFINE_BUDGET
    while work and len(extra) < budget:
        _, _, lo, hi, depth, switch = heapq.heappop(work)
        mid = peak(math.sqrt(lo[0] * hi[0]))
        if mid is None:
            continue
        pts = sorted(nodes.values())
        cubic = PchipInterpolator(np.log([t[0] for t in pts]), np.log([t[1] for t in pts]))
        err = abs(math.log(mid[1]) - float(cubic(math.log(mid[0]))))
        nodes[mid[0]] = mid
        extra.append(mid)
        jump = switch and abs(hi[2] - lo[2]) > SWITCH_OMEGA
        if depth > 1 and (err > REFINE_LOG_A or jump):
            key = -max(err, REFINE_LOG_A * 1.01 if jump else 0.0)
            for a, b in ((lo, mid), (mid, hi)):
                count += 1
                heapq.heappush(work, (key, count, a, b, depth - 1, switch))
    return extra


def _solve_rows(jobs, workers):
    """The missing curves, one per process (every core by default)."""
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(jobs) <= 1:
        return [_solve_row(j) for j in jobs]
    from benchfit.simulate import compile_ahead

    compile_ahead.ready("elastic")  # so that the workers load the kernel, not compile it each
    with process_pool(min(workers, len(jobs))) as pool:
        return list(pool.map(_solve_row, jobs))
