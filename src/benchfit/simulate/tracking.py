"""Peak tracking: the master curve by following the resonance peak from one drive level to the next.

:func:`benchfit.simulate.sweep.peak_over_frequency` searches each level afresh (a continuation
scan across the resonance, then a refinement): robust, and about 40 steady states a level. Along a
master curve the peak moves smoothly with q, so the previous level's peak orbit, scaled to the new
drive, is an excellent start: :func:`track_peak` solves at the extrapolated peak frequency and at
two neighbours, and walks the vertex of the parabola through the three (successive parabolic
interpolation) until it moves less than the frequency tolerance, each steady state seeded by the
nearest one; it then walks down the branch by the search's step until the response has fallen well
below the peak (a higher hump there, which grows from q ~ 0.6 * 4/pi, hands the level to the
search). A level whose three points are not a clean interior maximum (a fold: the branch
drops by more than 10 % beside the peak; a point that does not converge; a vertex that keeps
running away) is handed back to the search, and so is every level from 0.95 to 1.25 times 4/pi
(where the large-motion peak, near Omega = 1, overtakes the tracked one), and
:func:`track_master_curve` says how each level was found. The search stays the reference that tests
the tracker (``benchmarks/bench_simulate.py``).
"""

import math

import numpy as np

from benchfit.model import FOUR_OVER_PI, slip_onset_drive
from benchfit.simulate.steady import steady_state

#: a neighbour of the peak more than this far below it means a fold or a jump: the level is searched
DROP = 0.9
MAX_STEPS = 8
#: levels from LARGE_MOTION_FROM to LARGE_MOTION_TO times 4/pi are searched: past 4/pi the large-motion branch
#: (Eq. 9), which peaks near Omega = 1, far from the tracked partial-slip peak, overtakes it (with an elastic
#: contact the tracker otherwise stayed on the lower peak, up to 70 % low); above, the tracker follows the
#: large-motion peak from the last searched level
LARGE_MOTION_FROM = 0.95
LARGE_MOTION_TO = 1.25


def _solve(seed, shape, q, omega, counter, tol, kappa_contact=None):
    from benchfit.simulate.sweep import _continue

    counter[0] += 1
    return _continue(seed, *shape, q, float(omega), tol=tol, kappa_contact=kappa_contact)


def track_peak(shape, q, seed, omega0, h, omega_tol=2e-5, tol=1e-9, kappa_contact=None):
    """The largest steady amplitude near ``omega0`` at drive q, from the orbit ``seed``.

    Returns ``(best SteadyState, steady states solved, bracket half-width)``, or ``(None, solved, h)``
    when the level is not a clean interior maximum near ``omega0`` (the caller searches it then).
    """
    n = [0]
    pts = {}

    def at(om, near):
        r = _solve(near, shape, q, om, n, tol, kappa_contact)
        pts[float(om)] = r
        return r

    c = at(omega0, seed)
    if not c.converged or c.regime == "stick":
        return None, n[0], h
    at(omega0 - h, c)
    at(omega0 + h, c)
    for _ in range(MAX_STEPS):
        oms = np.array(sorted(pts))
        amps = np.array([pts[o].amplitude if pts[o].converged else -math.inf for o in oms])
        i = int(np.argmax(amps))
        if i == 0 or i == oms.size - 1:
            # the maximum is outside the bracket: step out in its direction (the peak moved further)
            if any(not pts[o].converged for o in oms):
                return None, n[0], h
            edge = oms[i]
            step = (oms[1] - oms[0]) if i == 0 else (oms[-1] - oms[-2])
            at(edge - 2 * step if i == 0 else edge + 2 * step, pts[edge])
            continue
        x = oms[i - 1:i + 2]
        y = amps[i - 1:i + 2]
        if not np.all(np.isfinite(y)) or min(y[0], y[2]) < DROP * y[1]:
            return None, n[0], h
        d = (x[1] - x[0]) * (y[1] - y[2]) - (x[1] - x[2]) * (y[1] - y[0])
        if d == 0:
            break
        v = x[1] - 0.5 * ((x[1] - x[0]) ** 2 * (y[1] - y[2]) - (x[1] - x[2]) ** 2 * (y[1] - y[0])) / d
        if not (x[0] < v < x[2]):
            return None, n[0], h
        if abs(v - x[1]) < omega_tol or min(abs(v - x[0]), abs(v - x[2])) < 0.5 * omega_tol:
            break
        at(v, pts[float(x[1])])
        # shrink the bracket about the new vertex for the next parabola
        keep = sorted(pts, key=lambda o: abs(o - v))[:3]
        pts = {o: pts[o] for o in keep}
    else:
        return None, n[0], h
    good = [r for r in pts.values() if r.converged]
    best = max(good, key=lambda r: r.amplitude)
    width = max(abs(o - best.omega) for o in pts)
    return best, n[0], min(max(width, 4 * omega_tol), 0.01)


#: the walk below a tracked peak (:func:`_higher_below`): the search's step, and the fraction of the peak below
#: which the branch has left it
BELOW_STEP = 0.02
BELOW_DIP = 0.8


def _higher_below(shape, q, best, counter, tol, kappa_contact=None):
    """True when the branch below the tracked peak ``best`` rises again: walking down in frequency from the peak
    by the search's step (each orbit seeding the next) to the search's lowest frequency, until the response has
    fallen below BELOW_DIP of the peak. In partial slip towards 4/pi the response has two humps on
    one branch, the fold-side one the tracker follows and a higher one nearer Omega = 1 that grows with q (the
    paper's shape on a fine grid: the tracked curve was 0.6-29 % low from 0.64 to 0.95 * 4/pi); the search finds
    the higher one. A point that does not converge also hands the level to the search."""
    from benchfit.simulate.sweep import scan_range

    lo = scan_range(*shape, q, kappa_contact)[0]
    seed, om = best, best.omega - BELOW_STEP
    while om >= lo:
        r = _solve(seed, shape, q, om, counter, tol, kappa_contact)
        # away from a single peak the branch only falls: a rise is another hump (its top may lie between the
        # walk's points: p = 0.27 at 0.64 * 4/pi, 0.1 % above the tracked peak, straddled by the 0.02 steps)
        if not r.converged or r.amplitude > seed.amplitude * (1 + 1e-9):
            return True
        if r.amplitude < BELOW_DIP * best.amplitude:
            return False
        seed, om = r, om - BELOW_STEP
    return False


def track_master_curve(eps, p, xi1, xi2, qs, omega_tol=2e-5, tol=1e-9, kappa_contact=None):
    """Peak over frequency at each drive in ``qs`` (any order; solved in increasing q), tracking the peak
    from level to level and searching where it cannot be tracked. Returns PeakResponse objects in the
    order of ``qs``, each saying how it was found (``message``) and how many steady states it took."""
    from benchfit.simulate.sweep import PeakResponse, peak_over_frequency

    shape = (eps, p, xi1, xi2)
    qs = [float(q) for q in qs]
    order = np.argsort(qs, kind="stable")
    out = [None] * len(qs)
    kc = {"kappa_contact": kappa_contact}
    if kappa_contact is not None and math.isfinite(kappa_contact):
        from benchfit.model import elastic

        q1 = elastic.slip_onset(*shape, kappa_contact)["q1"]
    else:
        q1 = slip_onset_drive(*shape)
    prev = None  # (SteadyState at the previous peak, previous peak omega, omega shift per log q)
    h = 2e-3
    for k in order:
        q = qs[k]
        res = None
        if LARGE_MOTION_FROM * FOUR_OVER_PI <= q < LARGE_MOTION_TO * FOUR_OVER_PI:
            searched = peak_over_frequency(*shape, q, omega_tol=omega_tol, tol=tol, **kc)
            res = PeakResponse(**{**searched.to_dict(), "message": "searched (near or past 4/pi, where the "
                                  f"large-motion peak can overtake the tracked one); {searched.message}"})
        elif prev is not None and q > q1:
            seed, om_prev, lq_prev, slope = prev
            guess = om_prev + slope * (math.log(q) - lq_prev)
            best, n, h_new = track_peak(shape, q, seed, guess, h, omega_tol, tol, kappa_contact)
            if best is not None:
                counter = [n]
                if _higher_below(shape, q, best, counter, tol, kappa_contact):
                    best = None  # a higher hump below the tracked peak: the level is searched
                n = counter[0]
            if best is not None:
                res = PeakResponse(q=q, omega=best.omega, amplitude=best.amplitude, peak=best.peak,
                                   regime=best.regime, converged=True, omega_tol=omega_tol, n_points=n,
                                   message="tracked from the previous level")
                slope = (best.omega - om_prev) / (math.log(q) - lq_prev) if q != math.exp(lq_prev) else 0.0
                prev, h = (best, best.omega, math.log(q), slope), h_new
            else:
                searched = peak_over_frequency(*shape, q, omega_tol=omega_tol, tol=tol, **kc)
                res = PeakResponse(**{**searched.to_dict(), "n_points": searched.n_points + n,
                                      "message": f"searched (not trackable here: a fold or a jump); "
                                                 f"{searched.message}"})
        if res is None:
            res = peak_over_frequency(*shape, q, omega_tol=omega_tol, tol=tol, **kc)
        if not res.message.startswith("tracked"):
            prev = None
            if res.converged and res.regime != "stick":
                orbit = steady_state(*shape, q, res.omega, tol=tol, **kc)
                if orbit.converged:
                    prev = (orbit, res.omega, math.log(q), 0.0)
                    res = PeakResponse(**{**res.to_dict(), "n_points": res.n_points + 1})
        out[k] = res
    return out
