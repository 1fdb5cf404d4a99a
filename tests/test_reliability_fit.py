"""No confident numbers from nonsense: the determination gate and saturated calibrations.

Each test's input is a reproduction from the hostile-input catalogue, made from a copy of the
example campaign.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from benchfit.calibration.detuning import DetectorCalibration, saturated_points
from benchfit.cli import main
from benchfit.errors import InputError
from benchfit.fits.damper import WeightCurve, fit_damper
from tests import campaigns


def _replace_readings(folder: Path, make):
    """Rewrite every damper-on sweep's reading column with ``make(n, weight)`` (volts)."""
    for w in (120, 85, 60):
        p = folder / f"damper_on_{w}g.tsv"
        lines = p.read_text().splitlines()
        data = [i for i, ln in enumerate(lines) if ln and not ln.startswith("#") and not ln.startswith("source")]
        vals = make(len(data), w)
        for i, v in zip(data, vals, strict=True):
            cells = lines[i].split("\t")
            cells[1] = f"{v:.7g}"
            lines[i] = "\t".join(cells)
        p.write_text("\n".join(lines) + "\n")


def _lognormal(sigma, seed):
    rng = np.random.default_rng(seed)
    return lambda n, w: 3e-4 * np.exp(sigma * rng.standard_normal(n))


def test_the_example_passes_every_check(finished_example_run):
    fit = json.loads((finished_example_run / "fit.json").read_text())
    gate = fit["determination"]
    assert fit["converged"] and gate["determined"] and gate["not_determined"] == []
    names = {c["check"] for c in gate["checks"]}
    assert names == {"damper_off_linear", "goodness_of_fit", "covariance", "within_bounds", "branches_present",
                     "repeats_agree",
                     "finite", "outliers", "model_values"}
    assert fit["unconverged_points"] == [] and fit["points_solved_directly"] >= 0


def test_lognormal_noise_is_not_a_fit_and_later_commands_warn(campaign, tmp_path, capsys):
    """Catalogue item 1: lognormal readings around 0.3 mV (sigma 0.5 in log) once ran to 'converged: yes'."""
    cfg, _ = campaign
    _replace_readings(tmp_path / "example_106mhz", _lognormal(0.5, 1))
    assert main(["run", str(cfg), "--quiet"]) == 1
    run = tmp_path / "runs" / "camp" / "run-001"
    fit = json.loads((run / "fit.json").read_text())
    assert fit["converged"] is False
    failed = {c["check"] for c in fit["determination"]["checks"] if not c["passed"]}
    assert "goodness_of_fit" in failed
    assert any("does not follow the damper model" in t for t in fit["determination"]["not_determined"])
    md = (run / "report.md").read_text()
    assert "the data do not determine the fit" in md and "NOT DETERMINED" in md
    assert json.loads((run / "manifest.json").read_text())["converged"] is False
    capsys.readouterr()
    # predict and microphonics --run print, but say the numbers are for diagnosis only, and exit 1
    assert main(["predict", str(run), "--weights", "45"]) == 1
    err = capsys.readouterr().err
    assert "warning" in err and "not determined" in err and len(err.strip().splitlines()) == 1
    rec = tmp_path / "example_106mhz" / "online_cav1.tsv"
    assert main(["microphonics", str(rec), "--sample-rate", "1000", "--k-v-per-rad", "1", "--loaded-q", "5e6",
                 "--f-r", "106e6", "--run", str(run)]) == 1
    assert "not determined" in capsys.readouterr().err


@pytest.mark.parametrize("make", [_lognormal(1.0, 7), lambda n, w: np.full(n, 3e-4)], ids=["sigma1-seed7", "constant"])
def test_wilder_nonsense_exits_1_with_a_report(campaign, tmp_path, make):
    cfg, _ = campaign
    _replace_readings(tmp_path / "example_106mhz", make)
    assert main(["run", str(cfg), "--quiet"]) == 1
    run = tmp_path / "runs" / "camp" / "run-001"
    fit = json.loads((run / "fit.json").read_text())  # valid JSON: no NaN
    assert fit["converged"] is False and fit["determination"]["not_determined"]
    assert (run / "report.html").is_file()


def test_gate_on_per_point_errors_passes_truth_and_fails_a_flat_sweep():
    """The gate at the fit level, with per-point errors (the noise model is then the tables' own)."""
    data = campaigns.campaign(seed=3)
    good = fit_damper(data)
    assert good.determined, good.gate["not_determined"]
    w0 = data.weights[0]
    flat = WeightCurve(w0.weight_g, w0.drive_v, np.full(w0.drive_v.size, float(np.median(w0.detuning_hz))),
                       detuning_err_hz=0.02 * np.full(w0.drive_v.size, float(np.median(w0.detuning_hz))))
    bad = fit_damper(dataclasses.replace(data, weights=[flat, *data.weights[1:]]))
    assert not bad.determined
    failed = [c for c in bad.gate["checks"] if not c["passed"]]
    assert any(c.get("weight_g") == w0.weight_g for c in failed)


def _clip_calibration(path: Path, limit_mv=None, constant=None):
    lines = path.read_text().splitlines()
    out = []
    for ln in lines:
        if ln.startswith("#") or ln.startswith("offset"):
            out.append(ln)
            continue
        a, b = ln.split("\t")
        v = float(b) if constant is None else constant
        if limit_mv is not None:
            v = max(-limit_mv, min(limit_mv, v))
        out.append(f"{a}\t{v:.8g}")
    path.write_text("\n".join(out) + "\n")


def test_clipped_calibration_is_refused_naming_the_lines(campaign, tmp_path, capsys):
    """Catalogue item 2: clipped at +-40 mV the record once gave K = 0.498 V/rad, silently."""
    cfg, _ = campaign
    _clip_calibration(tmp_path / "example_106mhz" / "calibration.tsv", limit_mv=40.0)
    assert main(["run", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "calibration.tsv" in err and "saturates" in err and "lines 5-17, 32-45" in err
    assert not (tmp_path / "runs" / "camp" / "run-001").exists()
    assert main(["validate", str(cfg)]) == 0  # the files are well formed; the physics is what fails


def test_detector_without_spread_names_the_calibration_file(campaign, tmp_path, capsys):
    cfg, _ = campaign
    _clip_calibration(tmp_path / "example_106mhz" / "calibration.tsv", constant=3.0)
    assert main(["run", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "calibration.tsv" in err and "no spread" in err and "damper_off" not in err


@pytest.mark.parametrize("n,noise,span", [(41, 5e-5, 2000.0), (2000, 5e-3, 40000.0), (2000, 5e-5, 1e5),
                                          (41, 5e-3, 1e5)])
def test_saturation_detector_has_no_false_alarm_and_finds_clipping(n, noise, span):
    rng = np.random.default_rng(11)
    off = np.linspace(-span, span, n)
    clean = np.arctan(2 * 3000 * off / 106e6)
    v = clean + noise * rng.standard_normal(n)
    assert saturated_points(off, v, 3000, 106e6).size == 0
    limit = 0.6 * float(np.max(np.abs(v)))
    clipped = np.clip(v, -limit, limit)
    found = set(saturated_points(off, clipped, 3000, 106e6).tolist())
    # every point flagged was clipped, and every point clipped well past the noise is flagged
    assert found <= set(np.flatnonzero(np.abs(v) > limit).tolist())
    assert found >= set(np.flatnonzero(np.abs(clean) > limit + 10 * noise).tolist())
    with pytest.raises(InputError, match="saturates"):
        DetectorCalibration.fit_record(off, clipped, loaded_q=3000, f_r_hz=106e6)
