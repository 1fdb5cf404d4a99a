"""The excitation scale at which a weight starts to slip, stops controlling the motion, and breaks the excursion
limit: found to +-5 %, not read off the grid of scales (issue 27, item 4).

Each criterion is a threshold on a Monte Carlo figure that grows with the excitation: the slip fraction and the
uncontrolled fraction above THRESHOLD (the grid's :func:`~benchfit.operation.montecarlo.excitation_margins`
definition), the excursions beyond a margin's half-bandwidth above the decision's limit per hour. The grid's
rows give each criterion's first bracket (the largest scale where it is false below the smallest where it is
true); the bracket is then narrowed until its ends are within a factor (1 + TOLERANCE) / (1 - TOLERANCE) of each
other, and the scale reported is its geometric centre: within +-5 % of both ends.

Each step is the crossing interpolated from the bracket's ends (the figure against the scale, both in logs;
linearly where the figure is zero at the lower end, as a stuck damper's slip fraction is), moved by NUDGE past it
towards the bracket's longer side: where the interpolation is right, two evaluations close the bracket (halving
it needs three or four from the grid's). A step that did not narrow its bracket by a third is followed by a halving
at the geometric midpoint, so the search is never much slower than bisection.

The evaluations are fixed-count Monte Carlo runs with the rows' seeds (common random numbers: the same forces at
every scale), so each figure is a smooth, deterministic function of the scale and the search is well defined; one
evaluation serves every criterion whose bracket contains it, and the widest bracket is narrowed first. A criterion
already true at the grid's smallest scale is looked for below it (by factors of EXPAND, at most MAX_EXPANSIONS
times); one never true within the grid is "beyond the scan" (its bracket open above).

The excursion rate's estimate changes with the scale: Rice's formula while every realisation stays stuck, the
generalised Pareto tail once one slips (:mod:`benchfit.operation.excursions`). The two extrapolate very
differently (on the example's rows, cav2's 45 g damper: Rice 8e-14 per hour at scale 1, stuck; the tail 0.18 at
scale 2, slipping 0.07 % of the time), so a bracket across that change may hold the estimates' step rather than a
rise of the rate: the search says so (``estimate_switch``), and the report with it.
"""

import math

#: the slip and the uncontrolled fractions beyond this count (as in the grid's margins)
THRESHOLD = 0.01
#: the scale found is within +-TOLERANCE of its bracket's ends
TOLERANCE = 0.05
#: realisations of each bisection evaluation (fixed, the rows' seeds)
REALISATIONS = 2
#: evaluations per weight, record and dimension at most
MAX_EVALUATIONS = 16
EXPAND = 3.0
MAX_EXPANSIONS = 2


#: a step is moved this far (in log scale) past the interpolated crossing, towards the bracket's longer side
NUDGE = math.log1p(0.9 * TOLERANCE)


class Criterion:
    """A test on a Prediction, ``figure(p) > threshold``, whose figure the search interpolates; ``method(p)``: how
    the figure was estimated, where that can change with the scale (the excursion rate: counted, Rice or tail)."""

    def __init__(self, figure, threshold, method=None):
        self.figure, self.threshold, self.method = figure, float(threshold), method

    def __call__(self, p):
        return self.figure(p) > self.threshold


def criteria(max_rate, margins):
    """name -> :class:`Criterion` on a Prediction."""
    out = {"slips_from_scale": Criterion(lambda p: p.slip_fraction, THRESHOLD),
           "uncontrolled_from_scale": Criterion(lambda p: p.uncontrolled_fraction, THRESHOLD)}
    for m in margins:
        out[f"excursion_limit_from_scale_m{m:g}"] = Criterion(
            lambda p, m=m: p.excursions_per_hour[m]["rate"], max_rate,
            method=lambda p, m=m: p.excursions_per_hour[m]["method"].split(" ")[0])
    return out


def estimate_switch(test, at_lo, at_hi):
    """[method at the bracket's lower end, at its upper end] where the figure's estimate changes across the bracket
    (the crossing found is then the estimates' step, not the figure's rise), else None."""
    method = getattr(test, "method", None)
    if method is None:
        return None
    a, b = method(at_lo), method(at_hi)
    return None if a == b else [a, b]


def _step(at, test, lo, hi):
    """The next scale for the bracket (lo, hi) of ``test``: interpolated and nudged (see the module docstring) where
    the test is a :class:`Criterion` whose figure rises across the bracket, else the geometric midpoint."""
    xl, xh = math.log(lo), math.log(hi)
    figure, threshold = getattr(test, "figure", None), getattr(test, "threshold", None)
    if figure is None:
        return math.sqrt(lo * hi)
    f_lo, f_hi = figure(at[lo]), figure(at[hi])
    if not (f_hi > f_lo and f_lo <= threshold < f_hi):
        return math.sqrt(lo * hi)
    if f_lo > 0 and threshold > 0:
        t = (math.log(threshold) - math.log(f_lo)) / (math.log(f_hi) - math.log(f_lo))
    else:
        t = (threshold - f_lo) / (f_hi - f_lo)
    x = xl + t * (xh - xl)
    x = x + NUDGE if xh - x > x - xl else x - NUDGE
    w = xh - xl
    return math.exp(min(max(x, xl + 0.1 * w), xh - 0.1 * w))


def _bracket(points, test):
    """(lo, hi) from the evaluated (scale, prediction) points: the largest false scale below the smallest true one
    (None where there is none)."""
    true = [s for s, p in points if test(p)]
    hi = min(true) if true else None
    false = [s for s, p in points if not test(p) and (hi is None or s < hi)]
    return (max(false) if false else None), hi


def _done(lo, hi):
    return lo is None or hi is None or hi / lo <= (1 + TOLERANCE) / (1 - TOLERANCE)


def find_scales(evaluate, grid, tests):
    """Every criterion's scale by bisection. ``evaluate(scale)`` -> Prediction; ``grid``: the (scale, Prediction)
    pairs computed already; ``tests``: name -> test (:func:`criteria`). Returns name -> {"scale", "bracket",
    "state"}: "found" (the scale within +-TOLERANCE), "beyond the scan" (never true; bracket [largest scale tried,
    None]), "below the scan" (true at the smallest scale tried; bracket [None, it]), or "not resolved" (the
    evaluations ran out; the bracket's centre), with "estimate_switch" (:func:`estimate_switch`) where a bracket
    closed; and "evaluations": how many were run."""
    points = list(grid)
    runs = 0

    def run(scale):
        nonlocal runs
        runs += 1
        points.append((scale, evaluate(scale)))

    expansions = 0
    while expansions < MAX_EXPANSIONS and runs < MAX_EVALUATIONS:
        low = min(s for s, _ in points)
        if not any(_bracket(points, t)[0] is None and _bracket(points, t)[1] == low for t in tests.values()):
            break
        run(low / EXPAND)
        expansions += 1
    last = {}  # name -> the bracket's log width before its last step
    while runs < MAX_EVALUATIONS:
        open_ = [(hi / lo, name, lo, hi) for name, (lo, hi) in ((n, _bracket(points, t)) for n, t in tests.items())
                 if not _done(lo, hi)]
        if not open_:
            break
        _, name, lo, hi = max(open_)
        width = math.log(hi / lo)
        slow = name in last and width > 2.0 / 3.0 * last[name]
        last[name] = width
        at = dict(points)
        run(math.sqrt(lo * hi) if slow else _step(at, tests[name], lo, hi))
    out = {}
    for name, test in tests.items():
        lo, hi = _bracket(points, test)
        if hi is None:
            out[name] = {"scale": None, "bracket": [lo, None], "state": "beyond the scan"}
        elif lo is None:
            out[name] = {"scale": None, "bracket": [None, hi], "state": "below the scan"}
        else:
            at = dict(points)
            out[name] = {"scale": math.sqrt(lo * hi), "bracket": [lo, hi],
                         "state": "found" if _done(lo, hi) else "not resolved",
                         "estimate_switch": estimate_switch(test, at[lo], at[hi])}
    out["evaluations"] = runs
    return out
