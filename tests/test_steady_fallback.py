"""Steady states that never fail silently (issue 32): the time-march fallback where Newton does not converge,
tabulated sweeps refined where the response is steep in drive, every model value accounted for.

The references are physics the shooting Newton does not share: a long time march of the event-driven solver
from rest (for the rigid Coulomb contact with viscous damping on both masses the periodic steady state is
unique and attracts every start, so the march must end on it), and direct solves at each point's own drive.
"""

import math

import numpy as np
import pytest

from benchfit.simulate import backend, frequency_sweep, peak_over_frequency, steady_state
from benchfit.simulate.oned import System1D
from benchfit.simulate.periodic import march
from benchfit.simulate.pieces import SystemParams

#: the issue's light tube just below its plateau edge, where Newton alone failed for W = 1.1639 .. 1.1694
SHAPE = (0.068, 0.37, 0.0012195, 0.0065)
Q = 0.3635


def _phase_state(prm, state0, t_section, t):
    """The orbit from ``state0`` at ``t_section`` read at time ``t`` (modulo the period)."""
    system = System1D(prm)
    dt = (t - t_section) % prm.period
    return backend.propagate(system, t_section, np.asarray(state0, float), t_section + dt, segments=False).x


def test_every_frequency_below_the_plateau_edge_converges_and_equals_a_long_time_march():
    """W from 1.15 to 1.18 in steps of 0.0005: every point converged, the fallback used where Newton failed
    (16 points when written), and each orbit equal to a march from rest to residual 1e-12 within 1e-6."""
    fell_back, worst = 0, 0.0
    for w in np.arange(1.15, 1.18 + 1e-9, 0.0005):
        r = steady_state(*SHAPE, Q, float(w))
        assert r.converged, (w, r.message)
        fell_back += r.path == "march + newton"
        if r.path == "closed form":
            continue
        prm = SystemParams(*SHAPE, Q, float(w))
        system = System1D(prm)

        def advance(t0, x, t1, system=system):
            run = backend.propagate(system, t0, x, t1, segments=False)
            return run.x, run.t

        x, t, residual, _, _ = march(advance, np.zeros(4), 0.0, prm.period, tol=1e-12, max_periods=40000)
        assert residual <= 1e-12
        got = _phase_state(prm, r.state0, r.t_section, t)
        worst = max(worst, float(np.max(np.abs(got - x)) / max(1.0, np.max(np.abs(x)))))
    assert fell_back >= 10  # the band where Newton alone fails is still exercised
    assert worst < 1e-6, worst


def test_without_the_fallback_newton_still_says_it_failed():
    """The fallback is what converges there: Newton alone reports failure, never a number to trust."""
    r = steady_state(*SHAPE, Q, 1.166, fallback=False)
    assert not r.converged and "Newton did not reach" in r.message
    r2 = steady_state(*SHAPE, Q, 1.166)
    assert r2.converged and r2.path == "march + newton" and "time march" in r2.message


def test_march_stops_at_its_budget_and_says_so():
    """A march that cannot settle within its budget returns its residual (the caller reports it)."""
    prm = SystemParams(*SHAPE, Q, 1.166)
    system = System1D(prm)

    def advance(t0, x, t1):
        run = backend.propagate(system, t0, x, t1, segments=False)
        return run.x, run.t

    _, _, residual, periods, stalled = march(advance, np.zeros(4), 0.0, prm.period, tol=1e-12, max_periods=30)
    assert periods >= 30 and residual > 1e-12 and not stalled


def test_a_motion_that_never_repeats_stalls_the_march_early():
    """A quasi-periodic motion (the state turned by an irrational angle every period: no orbit of the drive's
    period attracts it) keeps its residual: the march says it stalled after a few hundred periods instead of
    spending its whole budget."""
    from benchfit.simulate.periodic import STALL_PERIODS

    turn = 2 * math.pi * (math.sqrt(5) - 1) / 2

    def advance(t0, x, t1):
        k = round((t1 - t0) / 1.0)
        c, s = math.cos(k * turn), math.sin(k * turn)
        return np.array([c * x[0] - s * x[1], s * x[0] + c * x[1]]), t1

    _, _, residual, periods, stalled = march(advance, np.array([1.0, 0.0]), 0.0, 1.0, tol=1e-9)
    assert stalled and residual > 0.1 and periods <= STALL_PERIODS + 30


def test_the_elastic_contact_falls_back_too():
    """The Jenkins contact shares the fallback: from a deliberately poor seed and two Newton iterations, the
    march ends on the same orbit as a converged cold solve."""
    kappa = 5.0
    cold = steady_state(*SHAPE, 0.3, 1.1, kappa_contact=kappa)
    assert cold.converged
    seeded = steady_state(*SHAPE, 0.3, 1.1, kappa_contact=kappa, x0=np.zeros(5), t_section=0.0, max_iter=2)
    assert seeded.converged and seeded.path == "march + newton"
    assert seeded.amplitude == pytest.approx(cold.amplitude, rel=1e-7)


@pytest.mark.parametrize("direction", ["up", "down"])
@pytest.mark.parametrize("q_of_q3", [0.119, 0.9, 0.94])
def test_a_frequency_sweep_table_read_at_the_true_drive_is_within_0_1_percent(q_of_q3, direction):
    """A frequency sweep tabulated from a start drive 7 % off the truth and read at the true drive, against the
    simulator solved there directly: within 0.1 % at every frequency, at a partial-slip drive and at 0.9 and
    0.94 q3 (where 17 fixed levels were off by up to a factor 2 between the levels either side of q3)."""
    from benchfit.fits.exact_sweeps import frequency_sweep_table
    from benchfit.model import instability_drive

    q = q_of_q3 * instability_drive(*SHAPE)
    pk = peak_over_frequency(*SHAPE, q)
    oms = np.linspace(pk.omega * 0.95, pk.omega * 1.04, 30)
    tab = frequency_sweep_table(SHAPE, q * 1.07, oms, direction, "test")
    direct = np.array([r.amplitude for r in frequency_sweep(*SHAPE, q, oms, direction=direction)])
    err = np.abs(tab(np.array([q])) / direct - 1)
    assert err.max() < 1e-3, (err.max(), oms[np.argmax(err)])
    assert tab.error_at(q)[0] < 5e-3  # and the table knows it is good there


def test_up_and_down_sweeps_give_the_same_curve():
    """The rigid contact's steady state is unique: a sweep's direction changes nothing but the continuation
    (docs/guide.md, section 5); up and down agree within 1e-6 at a partial-slip drive and at 0.94 q3."""
    from benchfit.model import instability_drive

    for q in (0.152, 0.94 * instability_drive(*SHAPE)):
        pk = peak_over_frequency(*SHAPE, q)
        oms = np.linspace(pk.omega * 0.95, pk.omega * 1.04, 30)
        up = np.array([r.amplitude for r in frequency_sweep(*SHAPE, q, oms, direction="up")])
        down = np.array([r.amplitude for r in frequency_sweep(*SHAPE, q, oms, direction="down")])
        assert np.max(np.abs(up / down - 1)) < 1e-6


def test_refine_closes_a_smooth_response_and_keeps_open_a_step():
    """The refinement on closed forms: a smooth power law closes at once (the midpoints' error below the
    tolerance), a step keeps halving its interval down to the narrowest step and says it never passed."""
    from benchfit.fits.exact_sweeps import MIN_LOG_STEP, refine

    q, a, err = refine(np.geomspace(0.1, 10.0, 9), lambda qs: np.asarray(qs) ** 1.5)
    assert q.size == 17 and np.all(err < 1e-12)
    q, a, err = refine(np.geomspace(0.1, 10.0, 9), lambda qs: np.where(np.asarray(qs) < 2.0, 1.0, 10.0))
    lq = np.log(q)
    i = int(np.searchsorted(lq, math.log(2.0))) - 1
    assert lq[i + 1] - lq[i] <= 2 * MIN_LOG_STEP  # the step bracketed to the narrowest interval
    assert err[i] > 1e-3  # and that interval never passed
    assert np.all(err[np.abs(np.arange(err.size) - i) > 3] < 1e-12)  # the flat parts closed at once


def test_a_model_value_that_cannot_be_trusted_is_named_and_fails_the_gate(monkeypatch):
    """A point read from an interval whose error estimate is large is solved directly; when the direct solve
    does not converge (forced here) it is named with its table, line and reason, and more than
    MAX_UNCONVERGED of them fail the determination gate."""
    from types import SimpleNamespace

    from benchfit.fits import exact_sweeps, gate
    from benchfit.fits.damper import SweepInfo, WeightCurve, join_sweeps

    oms = np.linspace(1.10, 1.12, 5)
    curve = WeightCurve(60.0, np.full(5, 0.5), np.ones(5), freq_hz=oms * 72.0, table="fsweep_60g.tsv",
                        sweeps=(SweepInfo("frequency", "fsweep_60g.tsv", drive_v=0.5),), omega=oms,
                        lines=np.arange(5) + 3.0)
    w = join_sweeps([curve])
    data = SimpleNamespace(weights=[w])
    log_q = np.log(np.array([0.05, 0.1, 0.2]))
    tab = exact_sweeps.Tabulated(log_q, np.zeros((3, 5)), "frequency", "fsweep_60g.tsv (60 g)",
                                 interval_error=np.array([0.02, 1e-5]), filled=np.zeros((3, 5), bool))
    failed = SimpleNamespace(amplitude=math.nan, converged=False, message="forced not to converge")
    import benchfit.simulate as sim

    monkeypatch.setattr(sim, "frequency_sweep", lambda *a, **k: [failed] * 5)
    # g V / D_w = 0.07: inside the first interval (error estimate 2 %): every point solved directly
    bad, solved = exact_sweeps.account_points(data, [((0, 0), tab)], SHAPE, 1.4, [10.0])
    assert solved == 5 and len(bad) == 5
    assert bad[0]["table"] == "fsweep_60g.tsv" and bad[0]["line"] == 3 and bad[0]["x"] == pytest.approx(1.10 * 72)
    assert "did not converge" in bad[0]["reason"] and "2.00%" in bad[0]["reason"]
    # in the second interval (estimate 1e-5) nothing needs solving
    assert exact_sweeps.account_points(data, [((0, 0), tab)], SHAPE, 1.4 * 2, [10.0]) == ([], 0)

    fit = SimpleNamespace(extra={"unconverged_points": bad, "points_solved_directly": 5}, params={}, nvarys=0)
    got = gate.evaluate(SimpleNamespace(off_linearity=None, chain_rel_noise=None, weights=[], off_drive_v=[]), fit,
                        [], "exact")
    check = next(c for c in got["checks"] if c["check"] == "model_values")
    assert not check["passed"] and not got["determined"] and "5 could not be trusted" in check["detail"]


# -- a campaign with frequency sweeps up and down at a partial-slip drive and at 0.94 q3 (tests/campaigns.py)


def test_the_tabulated_model_at_the_true_parameters_is_within_0_3_percent_of_the_truth():
    """The fit's model of every frequency-sweep point (tables built from start values 6 % off in drive, read at
    the true g and D_w, the true shape): within 0.3 % of the noise-free truth, in both directions, at the
    partial-slip drive and at 0.94 q3 (2.5-4.8 % high on the rising flank with 17 fixed levels)."""
    from benchfit.fits import exact_sweeps
    from tests.campaigns import TRUTH, sweep_campaign

    data, truth = sweep_campaign(1)
    shape = (TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2)
    g, d = TRUTH.gain_hz_per_v(), [TRUTH.d_w_hz(w.weight_g) for w in data.weights]
    tables = exact_sweeps.sweep_tables(data, shape, g * 1.06, d)
    worst = 0.0
    for (k, s_idx), tab in tables:
        w = data.weights[k]
        idx = np.flatnonzero(w.sweep_of_point() == s_idx)
        wt, drive, oms, a = truth[w.sweep_list()[s_idx].table]
        model = tab(np.array([g * drive / d[k]]))
        worst = max(worst, float(np.max(np.abs(model / a - 1))))
        assert np.allclose(np.asarray(w.omega)[idx], oms)
    assert len(tables) == 8 and worst < 3e-3, worst


@pytest.mark.long
def test_the_fit_with_steep_frequency_sweeps_accounts_for_every_point_and_calls_proportional_consistent():
    """The exact fit of that campaign: determined, every model value accounted for (none left untrusted), mu N
    within 3 % of the truth, and the proportionality comparison, judged with the gate's model-form allowance,
    says consistent on this proportional truth (it said 'not proportional' with the fits' own scatter)."""
    from benchfit.fits.damper import fit_damper
    from tests.campaigns import TRUTH, sweep_campaign

    data, _ = sweep_campaign(2)
    fit = fit_damper(data, model="exact", workers=1)
    assert fit.determined, fit.gate["not_determined"]
    assert fit.free.extra["unconverged_points"] == []
    for w, dw in zip(fit.weights_g, fit.free.extra["d_w_hz"], strict=True):
        assert dw == pytest.approx(TRUTH.d_w_hz(w), rel=0.03)
    assert "consistent with proportional" in fit.comparison["verdict"], fit.comparison
    assert "chisqr_free_noise_model" in fit.comparison


def _fit_like(resid, nvarys, chisqr):
    from types import SimpleNamespace

    n = resid.size
    return SimpleNamespace(chisqr=chisqr, nvarys=nvarys, n_used=n + 20,
                           extra={"d_w_hz": [10.0, 7.0], "outlier_mask": None,
                                  "log_residuals": {"off": np.zeros(20), "weights": [resid[: n // 2], resid[n // 2:]]}})


@pytest.mark.parametrize("prop_rms, verdict", [(0.0022, "consistent"), (0.05, "not proportional")])
def test_the_proportionality_verdict_weighs_residuals_with_the_gates_allowance(prop_rms, verdict):
    """On precise data (0.1 % chain noise) a proportional fit 0.22 % rms off against the free fit's 0.2 % is
    within the exact model's 1 % form allowance: consistent, where the fits' own scatter (chi-square ratio
    1.21 over 220 points) called it 'not proportional'; 5 % rms off is not proportional either way."""
    from types import SimpleNamespace

    from benchfit.fits.damper_result import _compare

    rng = np.random.default_rng(0)
    z = rng.standard_normal(200)
    free = _fit_like(0.002 * z, 7, 200.0)
    prop = _fit_like(prop_rms * z, 6, 200.0 * (prop_rms / 0.002) ** 2)
    data = SimpleNamespace(chain_rel_noise=1e-3, off_detuning_err_hz=None, off_detuning_hz=np.ones(20),
                           off_drive_v=np.ones(20),
                           weights=[SimpleNamespace(weight_g=120.0, detuning_err_hz=None, detuning_hz=np.ones(100),
                                                    drive_v=np.ones(100)),
                                    SimpleNamespace(weight_g=85.0, detuning_err_hz=None, detuning_hz=np.ones(100),
                                                    drive_v=np.ones(100))])
    got = _compare(free, prop, data, "exact")
    assert verdict in got["verdict"], got
    n = 220
    old_rule_consistent = n * math.log(prop.chisqr / n) + 12 <= n * math.log(free.chisqr / n) + 14 + 2
    assert not old_rule_consistent  # what the fits' own scatter said in both cases
