"""Frequency sweeps and the peak over frequency at a given drive (over every drive, the master curve A(q):
:mod:`benchfit.simulate.master`).

The bench tracks the resonance: at each drive level the reading is the largest steady
response over frequency. With friction the response curve leans to higher frequency as the
drive rises (a hardening fold), so the largest response sits at the top of the upper branch.
:func:`peak_over_frequency` follows the branch upwards in frequency by continuation (each
orbit seeds the next), shortens the step where the amplitude changes quickly, stops once no
response further up can reach the best one (:func:`response_bound`: the friction never exceeds
1), and refines the maximum: Brent's search about every hump sampled near the top (continued from the
nearest orbit solved, in steps where Newton cannot jump), bisection on a fold.
"""

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np
from scipy.optimize import minimize_scalar

from benchfit.model import FOUR_OVER_PI, instability_drive, slip_onset_drive, stuck_resonance
from benchfit.simulate.pieces import SystemParams
from benchfit.simulate.steady import SteadyState, steady_state, stick_steady_state


@dataclass(frozen=True)
class PeakResponse:
    """Largest steady response over frequency at drive q (first harmonic and peak of u)."""

    q: float
    omega: float
    amplitude: float
    peak: float
    regime: str
    converged: bool
    omega_tol: float
    n_points: int
    message: str = ""
    friction_law: str = "exact Coulomb (event-driven)"
    points: list = field(default_factory=list, repr=False)
    #: the steady state at the peak (a continuation's seed; not part of the result's data)
    orbit: SteadyState | None = field(default=None, repr=False, compare=False)

    def to_dict(self, with_points=False):
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("points", "orbit")}
        if with_points:
            d["points"] = [asdict(r) for r in self.points]
        return d


def _continue(prev: SteadyState, eps, p, xi1, xi2, q, omega, **kw):
    """Steady state at a new (q, omega) seeded with a neighbouring orbit."""
    if prev is None or prev.regime == "stick" or not prev.converged:
        return steady_state(eps, p, xi1, xi2, q, omega, **kw)
    phase = (prev.omega * prev.t_section) % (2 * math.pi)
    state = np.array(prev.state0) * (q / prev.q if prev.q > 0 else 1.0)
    res = steady_state(eps, p, xi1, xi2, q, omega, x0=state, t_section=phase / omega, **kw)
    if not res.converged:
        res = steady_state(eps, p, xi1, xi2, q, omega, **kw)
    return res


def stick_peak(eps, p, xi1, xi2, q, kappa_contact=None):
    """Peak of the stuck response over frequency (Eq. 3, or the elastic 2-DOF response), if the damper
    stays stuck there."""
    if _elastic(kappa_contact):
        from benchfit.model import elastic
        from benchfit.simulate.jenkins_steady import stuck_steady_state

        om = elastic.stuck_peak(eps, p, xi1, xi2, kappa_contact)[0]
        return om, stuck_steady_state(SystemParams(eps, p, xi1, xi2, q, om), kappa_contact)
    m, k = 1.0 + eps, 1.0 + p
    zeta = xi1 + xi2 * math.sqrt(eps * p)
    c = 2.0 * zeta
    om = math.sqrt(k / m - c**2 / (2 * m**2))
    res = stick_steady_state(SystemParams(eps, p, xi1, xi2, q, om))
    return om, res


def frequency_sweep(eps, p, xi1, xi2, q, omegas, direction=None, **kw):
    """Steady states at the frequencies ``omegas``, each seeded with the previous orbit.

    ``direction`` "up" or "down" visits them in increasing or decreasing frequency, as a bench
    sweep would (so a branch is followed until it ends, and the jump shows where the bench sees
    it); None visits them in the given order. The results are in the order of ``omegas``.
    """
    omegas = np.asarray(omegas, dtype=float)
    if direction is None:
        order = np.arange(omegas.size)
    elif direction in ("up", "down"):
        order = np.argsort(omegas, kind="stable")
        order = order if direction == "up" else order[::-1]
    else:
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    out = [None] * omegas.size
    prev = None
    for i in order:
        prev = _continue(prev, eps, p, xi1, xi2, q, float(omegas[i]), **kw)
        out[i] = prev
    return out


def drive_sweep_at_frequency(eps, p, xi1, xi2, qs, omega, direction="up", **kw):
    """Steady states at one frequency over the drives ``qs`` (a drive sweep held at ``omega``), visited
    upwards or downwards in drive, each seeded with the previous orbit; in the order of ``qs``."""
    qs = np.asarray(qs, dtype=float)
    if direction not in ("up", "down"):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    order = np.argsort(qs, kind="stable")
    order = order if direction == "up" else order[::-1]
    out = [None] * qs.size
    prev = None
    for i in order:
        prev = _continue(prev, eps, p, xi1, xi2, float(qs[i]), float(omega), **kw)
        out[i] = prev
    return out


def _elastic(kappa_contact):
    return kappa_contact is not None and math.isfinite(kappa_contact)


def scan_range(eps, p, xi1, xi2, q, kappa_contact=None, step=0.02):
    """(lowest frequency, step, highest frequency or None for Omega1 + 0.3) of :func:`peak_over_frequency`'s
    scan at drive q past the slip onset: where the largest response can sit."""
    q3 = instability_drive(eps, p, xi1, xi2)
    if q > 1.05 * q3:
        # large motion: the inner conductor's own resonance (Omega = 1, Eq. 9) carries the maximum
        return 0.98, min(step, 0.004), 1.03
    if _elastic(kappa_contact):
        from benchfit.model import elastic

        # an elastic contact softens as it slips: the peak moves from the stuck mode towards the inner
        # conductor's own resonance (Omega = 1) well before the stability boundary, so the scan starts below it
        return min(0.98, 0.99 * elastic.stuck_common_mode(eps, p, kappa_contact)), step, None
    om1 = stuck_resonance(eps, p)
    if q < 0.6 * FOUR_OVER_PI:
        # partial slip: the response leans to higher frequency from the stuck resonance, so the
        # upper branch is followed from just below Omega1
        return om1 * (1.0 - 0.01), step, None
    # towards the stability boundary a branch near the inner conductor's resonance can carry it
    return min(0.95, 0.95 * om1), step, None


def peak_over_frequency(eps, p, xi1, xi2, q, *, omega_lo=None, omega_hi=None, step=0.02,
                        omega_tol=2e-5, keep_points=False, tol=1e-9, kappa_contact=None):
    """Largest steady amplitude over frequency at drive q, and where it occurs.

    ``kappa_contact`` (kt / k1) makes the contact elastic: the search then starts below the elastic stuck
    common mode, and the stuck regime ends at the elastic slip onset (:mod:`benchfit.model.elastic`)."""
    if _elastic(kappa_contact):
        from benchfit.model import elastic

        onset = elastic.slip_onset(eps, p, xi1, xi2, kappa_contact)
        om1, q_onset = elastic.stuck_common_mode(eps, p, kappa_contact), onset["q1"]
    else:
        om1, q_onset = stuck_resonance(eps, p), slip_onset_drive(eps, p, xi1, xi2)
    if q <= q_onset:
        om, res = stick_peak(eps, p, xi1, xi2, q, kappa_contact)
        if res is not None:
            return PeakResponse(q=q, omega=om, amplitude=res.amplitude, peak=res.peak,
                                regime="stick", converged=True, omega_tol=0.0, n_points=1,
                                message="closed form (stuck peak of Eq. 3)" if not _elastic(kappa_contact)
                                else "closed form (stuck peak of the elastic 2-DOF response)",
                                friction_law=res.friction_law)
    if omega_lo is not None:
        lo = omega_lo
    else:
        lo, step, hi_default = scan_range(eps, p, xi1, xi2, q, kappa_contact, step)
        omega_hi = hi_default if omega_hi is None else omega_hi
    hi = omega_hi if omega_hi is not None else om1 + 0.3
    kw = {"tol": tol, "kappa_contact": kappa_contact}
    pts = []
    om = lo
    prev = None
    h = step
    best = 0.0
    while om <= hi:
        if pts and out_of_reach(q, om, xi1, best, pts[-1]):
            break  # no steady state from here up can be the maximum, or a fold's top (_refine)
        cur = _continue(prev, eps, p, xi1, xi2, q, om, **kw)
        if prev is not None and h > 1e-4:
            change = abs(cur.amplitude - prev.amplitude) / max(prev.amplitude, 1e-12)
            # a large change, or a point that did not converge (often the top of a narrow peak a coarse
            # step landed on): shorten the step, so that the maximum is bracketed by converged points
            if change > 0.25 or not cur.converged:
                h *= 0.5
                om = prev.omega + h
                continue
        pts.append(cur)
        prev = cur
        if cur.converged:
            best = max(best, cur.amplitude)
        if _change_small(pts):
            h = min(step, h * 2.0)
        om = cur.omega + h
    return _refine(pts, eps, p, xi1, xi2, q, omega_tol, keep_points, kw)


#: a sampled response below this share of the largest is neither a candidate nor a fold's top in :func:`_refine`
NEAR_TOP = 0.9
#: a maximum at the scan's first point is followed down at most this many of its steps, and not below OMEGA_FLOOR
MAX_WALK_DOWN = 40
OMEGA_FLOOR = 0.5
#: a refinement point that does not converge from the nearest orbit is reached in steps of at most REACH_STEP (in
#: Omega), halved down to MIN_REACH_STEP where one does not converge, in at most MAX_REACH_SOLVES steady states
REACH_STEP = 1e-3
MIN_REACH_STEP = 1e-5
MAX_REACH_SOLVES = 60


def response_bound(q, omega, xi1):
    """An upper bound on the steady first harmonic of u at drive q and frequency omega, whatever the damper does.

    The inner conductor obeys u'' + 2 xi1 u' + u = q cos(omega t) - f (Eq. 2) with |f| <= 1, for the rigid slider
    (f = +-1 in slip, within 1 in stick) and the elastic contact alike (its spring force is the slider's); a signal
    bounded by 1 has a first harmonic of at most 4/pi, so |u_1| = |H(omega)| |q - f_1| <= |H(omega)| (q + 4/pi)
    with H(omega) = 1 / (1 - omega^2 + 2 i xi1 omega). Above omega = 1 it falls with omega."""
    return (q + FOUR_OVER_PI) / math.hypot(1.0 - omega * omega, 2.0 * xi1 * omega)


def out_of_reach(q, omega, xi1, best, last):
    """True when the scan can stop before ``omega``: above omega = 1 no response from there up can reach
    NEAR_TOP of the ``best`` converged one (:func:`response_bound`), and the ``last`` point sampled is not near
    the top either (it would start a fold whose next point decides it). What the scan then leaves out could
    change nothing :func:`_refine` finds."""
    return (omega > 1.0 and best > 0.0 and response_bound(q, omega, xi1) < NEAR_TOP * best
            and (not last.converged or last.amplitude <= NEAR_TOP * best))


def _change_small(pts):
    if len(pts) < 2:
        return False
    a, b = pts[-2].amplitude, pts[-1].amplitude
    return abs(b - a) / max(a, 1e-12) < 0.05


def _refine(pts, eps, p, xi1, xi2, q, omega_tol, keep_points, kw):
    """The largest response near the sampled points: Brent's search about the sampled maximum, and at every
    drop of the branch (a fold) the fold's edge and the largest response just below it, so that a maximum a
    coarse step straddled, or one on a nearly flat branch ending in a fold, is not missed."""
    good = [i for i, r in enumerate(pts) if r.converged]
    if not good:
        return PeakResponse(q=q, omega=math.nan, amplitude=math.nan, peak=math.nan, regime="",
                            converged=False, omega_tol=omega_tol, n_points=len(pts),
                            message="no converged steady state on the sweep",
                            points=pts if keep_points else [])
    n_eval = [len(pts)]

    def brent(seed, lo, hi):
        cache = {}

        def _reach(start, om):
            cur, h = start, REACH_STEP
            for _ in range(MAX_REACH_SOLVES):
                # the last step lands on om itself (cur.omega + (om - cur.omega) can miss it by a rounding)
                last = abs(om - cur.omega) <= h
                nxt = _continue(cur, eps, p, xi1, xi2, q, om if last else cur.omega + math.copysign(h, om - cur.omega),
                                **kw)
                n_eval[0] += 1
                if nxt.converged:
                    if last:
                        return nxt
                    cur, h = nxt, min(REACH_STEP, 2.0 * h)
                    cache[cur.omega] = cur
                else:
                    h *= 0.5
                    if h < MIN_REACH_STEP:
                        return None
            return None

        def neg_amp(om):
            # continued from the nearest orbit solved so far: Brent's later points are close to each other
            near = min((r for r in cache.values() if r.converged), key=lambda r: abs(r.omega - om), default=seed)
            near = near if abs(near.omega - om) < abs(seed.omega - om) else seed
            r = _continue(near, eps, p, xi1, xi2, q, float(om), **kw)
            if not r.converged and near.converged:
                # too far a jump for a sharp branch (Newton does not converge there from that orbit): continued
                # there in steps of at most REACH_STEP, halved where a step does not converge, each point kept
                r = _reach(near, float(om)) or r
            cache[float(om)] = r
            return -r.amplitude if r.converged else 0.0

        opt = minimize_scalar(neg_amp, bounds=(lo, hi), method="bounded", options={"xatol": omega_tol})
        n_eval[0] += opt.nfev
        found = [r for r in cache.values() if r.converged]
        return max(found, key=lambda r: r.amplitude) if found else None

    def fold_edge(a, b):
        while b.omega - a.omega > omega_tol:
            mid = _continue(a, eps, p, xi1, xi2, q, 0.5 * (a.omega + b.omega), **kw)
            n_eval[0] += 1
            if mid.converged and mid.amplitude >= 0.98 * a.amplitude:
                a = mid
            else:
                b = mid
        return a

    i = max(good, key=lambda k: pts[k].amplitude)
    best = pts[i]
    candidates = [(best, "")]
    # the converged neighbours (a point that did not converge brackets nothing)
    left = next((pts[k] for k in reversed(good) if k < i), None)
    right = next((pts[k] for k in good if k > i), None)
    at_end = i + 1 == len(pts)
    if left is None and right is not None and right.converged and right.amplitude > 0.7 * best.amplitude:
        # the largest sampled response is the scan's first point: the branch still rises below the start (a
        # contact that softens the stuck mode, or a large drive moving the peak towards Omega = 1 sooner than
        # scan_range assumed). Walk down with the scan's first step while it rises, then search that bracket
        h = right.omega - best.omega
        top, upper, lower = best, right, None
        for _ in range(MAX_WALK_DOWN):
            if top.omega - h <= OMEGA_FLOOR:
                break
            nxt = _continue(top, eps, p, xi1, xi2, q, top.omega - h, **kw)
            n_eval[0] += 1
            if not nxt.converged or nxt.amplitude <= top.amplitude:
                lower = nxt
                break
            top, upper = nxt, top
        if top is not best:
            candidates.append((top, "maximum below the start of the scan"))
        r = brent(top, lower.omega if lower is not None else top.omega - h, upper.omega)
        if r is not None:
            candidates.append((r, "maximum near the start of the scan" if top is best
                               else "maximum below the start of the scan"))
    if left is not None and right is not None and right.converged and left.converged and \
            right.amplitude > 0.7 * best.amplitude:
        # interior maximum on a smooth branch: Brent's bounded search, warm-started
        r = brent(best, left.omega, right.omega)
        if r is not None:
            candidates.append((r, ""))
    # every other hump the scan sampled near the top: refined, it can be the higher (two humps a step apart)
    for k in range(1, len(pts) - 1):
        a, b, c = pts[k - 1], pts[k], pts[k + 1]
        if k != i and a.converged and b.converged and c.converged and b.amplitude >= max(a.amplitude, c.amplitude) \
                and b.amplitude > NEAR_TOP * best.amplitude:
            r = brent(b, a.omega, c.omega)
            if r is not None:
                candidates.append((r, "the higher of two humps"))
    # every drop of the branch: its edge, and the largest response between the point before it and the edge
    drops = [j for j in range(len(pts) - 1)
             if pts[j].converged and pts[j + 1].amplitude < 0.9 * pts[j].amplitude
             and pts[j].amplitude > NEAR_TOP * best.amplitude]
    for j in drops:
        edge = fold_edge(pts[j], pts[j + 1])
        candidates.append((edge, "maximum at the fold of the upper branch"))
        start = pts[j - 1] if j > 0 and pts[j - 1].converged else pts[j]
        if edge.omega - start.omega > omega_tol:
            r = brent(start, start.omega, edge.omega)
            if r is not None:
                candidates.append((r, "interior maximum below a drop of the branch"))
    best, message = max(candidates, key=lambda c: c[0].amplitude)
    if at_end and best is pts[i]:
        message = "maximum at the end of the sweep range: widen omega_hi"
    return PeakResponse(q=q, omega=best.omega, amplitude=best.amplitude, peak=best.peak,
                        regime=best.regime, converged=best.converged and "end of the sweep" not in message,
                        omega_tol=omega_tol, n_points=n_eval[0], message=message or best.message,
                        friction_law=best.friction_law, points=pts if keep_points else [],
                        orbit=best if best.converged else None)
