"""Online records: a simulated record with known sigma and mode frequency is recovered."""

import math

import numpy as np
import pytest

from benchfit.calibration import DetectorCalibration, phase_error_rad
from benchfit.microphonics import analyse_record, lightest_safe_weight, place_on_bench_curve
from benchfit.synth.online import detuning_record

F_R, QL = 106.0e6, 5.0e6
F_MODE = 82.0


@pytest.fixture(scope="module")
def record():
    rng = np.random.default_rng(42)
    det = detuning_record(3.0, F_MODE, 2000.0, 140.0, rng)  # a strongly excited cavity: peaks ~12 Hz
    cal = DetectorCalibration.from_coefficient(loaded_q=QL, f_r_hz=F_R, k_v_per_rad=1.3, offset_v=0.02)
    return det, cal, cal.inverse(det, kind="sample")


def test_sigma_and_mode_recovered(record):
    det, cal, volts = record
    ra = analyse_record("cavA", volts, 2000.0, cal)
    assert ra.sigma_hz == pytest.approx(3.0, rel=0.03)
    assert ra.rms_hz == pytest.approx(3.0, rel=1e-6)
    assert abs(ra.peaks[0]["freq_hz"] - F_MODE) < 0.2
    assert ra.duration_s == pytest.approx(140.0)
    assert ra.peak_hz == pytest.approx(np.max(np.abs(det)), rel=1e-6)


def test_small_angle_conversion_is_wrong_for_it_and_not_used(record):
    det, cal, volts = record
    ra = analyse_record("cavA", volts, 2000.0, cal)
    # 12 Hz at Q_L = 5e6 is ~48 degrees: the small-angle line would be off by tens of percent at the peaks
    assert math.degrees(phase_error_rad(ra.peak_hz, QL, F_R)) > 40
    assert ra.small_angle_error_at_peak_pct < -15
    assert abs(ra.sigma_small_angle_hz / 3.0 - 1) > 0.03  # and would miss sigma by more than the tolerance
    assert abs(ra.sigma_hz / 3.0 - 1) < 0.03


def test_placement_and_damper_choice(record):
    _, cal, volts = record
    ra = analyse_record("cavA", volts, 2000.0, cal)
    out = place_on_bench_curve(ra, slip_onset_detuning_hz=20.0, stick_slope_hz_per_v=800.0, force_per_hz_n=2e-4)
    assert out["regime"] == "stick"
    assert out["margin_to_slip_onset"] == pytest.approx(20.0 / ra.peak_hz)
    assert out["implied_drive_v_rms"] == pytest.approx(ra.rms_hz / 800.0)
    slipping = place_on_bench_curve(ra, slip_onset_detuning_hz=5.0)
    assert slipping["regime"].startswith("partial slip")
    choice = lightest_safe_weight(0.05, mu_n_per_kg=3.43, phi_d=0.31, safety_factor=2.0, candidates_g=[45, 60, 85, 120])
    # boundary 4 phi_d mu N / pi must reach 0.1 N: m >= pi 0.1 / (4 0.31 3.43) = 73.9 g
    assert choice["minimum_weight_g"] == pytest.approx(math.pi * 0.1 / (4 * 0.31 * 3.43) * 1e3)
    assert choice["lightest_safe_g"] == 85


def test_short_record_rejected():
    cal = DetectorCalibration.from_coefficient(loaded_q=QL, f_r_hz=F_R, k_v_per_rad=1.0)
    from benchfit.errors import InputError

    with pytest.raises(InputError, match="at least 64 needed"):
        analyse_record("x", np.zeros(10), 1000.0, cal)


def test_cli_on_the_example_records(capsys):
    import json
    from pathlib import Path

    from benchfit.cli import main

    data = Path(__file__).resolve().parents[1] / "bench_configs" / "example_106mhz"
    files = sorted(str(p) for p in data.glob("online_cav*.tsv"))
    assert main(["microphonics", *files, "--sample-rate", "1000", "--k-v-per-rad", "1", "--loaded-q", "5e6",
                 "--f-r", "106e6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    truth = json.loads((data / "truth.json").read_text())["online_records"]
    for rec in out:
        t = truth[rec["name"].removeprefix("online_")]
        if "stuck_rms_hz" in t:  # made by the exact simulator: its rms is an outcome, recorded in the truth
            assert rec["rms_hz"] == pytest.approx(t["rms_hz"], rel=0.03)
        else:
            assert rec["sigma_hz"] == pytest.approx(t["sigma_hz"], rel=0.03)
        assert abs(rec["peaks"][0]["freq_hz"] - t["mode_hz"]) < 0.2
    assert main(["microphonics", files[0], "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6"]) == 2
