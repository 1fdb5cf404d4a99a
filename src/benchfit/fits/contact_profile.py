"""The contact profile's minimum in u = 1 / kappa and kappa's interval read off it, for the contact comparison
(:mod:`benchfit.fits.contact`; ``prof`` is its profile: chi-square at any u, every other parameter refitted).

The profile is rough on a scale of a few units of chi-square, and that is physics, not numerics: an elastic
contact's curve A(q; kappa) has narrow features (a steep knee above the slip onset, a second peak over frequency
that overtakes the first, the contact mode's resonances with odd harmonics of the drive), which an independent
integrator reproduces (tests/test_jenkins_reference.py), and as kappa moves they cross single data points, each
of which changes chi-square by a few units (issue 30's kappa 5 campaign: 4.78 at 72.0, 4.87 at 73.2, 5.02 at 78.3,
with the inner fits converged from every start). The rise of 3.84 read off such a profile is the curvature of one
point's crossing, not of the evidence (that campaign's interval, 4.49-4.94, excluded the truth). So kappa's
interval about the best basin is the wider of the raw profile's and that of a smooth curve through the basin (a
quadratic in u fitted to its points up to BASIN_RISE above the minimum, the profile's roughness their rms about
it); every other basin whose minimum lies within 3.84 of the best adds its own interval, and the result is their
union (``intervals``)."""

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
#: the rise of a 95 % profile-likelihood interval (one parameter), and of the one-sided 95 % bound
RISE_95 = 3.84
RISE_95_ONE_SIDED = 2.71
#: the smooth curve through the best basin is fitted to its points up to this rise above the minimum (and the first
#: point beyond on each side); on issue 30's campaign rises of 10, 15 and 20 gave 4.25-5.20, 4.26-5.32, 4.27-5.46
BASIN_RISE = 15.0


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
    until it has risen past BASIN_RISE on each, solved in parallel, linearly interpolated to the crossing), widened
    to the smooth curve through the basin and joined by the other basins within 3.84 (the module docstring);
    where it does not rise that much towards the rigid contact, a lower bound on kappa (the one-sided 95 % point, a
    rise of 2.71)."""
    u0 = el.u
    steps = np.array(INTERVAL_STEPS)
    # relative steps about the minimum, continued by the coarse grid's contacts beyond them
    ups = sorted({*(u0 * (1 + steps) if u0 > 0 else []), *(u for u in U_GRID if u > u0 * (1 + steps[-1]))})
    downs = sorted({*(u0 * (1 - steps) if u0 > 0 else []), *(u for u in U_GRID if u < u0 * (1 - steps[-1]))},
                   reverse=True)
    # outwards on both sides together (in parallel), each side until the profile has risen past BASIN_RISE there
    # (the smooth curve through the basin is fitted to the points up to it)
    up, down = list(ups), list(downs)
    while up or down:
        batch = [(side, side.pop(0)) for side in (up, down) if side]
        prof.curves.prefetch([u for _, u in batch])
        values = [(side, prof.chi2(u)) for side, u in batch]
        best_now = min(x for _, x in prof.table())
        for side, x in values:
            if x - best_now > BASIN_RISE:
                side.clear()
    table = prof.table()  # every contact evaluated so far, by u; the minimum may have moved
    u0, best = min(table, key=lambda t: t[1])
    us = np.array([t[0] for t in table])
    d = np.array([t[1] for t in table]) - best
    i0 = int(np.argmin(d))

    def edge(target, side):
        """The crossing of best + target walking from the minimum towards larger (side > 0) or smaller u,
        interpolated linearly; None when the profile stays below it to the end of what was evaluated."""
        return _crossing(us, d, i0, side, target)

    lo_u = edge(RISE_95, -1) if u0 > 0 else None
    closes_at_rigid = u0 > 0 and lo_u is not None and lo_u > 0
    hi_u = edge(RISE_95, +1)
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
    if doc["determined"]:
        _widen_to_the_evidence(doc, us, d, i0)
    if not closes_at_rigid:  # only a one-sided statement: kappa above this at 95 %
        one = edge(RISE_95_ONE_SIDED, +1)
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
            one = edge(RISE_95_ONE_SIDED, +1)
        doc["lower_bound"] = None if not one else 1.0 / one
        doc["lo95"] = doc["lower_bound"]
    return doc


def _crossing(us, d, i0, side, target):
    """u where the profile d (above its minimum, on the sorted contacts us) first rises past ``target`` walking
    from i0 towards larger (side > 0) or smaller u, interpolated linearly; None when it does not."""
    k = i0
    while 0 <= k + side < us.size:
        if d[k + side] > target:
            return us[k] + (us[k + side] - us[k]) * (target - d[k]) / (d[k + side] - d[k])
        k += side
    return None


def smooth_basin(us, d, i0, rise=BASIN_RISE):
    """The quadratic in u through the basin about i0 (its points up to ``rise`` above the minimum and the first
    beyond on each side, least squares): (u at its minimum, the u interval where it is within RISE_95 of its
    minimum, the rms of the points about it); None when it has fewer than four points or does not curve upwards."""
    lo = hi = i0
    while lo > 0 and d[lo] <= rise:
        lo -= 1
    while hi < us.size - 1 and d[hi] <= rise:
        hi += 1
    x, y = us[lo:hi + 1], d[lo:hi + 1]
    if x.size < 4:
        return None
    a, b, c = np.polyfit(x, y, 2)
    if a <= 0:
        return None
    u_min = -b / (2 * a)
    half = math.sqrt(RISE_95 / a)
    rms = float(np.sqrt(np.mean((np.polyval([a, b, c], x) - y) ** 2)))
    return float(u_min), (float(u_min - half), float(u_min + half)), rms


def _widen_to_the_evidence(doc, us, d, i0):
    """Widen kappa's interval (``doc``, from the raw profile about its minimum i0) to the smooth curve's through the
    basin, and add every other basin within RISE_95 (a local minimum of the profile): ``intervals`` (kappa, ascending,
    merged where they overlap), ``lo95``/``hi95`` their hull, ``profile_roughness`` and ``basins``."""
    raw = (_crossing(us, d, i0, -1, RISE_95), _crossing(us, d, i0, +1, RISE_95))
    spans = [raw]
    sm = smooth_basin(us, d, i0)
    if sm is not None:
        u_min, (s_lo, s_hi), rms = sm
        # a smooth curve that reaches the rigid contact (u <= 0) does not widen that side: the raw crossing stands
        spans[0] = (min(raw[0], s_lo) if s_lo > 0 else raw[0], max(raw[1], s_hi))
        doc["profile_roughness"] = rms
        if u_min > 0:  # the smooth curve's curvature: sigma_u = half-width / 1.96 = 1 / sqrt(its u^2 coefficient)
            doc["stderr"] = float((s_hi - s_lo) / (2 * 1.96) / u_min**2)
    minima = [i for i in range(us.size) if us[i] > 0 and d[i] <= RISE_95 and i != i0
              and (i == 0 or d[i] <= d[i - 1]) and (i == us.size - 1 or d[i] <= d[i + 1])]
    for i in minima:
        lo, hi = _crossing(us, d, i, -1, RISE_95), _crossing(us, d, i, +1, RISE_95)
        spans.append((lo if lo is not None else us[0], hi if hi is not None else us[-1]))
    spans = [(max(a, 1e-12), b) for a, b in spans if b > 0]
    merged = []
    for a, b in sorted(spans):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    intervals = sorted([1.0 / b, 1.0 / a] for a, b in merged)
    doc["intervals"] = intervals
    doc["lo95"], doc["hi95"] = intervals[0][0], intervals[-1][1]
    doc["basins"] = len(intervals)
    if len(intervals) > 1:
        doc["determined"] = False
