"""The excitation scale at which a weight starts to slip, stops controlling the motion, and breaks the excursion
limit: found by bisection to +-5 %, not read off the grid of scales (issue 27, item 4).

Each criterion is a threshold on a Monte Carlo figure that grows with the excitation: the slip fraction and the
uncontrolled fraction above THRESHOLD (the grid's :func:`~benchfit.operation.montecarlo.excitation_margins`
definition), the excursions beyond a margin's half-bandwidth above the decision's limit per hour. The grid's
rows give each criterion's first bracket (the largest scale where it is false below the smallest where it is
true); the bracket is then halved in log scale, at its geometric midpoint, until its ends are within a factor
(1 + TOLERANCE) / (1 - TOLERANCE) of each other, and the scale reported is its geometric centre: within +-5 %
of both ends. The evaluations are fixed-count Monte Carlo runs with the rows' seeds (common random numbers:
the same forces at every scale), so each figure is a smooth, deterministic function of the scale and the
bisection is well defined; one evaluation serves every criterion whose bracket contains it, and the widest
bracket is halved first. A criterion already true at the grid's smallest scale is looked for below it (by
factors of EXPAND, at most MAX_EXPANSIONS times); one never true within the grid is "beyond the scan" (its
bracket open above).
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


def criteria(max_rate, margins):
    """name -> (what it says, a test on a Prediction)."""
    out = {"slips_from_scale": lambda p: p.slip_fraction > THRESHOLD,
           "uncontrolled_from_scale": lambda p: p.uncontrolled_fraction > THRESHOLD}
    for m in margins:
        out[f"excursion_limit_from_scale_m{m:g}"] = (
            lambda p, m=m: p.excursions_per_hour[m]["rate"] > max_rate)
    return out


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
    evaluations ran out; the bracket's centre); and "evaluations": how many were run."""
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
    while runs < MAX_EVALUATIONS:
        open_ = [(hi / lo, lo, hi) for lo, hi in (_bracket(points, t) for t in tests.values()) if not _done(lo, hi)]
        if not open_:
            break
        _, lo, hi = max(open_)
        run(math.sqrt(lo * hi))
    out = {}
    for name, test in tests.items():
        lo, hi = _bracket(points, test)
        if hi is None:
            out[name] = {"scale": None, "bracket": [lo, None], "state": "beyond the scan"}
        elif lo is None:
            out[name] = {"scale": None, "bracket": [None, hi], "state": "below the scan"}
        else:
            out[name] = {"scale": math.sqrt(lo * hi), "bracket": [lo, hi],
                         "state": "found" if _done(lo, hi) else "not resolved"}
    out["evaluations"] = runs
    return out
