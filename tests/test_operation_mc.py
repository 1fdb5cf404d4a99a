"""The Monte Carlo of each candidate under the inferred excitation (operation/montecarlo.py): closure on the
installed damper, reproducibility, and lighter dampers slipping first."""

import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.operation.excitation import cold_detuning_factor, cold_frequency_factor, fit_mode, force_psd
from benchfit.operation.montecarlo import ColdSystem, excitation_margins, predict_weight
from benchfit.synth import TrueParameters
from benchfit.synth.campaign import exact_plateau_amplitude
from tests.test_excitation import EPS, FS, K1, M1, MU_N, PHI_D, RISE, XI1, XI2, P, S, _record


def cold_system():
    """The test cavity at 4.2 K (also benchmarks/bench_excursions.py's)."""
    f1c = math.sqrt(K1 / M1) / (2 * math.pi) * cold_frequency_factor(RISE)
    return ColdSystem(EPS, P, XI1, XI2, f1c, K1 / cold_detuning_factor(RISE), S, PHI_D,
                      exact_plateau_amplitude(TrueParameters())[1])


@pytest.fixture(scope="module")
def cold():
    return cold_system()


def _mu_n(w):
    return 0.35 * w * 1e-3 * 9.80665


def test_closure_the_installed_damper_reproduces_the_records(cold):
    """Records of 140 s made with the 120 g damper: the force inferred from each, simulated again with other seeds,
    gives the record's rms (each within the Monte Carlo range; on average within 5 %, measured 1.3 %)."""
    ratios = []
    for seed in (11, 12, 13):
        det, _ = _record(seed, seconds=140)
        s0 = force_psd(fit_mode(det, FS, 82.0), k1_n_per_m=K1, p=P, s_hz_per_m=S, rise=RISE).s0_n2_per_hz
        pr = predict_weight(cold, 120, MU_N, s0, FS, 140, half_bandwidths_hz={0.1: 9.1}, realisations=8, seed=5)
        assert pr.rms_spread_lo_hz * 0.97 <= np.std(det) <= pr.rms_spread_hi_hz * 1.03
        ratios.append(pr.rms_hz / np.std(det))
        assert pr.slip_fraction == 0
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.05), ratios


def test_reproducible_from_the_seed(cold):
    kw = {"half_bandwidths_hz": {0.1: 9.1}, "realisations": 3, "scale": 3.0}
    a = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 10, seed=4, **kw)
    b = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 10, seed=4, **kw)
    c = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 10, seed=5, **kw)
    assert a == b and a.rms_hz != c.rms_hz


def test_lighter_dampers_slip_first_and_lose_control_first(cold):
    preds = [predict_weight(cold, w, _mu_n(w), 5.6e-7, FS, 20, half_bandwidths_hz={0.1: 9.1}, scale=sc,
                            realisations=3, seed=1) for w in (45, 120) for sc in (1, 3, 30)]
    by = {(p.weight_g, p.scale): p for p in preds}
    assert by[(45, 3)].slip_fraction > by[(120, 3)].slip_fraction > 0
    assert by[(45, 30)].uncontrolled_fraction > by[(120, 30)].uncontrolled_fraction > 0
    assert by[(120, 1)].slip_fraction == 0
    margins = excitation_margins(preds)
    assert margins[45.0]["slips_from_scale"] <= margins[120.0]["slips_from_scale"]
    row = by[(45, 3)].to_row()
    assert row["weight_g"] == 45.0 and row["over_bandwidth_fraction_m0.1"] >= 0


def test_2d_closure_and_the_shared_friction(cold):
    """2D: two independent force components of the inferred density. Stuck (the installed damper, a record it
    made), each direction is the linear response: the 2D rms is the record's within the Monte Carlo range, as in 1D.
    Stronger, the orthogonal component shares the friction: the damper slips more, and sooner, than in 1D."""
    det, _ = _record(11, seconds=60)
    s0 = force_psd(fit_mode(det, FS, 82.0), k1_n_per_m=K1, p=P, s_hz_per_m=S, rise=RISE).s0_n2_per_hz
    kw = {"half_bandwidths_hz": {0.1: 9.1}, "realisations": 4, "seed": 5}
    edges = np.linspace(-4 * np.std(det), 4 * np.std(det), 41)
    two = predict_weight(cold, 120, MU_N, s0, FS, 60, dim=2, hist_edges_hz=edges, **kw)
    assert two.dim == 2 and two.slip_fraction == 0
    assert two.rms_spread_lo_hz * 0.97 <= np.std(det) <= two.rms_spread_hi_hz * 1.03
    h = two.histogram
    assert np.sum(np.asarray(h["density"]) * np.diff(h["edges_hz"])) == pytest.approx(1 - h["outside_fraction"])
    assert "histogram" not in two.to_row()
    one = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 20, scale=3.0, **kw)
    two = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 20, scale=3.0, dim=2, **kw)
    assert two.slip_fraction > one.slip_fraction > 0
    assert predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 20, scale=3.0, dim=2, **kw) == two  # seeded
    # the Monte Carlo's looser slip tolerance (RTOL_2D) against the solver's default: the same statistics
    tight = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, 20, scale=3.0, dim=2, rtol_2d=1e-9, **kw)
    assert two.rms_hz == pytest.approx(tight.rms_hz, rel=1e-4)
    assert two.slip_fraction == pytest.approx(tight.slip_fraction, rel=1e-3)


def test_a_record_the_2d_physics_made_is_reproduced_by_the_2d_prediction_not_the_1d_one(cold):
    """Truth from the other physics: a 60 s record made by the 2D solver with the installed 120 g damper under an
    isotropic force six times the example's density per direction, so that it slips a fifth of the time. Given that
    force density, the 2D Monte Carlo reproduces the record's rms (within its range) and slip fraction (within 0.05);
    the 1D one, which gives the damper all of its friction against one direction, slips half as often and
    overestimates the rms beyond its range (measured: record 8.26 Hz, 2D 8.20, 1D 9.20)."""
    from benchfit.simulate.forced2d import simulate_forced_2d
    from tests.test_excitation import S0

    scale, n = 6.0, int(60 * FS)
    rng = np.random.default_rng(77)
    F = rng.standard_normal((n, 2)) * math.sqrt(S0 * FS / 2) * scale
    r = simulate_forced_2d(EPS, P, XI1, XI2, F / (PHI_D * MU_N), 2 * math.pi * cold.f1_cold_hz / FS)
    det = S * (r.u - r.u.mean()) * PHI_D * MU_N / cold.k1_cold_n_per_m
    assert 0.1 < r.slip_fraction < 0.4
    kw = {"half_bandwidths_hz": {0.1: 9.1}, "realisations": 4, "seed": 3, "scale": scale}
    two = predict_weight(cold, 120, MU_N, S0, FS, 60, dim=2, **kw)
    one = predict_weight(cold, 120, MU_N, S0, FS, 60, dim=1, **kw)
    assert two.rms_spread_lo_hz * 0.99 <= np.std(det) <= two.rms_spread_hi_hz * 1.01
    assert two.slip_fraction == pytest.approx(r.slip_fraction, abs=0.05)
    assert one.rms_spread_lo_hz > 1.05 * np.std(det) and one.slip_fraction < 0.7 * r.slip_fraction


def test_with_the_elastic_contact_the_record_it_made_is_reproduced(cold):
    """When the bench fit chose the elastic contact (kappa 3), the what-if runs the elastic simulator: a 140 s record
    (1 kHz) that simulator made with the installed damper stuck gives back its force density (within 10 %: the lower
    stuck mode read as one resonance, static stiffness k1 (1 + p kappa/(p + kappa))), and the prediction under it
    the record's rms within 6 % (measured 2-4 % high; a record's own rms scatters by a few % at this length)."""
    import dataclasses

    from benchfit.model.elastic import stuck_common_mode, stuck_common_mode_damping
    from benchfit.simulate.jenkins2d import simulate_elastic_2d
    from tests.test_excitation import S0

    kappa, fs, seconds = 3.0, 1000.0, 140
    n = int(seconds * fs)
    assert stuck_common_mode_damping(EPS, P, XI1, XI2, 1e9) == pytest.approx(
        stuck_common_mode_damping(EPS, P, XI1, XI2, math.inf), rel=1e-6)
    elastic = dataclasses.replace(cold, kappa_contact=kappa)
    f = np.random.default_rng(11).standard_normal(n) * math.sqrt(S0 * fs / 2)
    r = simulate_elastic_2d(EPS, P, XI1, XI2, kappa, np.c_[f / (PHI_D * MU_N), np.zeros(n)],
                            2 * math.pi * cold.f1_cold_hz / fs)
    assert r.slip_fraction == 0
    det = S * r.u * PHI_D * MU_N / cold.k1_cold_n_per_m
    mode = fit_mode(det, fs, stuck_common_mode(EPS, P, kappa) * cold.f1_cold_hz)
    fp = force_psd(mode, k1_n_per_m=K1, p=P, s_hz_per_m=S, rise=RISE, kappa_contact=kappa)
    assert fp.s0_n2_per_hz == pytest.approx(S0, rel=0.10)
    pr = predict_weight(elastic, 120, MU_N, fp.s0_n2_per_hz, fs, seconds, half_bandwidths_hz={0.1: 9.1},
                        realisations=4, seed=5)
    assert pr.slip_fraction == 0
    assert pr.rms_hz == pytest.approx(np.std(det), rel=0.06)


@pytest.mark.parametrize(("kw", "words"), [({"weight_g": 0}, "must be > 0"), ({"scale": -1.0}, "scale"),
                                           ({"realisations": 1}, "at least 2"), ({"seconds": 0.01}, "too short"),
                                           ({"dim": 3}, "dim must be 1 or 2")])
def test_bad_input(cold, kw, words):
    args = {"weight_g": 60, "mu_n_n": _mu_n(60), "s0_n2_per_hz": 5.6e-7, "fs": FS, "seconds": 5,
            "half_bandwidths_hz": {0.1: 9.1}, "realisations": 3}
    args.update(kw)
    with pytest.raises(InputError, match=words):
        predict_weight(cold, **args)


def test_operate_on_a_finished_run(finished_example_run, tmp_path, capsys):
    """``benchfit operate`` on the example: the excitation of a record, every weight at each scale, the closure."""
    import json

    import pandas as pd

    from benchfit.cli import main

    out = tmp_path / "operation.csv"
    assert main(["operate", str(finished_example_run), "cav2", "--weights", "45", "--scales", "1", "10",
                 "--realisations", "4", "--out", str(out), "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    [exc] = doc["excitation"]
    assert exc["record"] == "cav2" and exc["reliable"]
    assert exc["mode"]["f_mode_hz"] == pytest.approx(81.5, abs=0.5)  # the cold common mode of the example
    # the safety factor's scale (2) is simulated too: the recommendation is taken there; 1D and 2D by default
    assert [(r["weight_g"], r["dim"], r["scale"]) for r in doc["rows"]] == [
        (w, d, sc) for d in (1, 2) for w in (45, 120) for sc in (1, 2, 10)]
    assert doc["dims"] == [1, 2] and [c["dim"] for c in doc["closure"]] == [1, 2]
    for c in doc["closure"]:
        assert c["within"] and c["predicted_rms_hz"] == pytest.approx(c["measured_rms_hz"], rel=0.1)
    rows = {(r["weight_g"], r["dim"], r["scale"]): r for r in doc["rows"]}
    assert rows[(45, 1, 10)]["slip_fraction"] > rows[(120, 1, 10)]["slip_fraction"]  # the lighter slips more
    # in 2D the orthogonal component shares the friction: the same damper slips more than in 1D
    assert rows[(45, 2, 10)]["slip_fraction"] > rows[(45, 1, 10)]["slip_fraction"]
    assert {h["dim"] for h in doc["histograms"]} == {1, 2} and "cav2" in doc["measured_histograms"]
    table = pd.read_csv(out)
    assert {"record", "weight_g", "dim", "scale", "rms_hz", "rms_lo_hz", "rms_hi_hz", "p99_hz", "peak_hz",
            "slip_fraction", "uncontrolled_fraction", "over_bandwidth_fraction_m0.1"} <= set(table.columns)


@pytest.mark.parametrize(("args", "words"), [(["--scales", "0"], "--scales"), (["--weights", "-5"], "--weights"),
                                             (["--dim", "3"], "--dim"), (["nope"], "not in the run's"),
                                             (["--realisations", "1"], "--realisations")])
def test_operate_bad_input_is_one_line_and_exit_2(finished_example_run, capsys, args, words):
    from benchfit.cli import main

    try:
        code = main(["operate", str(finished_example_run), *args, "--quiet"])
    except SystemExit as exc:  # argparse's own checks exit
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_operate_refuses_a_run_whose_fit_is_not_determined(finished_example_run, tmp_path, capsys):
    import json
    import shutil

    from benchfit.cli import main

    run = tmp_path / "run"
    shutil.copytree(finished_example_run, run)
    doc = json.loads((run / "fit.json").read_text())
    doc["converged"] = False
    (run / "fit.json").write_text(json.dumps(doc))
    assert main(["operate", str(run), "--quiet"]) == 2
    assert "not determined" in capsys.readouterr().err


def test_the_example_run_writes_operation_csv_and_the_report_section(finished_example_run):
    """The README's first command leaves operation.csv, operation.json and the report's operation sections."""
    import json

    import pandas as pd

    d = finished_example_run
    table = pd.read_csv(d / "operation.csv")
    assert set(table["record"]) == {"cav1", "cav2", "cav3", "cav4"} and set(table["scale"]) == {1, 2, 5}
    assert set(table["weight_g"]) == {45, 60, 85, 120}
    doc = json.loads((d / "operation.json").read_text())
    assert all(c["within"] for c in doc["closure"])
    at5 = table[table.scale == 5].groupby("weight_g")["slip_fraction"].median()
    assert at5[45] > at5[120]  # five times the measured excitation: the lighter dampers slip more
    report = (d / "report.md").read_text()
    assert "Operation: closure on the installed damper" in report and "the margin each damper has" in report
    # the predicted histograms against the records', and detuning and slipping against the scale, per weight
    assert "figures/operation_histograms.png" in report and "figures/operation_scan.png" in report
    assert (d / "figures" / "operation_histograms.png").is_file() and (d / "figures" / "operation_scan.png").is_file()
    # the operation what-if replaces the single-mode force equivalent of the older damper choice
    assert "## Damper choice (stability against detuning)" not in report and "replaces the single-mode" in report
    assert set(table["dim"]) == {1, 2} and {c["dim"] for c in doc["closure"]} == {1, 2}
    manifest = json.loads((d / "manifest.json").read_text())
    assert manifest["stages"]["operation"]["status"] == "computed"


def test_operation_without_records_is_a_config_error(campaign, capsys):
    from benchfit.cli import main

    cfg, _ = campaign
    text = cfg.read_text()
    head, _, tail = text.partition("microphonics:")
    body, _, rest = tail.partition("\ntruth:")
    cfg.write_text(head + "truth:" + rest + "\noperation:\n  realisations: 4\n")
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "operation" in err[0] and "microphonics.records" in err[0], err


def test_recommend_the_least_power_weight_that_keeps_the_loop_locked():
    from benchfit.operation.decision import LOCK_LOSS_MAX, recommend

    def row(w, over, unc=0.0, record="cav1"):
        return {"record": record, "weight_g": w, "scale": 2.0, "over_bandwidth_fraction_m0.1": over,
                "uncontrolled_fraction": unc, "p99_hz": 3.0}

    rows = [row(45, 0.02), row(60, 0.0), row(85, 0.0), row(120, 0.0), row(60, 0.5 * LOCK_LOSS_MAX, record="cav2"),
            row(45, 0.0, record="cav2"), row(85, 0.0, record="cav2"), row(120, 0.0, record="cav2"),
            row(30, 0.0, unc=0.1), row(30, 0.0, unc=0.1, record="cav2")]
    power = [{"weight_g": w, "margin": 0.1, "forward_power_w": 2.0 * w, "loaded_bandwidth_hz": w / 5}
             for w in (30, 45, 60, 85, 120)]
    rec = recommend(rows, power, 120.0, 2.0)["0.1"]
    assert rec["recommended_g"] == 60  # 45 g loses lock in cav1 (the worst record decides), 30 g is not controlled
    why = {v["weight_g"]: v["why"] for v in rec["candidates"]}
    assert "loses lock" in why[45] and "cav1" in why[45] and "not controlled" in why[30]
    assert "needs 170 W against 120 W" in why[85]
    assert rec["summary"].startswith("machine the 60 g damper") and "240 W with today's 120 g" in rec["summary"]
    assert recommend([row(45, 0.5)], power, 120.0, 2.0)["0.1"]["recommended_g"] is None


def test_the_example_report_opens_with_the_decision(finished_example_run):
    import json

    doc = json.loads((finished_example_run / "operation.json").read_text())
    rec = doc["recommendation"]["0.1"]
    # cav4's excitation, doubled, takes every candidate beyond its bandwidth: the decision says so
    assert rec["safety_factor"] == 2.0 and rec["recommended_g"] is None
    assert rec["summary"].startswith("no candidate keeps the loop locked")
    assert all(v["worst_record"] == "cav4" for v in rec["candidates"] if not v["passes"])
    assert {r["scale"] for r in doc["rows"]} == {1.0, 2.0, 5.0}  # the safety factor's scale is simulated too
    first = next(ln for ln in (finished_example_run / "report.md").read_text().splitlines() if ln.startswith("## "))
    assert first.startswith("## Decision: the damper to machine")


def test_the_strongly_excited_example_cavity_makes_the_lighter_dampers_slip(finished_example_run):
    """cav4 is made by the exact simulator with the 120 g damper under ~6 Hz rms of excitation: its inference is
    flagged (the damper may slip), and under the same excitation the lighter candidates lose lock more often."""
    import json

    import pandas as pd

    d = finished_example_run
    exc = {e["record"]: e for e in json.loads((d / "operation.json").read_text())["excitation"]}
    assert not exc["cav4"]["reliable"] and "slip" in exc["cav4"]["unreliable_because"][0]
    assert all(exc[n]["reliable"] for n in ("cav1", "cav2", "cav3"))
    t = pd.read_csv(d / "operation.csv")
    assert set(t["dim"]) == {1, 2}
    for dim in (1, 2):
        at1 = t[(t.record == "cav4") & (t.scale == 1) & (t.dim == dim)].set_index("weight_g")
        assert at1.loc[45, "slip_fraction"] > at1.loc[85, "slip_fraction"] > at1.loc[120, "slip_fraction"]
        assert at1.loc[45, "over_bandwidth_fraction_m0.1"] > 10 * max(at1.loc[120, "over_bandwidth_fraction_m0.1"],
                                                                      1e-4)


def test_the_example_decides_per_cavity_and_in_common(finished_example_run):
    """Operation at linac scale, item 6: the worst record decided for every cavity (cav4's strong excitation left
    "no candidate" for all four). Each cavity now gets the weight its own excitation allows, and the report gives
    both decisions with the forward power each costs in all."""
    import json

    doc = json.loads((finished_example_run / "operation.json").read_text())
    per = doc["decision_per_record"]["0.1"]["records"]
    rows = [r for r in doc["rows"] if r["scale"] == 2.0]
    for name in ("cav1", "cav2", "cav3"):
        w = per[name]["recommended_g"]
        assert w is not None and w < 120, per[name]["summary"]
        # the weight passes there in every dimension, and no lighter-power candidate does
        mine = [r for r in rows if r["record"] == name and r["weight_g"] == w]
        assert all(r["over_bandwidth_fraction_m0.1"] <= 1e-3 and r["uncontrolled_fraction"] <= 1e-3 for r in mine)
    assert per["cav4"]["recommended_g"] is None and "needs a heavier damper" in per["cav4"]["summary"]
    total = doc["decision_per_record"]["0.1"]["total_forward_power_w"]
    assert total == pytest.approx(sum(per[n]["forward_power_w"] for n in ("cav1", "cav2", "cav3")))
    assert doc["decision_per_record"]["0.1"]["without_a_weight"] == ["cav4"]
    assert doc["decision_common"]["0.1"]["recommended_g"] is None  # one weight for all: cav4 still decides
    report = (finished_example_run / "report.md").read_text()
    assert "each cavity its own weight, margin 0.1" in report and "one weight for every cavity" in report


def test_the_example_rows_carry_excursions_per_hour_with_intervals(finished_example_run):
    """operation.csv: per margin the excursions beyond the half-bandwidth per hour with their 95 % interval and
    how each was estimated (tests/test_excursions.py checks the estimators against a closed form); a row whose
    damper never slipped uses Rice's formula unless the count is large, and a counted rate is the count over
    the simulated hours."""
    import pandas as pd

    table = pd.read_csv(finished_example_run / "operation.csv")
    margins = [c.removeprefix("over_bandwidth_fraction_m") for c in table if c.startswith("over_bandwidth_fraction_m")]
    assert margins
    for m in margins:
        rate, lo, hi = (table[f"excursions_per_hour{s}_m{m}"] for s in ("", "_lo", "_hi"))
        method = table[f"excursion_method_m{m}"]
        assert rate.notna().all() and (lo <= rate + 1e-12).all() and (rate <= hi + 1e-12).all()
        assert set(method.str.split(" ").str[0]) <= {"counted", "Rice", "tail"}
        stuck = table.slip_fraction_hi == 0
        assert method[stuck].isin(["Rice (Gaussian, stuck)", "counted"]).all()
        assert not method[~stuck].str.startswith("Rice").any()
        # an excitation five times the measured one: the lightest damper's excursions outnumber the heaviest's
        at5 = table[(table.scale == 5) & (table.dim == 1)].groupby("weight_g")[f"excursions_per_hour_m{m}"].median()
        assert at5[45] >= at5[120]


def _rate_row(w, rate, lo, hi, record="cav1", unc=0.0):
    return {"record": record, "weight_g": w, "scale": 2.0, "over_bandwidth_fraction_m0.1": 0.0,
            "uncontrolled_fraction": unc, "p99_hz": 3.0, "dim": 1, "excursions_per_hour_m0.1": rate,
            "excursions_per_hour_lo_m0.1": lo, "excursions_per_hour_hi_m0.1": hi}


def test_the_decision_reads_excursions_per_hour_with_their_intervals():
    """With excursion rates in the rows a weight passes when every row's 95 % interval is below the limit, fails
    when one is above it, and is undecided within the precision when one straddles it; an undecided weight
    cheaper than the recommended one is named, and with none passing the decision is undecided, not 'none'."""
    from benchfit.operation.decision import recommend, recommend_per_record

    power = [{"weight_g": w, "margin": 0.1, "forward_power_w": 2.0 * w, "loaded_bandwidth_hz": w / 5}
             for w in (45, 60, 85, 120)]
    rows = [_rate_row(45, 0.3, 0.1, 0.9), _rate_row(60, 0.01, 0.002, 0.05), _rate_row(85, 1e-4, 5e-5, 2e-4),
            _rate_row(120, 1e-9, 1e-10, 1e-8)]
    rec = recommend(rows, power, 120.0, 2.0, max_rate=0.01)["0.1"]
    state = {v["weight_g"]: v["state"] for v in rec["candidates"]}
    assert state == {45: "fails", 60: "undecided", 85: "passes", 120: "passes"}
    assert rec["recommended_g"] == 85
    assert "the 60 g damper (120 W) might do" in rec["summary"] and "0.002 .. 0.05 per hour" in rec["summary"]
    why = {v["weight_g"]: v["why"] for v in rec["candidates"]}
    assert why[45].startswith("loses lock: 0.3 excursions per hour") and "undecided within the precision" in why[60]
    # nothing sure: undecided, with the weight that might do
    undecided = recommend(rows[:2], power, 120.0, 2.0, max_rate=0.01)["0.1"]
    assert undecided["recommended_g"] is None and undecided["summary"].startswith("undecided within the precision")
    per = recommend_per_record(rows[:2], power, 2.0, max_rate=0.01)["0.1"]["records"]["cav1"]
    assert per["recommended_g"] is None and per["verdict"].startswith("undecided within the precision")
    # an uncontrolled motion fails whatever the rate says
    rec = recommend([_rate_row(85, 1e-4, 5e-5, 2e-4, unc=0.1)], power, 120.0, 2.0, max_rate=0.01)["0.1"]
    assert rec["candidates"][0]["state"] == "fails" and "not controlled" in rec["candidates"][0]["why"]


def test_a_case_at_the_limit_gives_one_decision_or_says_undecided_for_five_seeds(cold):
    """The 120 g damper, stuck, with the half-bandwidth set where a long run (8 x 150 s, Rice's formula) puts its
    excursions at the limit of 0.01 an hour: five short what-ifs (4 x 30 s, other seeds) agree on the verdict or
    say undecided within the precision."""
    from benchfit.model import stuck_resonance
    from benchfit.operation.decision import _judge
    from benchfit.operation.excursions import excursion_rates

    ref = predict_weight(cold, 120, MU_N, 2e-7, FS, 150, half_bandwidths_hz={0.1: 9.1}, realisations=8, seed=40,
                         keep_detunings=8)
    assert ref.slip_fraction_hi == 0
    levels = {k: k * ref.rms_hz for k in np.arange(3.0, 6.01, 0.25)}
    mode = stuck_resonance(cold.eps, cold.p) * cold.f1_cold_hz
    got = excursion_rates(ref.detunings, FS, levels, mode, gaussian=True)
    lv = np.array(list(levels.values()))
    lr = np.log([got[k]["rate"] for k in levels])
    level = float(np.interp(math.log(0.01), lr[::-1], lv[::-1]))  # the rate falls with the level
    power = {(120.0, 0.1): {"forward_power_w": 200.0, "loaded_bandwidth_hz": 2 * level}}
    states = []
    for seed in range(5):
        pr = predict_weight(cold, 120, MU_N, 2e-7, FS, 30, half_bandwidths_hz={0.1: level}, realisations=4,
                            seed=100 + seed)
        row = {"record": "cav1", **pr.to_row(), "scale": 2.0}
        states.append(_judge([row], power, 0.1, 2.0, max_rate=0.01)[0][0]["state"])
    assert len({s for s in states if s != "undecided"}) <= 1, states
    assert "undecided" in states, states  # at the limit itself, short runs cannot tell
