"""Which contact the data show: truth recovery on campaigns the elastic simulator made, and on rigid ones.

Campaigns: the paper's parameters, three weights, 2 % noise (tests/campaigns.py); the elastic one has
kappa_contact = kt / k1 = 3, the compliant contact of the paper's observation (Sec. IV). The larger
study (kappa 2, 3, 5, 10, four seeds each) is benchmarks/bench_contact.py.
"""

import math

import numpy as np
import pytest

from benchfit.fits.contact import fit_contact
from benchfit.fits.damper import fit_damper
from benchfit.fits.residuals import _dkey
from tests.campaigns import TRUTH, campaign, elastic_campaign, independent_elastic_campaign


def _d_w_errors(data, d_w):
    return [d / TRUTH.d_w_hz(w.weight_g) - 1 for w, d in zip(data.weights, d_w, strict=True)]


@pytest.fixture(scope="module")
def elastic_result():
    data = elastic_campaign(3.0, seed=1)
    exact = fit_damper(data, model="exact", workers=2)
    return data, exact, fit_contact(data, exact.free, workers=2)


def test_auto_picks_the_elastic_contact_and_recovers_kappa_and_mu_n(elastic_result):
    data, _, out = elastic_result
    assert out["contact"]["model"] == "elastic", out["contact"]["reason"]
    k = out["kappa_contact"]
    # a profile likelihood with the shape refitted at every contact; this campaign's interval missed the truth
    # (3.08-3.12) while the shape was held and the profile was ragged. Its coverage over kappa 2-10 and four
    # seeds is measured by benchmarks/bench_contact.py
    assert k["determined"] and k["lo95"] <= 3.0 <= k["hi95"], k
    assert k["value"] == pytest.approx(3.0, rel=0.05)
    errors = _d_w_errors(data, out["fits"]["elastic"].d_w)
    assert max(abs(e) for e in errors) < 0.05, errors  # mu N is D_w times known factors
    comparison = {row["contact"]: row for row in out["model_comparison"]}
    assert comparison["elastic"]["bic"] < comparison["rigid"]["bic"] - 10


def test_the_kappa_profile_is_smooth_about_its_minimum(elastic_result):
    """Within 10 % of the fitted kappa the profile rises smoothly: before the curves resolved the jump of the
    master curve (an internal resonance near q ~ 0.1) and the large-motion peak past 4/pi, contacts 2 % apart
    differed by 66 in chi-square."""
    _, _, out = elastic_result
    k0 = out["kappa_contact"]["value"]
    rows = sorted((r["kappa_contact"], r["chi2"]) for r in out["profile"]
                  if r["kappa_contact"] and abs(r["kappa_contact"] / k0 - 1) < 0.1)
    best = min(x for _, x in rows)
    assert len(rows) >= 5
    for k, x in rows:  # under a parabola about the minimum (before: 66 above it at 2 % off)
        assert x - best < 4 + 4000 * math.log(k / k0) ** 2, (k, x, best)
    # the shape is refitted at every contact, with the common mode's prior
    el = out["fits"]["elastic"]
    assert set(el.theta) == {"omega1", "xi1", "c"} and el.n_params == out["fits"]["rigid"].n_params + 1


def test_the_contact_curves_locate_the_jump_and_the_large_motion_peak():
    """The tabulated elastic curve (kappa 3) against the peak search at drives across its partial-slip jump
    and past 4/pi, where the tracker alone stayed on the partial-slip peak (up to 70 % low)."""
    import math as m

    from benchfit.fits.contact_curves import Curves
    from benchfit.fits.shape_response import shape_at
    from benchfit.model import elastic
    from benchfit.simulate import peak_over_frequency

    om_c = elastic.stuck_common_mode(TRUTH.eps, TRUTH.p, 3.0)
    c = TRUTH.xi2 * m.sqrt(TRUTH.eps * TRUTH.p)
    curves = Curves(TRUTH.eps, om_c, TRUTH.xi1, c, 3e-4, 6.0, workers=2)
    shape = shape_at(3.0, TRUTH.eps, om_c, TRUTH.xi1, c)
    q = np.array([0.0965, 0.1000, 0.1023, 0.1084, 0.115, 1.2546, 1.3299, 1.5])
    direct = np.array([peak_over_frequency(*shape, qq, kappa_contact=3.0).amplitude for qq in q])
    tab = curves.amplitude(q, 1 / 3.0)
    assert direct[3] / direct[2] > 1.03  # the jump is there
    err = tab / direct - 1
    assert np.max(np.abs(err[:7])) < 0.005, err  # across the jump and about 4/pi
    # far up the large-motion branch the tabulated levels are sparse: log-log interpolation is ~1.4 % low there
    assert abs(err[7]) < 0.02, err
    # the tracker itself: searched from 0.95 to 1.25 times 4/pi, tracking the large-motion peak above
    from benchfit.simulate import master_curve

    qs = [1.0, 1.2546, 1.3299, 1.7, 2.5, 4.0]
    tracked = master_curve(*shape, qs, method="track", kappa_contact=3.0)
    for qq, r in zip(qs, tracked, strict=True):
        ref = peak_over_frequency(*shape, qq, kappa_contact=3.0).amplitude
        assert r.amplitude == pytest.approx(ref, rel=1e-3), (qq, r.amplitude, ref, r.message)


def test_the_contact_curves_follow_a_second_peak_and_the_knee_within_their_tolerance():
    """The curve at the best contact of the kappa_contact = 5 reproduction (issue 30's campaign, its fitted shape):
    a second peak over frequency overtakes the first near q = 0.19 (the peak's frequency jumps from 1.120 to
    1.108) and the knee above the slip onset is steep. Interpolated between the levels alone the curve was 2.3 %
    off there, and the error moved with kappa; refined, it is within 0.3 % of the direct peak search."""
    from benchfit.fits.contact_curves import Curves
    from benchfit.fits.shape_response import shape_at
    from benchfit.simulate import peak_over_frequency

    eps, om_c, xi1, c, kappa = 0.08, 1.1054185, 0.001389, 0.0010425, 4.7778
    curves = Curves(eps, om_c, xi1, c, 3e-4, 6.0, workers=2)
    shape = shape_at(kappa, eps, om_c, xi1, c)
    q = np.array([0.026, 0.0277, 0.0315, 0.034, 0.17, 0.185, 0.19, 0.195, 0.203, 0.21, 0.23, 0.6])
    direct = np.array([peak_over_frequency(*shape, qq, kappa_contact=kappa).amplitude for qq in q])
    err = curves.amplitude(q, 1 / kappa) / direct - 1
    assert np.max(np.abs(err)) < 0.003, np.round(100 * err, 3)


def test_the_rigid_model_cannot_represent_the_elastic_data(elastic_result):
    """How wrong the rigid contact is on these data, in numbers: its chi-square per point is far above the
    elastic one's (the shape of the ramp in partial slip, not the friction scale, is what it misses)."""
    _, _, out = elastic_result
    rigid, el = out["fits"]["rigid"], out["fits"]["elastic"]
    assert rigid.chi2 / rigid.n_points > 1.5 * el.chi2 / el.n_points
    assert out["likelihood_ratio"]["p_value"] < 1e-6


def test_auto_keeps_the_rigid_contact_on_rigid_data_and_gives_a_lower_bound():
    data = campaign(1)
    exact = fit_damper(data, model="exact", workers=2)
    out = fit_contact(data, exact.free, workers=2)
    assert out["contact"]["model"] == "rigid", out["contact"]["reason"]
    assert out["kappa_contact"] is None
    bound = out["kappa_contact_elastic"]["lower_bound"]
    assert bound is not None and bound > 20
    # the rigid contact model agrees with the exact rigid fit within its errors
    for k, (d, d_exact) in enumerate(zip(out["fits"]["rigid"].d_w, exact.free.extra["d_w_hz"], strict=True)):
        err = exact.free.stderr(_dkey(k))
        assert abs(d - d_exact) < 3 * err + 0.02 * d_exact, (k, d, d_exact, err)


def test_synth_writes_an_elastic_campaign(tmp_path):
    import json

    import numpy as np

    from benchfit.cli import main
    from benchfit.model import elastic

    out = tmp_path / "data"
    assert main(["synth", "--out", str(out), "--weights", "120", "--contact", "elastic", "--kappa-contact", "3",
                 "--workers", "1"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["parameters"]["kappa_contact"] == 3.0
    f_c = truth["derived"]["f0_hz"] * elastic.stuck_common_mode(TRUTH.eps, TRUTH.p, 3.0)
    assert truth["derived"]["f_common_hz"] == pytest.approx(f_c, rel=1e-12)
    cm = np.genfromtxt(out / "common_mode.tsv", comments="#", skip_header=4)
    assert cm[np.argmax(cm[:, 1]), 0] == pytest.approx(f_c, rel=1e-3)  # the bench sees the elastic stuck mode


@pytest.mark.parametrize("args, words", [
    (["--contact", "elastic"], "--kappa-contact"),
    (["--kappa-contact", "3"], "--contact elastic"),
    (["--contact", "elastic", "--kappa-contact", "-1"], "kappa-contact"),
])
def test_synth_contact_options_are_checked(tmp_path, capsys, args, words):
    from benchfit.cli import main

    try:
        rc = main(["synth", "--out", str(tmp_path / "d"), *args])
    except SystemExit as stop:  # argparse's own range check exits
        rc = stop.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and not (tmp_path / "d").exists()


def test_benchfit_run_on_an_elastic_campaign_picks_it_and_projects_with_it(tmp_path):
    """From the data files to the projection: synth writes a campaign whose damper has kappa_contact 3; the run
    chooses the elastic contact, and recovers D_w, the plateau and a lighter candidate's maximum detuning."""
    import json

    import pandas as pd

    from benchfit.cli import main

    cfg = tmp_path / "camp.yaml"
    assert main(["synth", "--out", str(tmp_path / "data"), "--config", str(cfg), "--weights", "120", "60",
                 "--contact", "elastic", "--kappa-contact", "3", "--seed", "2"]) == 0
    assert main(["run", str(cfg), "--quiet"]) == 0
    run = tmp_path / "runs" / "camp" / "run-001"
    fit = json.loads((run / "fit.json").read_text())
    truth = json.loads((tmp_path / "data" / "truth.json").read_text())
    assert fit["contact"]["model"] == "elastic" and "likelihood ratio" in fit["contact"]["reason"]
    assert fit["kappa_contact"]["value"] == pytest.approx(3.0, rel=0.15)
    assert {m["contact"] for m in fit["model_comparison"]} == {"rigid", "elastic"}
    true_w = {w["weight_g"]: w for w in truth["weights"]}
    for w in fit["weights"]:
        assert w["d_w_hz"]["value"] == pytest.approx(true_w[w["weight_g"]]["d_w_hz"], rel=0.05)
        assert w["plateau_hz"]["value"] == pytest.approx(true_w[w["weight_g"]]["plateau_hz_exact"], rel=0.04)
    proj = pd.read_csv(run / "projection.csv")
    light = proj[proj["weight_g"] == 45].iloc[0]  # 25 % below the lightest measured weight
    assert light["contact"] == "elastic"
    assert light["max_detuning_hz"] == pytest.approx(true_w[45.0]["plateau_hz_exact"], rel=0.06)
    assert light["max_detuning_hz_lo"] <= light["max_detuning_hz"] <= light["max_detuning_hz_hi"]
    assert light["max_detuning_hz_rigid"] < light["max_detuning_hz_elastic"]
    report = (run / "report.md").read_text()
    assert "Contact model" in report and "kt / k1" in report


def test_the_residual_structure_warning_names_the_fitted_model(elastic_result):
    """The rigid exact fit of elastic data with the shape held at the analytic fit's leaves structure (runs test
    z = -3.7 on this campaign); the full-shape fit absorbs part of it (z = -2.9, under the warning's -3)."""
    from benchfit.fits.analytic_fit import _fit_analytic
    from benchfit.fits.damper_data import _analytic_view
    from benchfit.fits.exact_fit import refit_exact

    data, exact, _ = elastic_result
    held = refit_exact(data, _fit_analytic(_analytic_view(data), True), workers=2, shape="held")
    assert any("the exact stick-slip model misses" in w for w in held.free.warnings), held.free.warnings
    assert exact.free.extra["runs_z"] > held.free.extra["runs_z"]


def test_the_example_report_shows_the_contact_comparison(finished_example_run):
    import json

    fit = json.loads((finished_example_run / "fit.json").read_text())
    assert fit["contact"]["model"] == "rigid" and "cannot tell" in fit["contact"]["reason"]
    assert fit["kappa_contact"] is None
    assert [m["contact"] for m in fit["model_comparison"]] == ["rigid", "elastic"]
    assert fit["contact_detail"]["kappa_contact_elastic"]["lower_bound"] > 10
    report = (finished_example_run / "report.md").read_text()
    assert "Contact model: rigid slider or elastic (Jenkins) contact" in report
    assert "likelihood ratio" in report


# kappa's profile of issue 30's reproduction (synth --seed 3 --eps 0.08 --p 0.33 --xi1 0.001389 --xi2 0.007 --mu 0.36
# --weights 120 90 55 --contact elastic --kappa-contact 5), as benchfit fitted it: (kappa, chi-square)
ISSUE30_PROFILE = [(60.0, 123.1), (25.0, 110.38), (12.0, 103.59), (9.165, 94.74), (7.0, 96.17), (6.268, 91.37),
                   (5.965, 89.51), (5.612, 83.44), (5.303, 81.45), (5.026, 78.33), (5.023, 78.35), (4.87, 73.19),
                   (4.772, 72.04), (4.767, 72.05), (4.748, 72.11), (4.697, 72.64), (4.679, 72.62), (4.545, 74.38),
                   (4.5, 74.96), (4.338, 78.2), (3.977, 91.31), (3.795, 93.57), (3.2, 99.13), (2.771, 104.04),
                   (2.4, 93.6), (2.02, 90.67), (1.7, 117.81), (1.2, 152.81)]


def _interval_of(profile):
    from benchfit.fits.contact_profile import RISE_95, _crossing, _widen_to_the_evidence

    table = sorted((1.0 / k, x) for k, x in profile)
    us = np.array([t[0] for t in table])
    d = np.array([t[1] for t in table]) - min(t[1] for t in table)
    i0 = int(np.argmin(d))
    raw = (1.0 / _crossing(us, d, i0, +1, RISE_95), 1.0 / _crossing(us, d, i0, -1, RISE_95))
    doc = {"value": 1.0 / us[i0], "lo95": raw[0], "hi95": raw[1], "determined": True}
    _widen_to_the_evidence(doc, us, d, i0)
    return raw, doc


def test_kappas_interval_covers_the_basin_not_one_points_crossing():
    """The reproduction's raw 3.84 interval (4.49-4.94) excluded the truth, 5: the rise past 4.87 is one data
    point's residual changing as a feature of the curve crosses it. The interval of the smooth curve through the
    basin holds it, and says how rough the profile is."""
    raw, doc = _interval_of(ISSUE30_PROFILE)
    assert raw[1] < 5.0  # what the raw rise gave
    assert doc["lo95"] <= 5.0 <= doc["hi95"] and doc["lo95"] <= raw[0] and doc["hi95"] >= raw[1], doc
    assert doc["basins"] == 1 and doc["determined"] and doc["intervals"] == [[doc["lo95"], doc["hi95"]]]
    assert 1.0 < doc["profile_roughness"] < 3.0  # units of chi-square about the smooth curve
    assert doc["hi95"] < 6.0  # the basin, not the whole profile


def test_two_basins_within_the_threshold_give_a_union_that_is_not_a_determination():
    """A second basin as low as the best (the independent integrator's kappa 5 campaign chose 2.12 over 4.5):
    both intervals are reported, their hull is lo95-hi95, kappa is not determined between them, and the
    report says so instead of one number."""
    from benchfit.report.build import kappa_text
    from benchfit.report.page import _fmt

    second = [(k, x - 18.0 if 1.9 < k < 2.6 else x) for k, x in ISSUE30_PROFILE]  # 2.02 at 72.67
    _, doc = _interval_of(second)
    assert doc["basins"] == 2 and not doc["determined"], doc
    (a, b), (c, d) = doc["intervals"]
    assert a < 2.02 < b < c < 4.772 < d and (doc["lo95"], doc["hi95"]) == (a, d)
    text = kappa_text(doc)
    assert text.startswith(f"not determined between {_fmt(a)} and {_fmt(d)}") and "2 basins" in text, text


def test_on_a_campaign_an_independent_integrator_made_kappas_interval_covers_the_truth():
    """Issue 30: kappa 5, its damper-on curves from tests/jenkins_reference.py (no code shared with benchfit's
    solver; its curve agrees with benchfit's within 0.05 % in partial slip and 0.23 % on the second peak). The
    comparison picks the elastic contact, kappa's interval holds 5, and D_w (mu N) stays within today's 2.1 %.
    benchmarks/bench_contact.py --independent runs kappa 2-10 over several seeds."""
    data = independent_elastic_campaign(5.0, seed=1)
    exact = fit_damper(data, model="exact", workers=2)
    out = fit_contact(data, exact.free, workers=2)
    assert out["contact"]["model"] == "elastic", out["contact"]["reason"]
    k = out["kappa_contact"]
    assert any(lo <= 5.0 <= hi for lo, hi in k["intervals"]), k
    errors = _d_w_errors(data, out["fits"]["elastic"].d_w)
    assert max(abs(e) for e in errors) < 0.021, errors
