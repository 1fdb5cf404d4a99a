"""Peak tracking: the master curve by following the resonance peaks from one drive level to the next.

:func:`benchfit.simulate.sweep.peak_over_frequency` searches each level afresh (a continuation
scan across the resonance, then a refinement): robust, and about 40 steady states a level. Along a
master curve the peaks move smoothly with q, so each one is followed instead (:func:`track_master_curve`),
about 5 steady states a level on the paper's 40-level curve:

- **Every local maximum is a hump, followed on its own** (:func:`local_peak`). Its peak frequency is
  extrapolated from its last peaks (constant, linear or quadratic in log q: whichever predicted the last peak
  best; near 4/pi the large-motion peak turns round towards Omega = 1). Three steady states are solved there,
  each seeded by the nearest orbit scaled to the new drive, as far apart as the last prediction missed by;
  the bracket steps out while the maximum is at its end, and the top is then walked by successive parabolas
  (a cubic through four points once there are four: the peaks are lopsided near folds and past 4/pi) until
  the parabola promises less than AMP_RTOL more amplitude through points close enough on the peak to trust.
  A level just past the slip onset starts from the stuck peak; a steady state at the extrapolated peak far
  below the last level's (ON_HUMP) is off the hump, and the last peak's frequency is tried instead.
- **A fold is told from a steep flank where it is met.** A neighbour more than JUMP below the point it was
  seeded from is bisected towards: a fold's jump stays in one half as the interval shrinks, a smooth fall
  spreads over both. At a fold the branch's edge is found to the frequency tolerance (each mid seeded from
  the upper branch) and the maximum is that edge or an interior maximum below it, as the search's refinement
  finds; a maximum where the steady states stop converging is left to the search.
- **New humps are looked for below** (:func:`_walk_below`), from 0.13 * 4/pi up. From the lowest hump the
  branch is walked down with the search's steps (halved where the response changes by more than a quarter;
  the first a quarter of the way to Omega = 1, where humps crowd) until the response has fallen well below
  the peak or the damper sticks (where, from the closed-form stuck response, the slipping band left below is
  narrow). Where the branch rises again there is another hump: in partial slip from about 0.4-0.8 * 4/pi a
  hump nearer Omega = 1 grows out of the branch, overtakes the fold-side one and becomes the large-motion
  peak (Eq. 9) past 4/pi. It is refined and followed from then on.
- **A hump that runs into another** (the fold-side one, once the branch falls into its fold), or that falls
  below KEEP of the highest, is no longer followed.

A level where a hump cannot be followed (a steady state that does not converge, a vertex that keeps
running away) is searched, and tracking starts again from the search's peak; with an elastic contact the
levels from 0.95 to 1.25 times 4/pi are searched too (its large-motion peak grows apart from the tracked
one). Each result says how it was found. The search stays the reference that tests the tracker
(``benchmarks/bench_simulate.py``, ``benchmarks/bench_peaks.py``, ``tests/test_simulate.py``): within 1e-5 of
it on the paper's curve; on 98 random shapes x 40 levels (bench_peaks) below it by more than 1e-5 at 3 levels,
by at most 7.4e-4.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from benchfit.model import FOUR_OVER_PI, slip_onset_drive
from benchfit.simulate.sweep import PeakResponse, _continue, peak_over_frequency, scan_range, stick_peak

#: a peak is found when the parabola through the best three points promises less than this (relative) more
AMP_RTOL = 1e-6
#: the points about a peak found must be closer than this fraction of its width (where it falls by 5 %)
NARROW = 0.25
#: a steady state more than this fraction below the orbit it was seeded from has left the branch (a fold);
#: on the brackets used (at most H_MAX wide) a smooth branch falls far less
JUMP = 0.98
#: a fall more than this fraction of it in one half of an interval being bisected is a fold's jump
SMOOTH = 0.8
#: bracket half-widths: the last level's prediction error, twice, within these bounds
H_MIN, H_MAX, H_NEW = 1e-4, 1e-2, 2e-3
#: parabola steps, and steps out of the bracket, a hump may take at one level before the level is searched
MAX_STEPS = 8
MAX_STEPS_OUT = 12
#: below this fraction of 4/pi the branch is not walked for other humps: the first hump below the tracked one
#: appeared at 0.36 * 4/pi or higher on 80-level curves of 17 shapes (eps 0.02-0.2, p 0.1-0.8, xi1 3e-4 to 3e-3,
#: xi2 1e-3 to 3e-2), near 0.6 on the paper's; but at 0.133 on a stiff light tube (eps 0.024, p 0.88), whose
#: branch is flat to 0.2 % over 0.06 in Omega with two humps on it (1.6e-3 missed with 0.15; 0.10 costs 3.5 %
#: more steady states over 25 random shapes, 0.13 costs 1 %)
WALK_FROM = 0.13
#: the walk below the lowest hump (:func:`_walk_below`): the search's step, and the fraction of the peak
#: below which the branch has left it
BELOW_STEP = 0.02
BELOW_DIP = 0.8
MIN_WALK_STEP = 1e-4
#: a slipping band below the last point walked narrower than this holds no other hump
STUCK_GAP = 2e-3
#: a steady state at a hump's extrapolated peak below this fraction of the last level's peak is not on the hump
#: (a peak's response grows with the drive)
ON_HUMP = 0.8
#: a first level up to this factor past the slip onset is tracked from the stuck peak; above, it is searched
ONSET_SPAN = 1.5
#: humps lower than this fraction of the highest are no longer followed
KEEP = 0.9
#: humps whose peaks are closer than this in Omega are one
SAME_HUMP = 1e-3
#: with an elastic contact the levels from LARGE_MOTION_FROM to LARGE_MOTION_TO times 4/pi are searched: its
#: large-motion peak near Omega = 1 grows apart from the tracked partial-slip peak (the tracker otherwise stayed
#: on the lower peak, up to 70 % low)
LARGE_MOTION_FROM = 0.95
LARGE_MOTION_TO = 1.25


class _Solver:
    """Steady states at one drive level, counted."""

    def __init__(self, shape, q, tol, kappa_contact):
        self.shape, self.q, self.tol, self.kc = shape, q, tol, kappa_contact
        self.n = 0

    def __call__(self, near, omega):
        self.n += 1
        return _continue(near, *self.shape, self.q, float(omega), tol=self.tol, kappa_contact=self.kc)


def _on_branch(r, near):
    """A steady state solved from ``near`` is on its branch (a stuck one too: the slipping band of a level just
    past the slip onset is narrow, and the stuck response meets it continuously)."""
    return r.converged and r.amplitude >= JUMP * near.amplitude


def _parabola_vertex(x, y):
    """Vertex (omega, amplitude) of the parabola through three points, or None when it opens upwards."""
    x0, x1, x2 = (float(v) for v in x)
    y0, y1, y2 = (float(v) for v in y)
    d = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    if d <= 0:  # collinear, or a minimum
        return None
    v = x1 - 0.5 * ((x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)) / d
    # Newton's form of the parabola at v
    f01, f12 = (y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1)
    return v, y0 + f01 * (v - x0) + (f12 - f01) / (x2 - x0) * (v - x0) * (v - x1)


def _cubic_top(x, y, lo, hi):
    """The local maximum in (lo, hi) of the cubic through four points, or None."""
    x0, x1, x2, x3 = (float(v) for v in x)
    y0, y1, y2, y3 = (float(v) for v in y)
    # Newton's divided differences, then the power form in t = omega - x1:
    # p = y0 + f01 (t - a0) + f012 (t - a0) t + f0123 (t - a0) t (t - a2), a0 = x0 - x1, a2 = x2 - x1
    f01, f12, f23 = (y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1), (y3 - y2) / (x3 - x2)
    f012, f123 = (f12 - f01) / (x2 - x0), (f23 - f12) / (x3 - x1)
    f0123 = (f123 - f012) / (x3 - x0)
    a0, a2 = x0 - x1, x2 - x1
    c3 = f0123
    c2 = f012 - f0123 * (a0 + a2)
    c1 = f01 - f012 * a0 + f0123 * a0 * a2
    c0 = y0 - f01 * a0
    # p'(t) = 3 c3 t^2 + 2 c2 t + c1 = 0
    if c3 == 0.0:
        roots = [-c1 / (2 * c2)] if c2 != 0.0 else []
    else:
        disc = c2 * c2 - 3 * c3 * c1
        if disc < 0:
            return None
        r = math.sqrt(disc)
        roots = [(-c2 + r) / (3 * c3), (-c2 - r) / (3 * c3)]
    best = None
    for t in roots:
        if not lo < t + x1 < hi or 6 * c3 * t + 2 * c2 >= 0:
            continue
        val = ((c3 * t + c2) * t + c1) * t + c0
        if best is None or val > best[1]:
            best = (t + x1, val)
    return best


@dataclass
class Peak:
    """A local maximum at one level: its orbit, and its width (where the response falls by 5 %; at a fold, the
    points' spread)."""

    orbit: object
    width: float = H_NEW


def local_peak(solve, seed, omega0, h, omega_tol, floor=-math.inf, known=(), expect=0.0):
    """The local maximum of the steady amplitude near ``omega0`` at ``solve``'s level, from the orbit ``seed``
    (None: a cold start), with a first bracket of half-width ``h``; ``known``: steady states already solved at
    this level on the same branch (the walk's points). Returns ``(Peak or None, why)``: why is "" for a peak,
    "gone" when the maximum runs below ``floor`` (into the next hump below), "off" when the steady state at
    ``omega0`` is below ``expect`` (it is not on the hump), else why the peak cannot be followed."""
    pts = {float(r.omega): r for r in known}  # omega -> steady state on the branch
    # the branch's ends found on either side: (omega, True for a fold's jump, False where steady states stop
    # converging)
    ends = [(-math.inf, False), (math.inf, False)]
    same = seed is not None and seed.q == solve.q and seed.omega == omega0
    c = seed if same else solve(seed, omega0)
    if not c.converged or c.regime == "stick":
        return None, "the steady state at the extrapolated peak did not converge"
    if c.amplitude < expect:
        return None, "off"
    pts[float(c.omega)] = c

    def probe(om, near):
        """Solve at ``om`` from ``near``; a point off the branch moves the branch's end instead."""
        if not ends[0][0] < om < ends[1][0]:
            return
        r = solve(near, om)
        if _on_branch(r, near):
            pts[float(om)] = r
            return
        # bisect between near and om, each mid seeded from the branch: a fold keeps the fall in one half as the
        # interval shrinks (its jump), a steep but smooth flank spreads it over both (at most 3/4 in one half on
        # a parabola), and then both points are on the branch
        a, b, rb = near, om, r
        while abs(b - a.omega) > omega_tol:
            mid = 0.5 * (a.omega + b)
            r = solve(a, mid)
            if not r.converged:
                b, rb = mid, r
            elif rb.converged:
                whole, first = a.amplitude - rb.amplitude, a.amplitude - r.amplitude
                if max(first, whole - first) <= SMOOTH * whole:
                    pts[float(mid)], pts[float(b)] = r, rb
                    return
                if first > whole - first:
                    b, rb = mid, r
                else:
                    pts[float(mid)], a = r, r
            elif _on_branch(r, a):
                pts[float(mid)], a = r, r
            else:
                b, rb = mid, r
        side = 1 if b > a.omega else 0
        if (b - ends[side][0]) * (1 if side == 0 else -1) > 0:
            ends[side] = (b, rb.converged)

    probe(omega0 - h, c)
    probe(omega0 + h, c)
    steps = steps_out = 0
    while steps < MAX_STEPS and steps_out < MAX_STEPS_OUT:
        oms = np.array(sorted(pts))
        amps = np.array([pts[o].amplitude for o in oms])
        i = int(np.argmax(amps))
        best = pts[oms[i]]
        if i == 0 or i == oms.size - 1:
            # the maximum is at an end of the points solved: that end is the branch's fold, or the peak moved
            # further than the bracket; step out in its direction, twice the last spacing
            up = i == oms.size - 1 and oms.size > 1
            end, jump = ends[1] if up else ends[0]
            if math.isfinite(end) and abs(end - oms[i]) <= omega_tol:
                if not jump:
                    return None, "the steady states stop converging at the peak"
                return Peak(best, width=max(abs(o - best.omega) for o in oms)), ""
            if oms.size == 1:
                return None, "no neighbour of the extrapolated peak on the branch"
            step = (oms[-1] - oms[-2]) if up else (oms[1] - oms[0])
            target = oms[i] + 2 * step if up else oms[i] - 2 * step
            if not up and target < floor:
                return None, "gone"
            target = min(target, 0.5 * (oms[i] + end)) if up else max(target, 0.5 * (oms[i] + end))
            probe(target, best)
            steps_out += 1
            continue
        x, y = oms[i - 1:i + 2], amps[i - 1:i + 2]
        vertex = _parabola_vertex(x, y)
        if vertex is None:
            return None, "the points about the peak do not make a maximum"
        v, yv = vertex
        if oms.size >= 4:
            # a lopsided peak (steep towards a fold or Omega = 1): the cubic through the four points nearest the
            # best finds its top in fewer steps than successive parabolas
            near4 = np.sort(oms[np.argsort(np.abs(oms - x[1]))[:4]])
            top = _cubic_top(near4, np.array([pts[o].amplitude for o in near4]), x[0], x[2])
            if top is not None:
                v, yv = top
        curv = ((y[2] - y[1]) / (x[2] - x[1]) - (y[1] - y[0]) / (x[1] - x[0])) / (x[2] - x[0])
        width = math.sqrt(0.05 * yv / -curv)  # where the parabola falls by a twentieth
        spacing = max(x[2] - x[1], x[1] - x[0])
        # the frequency resolution: the search's (omega_tol), finer on a peak so sharp that omega_tol is a
        # sizeable part of its width (the large-motion peak past 4/pi with little damping)
        resolution = min(2 * omega_tol, 0.05 * width)
        promised = yv - y[1] <= AMP_RTOL * y[1] or min(abs(v - o) for o in x) < 0.25 * resolution
        if spacing <= resolution or (promised and spacing <= NARROW * width):
            return Peak(best, width=width), ""
        if promised:
            # the parabola promises no more, but through points too far apart on this peak to trust (a sharp,
            # lopsided peak), or its vertex is a point solved already: the wider side is closed in
            wide = 1 if x[2] - x[1] > x[1] - x[0] else -1
            probe(x[1] + wide * min(0.5 * NARROW * width, 0.5 * spacing), best)
        else:
            probe(v, best)
        steps += 1
        last = (width, spacing)
    if steps >= MAX_STEPS and last[1] <= NARROW * last[0]:
        # points close about the peak whose parabolas no longer agree (the steady states' own accuracy on a
        # very sharp peak): the best of them
        return Peak(max(pts.values(), key=lambda r: r.amplitude), width=last[0]), ""
    return None, "the vertex kept moving"


@dataclass
class Hump:
    """A local maximum followed from level to level: its last orbit and its last peaks (log q, Omega)."""

    orbit: object
    history: list = field(default_factory=list)
    h: float = H_NEW
    omega0: float = math.nan  # the first guess, before any peak (the stuck peak)

    def predict(self, lq):
        """The peak frequency at log q, extrapolated from the last peaks by the polynomial (constant, linear or
        quadratic in log q) that best predicted the last of them from those before it: near 4/pi the peak turns
        round (down towards Omega = 1 and back up to it), where a higher order runs away."""
        if not self.history:
            return self.omega0
        return _extrapolate(self.history[-(self.order + 1):], lq)

    @property
    def order(self):
        return min(range(min(3, len(self.history))), key=lambda k: self.miss(k))

    def miss(self, k):
        """How far the order-k extrapolation from the peaks before the last missed the last (infinite without
        enough peaks)."""
        if len(self.history) < k + 2:
            return 0.0 if k == 0 else math.inf
        *before, (lq, om) = self.history[-(k + 2):]
        return abs(_extrapolate(before, lq) - om)

    def moved_to(self, peak: Peak, lq, predicted):
        self.orbit = peak.orbit
        earlier = [pt for pt in self.history if pt[0] != lq]  # a level given twice is one point
        self.history = [*earlier[-3:], (lq, peak.orbit.omega)]
        miss = self.miss(self.order) if len(self.history) > 1 else abs(peak.orbit.omega - predicted)
        self.h = min(max(2.0 * miss, H_MIN), H_MAX, max(peak.width, H_MIN))


def _extrapolate(pts, x):
    """The polynomial through the points ``pts`` [(x, y)] (Lagrange) at x."""
    out = 0.0
    for i, (xi, yi) in enumerate(pts):
        w = 1.0
        for j, (xj, _) in enumerate(pts):
            if j != i:
                w *= (x - xj) / (xi - xj)
        out += w * yi
    return out


class _Sticks:
    """Where the damper sticks at one level, from the closed-form stuck response (Eq. 3, or the elastic 2-DOF
    one): it sticks where that response needs less than mu N."""

    def __init__(self, shape, q, kappa_contact):
        self.shape, self.q, self.kc = shape, q, kappa_contact

    def __call__(self, omega):
        from benchfit.simulate.pieces import SystemParams

        prm = SystemParams(*self.shape, self.q, float(omega))
        if self.kc is not None and math.isfinite(self.kc):
            from benchfit.simulate.jenkins_steady import stuck_steady_state

            return stuck_steady_state(prm, self.kc) is not None
        from benchfit.simulate.steady import stick_steady_state

        return stick_steady_state(prm) is not None

    def band_edge(self, stuck, slipping, tol=1e-4):
        """The edge of the slipping band between a frequency where the damper sticks and one where it slips."""
        while abs(slipping - stuck) > tol:
            mid = 0.5 * (stuck + slipping)
            stuck, slipping = (mid, slipping) if self(mid) else (stuck, mid)
        return slipping


def _walk_below(solve, start, lo, omega_tol):
    """Humps below the peak ``start`` (a SteadyState): the branch walked down in frequency from it (each orbit
    seeding the next) to ``lo``, until the response has fallen below BELOW_DIP of the peak, with the search's
    steps (BELOW_STEP, halved where the response changes by more than a quarter or a steady state does not
    converge, doubled again where it changes by less than 5 %); where it rises again (its top may lie between the
    walk's points: a 0.1 % rise at p = 0.27, 0.64 * 4/pi) the maximum is refined. Returns ``(peaks found,
    None)``, or ``(..., why)`` when the branch cannot be walked or a hump found cannot be refined."""
    found = []
    sticks = _Sticks(solve.shape, solve.q, solve.kc)
    # humps crowd towards Omega = 1 (the large-motion peak grows there, and a light damper's stuck resonance
    # sits just above it, p = 0.1): the first step is a quarter of the way there
    h = min(max(0.25 * (start.omega - 1.0), 0.125 * BELOW_STEP), BELOW_STEP)
    seed, prev, top = start, None, start.amplitude
    while True:
        r = solve(seed, seed.omega - h)
        if r.converged and r.regime == "stick":
            # the damper sticks here; the branch slips down to the band's edge, where the stuck response needs
            # mu N (closed form): walk on into that band if the step passed over part of it
            edge = sticks.band_edge(r.omega, seed.omega)
            if seed.omega - edge > STUCK_GAP:
                h = 0.5 * (seed.omega - edge)
                continue
        change = abs(r.amplitude / seed.amplitude - 1) if r.converged else math.inf
        if change > 0.25 and h > MIN_WALK_STEP and r.regime != "stick":
            h *= 0.5
            continue
        if not r.converged:
            return found, "a steady state below the peak did not converge"
        if r.amplitude > seed.amplitude * (1 + 1e-9) and r.regime != "stick":
            # rising: walk on while it rises
            if r.omega < lo - 5 * BELOW_STEP:
                return found, "the branch below the peak rises on beyond the search's range"
            prev, seed = seed, r
        else:
            if prev is not None:
                # the walk passed the top of another hump, between prev and r: refine it
                gap = min(prev.omega - seed.omega, seed.omega - r.omega)
                peak, why = local_peak(solve, seed, seed.omega, 0.25 * gap, omega_tol,
                                       known=(prev, r) if r.regime != "stick" else (prev,))
                if peak is None:
                    return found, f"a hump below the peak: {why}"
                found.append(peak)
                top, prev = max(top, peak.orbit.amplitude), None
            # the damper sticks below (the stuck response has no peak of its own there), or the response has
            # left the peak, or the walk has reached the bottom of the search's range
            if r.regime == "stick" or r.amplitude < BELOW_DIP * top or r.omega < lo:
                return found, None
            seed = r
        if change < 0.05:
            h = min(BELOW_STEP, 2 * h)


def _slip_band(shape, q, q1, om0, elastic):
    """A first bracket for a level just past the slip onset: half the band about the stuck peak where the stuck
    response needs more than mu N (|H(Omega)| > |H(Omega_peak)| q1 / q, Eq. 3 with the stuck damping)."""
    if elastic:
        return H_MIN
    eps, p, xi1, xi2 = shape
    zeta = (xi1 + xi2 * math.sqrt(eps * p)) / math.sqrt((1 + eps) * (1 + p))
    return min(max(0.5 * zeta * om0 * math.sqrt((q / q1) ** 2 - 1.0), H_MIN), H_NEW)


def track_master_curve(eps, p, xi1, xi2, qs, omega_tol=2e-5, tol=1e-9, kappa_contact=None):
    """Peak over frequency at each drive in ``qs`` (any order; solved in increasing q), following every hump of
    the response from level to level and searching where they cannot be followed. Returns PeakResponse objects
    in the order of ``qs``, each saying how it was found (``message``) and how many steady states it took."""
    shape = (eps, p, xi1, xi2)
    qs = [float(q) for q in qs]
    order = np.argsort(qs, kind="stable")
    out = [None] * len(qs)
    kc = {"kappa_contact": kappa_contact}
    elastic = kappa_contact is not None and math.isfinite(kappa_contact)
    if elastic:
        from benchfit.model import elastic as elastic_model

        q1 = elastic_model.slip_onset(*shape, kappa_contact)["q1"]
    else:
        q1 = slip_onset_drive(*shape)
    humps = []  # followed from the previous level, in increasing frequency

    def searched(q, why, extra=0):
        nonlocal humps
        res = peak_over_frequency(*shape, q, omega_tol=omega_tol, tol=tol, **kc)
        humps = []
        n = res.n_points + extra
        if res.converged and res.regime != "stick" and res.orbit is not None:
            humps = [Hump(res.orbit, [(math.log(q), res.orbit.omega)])]
        return PeakResponse(**{**res.to_dict(), "n_points": n,
                               "message": f"searched ({why}); {res.message}" if why else res.message})

    for k in order:
        q = qs[k]
        lq = math.log(q)
        if q <= q1:
            out[k] = peak_over_frequency(*shape, q, omega_tol=omega_tol, tol=tol, **kc)
            humps = []
            continue
        if elastic and LARGE_MOTION_FROM * FOUR_OVER_PI <= q < LARGE_MOTION_TO * FOUR_OVER_PI:
            out[k] = searched(q, "near or past 4/pi, where an elastic contact's large-motion peak can overtake "
                                 "the tracked one")
            continue
        if not humps and q > ONSET_SPAN * q1:
            out[k] = searched(q, "")
            continue
        solve = _Solver(shape, q, tol, kappa_contact)
        message = "tracked from the previous level"
        if not humps:
            # a first level just past the slip onset: from the stuck peak, where the slipping peak starts
            om0, _ = stick_peak(*shape, q, kappa_contact)
            humps = [Hump(None, [], _slip_band(shape, q, q1, om0, elastic), om0)]
            message = "tracked from the stuck peak"
        followed, why = [], ""
        for hump in humps:
            guess = hump.predict(lq)
            floor = followed[-1].orbit.omega + SAME_HUMP if followed else -math.inf
            expect = ON_HUMP * hump.orbit.amplitude if hump.orbit is not None else 0.0
            peak, why = local_peak(solve, hump.orbit, guess, hump.h, omega_tol, floor=floor, expect=expect)
            if why == "off" and guess != hump.orbit.omega:
                # the extrapolation left the hump (its peak turned round): from the last peak's frequency instead
                guess = hump.orbit.omega
                peak, why = local_peak(solve, hump.orbit, guess, max(hump.h, H_NEW), omega_tol, floor=floor,
                                       expect=expect)
            if why == "off":
                why = "the response at the extrapolated peak is far below the last level's"
            if peak is None and why == "gone":
                why = ""
                continue
            if peak is None:
                break
            hump.moved_to(peak, lq, guess)
            followed.append(peak)
        else:
            why = ""
        if why or not followed:
            out[k] = searched(q, f"not trackable here: {why or 'no hump left'}", solve.n)
            continue
        kept = [h for h in humps if h.history and h.history[-1][0] == lq]
        below, why = [], None
        if q >= WALK_FROM * FOUR_OVER_PI:
            below, why = _walk_below(solve, min((h.orbit for h in kept), key=lambda r: r.omega),
                                     scan_range(*shape, q, kappa_contact)[0], omega_tol)
        if why:
            out[k] = searched(q, f"not trackable here: {why}", solve.n)
            continue
        for peak in below:
            kept.append(Hump(peak.orbit, [(lq, peak.orbit.omega)], H_NEW))
            message = "tracked from the previous level; a new hump found below the tracked peak"
        # one hump per peak: where two ran together keep the higher
        kept.sort(key=lambda h: h.orbit.omega)
        humps = []
        for h in kept:
            if humps and abs(h.orbit.omega - humps[-1].orbit.omega) < SAME_HUMP:
                if h.orbit.amplitude > humps[-1].orbit.amplitude:
                    humps[-1] = h
                continue
            humps.append(h)
        best = max((h.orbit for h in humps), key=lambda r: r.amplitude)
        # a hump far below the highest no longer matters (the fold-side one once the large-motion peak has grown)
        humps = [h for h in humps if h.orbit.amplitude >= KEEP * best.amplitude]
        out[k] = PeakResponse(q=q, omega=best.omega, amplitude=best.amplitude, peak=best.peak, regime=best.regime,
                              converged=True, omega_tol=omega_tol, n_points=solve.n, message=message,
                              friction_law=best.friction_law)
    return out
