"""Global damper fit: truth recovery on campaigns made by the exact simulator.

Tolerances (the issue's): analytic fit, xi1 within 3 %, mu N of the weight with large-motion
points within 5 % and of every weight within 12 %; exact-model fit, mu N of every weight
within 5 %; projected maximum detuning of a lighter weight within 10 % of the simulated truth.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from benchfit.errors import InputError
from benchfit.fits.damper import DamperFit, fit_damper
from benchfit.projection import Cavity, Constants, Measured, project, rf, weight_results
from benchfit.simulate import peak_over_frequency
from tests.campaigns import TRUTH, campaign

CONST = Constants(Measured(TRUTH.k1_n_per_m, 0.005 * TRUTH.k1_n_per_m), Measured(TRUTH.phi_d, 0.005 * TRUTH.phi_d),
                  Measured(TRUTH.s_hz_per_m, 0.01 * TRUTH.s_hz_per_m))
CAV = Cavity(f_r_hz=106e6, v_acc_v=1e6, r_over_q_ohm=472.0, q0=rf.q0_from_cavity_power(1e6, 7.0, 472.0),
             present_forward_power_w=200.0)
SEEDS = (0, 1, 2, 3)


def _mu_n_errors(fit: DamperFit):
    rows = weight_results(fit, CONST)
    return {r["weight_g"]: r["mu_n"]["value"] / TRUTH.mu_n(r["weight_g"]) - 1 for r in rows}, rows


@pytest.mark.parametrize("seed", SEEDS)
def test_analytic_fit_recovers_xi1_and_mu_n(seed):
    fit = fit_damper(campaign(seed))
    assert fit.free.success
    assert fit.a1_free  # the lightest weight has large-motion points
    assert abs(fit.free.value("xi1") / TRUTH.xi1 - 1) < 0.03
    err, _ = _mu_n_errors(fit)
    assert abs(err[60.0]) < 0.05
    assert all(abs(e) < 0.12 for e in err.values()), err
    regimes = {r["weight_g"]: r for r in fit.identifiability["regimes"]}
    assert regimes[60.0]["large_motion"] >= 2 and regimes[120.0]["large_motion"] == 0
    assert "effective plateau" in fit.identifiability["a1"]


def test_analytic_fit_states_the_model_bias():
    fit = fit_damper(campaign(0, reach_large=False, top_v=0.8))
    assert not fit.a1_free
    assert "biased high" in fit.identifiability["a1"]
    bias = fit.identifiability["model_bias"]
    assert 1.01 < bias["exact_plateau_over_a1"] < 1.15  # the exact response ramps above A1
    assert bias["exact_peak_omega_over_omega1"] > 1.0  # and its peak sits above Omega1
    err, _ = _mu_n_errors(fit)
    assert all(0 < e < 0.12 for e in err.values()), err  # biased high, within 12 %


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_exact_model_fit_recovers_every_mu_n_within_5_percent(seed):
    fit = fit_damper(campaign(seed), model="exact")
    assert "exact" in fit.free.model
    err, _ = _mu_n_errors(fit)
    assert all(abs(e) < 0.05 for e in err.values()), err
    assert "analytic_free" in fit.comparison


def test_projection_of_a_lighter_weight_against_simulated_truth():
    covered = 0
    w = 45.0
    q_mid = 0.16  # the middle of the damping-effective range, where the plateau is read
    truth_amp = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, q_mid).amplitude
    truth = TRUTH.d_w_hz(w) * truth_amp
    seeds = range(8)
    for seed in seeds:
        fit = fit_damper(campaign(seed))
        row = project(fit, CONST, CAV, [w], [0.1])[0]
        assert abs(row["max_detuning_hz"] / truth - 1) < 0.10
        covered += row["max_detuning_hz_lo"] <= truth <= row["max_detuning_hz_hi"]
    assert covered >= 6  # "in most seeds": 7 of 8 when this was written


def test_campaign_below_every_stability_boundary_still_fits_honestly():
    data = campaign(5, top_v=0.5, reach_large=False, common_mode=False)
    fit = fit_damper(data)
    assert fit.free.success
    assert not fit.a1_free
    om = fit.free.params["omega1"]
    assert "prior from the configuration" in om.note
    assert "no common-mode frequency measured" in fit.identifiability["omega1"]
    # the configured 1 % uncertainty of Omega1 is not narrowed by data that cannot determine it
    assert om.stderr > 0.5 * data.omega1_config.stderr
    assert "eps from the configuration" in fit.identifiability["eps_p"]
    _, rows = _mu_n_errors(fit)
    for r in rows:  # uncertainties reflect the configured Omega1 uncertainty, not false precision
        assert r["mu_n"]["stderr"] > 0


def test_plateau_proportional_to_weight_is_recognised():
    fit = fit_damper(campaign(1))
    assert "consistent with proportional" in fit.comparison["verdict"]
    assert fit.comparison["d_per_kg_spread_rel"] < 0.1


def test_damper_fit_round_trips():
    fit = fit_damper(campaign(2))
    again = DamperFit.from_dict(fit.to_dict())
    assert again.free.summary() == fit.free.summary()
    assert again.weights_g == fit.weights_g


def test_bad_damper_data():
    data = campaign(0)
    data.weights[0] = type(data.weights[0])(-5.0, data.weights[0].drive_v, data.weights[0].detuning_hz)
    with pytest.raises(InputError, match="damper weight must be > 0 g"):
        fit_damper(data)
    with pytest.raises(InputError, match="model must be"):
        fit_damper(campaign(0), model="ansys")


def test_paper_chain_weight_scaling_bandwidth_and_power():
    # Sec. V: 20 Hz at 120 g, proportional scaling to 45 g
    d45 = 20.0 * 45 / 120
    assert d45 == pytest.approx(7.5)
    assert 100 * (1 - d45 / 20.0) == pytest.approx(62.5)  # "about 63 % less"
    bw60 = rf.required_bandwidth_hz(9.0, 0.1)  # the measured 9 Hz at 60 g, 10 % margin
    bw45 = rf.required_bandwidth_hz(d45, 0.3)
    assert bw60 == pytest.approx(20, rel=0.03) and bw45 == pytest.approx(20, rel=0.03)
    # 7 W in the cavity at 1 MV; the R/Q that puts a 20 Hz bandwidth at 100 W (full beta formula)
    v, f_r = 1e6, 106e6
    ql20 = rf.loaded_q_for_bandwidth(f_r, 20.0)

    def p_at(r_over_q, bw):
        q0 = rf.q0_from_cavity_power(v, 7.0, r_over_q)
        return rf.forward_power_w(v, r_over_q, q0, rf.loaded_q_for_bandwidth(f_r, bw), f_r)

    r_over_q = brentq(lambda r: p_at(r, 20.0) - 100.0, 100.0, 2000.0)
    q0 = rf.q0_from_cavity_power(v, 7.0, r_over_q)
    assert p_at(r_over_q, 20.0) == pytest.approx(100.0, rel=1e-9)
    # the present setting, a 40 Hz bandwidth for 20 Hz: ~200 W, twice that at the bandwidth edge
    ql_present = rf.loaded_q_for_bandwidth(f_r, 40.0)
    p_present = rf.forward_power_w(v, r_over_q, q0, ql_present, f_r)
    assert p_present == pytest.approx(200.0, rel=0.02)
    assert rf.forward_power_w(v, r_over_q, q0, ql_present, f_r, 20.0) == pytest.approx(2 * p_present)
    assert ql20 == pytest.approx(5.3e6)
    for bw in (bw60, bw45):
        p = rf.forward_power_w(v, r_over_q, q0, rf.loaded_q_for_bandwidth(f_r, bw), f_r)
        assert 1 - p / 200.0 > 0.49  # about half, the paper's "more than 50 %"
    assert 1 - rf.forward_power_w(v, r_over_q, q0, rf.loaded_q_for_bandwidth(f_r, bw45), f_r) / 200 > 0.5
    assert math.isclose(rf.cold_frequency_hz(77.0, 1.075**2), 82.8, rel_tol=1e-3)


def test_projection_rows_follow_the_contract():
    fit = fit_damper(campaign(3))
    rows = project(fit, CONST, CAV, [45, 60], [0.1, 0.3])
    assert len(rows) == 4
    need = {"weight_g", "margin", "max_detuning_hz", "max_detuning_hz_lo", "max_detuning_hz_hi", "reduction_pct",
            "slip_onset_drive_v", "instability_drive_v", "loaded_bandwidth_hz", "loaded_q", "forward_power_w"}
    assert need <= set(rows[0])
    r45 = [r for r in rows if r["weight_g"] == 45][0]
    assert r45["reduction_pct"] == pytest.approx(62.5)
    assert r45["max_detuning_hz_lo"] < r45["max_detuning_hz"] < r45["max_detuning_hz_hi"]
    assert np.isfinite(r45["forward_power_w"]) and r45["loaded_q"] > 0


def test_mu_n_intervals_cover_the_truth():
    inside = total = 0
    for seed in range(6):
        for r in weight_results(fit_damper(campaign(seed)), CONST):
            total += 1
            inside += r["mu_n"]["lo95"] <= TRUTH.mu_n(r["weight_g"]) <= r["mu_n"]["hi95"]
    assert inside / total >= 0.8


def test_projection_carries_2d_predictions():
    from benchfit.fits.damper import exact_shape_parameters

    fit = fit_damper(campaign(0))
    shape = exact_shape_parameters(fit.free, TRUTH.eps)
    row = project(fit, CONST, CAV, [60.0], [0.1], shape=shape)[0]
    # the 2D circular plateau is the same A1 analytically (Eq. 15); the exact circle sits a little above it
    assert row["max_detuning_2d_analytic_hz"] < row["max_detuning_2d_exact_hz"] < 1.1 * row["max_detuning_2d_analytic_hz"]
    assert row["instability_drive_2d_v"] < row["instability_drive_v"]
    assert 0 < row["ellipse_extra_detuning_hz"] < 0.1 * row["max_detuning_2d_analytic_hz"]
