"""The what-if at a stated precision (issue 27, items 1 and 2): the linear limits against the exact solvers and a
textbook closed form, the control-variate estimator's coverage, the stuck shortcut's exactness, and a row at the
default precision against a fixed count of 200 realisations."""

import math

import numpy as np
import pytest

from benchfit.operation.estimate import Precision, mean_interval
from benchfit.operation.linear import _discretise, linear_limits
from benchfit.operation.montecarlo import _Realiser, predict_weight, realisation_forces
from benchfit.simulate.forced import simulate_forced
from benchfit.simulate.forced2d import simulate_forced_2d
from tests.test_operation_mc import _mu_n
from tests.test_operation_mc import cold as cold  # noqa: F401  (the fixture)


def test_a_second_order_system_under_held_white_samples_has_the_textbook_variance():
    """m x'' + c x' + k x = F, F white of one-sided density G: var x = G / (4 c k) (the integral of G |H|^2 over
    frequency). Samples of variance G fs / 2 held linearly between them have the density G sinc^4(f / fs): with
    that factor at the resonance the discrete Lyapunov variance is the textbook one within 0.3 % at a tenth of
    the sample rate; without it 6 % off, and at a 200th of the sample rate within 0.05 % either way."""
    m, k, zeta, g = 1.3, 2.0, 0.01, 0.7
    c = 2 * zeta * math.sqrt(k * m)
    fn = math.sqrt(k / m) / (2 * math.pi)
    textbook = g / (4 * c * k)
    for fs, tol, with_hold in ((10 * fn, 0.003, True), (200 * fn, 5e-4, False)):
        (flt,) = _discretise(np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0], [1.0 / m]]),
                             np.array([[1.0, 0.0]]), np.array([[0.0]]), 1.0 / fs)
        var = flt.variance_per_input * g * fs / 2
        hold = np.sinc(fn / fs) ** 4 if with_hold else 1.0
        assert var == pytest.approx(textbook * hold, rel=tol)
    assert abs(var / textbook - 1) < 5e-4
    (flt,) = _discretise(np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0], [1.0 / m]]),
                         np.array([[1.0, 0.0]]), np.array([[0.0]]), 1.0 / (10 * fn))
    assert abs(flt.variance_per_input * g * 5 * fn / textbook - 1) > 0.05


def test_the_stuck_filter_is_the_exact_solvers_stuck_response(cold):  # noqa: F811
    """A record the damper never slips in: the stuck filter (scipy, first-order hold) and the event-driven solvers
    agree to rounding, in 1D and in 2D; and the demand the filter gives decides the slip: just inside the shortcut's
    margin the solver does not slip, 5 % beyond the sampled maximum it does."""
    fs = 2000.0
    lim = linear_limits(cold, fs)
    f, _ = realisation_forces(5.6e-7, fs, 20000, 1, 0, 2)
    dt = 2 * math.pi * cold.f1_cold_hz / fs
    demand = np.hypot(lim.stuck_demand(f[:, 0]), lim.stuck_demand(f[:, 1])).max()
    mu_n = 3 * demand
    pmu = cold.phi_d * mu_n
    hz = cold.s_hz_per_m * pmu / cold.k1_cold_n_per_m
    one = simulate_forced(cold.eps, cold.p, cold.xi1, cold.xi2, f[:, 0] / pmu, dt)
    two = simulate_forced_2d(cold.eps, cold.p, cold.xi1, cold.xi2, f / pmu, dt)
    lin = lim.stuck_detuning(f[:, 0])
    assert one.slip_fraction == 0 and two.slip_fraction == 0
    scale = np.abs(lin).max()
    assert np.abs(hz * one.u - lin).max() < 1e-9 * scale
    assert np.abs(hz * two.u - lin).max() < 1e-9 * scale
    assert np.abs(hz * two.v - lim.stuck_detuning(f[:, 1])).max() < 1e-9 * scale
    rz = _Realiser(cold, 1.0, 5.6e-7, fs, 1000, 1.0, 1, 0.0, 1, {}, 1e-7)
    for k in range(6):
        fk, _ = realisation_forces(5.6e-7, fs, 20000, 7, k, 1)
        d = np.abs(lim.stuck_demand(fk)).max()
        inside = d * rz.margin * (1 + 1e-9)
        r = simulate_forced(cold.eps, cold.p, cold.xi1, cold.xi2, fk / (cold.phi_d * inside), dt)
        assert r.slip_fraction == 0, k
        r = simulate_forced(cold.eps, cold.p, cold.xi1, cold.xi2, fk / (cold.phi_d * d / 1.05), dt)
        assert r.slip_fraction > 0, k


def test_the_control_variate_interval_covers_and_shrinks():
    """y = x + noise with x's mean known: the control-variate interval covers the true mean in 93-97 % of 400 seeded
    trials (95 % asked), as the plain mean's does, and is narrower by about the variance ratio; y equal to x gives
    the closed form with no width."""
    rng = np.random.default_rng(5)
    hit_cv = hit_plain = 0
    ratio = []
    for _ in range(400):
        x = rng.normal(3.0, 1.0, 16)
        y = 2.0 * x + rng.normal(0.0, 0.3, 16) + 1.0  # true mean 7
        cv = mean_interval(y, [(x, 3.0)])
        plain = mean_interval(y)
        hit_cv += cv.lo <= 7.0 <= cv.hi
        hit_plain += plain.lo <= 7.0 <= plain.hi
        ratio.append(plain.half_width / cv.half_width)
    assert 0.93 <= hit_cv / 400 <= 0.97 and 0.93 <= hit_plain / 400 <= 0.97
    assert np.median(ratio) == pytest.approx(math.sqrt(4.09 / 0.09), rel=0.2)
    for n in (8, 3):  # also below the regression's degrees of freedom: y is the stuck limit throughout
        x = rng.normal(3.0, 1.0, n)
        exact = mean_interval(x, [(x, 3.0)])
        assert exact.value == pytest.approx(3.0, abs=1e-12) and exact.half_width == 0 and math.isinf(exact.reduction)


def test_at_the_default_precision_the_rows_agree_with_200_realisations(cold):  # noqa: F811
    """A stuck row (120 g at the measured excitation) and a slipping one (60 g at three times it), 10 s records: at
    the default precision each meets it in fewer realisations than 200 and its rms, p99 and slip fraction agree
    with a fixed count of 200 (other seeds) within the two intervals (measured: 4.596 +- 0.040 against
    4.581 +- 0.018 Hz rms); the stuck row is the closed form, and the slipping one's control variates shrink the
    mean square's variance. The same for a slipping 2D row of 2 s records at half the precision (to keep the test
    short: the precision's cost is the simulated time it needs, whatever the record's length)."""
    kw = {"half_bandwidths_hz": {0.1: 9.1}}
    half = Precision(rms_rel=0.02, p99_rel=0.02, slip_abs=0.01, slip_rel=0.2)
    cases = [(120, 1.0, 1, 10.0, Precision()), (60, 3.0, 1, 10.0, Precision()), (60, 3.0, 2, 2.0, half)]
    for w, sc, dim, seconds, prec in cases:
        got = predict_weight(cold, w, _mu_n(w), 5.6e-7, 2000.0, seconds, scale=sc, dim=dim, seed=3, precision=prec,
                             **kw)
        ref = predict_weight(cold, w, _mu_n(w), 5.6e-7, 2000.0, seconds, scale=sc, dim=dim, seed=900,
                             realisations=200, **kw)
        assert got.precision_met and got.n_realisations < 200, (w, sc, dim, got.n_realisations)
        for key in ("rms", "p99", "slip_fraction"):
            v, lo, hi = (getattr(got, f"{key}{s}") for s in (("_hz", "_lo_hz", "_hi_hz") if key != "slip_fraction"
                                                              else ("", "_lo", "_hi")))
            rv, rlo, rhi = (getattr(ref, f"{key}{s}") for s in (("_hz", "_lo_hz", "_hi_hz") if key != "slip_fraction"
                                                                else ("", "_lo", "_hi")))
            assert abs(v - rv) <= (hi - lo) / 2 + (rhi - rlo) / 2 + 1e-12, (w, sc, dim, key, v, rv)
        assert (got.rms_hi_hz - got.rms_lo_hz) / 2 <= prec.rms_rel * got.rms_hz
        assert (got.p99_hi_hz - got.p99_lo_hz) / 2 <= prec.p99_rel * got.p99_hz
        if sc == 1.0:
            assert got.stuck_realisations == got.n_realisations and got.rms_lo_hz == got.rms_hi_hz
        elif dim == 1:
            assert got.stuck_realisations == 0 and got.variance_reduction > 1.2, got.variance_reduction


def test_a_fixed_count_says_whether_it_met_the_precision(cold):  # noqa: F811
    few = predict_weight(cold, 45, _mu_n(45), 5.6e-7, 2000.0, 5.0, half_bandwidths_hz={0.1: 9.1}, scale=10.0,
                         realisations=3, seed=2)
    assert few.n_realisations == 3 and not few.precision_met
    assert few.to_row()["precision_met"] is False
    capped = predict_weight(cold, 45, _mu_n(45), 5.6e-7, 2000.0, 5.0, half_bandwidths_hz={0.1: 9.1}, scale=10.0,
                            max_realisations=8, seed=2, precision=Precision(p99_rel=1e-4))
    assert capped.n_realisations == 8 and not capped.precision_met


def test_the_control_variates_reduce_the_variance_on_the_example(finished_example_run):
    """The example's cavity and its cav1 record's inferred force, 16 realisations of 60 s: the 45 g damper at 3.5
    times the excitation slips 1.3 % of the time, and the linear limits' control variates shrink the mean square's
    variance by a factor of 13 (measured: 260, 32, 13 and 6.2 at 2.5, 3, 3.5 and 4 times, slipping 0.05, 0.4, 1.3
    and 2.6 %; at least 5 asked here); at the measured excitation it never slips, and its rms is the closed form
    with no width (the stuck shortcut: no solver ran). The factors are printed."""
    from benchfit.finished import load_finished_run
    from benchfit.operation.whatif import plan_operation
    from benchfit.stages import analysis

    run = load_finished_run(finished_example_run)
    plan = plan_operation(run.cfg, run.dfit, analysis.constants(run.cfg, run.cal), run.damper_off, [45], [1.0])
    op = __import__("json").loads((finished_example_run / "operation.json").read_text())
    cav1 = next(e for e in op["excitation"] if e["record"] == "cav1")
    system = plan.cold.__class__(**{**plan.cold.__dict__, "xi1": plan.cold.xi1 * cav1["damping_scale_from_bench"],
                                    "xi2": plan.cold.xi2 * cav1["damping_scale_from_bench"]})
    s0 = cav1["force"]["s0_n2_per_hz"]
    kw = {"half_bandwidths_hz": {0.1: plan.half[(45.0, 0.1)]}, "realisations": 16, "seed": 1}
    mu_n = plan.per_kg * 45e-3
    slipping = predict_weight(system, 45, mu_n, s0, 1000.0, 60.0, scale=3.5, **kw)
    stuck = predict_weight(system, 45, mu_n, s0, 1000.0, 60.0, scale=1.0, **kw)
    print(f"variance reduction: slipping {100 * slipping.slip_fraction:.2f} % of the time "
          f"{slipping.variance_reduction:.2f}; stuck {stuck.variance_reduction}")
    assert 0.005 < slipping.slip_fraction < 0.05 and slipping.stuck_realisations == 0
    assert slipping.variance_reduction >= 5.0
    assert stuck.stuck_realisations == 16 and math.isinf(stuck.variance_reduction)
    assert stuck.rms_lo_hz == stuck.rms_hz == stuck.rms_hi_hz


def test_the_elastic_contacts_stuck_filter_is_the_jenkins_solvers_response(cold):  # noqa: F811
    """The elastic contact held (kappa 3): its stuck filter (model.elastic's matrices, first-order hold) equals the
    2D Jenkins solver's response to 1e-8 on a record it does not slip in, and its demand (the contact spring's
    force) decides the slip as the rigid one's does: just inside the shortcut's margin (here about 1.45: the upper
    stuck mode near 510 Hz peaks between samples at 2 kHz) no slip, 5 % beyond the sampled maximum a slip. At 1 kHz that
    mode is too fast for a margin: no shortcut, the control variates only."""
    from dataclasses import replace

    from benchfit.operation.montecarlo import _stuck_margin
    from benchfit.simulate.jenkins2d import simulate_elastic_2d

    elastic = replace(cold, kappa_contact=3.0)
    fs = 2000.0
    lim = linear_limits(elastic, fs)
    margin = _stuck_margin(lim, fs)
    from benchfit.model.elastic import stuck_modes

    upper = stuck_modes(elastic.eps, elastic.p, 3.0)[1] * elastic.f1_cold_hz
    assert lim.fastest_mode_hz == pytest.approx(upper, rel=1e-3) and 1.4 < margin < 1.6
    assert math.isinf(_stuck_margin(linear_limits(elastic, 1000.0), 1000.0))
    dt = 2 * math.pi * elastic.f1_cold_hz / fs
    for k in range(3):
        f, _ = realisation_forces(5.6e-7, fs, 20000, 5, k, 2)
        d = np.hypot(lim.stuck_demand(f[:, 0]), lim.stuck_demand(f[:, 1])).max()
        pmu = elastic.phi_d * d * margin * (1 + 1e-9)
        held = simulate_elastic_2d(elastic.eps, elastic.p, elastic.xi1, elastic.xi2, 3.0, f / pmu, dt)
        lin = lim.stuck_detuning(f[:, 0])
        hz = elastic.s_hz_per_m * pmu / elastic.k1_cold_n_per_m
        assert held.slip_fraction == 0 and np.abs(hz * held.u - lin).max() < 1e-8 * np.abs(lin).max()
        slips = simulate_elastic_2d(elastic.eps, elastic.p, elastic.xi1, elastic.xi2, 3.0,
                                    f / (elastic.phi_d * d / 1.05), dt)
        assert slips.slip_fraction > 0
