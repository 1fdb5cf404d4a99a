"""Excursions per hour (issue 27 item 3) against a case with a known answer.

The reference is a resonance at 70 Hz (damping ratio 0.002) driven by continuous white noise, sampled exactly:
the state is advanced by the exact discretisation of the linear stochastic differential equation (the transition
matrix and the noise covariance by Van Loan's matrix exponential), which shares nothing with benchfit's
simulators. Its one-sided spectrum G(omega) = q |H(omega)|^2 / pi is known in closed form, so are its band's
spectral moments (by quadrature) and Rice's envelope crossing rate.
"""

import math

import numpy as np
import pytest
from scipy import integrate, linalg, optimize, signal

from benchfit.operation import excursions as ex
from tests.test_operation_mc import cold as cold  # noqa: F401  (the fixture)

F1, ZETA, FS, Q = 70.0, 0.002, 2000.0, 1.0
W1 = 2 * math.pi * F1
BAND = (ex.BAND[0] * F1, ex.BAND[1] * F1)


def _discretisation():
    A = np.array([[0.0, 1.0], [-W1**2, -2 * ZETA * W1]])
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:], M[2:, 2:] = -A, np.array([[0.0, 0.0], [0.0, Q]]), A.T
    E = linalg.expm(M / FS)
    phi = E[2:, 2:].T
    return phi, np.linalg.cholesky(phi @ E[:2, 2:])


PHI, CHOL = _discretisation()


def simulate(seconds, rng, burn=10.0):
    """Displacement samples of the exactly discretised oscillator (a stationary start after ``burn`` seconds)."""
    n = int(round((seconds + burn) * FS))
    e = rng.standard_normal((n, 2)) @ CHOL.T
    den = [1.0, -(PHI[0, 0] + PHI[1, 1]), np.linalg.det(PHI)]
    x = signal.lfilter([0.0, 1.0, -PHI[1, 1]], den, e[:, 0]) + signal.lfilter([0.0, 0.0, PHI[0, 1]], den, e[:, 1])
    return x[int(round(burn * FS)):]


def exact_moments():
    """(lambda0, lambda1, lambda2) of the band, from the closed-form spectrum."""
    g = lambda w, k: w**k * Q / (math.pi * ((W1**2 - w**2) ** 2 + (2 * ZETA * W1 * w) ** 2))  # noqa: E731
    lo, hi = 2 * math.pi * BAND[0], 2 * math.pi * BAND[1]
    return tuple(integrate.quad(g, lo, hi, args=(k,), points=[W1], limit=400)[0] for k in (0, 1, 2))


def test_the_band_variance_is_the_closed_form():
    """Nearly all of the resonance's variance q / (4 zeta w1^3) lies in the mode's band (the reference's own
    check: the spectrum's normalisation)."""
    l0 = exact_moments()[0]
    assert l0 == pytest.approx(Q / (4 * ZETA * W1**3), rel=0.01)


def test_the_count_agrees_with_rice_where_it_has_30_events():
    """A 900 s run at 3 sigma: the counted envelope passages (>= 30), with their Garwood interval, contain Rice's
    rate from the closed-form moments."""
    lam = exact_moments()
    level = 3.0 * math.sqrt(lam[0])
    got = ex.excursion_rate([simulate(900.0, np.random.default_rng(1))], FS, level, F1, gaussian=True)
    assert got["method"] == "counted" and got["events"] >= 30
    truth = ex.rice_rate(lam, level) * 3600
    assert got["lo"] <= truth <= got["hi"], (got, truth)


def _campaigns(n_seeds, offset):
    """Eight records of 120 s per seed (a run's reach: one event in 960 s, 3.75 an hour)."""
    for seed in range(n_seeds):
        rng = np.random.default_rng(offset + seed)
        yield seed, [simulate(120.0, rng) for _ in range(8)]


def _level_at(rate_per_hour):
    lam = exact_moments()
    s = math.sqrt(lam[0])
    return optimize.brentq(lambda a: ex.rice_rate(lam, a) * 3600 - rate_per_hour, s, 10 * s)


def test_rice_extrapolates_100x_below_the_runs_reach_within_a_factor_2():
    """At the level whose true rate is 100 times below the runs' reach (0.0375 an hour, 5.3 sigma), the Rice
    estimate from each run's own spectra over ten seeds: within a factor 2 of the truth for at least eight (18 of
    20 when written: the rate is ~14 times as sensitive as lambda0, which 960 s know to 3.4 %), and its
    interval contains the truth for at least nine (20 of 20)."""
    truth = 3600.0 / 960.0 / 100
    level = _level_at(truth)
    within, covered = 0, 0
    for _, records in _campaigns(10, 100):
        got = ex.excursion_rate(records, FS, level, F1, gaussian=True)
        assert got["method"].startswith("Rice") and got["events"] < ex.MIN_COUNT
        within += 0.5 < got["rate"] / truth < 2.0
        covered += got["lo"] <= truth <= got["hi"]
    assert within >= 8 and covered >= 9, (within, covered)


def test_the_tail_fit_extrapolates_10x_below_reach_with_honest_intervals():
    """Treated as not Gaussian (the peaks-over-threshold path), the same kind of runs at the level whose true
    rate is 10 times below their reach, over 24 seeds: the bootstrap interval contains the truth for at least 21
    (24 when written) and the median estimate is within a factor 2 of it (0.81 when written; single estimates
    range over a factor 30: a tail fit is far less precise than Rice's formula, which is why a stuck damper uses
    the latter)."""
    truth = 3600.0 / 960.0 / 10
    level = _level_at(truth)
    ratios, covered = [], 0
    for seed, records in _campaigns(24, 200):
        got = ex.excursion_rate(records, FS, level, F1, gaussian=False, seed=seed)
        assert got["method"].startswith("tail"), got
        ratios.append(got["rate"] / truth)
        covered += got["lo"] <= truth <= got["hi"]
    assert covered >= 21 and 0.5 < float(np.median(ratios)) < 2.0, (covered, ratios)


def test_a_slipping_dampers_tail_rate_agrees_with_a_long_run(cold):  # noqa: F811
    """The 60 g damper slipping 1.7 % of the time (benchfit's exact solver, 1D): 96 realisations of 60 s (1.6 h)
    count the envelope's passages of the highest level they pass at least 30 times (21 an hour, 34 events). From
    two realisations at a time (a scale search's evaluation: that rate 5.2 times below their reach) the tail
    estimate's interval holds the long run's rate for at least 85 % of the 48 pairs (all when written) and its
    median is within a factor 3 (1.68: the fit from below the slip overstates the lighter tail above it); from
    eight at a time (a row's), for at least 85 % of the 12 and within a factor 1.5 (all, 1.04). With the
    threshold at 60 passages instead of 30 the pairs covered it 33 % of the time, 5.6 times too high.
    benchmarks/bench_excursions.py runs 40 hours of it."""
    from benchfit.operation.montecarlo import mode_frequency_hz, predict_weight
    from tests.test_operation_mc import _mu_n

    n = 96
    pr = predict_weight(cold, 60, _mu_n(60), 5.6e-7, 2000.0, 60.0, half_bandwidths_hz={0.1: 9.1}, scale=1.3,
                        realisations=n, seed=3, keep_detunings=n)
    assert 0.01 < pr.slip_fraction < 0.03 and pr.stuck_realisations == 0
    f_mode = mode_frequency_hz(cold)
    env = [ex.envelope(x, 2000.0, (ex.BAND[0] * f_mode, ex.BAND[1] * f_mode)) for x in pr.detunings]
    hours = n * 60.0 / 3600.0
    levels = np.quantile(np.concatenate(env), [0.9999, 0.99995, 0.99997, 0.99998, 0.99999])
    counts = [sum(ex.upcrossings(e, lv).size for e in env) for lv in levels]
    level, count = max((lv, c) for lv, c in zip(levels, counts, strict=True) if c >= 30)
    truth = count / hours
    for k, least, factor in ((2, 0.85, 3.0), (8, 0.85, 1.5)):
        got = [ex.excursion_rate(pr.detunings[j:j + k], 2000.0, level, f_mode, gaussian=False, seed=j)
               for j in range(0, n, k)]
        assert all(g["method"].startswith("tail") for g in got)
        covered = np.mean([g["lo"] <= truth <= g["hi"] for g in got])
        median = float(np.median([g["rate"] / truth for g in got]))
        assert covered >= least and 1 / factor < median < factor, (k, covered, median, count)


def test_a_level_nothing_reaches_gives_zero_with_garwoods_upper_bound():
    """Not Gaussian and too few passages even above any threshold: the count (zero) and its exact upper bound."""
    x = simulate(5.0, np.random.default_rng(4))
    got = ex.excursion_rate([x], FS, 50 * x.std(), F1, gaussian=False)
    assert got["method"] == "counted" and got["events"] == 0 and got["rate"] == 0.0
    assert got["hi"] == pytest.approx(3.689 / (5.0 / 3600), rel=1e-3)  # chi2(0.975, 2) / 2 events
