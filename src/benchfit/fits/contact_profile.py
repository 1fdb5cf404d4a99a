"""The contact profile's minimum in u = 1 / kappa and kappa's interval read off it, for the contact comparison
(:mod:`benchfit.fits.contact`; ``prof`` is its profile: chi-square at any u, every other parameter refitted)."""

import math

import numpy as np

from benchfit.fits.contact_curves import U_GRID

#: relative steps about the profile's minimum in u at which the interval is read (both sides)
INTERVAL_STEPS = (0.02, 0.05, 0.1, 0.2, 0.35, 0.6)
#: parabolic steps of the minimum's refinement between the best contact's neighbours
MINIMUM_STEPS = 4
#: grid contacts within this of the grid's best chi-square are explored too (the profile is bumpy where the
#: partial-slip jump sweeps across the data's drives: at kappa 10, 88.7 at 10, 105 at 12, 94.7 at 16.5)
CANDIDATE_RISE = 20.0
#: the second round of midpoints: between solved neighbours more than this ratio apart in u, beside a contact within
#: REFINE_RISE of the best
REFINE_RATIO = 1.2
REFINE_RISE = 8.0


def _minimum(prof, curves):
    """u at the profile's minimum: the coarse grid; the geometric midpoints on both sides of every grid contact
    within CANDIDATE_RISE of the best (solved together); a finer round of midpoints between solved neighbours
    near the best (REFINE_RATIO, REFINE_RISE); then MINIMUM_STEPS steps of successive parabolic interpolation
    about the best contact so far, between its grid neighbours. The interval's scan then refines it
    (:func:`_kappa_interval`)."""
    chi = {u: prof.chi2(u) for u in U_GRID}
    best = min(U_GRID, key=chi.get)
    if best == 0.0:
        # the rigid contact is the best of the grid: the stiff contacts between it and the grid's stiffest are
        # the costliest curves and cannot lower chi-square by much (the comparison then reads p = 0.5)
        return 0.0
    mids = set()
    for i, u in enumerate(U_GRID):
        if u > 0 and chi[u] <= chi[best] + CANDIDATE_RISE:
            for j in (i - 1, i + 1):
                if 0 < j < len(U_GRID):
                    mids.add(math.sqrt(u * U_GRID[j]))
                elif j == 0:  # towards the rigid contact: halfway in u
                    mids.add(0.5 * u)
    curves.prefetch(sorted(mids))
    for u in mids:
        prof.chi2(u)
    # a second, finer round: between every pair of neighbouring contacts solved so far that are still wider apart
    # than REFINE_RATIO and of which one lies within REFINE_RISE of the best, the geometric midpoint (a narrow
    # minimum sits between the first round's points: kappa 10, seed 3 had 97.1 at 12 and 97.4 at 9.2, 88.2 at 10.5)
    best_x = min(x for u, x in prof.table() if u > 0)
    solved = sorted(u for u, _ in prof.table() if u > 0)
    finer = {math.sqrt(a * b) for a, b in zip(solved[:-1], solved[1:], strict=True)
             if b / a > REFINE_RATIO and min(prof.chi2(a), prof.chi2(b)) <= best_x + REFINE_RISE}
    curves.prefetch(sorted(finer))
    for u in finer:
        prof.chi2(u)
    best = min((u for u, _ in prof.table() if u > 0), key=prof.chi2)
    below, above = [u for u in U_GRID if u < best], [u for u in U_GRID if u > best]
    lo, hi = (below[-1] if below else best), (above[0] if above else best)

    def bracketed():  # the contacts solved in [lo, hi] (the profile keys contacts rounded to 1e-10)
        return sorted(u for u, _ in prof.table() if lo - 1e-9 <= u <= hi + 1e-9)

    for _ in range(MINIMUM_STEPS):
        pts = bracketed()
        x0 = min(pts, key=prof.chi2)
        j = pts.index(x0)
        if len(pts) < 2:
            break
        if j == 0 or j == len(pts) - 1:  # at an end of the bracket: halve towards it
            u = 0.5 * (x0 + pts[1 if j == 0 else -2])
        else:
            a, b = pts[j - 1], pts[j + 1]
            ya, y0, yb = prof.chi2(a), prof.chi2(x0), prof.chi2(b)
            den = (x0 - a) * (y0 - yb) - (x0 - b) * (y0 - ya)
            u = x0 - 0.5 * ((x0 - a) ** 2 * (y0 - yb) - (x0 - b) ** 2 * (y0 - ya)) / den if den else 0.5 * (a + x0)
            tiny = 0.02 * (b - a)
            if not (a + tiny < u < b - tiny) or min(abs(u - p) for p in pts) < tiny:
                # off the bracket or on a point already solved: bisect the wider side
                u = 0.5 * (x0 + (a if x0 - a > b - x0 else b))
        if u <= 0:
            break
        curves.prefetch([u])
        prof.chi2(u)
    return min(bracketed(), key=prof.chi2)


def _kappa_interval(prof, el):
    """kappa's value, a curvature error and its 95 % interval: the outermost contacts about the minimum where
    the profile has risen by less than 3.84 (read on INTERVAL_STEPS, walked outwards on both sides together
    until it has risen past 3.84 on each, solved in parallel, linearly interpolated
    to the crossing); where it does not rise that much towards the rigid contact, a lower bound on kappa (the
    one-sided 95 % point, a rise of 2.71)."""
    u0 = el.u
    steps = np.array(INTERVAL_STEPS)
    # relative steps about the minimum, continued by the coarse grid's contacts beyond them
    ups = sorted({*(u0 * (1 + steps) if u0 > 0 else []), *(u for u in U_GRID if u > u0 * (1 + steps[-1]))})
    downs = sorted({*(u0 * (1 - steps) if u0 > 0 else []), *(u for u in U_GRID if u < u0 * (1 - steps[-1]))},
                   reverse=True)
    # outwards on both sides together (in parallel), each side until the profile has risen past 3.84 there
    up, down = list(ups), list(downs)
    while up or down:
        batch = [(side, side.pop(0)) for side in (up, down) if side]
        prof.curves.prefetch([u for _, u in batch])
        values = [(side, prof.chi2(u)) for side, u in batch]
        best_now = min(x for _, x in prof.table())
        for side, x in values:
            if x - best_now > 3.84:
                side.clear()
    table = prof.table()  # every contact evaluated so far, by u; the minimum may have moved
    u0, best = min(table, key=lambda t: t[1])
    us = np.array([t[0] for t in table])
    d = np.array([t[1] for t in table]) - best
    i0 = int(np.argmin(d))

    def edge(target, side):
        """The crossing of best + target walking from the minimum towards larger (side > 0) or smaller u,
        interpolated linearly; None when the profile stays below it to the end of what was evaluated."""
        k = i0
        while 0 <= k + side < us.size:
            if d[k + side] > target:
                return us[k] + (us[k + side] - us[k]) * (target - d[k]) / (d[k + side] - d[k])
            k += side
        return None

    lo_u = edge(3.84, -1) if u0 > 0 else None
    closes_at_rigid = u0 > 0 and lo_u is not None and lo_u > 0
    hi_u = edge(3.84, +1)
    kappa = 1.0 / u0 if u0 > 0 else math.inf
    stderr = None
    inside = [(u, x - best) for u, x in table if x - best <= 4.0]
    if u0 > 0 and len(inside) >= 3:
        x = np.array([t[0] for t in inside])
        y = np.array([t[1] for t in inside])
        a2 = np.polyfit(x - u0, y, 2)[0] if np.ptp(x) > 0 else 0.0
        if a2 > 0:
            stderr = float(1.0 / math.sqrt(a2) / u0**2)  # chi2 ~ a2 (u - u0)^2: sigma_u = 1 / sqrt(a2)
    doc = {"value": None if math.isinf(kappa) else kappa, "stderr": stderr, "fixed": False,
           "lo95": None if not hi_u else 1.0 / hi_u, "hi95": 1.0 / lo_u if closes_at_rigid else None,
           # determined only where the profile rises past 3.84 on both sides: a minimum at the search's soft edge
           # (the profile still falling beyond the last contact evaluated) is a bound, not a value
           "determined": bool(closes_at_rigid and hi_u is not None),
           "at_bound": bool(u0 == 0 or hi_u is None)}
    if not closes_at_rigid:  # only a one-sided statement: kappa above this at 95 %
        one = edge(2.71, +1)
        if one is not None:  # read the crossing on two more contacts between its grid neighbours
            right = min((u for u in us if u > one), default=one)
            left = max((u for u in us if u < one), default=0.0)
            extra = list(np.linspace(left, right, 4)[1:-1])
            prof.curves.prefetch(extra)
            for u in extra:
                prof.chi2(u)
            table = prof.table()
            us = np.array([t[0] for t in table])
            d = np.array([t[1] for t in table]) - best
            i0 = int(np.argmin(d))
            one = edge(2.71, +1)
        doc["lower_bound"] = None if not one else 1.0 / one
        doc["lo95"] = doc["lower_bound"]
    return doc
