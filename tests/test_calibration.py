"""Eq. (24) conversion and the detector calibration: round trips, nonlinearity, recovery."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchfit.calibration import (
    DetectorCalibration,
    detuning_from_phase_hz,
    phase_error_rad,
    relative_small_angle_error,
)
from benchfit.errors import InputError, ParameterError

F_R = 106.0e6


def test_eq24_round_trip_on_random_values():
    rng = np.random.default_rng(1)
    for q_l in (2e3, 5e4, 5e6):
        df = rng.uniform(-30, 30, 1000)
        back = detuning_from_phase_hz(phase_error_rad(df, q_l, F_R), q_l, F_R)
        np.testing.assert_allclose(back, df, rtol=1e-12, atol=1e-12)


def test_small_angle_line_wrong_online_and_not_used():
    q_l = 5e6
    err = relative_small_angle_error(20.0, q_l, F_R)
    assert abs(err) > 0.01  # the small-angle line is wrong by more than 1 % ...
    assert abs(err) > 0.3  # ... by tens of percent: 20 Hz is ~62 degrees
    assert np.degrees(phase_error_rad(20.0, q_l, F_R)) == pytest.approx(62.1, abs=0.2)
    cal = DetectorCalibration.from_coefficient(loaded_q=q_l, f_r_hz=F_R, k_v_per_rad=1.0)
    volts = cal.inverse(20.0, kind="sample")
    det, _ = cal.apply(volts, kind="sample")
    assert det == pytest.approx(20.0, rel=1e-12)  # the conversion inverts the tangent
    small = cal.small_signal_hz_per_v() * volts
    assert abs(small - 20.0) / 20.0 > 0.3  # what the small-angle line would have given


def test_calibration_round_trip_amplitude_and_sample():
    rng = np.random.default_rng(2)
    cal = DetectorCalibration.from_coefficient(loaded_q=3e5, f_r_hz=F_R, k_v_per_rad=-2.5, offset_v=0.13)
    df = rng.uniform(0.01, 80, 500)
    for kind in ("line", "peak", "sample"):
        back, _ = cal.apply(cal.inverse(df, kind=kind), kind=kind)
        np.testing.assert_allclose(back, df, rtol=1e-11)


def _record(k, off, q_l, n, noise, rng, span_hz):
    df = np.linspace(-span_hz, span_hz, n)
    v = k * np.arctan(2 * q_l * df / F_R) + off + rng.normal(0, noise, n)
    return df, v


@pytest.mark.parametrize("seed", range(6))
def test_calibration_record_recovered_within_its_standard_errors(seed):
    rng = np.random.default_rng(seed)
    k, off, q_l = 1.8, 0.02, 4.0e4
    df, v = _record(k, off, q_l, 41, 2e-3, rng, span_hz=300.0)  # small phase: Q_L fixed
    cal = DetectorCalibration.fit_record(df, v, loaded_q=q_l, f_r_hz=F_R)
    assert not cal.loaded_q_fitted
    fit = cal.fit
    assert fit.success
    assert abs(cal.k_v_per_rad - k) < 3 * fit.stderr("k_v_per_rad")
    assert abs(cal.offset_v - off) < 3 * fit.stderr("offset_v")
    assert fit.params["loaded_q"].fixed


def test_calibration_pulls_within_two_sigma_in_most_seeds():
    k, off, q_l = 1.8, 0.02, 4.0e4
    pulls = []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        df, v = _record(k, off, q_l, 41, 2e-3, rng, span_hz=300.0)
        cal = DetectorCalibration.fit_record(df, v, loaded_q=q_l, f_r_hz=F_R)
        pulls.append((cal.k_v_per_rad - k) / cal.fit.stderr("k_v_per_rad"))
    pulls = np.abs(pulls)
    assert np.mean(pulls < 2) >= 0.8  # ~95 % expected; 80 % allows for 20 seeds
    assert np.all(pulls < 4)


def test_loaded_q_fitted_when_record_spans_enough_phase():
    rng = np.random.default_rng(7)
    k, off, q_l = 1.8, 0.0, 4.0e4
    df, v = _record(k, off, q_l, 61, 2e-3, rng, span_hz=3000.0)  # +-66 degrees
    cal = DetectorCalibration.fit_record(df, v, loaded_q=3.0e4, f_r_hz=F_R)  # configured Q_L off by 25 %
    assert cal.loaded_q_fitted
    assert abs(cal.loaded_q - q_l) < 3 * cal.fit.stderr("loaded_q")
    assert abs(cal.k_v_per_rad - k) < 3 * cal.fit.stderr("k_v_per_rad")


def test_uncertainty_propagates_to_each_point():
    cal = DetectorCalibration.from_coefficient(loaded_q=4e4, f_r_hz=F_R, k_v_per_rad=2.0, k_stderr=0.02)
    det, err = cal.apply(np.array([0.01, 0.1, 1.0]))
    # 1 % on K is ~1 % on small detunings, more where the tangent bends
    assert err[0] / det[0] == pytest.approx(0.01, rel=1e-3)
    assert err[2] / det[2] > 0.01


def test_hz_per_v_coefficient_is_inverted_exactly():
    cal = DetectorCalibration.from_coefficient(loaded_q=4e4, f_r_hz=F_R, hz_per_v=100.0, hz_per_v_stderr=1.0)
    det, err = cal.apply(1e-4)
    assert det == pytest.approx(0.01, rel=1e-6)
    assert err / det == pytest.approx(0.01, rel=1e-3)


def test_calibration_json_round_trip():
    rng = np.random.default_rng(3)
    df, v = _record(1.5, 0.01, 4e4, 21, 1e-3, rng, 300.0)
    cal = DetectorCalibration.fit_record(df, v, loaded_q=4e4, f_r_hz=F_R)
    again = DetectorCalibration.from_dict(cal.to_dict())
    np.testing.assert_allclose(again.apply([0.1, 0.5])[0], cal.apply([0.1, 0.5])[0])
    assert again.fit.summary() == cal.fit.summary()


def test_bad_calibration_inputs():
    with pytest.raises(ParameterError, match="exactly one of"):
        DetectorCalibration.from_coefficient(loaded_q=1e4, f_r_hz=F_R)
    with pytest.raises(ParameterError, match="loaded_q must be > 0"):
        DetectorCalibration.from_coefficient(loaded_q=-1, f_r_hz=F_R, k_v_per_rad=1)
    cal = DetectorCalibration.from_coefficient(loaded_q=1e4, f_r_hz=F_R, k_v_per_rad=1.0)
    with pytest.raises(InputError, match="beyond the detector"):
        cal.apply(2.0)


def test_line_amplitude_is_the_fundamental_of_the_detector_output():
    # a sinusoidal detuning through Eq. 24 and the detector, then the DSA's line at the drive frequency
    q_l, k = 5e6, 1.7
    cal = DetectorCalibration.from_coefficient(loaded_q=q_l, f_r_hz=F_R, k_v_per_rad=k)
    theta = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    for amp_hz in (0.5, 5.0, 20.0, 60.0):
        v_t = k * phase_error_rad(amp_hz * np.sin(theta), q_l, F_R)
        line = 2 * np.mean(v_t * np.sin(theta))  # fundamental amplitude
        assert cal.inverse(amp_hz, kind="line") == pytest.approx(line, rel=1e-9)
        det, _ = cal.apply(line, kind="line")
        assert det == pytest.approx(amp_hz, rel=1e-9)
    # at 20 Hz online, reading the line as a peak would be wrong by more than 1 %
    line20 = cal.inverse(20.0, kind="line")
    assert abs(cal.apply(line20, kind="peak")[0] / 20.0 - 1) > 0.01


def test_line_uncertainty_matches_finite_differences():
    cal = DetectorCalibration.from_coefficient(loaded_q=5e6, f_r_hz=F_R, k_v_per_rad=1.0, k_stderr=0.01)
    det, err = cal.apply(1.2, kind="line")
    up = DetectorCalibration.from_coefficient(loaded_q=5e6, f_r_hz=F_R, k_v_per_rad=1.01).apply(1.2, kind="line")[0]
    dn = DetectorCalibration.from_coefficient(loaded_q=5e6, f_r_hz=F_R, k_v_per_rad=0.99).apply(1.2, kind="line")[0]
    assert err == pytest.approx(abs(up - dn) / 2, rel=1e-3)


@settings(max_examples=200, deadline=None)
@given(k=st.floats(0.05, 20.0) | st.floats(-20.0, -0.05), loaded_q=st.floats(1e2, 1e8),
       frac=st.lists(st.floats(-0.99, 0.99), min_size=1, max_size=20), kind=st.sampled_from(["line", "peak", "sample"]),
       offset=st.floats(-0.1, 0.1))
def test_calibration_contract_inverse_of_apply_is_identity(k, loaded_q, frac, kind, offset):
    """The calibration contract on arbitrary calibrations: apply(inverse(df)) == df (and back), within
    the detector's +-90 degree range (frac is the detuning over the half-bandwidth scale)."""
    cal = DetectorCalibration.from_coefficient(loaded_q=loaded_q, f_r_hz=F_R, k_v_per_rad=k, offset_v=offset)
    half_bw = F_R / (2 * loaded_q)
    df = np.array(frac) * 20 * half_bw  # up to ~87 degrees of phase
    if kind in ("line", "peak"):
        df = np.abs(df)
    raw = cal.inverse(df, kind=kind)
    back, _ = cal.apply(raw, kind=kind)
    np.testing.assert_allclose(back, df, rtol=1e-9, atol=1e-9 * half_bw)
    np.testing.assert_allclose(cal.inverse(back, kind=kind), raw, rtol=1e-9, atol=1e-12)
