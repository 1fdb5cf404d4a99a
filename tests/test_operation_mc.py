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


@pytest.fixture(scope="module")
def cold():
    f1c = math.sqrt(K1 / M1) / (2 * math.pi) * cold_frequency_factor(RISE)
    return ColdSystem(EPS, P, XI1, XI2, f1c, K1 / cold_detuning_factor(RISE), S, PHI_D,
                      exact_plateau_amplitude(TrueParameters())[1])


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
        assert pr.rms_lo_hz * 0.97 <= np.std(det) <= pr.rms_hi_hz * 1.03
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


@pytest.mark.parametrize(("kw", "words"), [({"weight_g": 0}, "must be > 0"), ({"scale": -1.0}, "scale"),
                                           ({"realisations": 1}, "at least 2"), ({"seconds": 0.01}, "too short")])
def test_bad_input(cold, kw, words):
    args = {"weight_g": 60, "mu_n_n": _mu_n(60), "s0_n2_per_hz": 5.6e-7, "fs": FS, "seconds": 5,
            "half_bandwidths_hz": {0.1: 9.1}, "realisations": 3}
    args.update(kw)
    with pytest.raises(InputError, match=words):
        predict_weight(cold, **args)
