"""Unit tests of benchfit.model against the paper's numbers and closed forms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchfit import model
from benchfit.errors import ParameterError
from tests.conftest import PAPER, PAPER_PHYSICAL


def test_stuck_resonance_maps_683_to_763_hz():
    om1 = model.stuck_resonance(PAPER["eps"], PAPER["p"])
    assert om1 == pytest.approx(math.sqrt(1.34 / 1.073), rel=1e-12)
    assert om1 == pytest.approx(1.1175, abs=5e-5)
    assert 68.3 * om1 == pytest.approx(76.3, abs=0.05)


def test_thresholds_match_issue_numbers_1d():
    t = model.thresholds(**PAPER)
    assert t["omega1"] == pytest.approx(1.1175, rel=5e-5)
    assert t["A1"] == pytest.approx(4.0186, rel=5e-5)
    assert t["q1"] == pytest.approx(0.02017, rel=5e-4)
    assert t["q2"] == pytest.approx(1.2934, rel=5e-5)
    assert t["q3"] == pytest.approx(1.2837, rel=5e-5)
    assert t["zeta"] == pytest.approx(0.0013 + 0.006 * math.sqrt(0.073 * 0.34), rel=1e-12)


def test_thresholds_match_issue_numbers_2d():
    t = model.thresholds(**PAPER, dim=2)
    assert t["q3"] == pytest.approx(1.0104, rel=5e-5)
    assert t["q2"] == pytest.approx(1.0116, rel=5e-5)
    # tan(delta) = 2 xi2 sqrt(eps p) Omega1 / (Omega1^2 - 1)  (Eq. 13)
    om1 = t["omega1"]
    expect = 2 * 0.006 * math.sqrt(0.073 * 0.34) * om1 / (om1**2 - 1)
    assert math.tan(t["delta"]) == pytest.approx(expect, rel=1e-12)


def test_a1_against_closed_form_approximation():
    # p - eps Omega1^2 = (p - eps)/(1 + eps): A1 ~ (1 + eps)/(p - eps) when xi2 is small
    a1 = model.slip_onset_amplitude(**PAPER)
    approx = (1 + PAPER["eps"]) / (PAPER["p"] - PAPER["eps"])
    assert a1 == pytest.approx(approx, rel=1e-4)
    assert a1 < approx  # the xi2 term only lowers it


def test_2d_lower_boundary_offset_is_4_over_pi_minus_1():
    d1 = model.instability_drive(**PAPER) - model.instability_drive_2d(**PAPER)
    assert d1 == pytest.approx(4 / math.pi - 1, rel=1e-12)
    assert round(d1, 2) == 0.27


def test_q3_below_q2_and_2d_q2_near_one_plus_q1():
    assert model.instability_drive(**PAPER) < model.full_slip_drive(**PAPER)
    q1 = model.slip_onset_drive(**PAPER)
    assert model.full_slip_drive_2d(**PAPER) == pytest.approx(1 + q1, abs=0.01)


def test_max_response_branches_and_continuity():
    t = model.thresholds(**PAPER)
    q1, q3, a1 = t["q1"], t["q3"], t["A1"]
    h = 1e-9
    assert model.max_response(q1 - h, **PAPER) == pytest.approx(a1, rel=1e-6)
    assert model.max_response(q1 + h, **PAPER) == pytest.approx(a1, rel=1e-12)
    assert model.max_response(q3 - h, **PAPER) == pytest.approx(a1, rel=1e-12)
    assert model.max_response(q3 + h, **PAPER) == pytest.approx(a1, rel=1e-6)
    # stick branch (Eq. 4) and large-motion branch (Eq. 9) explicitly
    assert model.max_response(0.01, **PAPER) == pytest.approx(0.01 / (2 * t["zeta"] * t["omega1"]))
    assert model.max_response(2.0, **PAPER) == pytest.approx((2.0 - 4 / math.pi) / (2 * 0.0013))
    qs = np.array([0.001, 0.5, 3.0])
    np.testing.assert_allclose(model.max_response(qs, **PAPER), [model.max_response(x, **PAPER) for x in qs])


def test_max_response_2d_branches_and_continuity():
    t = model.thresholds(**PAPER, dim=2)
    h = 1e-9
    assert model.max_response_2d(t["q1"] - h, **PAPER) == pytest.approx(t["A1"], rel=1e-6)
    assert model.max_response_2d(t["q3"] + h, **PAPER) == pytest.approx(t["A1"], rel=1e-6)
    assert model.max_response_2d(0.5, **PAPER) == t["A1"]
    assert model.max_response_2d(1.5, **PAPER) == pytest.approx(0.5 / (2 * 0.0013))
    assert model.response(1.5, **PAPER, dim=2) == model.max_response_2d(1.5, **PAPER)


def test_stick_response_peaks_at_omega1_with_eq4_value():
    om1 = model.stuck_resonance(PAPER["eps"], PAPER["p"])
    q = 0.01
    assert model.stick_response(q, om1, **PAPER) == pytest.approx(
        model.stick_resonant_response(q, **PAPER), rel=1e-12
    )
    # quasi-static limit: q / (1 + p)
    assert model.stick_response(q, 1e-6, **PAPER) == pytest.approx(q / 1.34, rel=1e-9)
    grid = np.linspace(0.9 * om1, 1.1 * om1, 20001)
    assert grid[np.argmax(model.stick_response(q, grid, **PAPER))] == pytest.approx(om1, rel=1e-4)


def test_damper_off_oscillator():
    xi1 = 0.0013
    assert model.damper_off_response(1.0, 1.0, xi1) == pytest.approx(1 / (2 * xi1))
    assert model.damper_off_resonant_response(0.3, xi1) == pytest.approx(0.3 / (2 * xi1))
    assert model.damper_off_response(1.0, 1e-6, xi1) == pytest.approx(1.0, rel=1e-9)
    assert model.quality_factor(xi1) == pytest.approx(384.6, abs=0.1)
    assert model.damping_ratio(378) == pytest.approx(1 / 756, rel=1e-12)
    assert round(model.damping_ratio(378), 4) == 0.0013  # the paper rounds Q = 378 to xi1 = 0.0013


def test_ellipse_amplitude_and_phase():
    om1 = model.stuck_resonance(PAPER["eps"], PAPER["p"])
    da = model.ellipse_amplitude(0.01, **PAPER)
    assert da == pytest.approx(0.01 / math.hypot(1 - om1**2, 2 * 0.0013 * om1), rel=1e-12)
    assert da < model.slip_onset_amplitude(**PAPER)  # "typically far smaller than A1"
    theta = model.ellipse_phase(**PAPER)
    assert math.tan(theta) == pytest.approx((1 - om1**2) / (2 * 0.0013 * om1), rel=1e-12)


def test_physical_units_round_trip_and_boundary():
    k1, phi = PAPER_PHYSICAL["k1"], PAPER_PHYSICAL["phi_d"]
    mun = 0.35 * 0.12 * 9.80665
    u = model.displacement_m(4.0, k1, phi, mun)
    assert u == pytest.approx(4.0 * phi * mun / k1)
    assert model.amplitude_from_displacement(u, k1, phi, mun) == pytest.approx(4.0)
    assert model.drive_from_force(model.force_n(0.7, phi, mun), phi, mun) == pytest.approx(0.7)
    assert model.stability_boundary_force_n(phi, mun) == pytest.approx(4 * phi * mun / math.pi)
    f = model.natural_frequency_hz(k1, PAPER_PHYSICAL["m1"])
    assert f == pytest.approx(67.9, abs=0.1)  # the bench's 68 Hz inner-conductor mode


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"eps": -0.1}, "eps must be > 0"),
        ({"p": 0.0}, "p must be > 0"),
        ({"p": 0.05}, "p must exceed eps"),
        ({"xi1": 0.0}, "xi1 must lie in (0, 1)"),
        ({"xi2": 1.0}, "xi2 must lie in (0, 1)"),
        ({"xi1": float("nan")}, "xi1 must be finite"),
    ],
)
def test_invalid_parameters_name_the_parameter(kwargs, needle):
    with pytest.raises(ParameterError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        model.thresholds(**{**PAPER, **kwargs})
    assert issubclass(ParameterError, ValueError)


def test_invalid_drive_and_units():
    with pytest.raises(ParameterError, match="q must be >= 0"):
        model.max_response(-1.0, **PAPER)
    with pytest.raises(ParameterError, match="k1 must be > 0"):
        model.displacement_m(1.0, -1.0, 0.3, 0.4)
    with pytest.raises(ValueError, match="dim must be 1 or 2"):
        model.thresholds(**PAPER, dim=3)


valid_params = st.tuples(
    st.floats(0.01, 0.5), st.floats(1.05, 20.0), st.floats(1e-4, 0.05), st.floats(1e-4, 0.05)
).map(lambda t: {"eps": t[0], "p": t[0] * t[1], "xi1": t[2], "xi2": t[3]})


@settings(max_examples=200, deadline=None)
@given(valid_params)
def test_properties_over_random_parameters(prm):
    t1 = model.thresholds(**prm)
    t2 = model.thresholds(**prm, dim=2)
    assert t1["omega1"] > 1.0
    assert 0 < t1["q1"] < t1["q3"] < t1["q2"]
    assert t2["q3"] == pytest.approx(t1["q3"] - (4 / math.pi - 1), rel=1e-9, abs=1e-12)
    assert 0 < t2["delta"] < math.pi / 2
    # the maximum response is continuous and non-decreasing in q
    qs = np.concatenate([np.linspace(0, 3 * t1["q3"], 400), [t1["q1"], t1["q3"]]])
    qs.sort()
    a = model.max_response(qs, **prm)
    assert np.all(np.diff(a) >= -1e-9 * a.max())
    assert model.max_response(t1["q3"] * (1 + 1e-12), **prm) == pytest.approx(t1["A1"], rel=1e-6)
    # A1 solves Eq. (5) exactly
    om1, a1 = t1["omega1"], t1["A1"]
    lhs = math.hypot(prm["p"] * a1 - prm["eps"] * a1 * om1**2,
                     2 * prm["xi2"] * math.sqrt(prm["eps"] * prm["p"]) * om1 * a1)
    assert lhs == pytest.approx(1.0, rel=1e-12)
