"""Monte Carlo means with control variates, their confidence intervals, and the stated precision they must meet.

Each realisation of the what-if gives one value y_k of a figure (a record's mean-square detuning, its 99th
percentile, a fraction of time) and, from the same force (common random numbers), the values x_jk of the same
figure in the linear limits (:mod:`benchfit.operation.linear`), whose expectations mu_j are known in closed
form. The estimate is the regression (control-variate) estimator

    theta = mean(y - sum_j beta_j (x_j - mu_j)),   beta = the least-squares slopes of y on the x_j,

unbiased to O(1/n) and, when y follows the x_j closely (a mostly stuck damper is nearly linear), far less
scattered than mean(y): its variance is that of the regression's residuals over n (Glasserman, Monte Carlo
Methods in Financial Engineering, 2004, Sec. 4.1). Where every y equals its stuck x (the damper never slipped)
the residuals vanish and the estimate is the closed form itself (also with fewer realisations than a regression
needs: y equal to x throughout). The interval is Student's t with n - 1 - J
degrees of freedom. A control variate is used only with at least CV_MIN_DOF degrees of freedom left and
when it varies.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from benchfit.config.schema import default_of

#: degrees of freedom a control-variate regression must leave for its residual scatter
CV_MIN_DOF = 3


@dataclass(frozen=True)
class Estimate:
    value: float
    lo: float
    hi: float
    n: int
    #: var(y) / var(residuals): how much the control variates shrank the scatter (1 without them; inf when the
    #: residuals vanish)
    reduction: float = 1.0

    @property
    def half_width(self):
        return 0.5 * (self.hi - self.lo)


def mean_interval(y, controls=(), level=0.95, bounds=(-math.inf, math.inf)):
    """The (control-variate) mean of ``y`` with its ``level`` interval, clipped to ``bounds``; ``controls``:
    pairs (x, mu) of a covariate's values and its known mean."""
    y = np.asarray(y, float)
    n = y.size
    if n < 2:
        raise ValueError("an interval needs at least 2 realisations")
    cols = [(np.asarray(x, float), float(mu)) for x, mu in controls]
    for x, mu in cols:
        if np.array_equal(x, y):  # every realisation is the linear limit itself: its mean is the closed form
            v = min(max(mu, bounds[0]), bounds[1])
            return Estimate(v, v, v, n, math.inf)
    cols = [(x, mu) for x, mu in cols if np.ptp(x) > 0][: max(0, n - 1 - CV_MIN_DOF)]
    if cols:
        X = np.column_stack([x - x.mean() for x, _ in cols])
        beta, *_ = np.linalg.lstsq(X, y - y.mean(), rcond=None)
        shift = sum(b * (x.mean() - mu) for b, (x, mu) in zip(beta, cols, strict=True))
        resid = (y - y.mean()) - X @ beta
        value = float(y.mean() - shift)
        dof = n - 1 - len(cols)
        ss = float(resid @ resid)
        scale = float(np.max(np.abs(y))) if y.size else 0.0
        se = 0.0 if ss <= (1e-13 * max(scale, 1e-300)) ** 2 * n else math.sqrt(ss / dof / n)
        var_y = float(np.var(y, ddof=1))
        reduction = math.inf if se == 0 else var_y / (ss / dof) if var_y > 0 else 1.0
    else:
        value = float(y.mean())
        dof = n - 1
        se = float(np.std(y, ddof=1) / math.sqrt(n))
        reduction = 1.0
    t = float(stats.t.ppf(0.5 + level / 2, dof)) if se > 0 else 0.0
    lo, hi = bounds
    return Estimate(min(max(value, lo), hi), max(value - t * se, lo), min(value + t * se, hi), n, reduction)


@dataclass(frozen=True)
class Precision:
    """What every row must reach (issue 27): rms and p99 to +-``rms_rel`` / ``p99_rel`` relative, the slip
    fraction to +-``slip_abs`` or +-``slip_rel`` of itself, whichever is larger, at ``level``."""

    rms_rel: float = default_of("operation", "precision", "rms_rel")
    p99_rel: float = default_of("operation", "precision", "p99_rel")
    slip_abs: float = default_of("operation", "precision", "slip_abs")
    slip_rel: float = default_of("operation", "precision", "slip_rel")
    level: float = default_of("operation", "precision", "level")

    @classmethod
    def from_settings(cls, d):
        return cls(**{k: float(v) for k, v in (d or {}).items()})

    def shortfall(self, rms, p99, slip):
        """The largest ratio of an achieved half-width to its target (<= 1: met); ``rms`` and ``p99`` are
        :class:`Estimate` s in Hz, ``slip`` one of the slip fraction."""
        ratios = [_rel(rms) / self.rms_rel, _rel(p99) / self.p99_rel,
                  slip.half_width / max(self.slip_abs, self.slip_rel * abs(slip.value))]
        return max(ratios)


def _rel(e):
    return e.half_width / abs(e.value) if e.value != 0 else (0.0 if e.half_width == 0 else math.inf)
