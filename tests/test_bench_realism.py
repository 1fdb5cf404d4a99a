"""Bench data as labs record them: repeats with a gain drift, glitches, a weight swept only at a fixed
frequency, frequency sweeps at one drive — all in one campaign made by the exact simulator.

Truth: the paper-like parameters of :mod:`tests.campaigns` (120, 85, 60 g). The 120 g sweep is repeated
with the chain's gain 3 % higher; the 85 g weight is swept only at the stuck common-mode frequency;
the 60 g and 120 g weights also have a frequency sweep at the centre of the damping-effective range;
three readings are off by x3 or x0.3. 1 % reading noise, seeds 1 and 2 (about 3 s of fitting each).

Measured when written (exact model, soft_l1): D_w within 0.8 % for every weight (85 g: 0.25 %), the
gain factor within 0.1 % of 1.03, every glitch flagged at > 90 sigma and no clean point flagged. With
``loss: linear`` the same data pull the 120 g D_w by 1.7-4.8 % and the gate rejects the fit; fitting the
85 g fixed-frequency sweep as if peak-tracked biases its D_w by 1.5-2.2 % (0.01-0.18 % when modelled).
"""

import numpy as np
import pytest

from benchfit.fits.damper import fit_damper
from benchfit.synth.campaign import exact_plateau_amplitude
from tests.campaigns import MESSY_FIXED_WEIGHT, MESSY_GAIN, TRUTH, messy_campaign

SEEDS = (1, 2)


def _errors(fit):
    return {w: dw / TRUTH.d_w_hz(w) - 1 for w, dw in zip(fit.weights_g, fit.free.extra["d_w_hz"], strict=True)}


@pytest.fixture(scope="module")
def robust_fits():
    out = {}
    for seed in SEEDS:
        data, injected = messy_campaign(seed)
        out[seed] = (fit_damper(data, model="exact", workers=1), injected)
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_all_four_at_once_recover_the_truth(robust_fits, seed):
    fit, injected = robust_fits[seed]
    assert fit.determined, fit.gate["not_determined"]
    err = _errors(fit)
    # mu N = D_w k1 / (S phi_d): the same relative error as D_w
    assert max(abs(e) for e in err.values()) < 0.05, err
    assert abs(err[MESSY_FIXED_WEIGHT]) < 0.06  # its only sweep is held at one frequency
    a_true = exact_plateau_amplitude(TRUTH)[1]
    for w, dw in zip(fit.weights_g, fit.free.extra["d_w_hz"], strict=True):
        assert dw * fit.free.value("a1") == pytest.approx(TRUTH.d_w_hz(w) * a_true, rel=0.04)
    gain = fit.free.value("gain0")
    assert gain == pytest.approx(MESSY_GAIN, rel=0.01)
    # the gain's interval is honest: within 3 standard errors of the truth
    assert abs(gain - MESSY_GAIN) < 3 * fit.free.stderr("gain0")
    flagged = {(o["table"], o["line"]) for o in fit.free.extra["outliers"]}
    injected_lines = {(table, i + 2) for table, i in injected["glitches"]}  # lines = index + 2 in the campaign
    assert injected_lines <= flagged, (injected_lines, flagged)
    assert flagged == injected_lines, f"clean points flagged: {flagged - injected_lines}"
    assert fit.free.extra["repeats"][0]["table"] == "peak_120g_2"
    assert [c["passed"] for c in fit.gate["checks"] if c["check"] == "repeats_agree"] == [True]
    curves = fit.free.extra["frequency_sweeps"]
    assert [c["weight_g"] for c in curves] == [120.0, 60.0]
    for c in curves:  # the exact fit follows the measured resonance curve to about the noise
        r = np.log(np.asarray(c["fitted_hz"]) / np.asarray(c["measured_hz"]))
        assert np.sqrt(np.mean(r**2)) < 0.02


def test_linear_loss_is_pulled_by_the_glitches(robust_fits):
    """The same campaign with least squares: the glitches pull D_w and the gate says not determined."""
    data, _ = messy_campaign(1, loss="linear")
    fit = fit_damper(data, model="exact", workers=1)
    lin, rob = _errors(fit), _errors(robust_fits[1][0])
    assert abs(lin[120.0]) > 0.02 and abs(lin[120.0]) > 5 * abs(rob[120.0]), (lin, rob)
    assert not fit.determined


@pytest.mark.parametrize("seed", SEEDS)
def test_a_fixed_frequency_sweep_read_as_peak_tracked_is_biased(seed):
    """In partial slip the peak moves up in frequency, so a sweep held at the stuck common mode reads below the
    peak (2-3 %, and 23 % near the stability boundary): read as peak-tracked, its D_w comes out biased."""
    fits = {}
    for as_peak in (False, True):
        data, _ = messy_campaign(seed, glitches=0, fixed_as_peak=as_peak, loss="linear")
        fits[as_peak] = _errors(fit_damper(data, model="exact", workers=1))[MESSY_FIXED_WEIGHT]
    assert abs(fits[False]) < 0.01
    assert abs(fits[True]) > 0.01 and abs(fits[True]) > 4 * abs(fits[False]), fits


def test_the_analytic_model_refuses_fixed_and_frequency_sweeps():
    from benchfit.errors import InputError

    data, _ = messy_campaign(1, glitches=0)
    with pytest.raises(InputError, match="exact"):
        fit_damper(data, model="analytic")


# -- the config: repeats, tracking, frequency sweeps; bad input is one line and exit 2

BAD = [
    ("    - weight_g: 85\n      file: example_106mhz/damper_on_85g.tsv\n"
     "      columns: {drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}\n",
     "    - weight_g: 85\n      tracking: fixed\n      file: example_106mhz/damper_on_85g.tsv\n"
     "      columns: {drive_v: source_V, reading_v: line_Vrms}\n",
     "dampers.sweeps[1].fixed_freq_hz", "fixed_freq_hz"),
    ("    - weight_g: 120\n      drive_v:", "    - weight_g: 50\n      drive_v:",
     "dampers.frequency_sweeps[0].weight_g", "no drive sweep"),
    ("      direction: up\n", "      direction: sideways\n", "dampers.frequency_sweeps[0].direction", "up, down"),
    ("  model: exact", "  model: analytic", "fit.model", "exact"),
    ("    - weight_g: 85\n      file:", "    - weight_g: 85\n      fixed_freq_hz: 75.9\n      file:",
     "dampers.sweeps[1].fixed_freq_hz", "only for tracking: fixed"),
]


@pytest.mark.parametrize(("old", "new", "key", "words"), BAD, ids=["fixed-no-frequency", "fsweep-no-drive-sweep",
                                                                   "unknown-direction", "analytic-model",
                                                                   "frequency-on-peak"])
def test_bad_sweep_config_is_one_line_and_exit_2(campaign, capsys, old, new, key, words):
    from benchfit.cli import main

    cfg, _ = campaign
    text = cfg.read_text()
    assert old in text
    cfg.write_text(text.replace(old, new, 1))
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert key in lines[0] and words in lines[0] and cfg.name in lines[0], lines[0]


def test_example_campaign_repeat_and_frequency_sweep(finished_example_run):
    """The example has the 120 g sweep twice and one frequency sweep: both in fit.json and the report."""
    import json

    d = finished_example_run
    fit = json.loads((d / "fit.json").read_text())
    truth = json.loads((d.parents[2] / "example_106mhz" / "truth.json").read_text())
    assert fit["converged"]
    [rep] = fit["repeats"]
    assert rep["weight_g"] == 120.0 and rep["agrees"] is True
    [t] = truth["repeats"]
    # the example's gain drift, recovered within 3 standard errors (2 % reading noise, 30 points)
    assert abs(rep["gain"] - t["gain"]) < 3 * rep["gain_stderr"]
    [fs] = fit["frequency_sweeps"]
    assert fs["weight_g"] == 120.0 and len(fs["freq_hz"]) == 25
    report = (d / "report.md").read_text()
    assert "Repeated sweeps" in report and "Frequency sweeps at one drive" in report
    assert (d / "figures" / "frequency_sweeps.png").is_file()


def test_synth_writes_repeats_fixed_frequency_and_frequency_sweeps(tmp_path, capsys):
    """``benchfit synth`` makes each of these with the truth recorded and a config that describes them."""
    import json

    from benchfit.cli import main

    out, cfg = tmp_path / "data", tmp_path / "camp.yaml"
    assert main(["synth", "--out", str(out), "--config", str(cfg), "--weights", "120", "60", "--repeats", "1",
                 "--fixed-frequency", "60", "--frequency-sweeps", "1", "--glitches", "1", "--workers", "1"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    [rep] = truth["repeats"]
    assert rep["weight_g"] == 120.0 and abs(rep["gain"] - 1) <= 0.04
    assert truth["fixed_frequency"] == [{"weight_g": 60.0, "freq_hz": truth["derived"]["f_common_hz"]}]
    [fs] = truth["frequency_sweeps"]
    assert fs["weight_g"] == 120.0 and (out / fs["table"]).is_file() and len(truth["glitches"]) == 1
    held = np.genfromtxt(out / "damper_on_60g.tsv", comments="#", skip_header=4)
    assert np.ptp(held[:, 2]) == 0  # one drive frequency throughout
    text = cfg.read_text()
    assert "tracking: fixed" in text and "frequency_sweeps:" in text and "model: exact" in text
    capsys.readouterr()
    assert main(["validate", str(cfg)]) == 0
    assert main(["synth", "--out", str(tmp_path / "x"), "--weights", "120", "--fixed-frequency", "50"]) == 2
    assert "--fixed-frequency 50" in capsys.readouterr().err
