"""The excitation inferred from an online record: truth recovery on records made by the exact forced simulator
(white tip force of known spectral density, the 120 g damper stuck, the paper's cavity at 4.2 K)."""

import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.operation.excitation import cold_detuning_factor, cold_frequency_factor, fit_mode, force_psd
from benchfit.simulate.forced import simulate_forced

EPS, P, XI1, XI2 = 0.073, 0.34, 0.0013, 0.006
K1, M1, PHI_D, S, RISE = 1.11e5, 0.61, 0.31, 4.3e6, 0.155
MU_N = 0.35 * 0.120 * 9.80665
FS, S0 = 2000.0, 5.6e-7  # 2 kHz; one-sided tip-force density, N^2/Hz (a few Hz rms of detuning)


def _record(seed, seconds=140.0):
    f1_cold = math.sqrt(K1 / M1) / (2 * math.pi) * cold_frequency_factor(RISE)
    k1_cold = K1 / cold_detuning_factor(RISE)
    rng = np.random.default_rng(seed)
    force = rng.standard_normal(int(seconds * FS)) * math.sqrt(S0 * FS / 2)  # white, one-sided S0
    r = simulate_forced(EPS, P, XI1, XI2, force / (PHI_D * MU_N), 2 * math.pi * f1_cold / FS)
    assert r.slip_fraction == 0  # the damper stays stuck: the cavity is linear
    return S * r.u * PHI_D * MU_N / k1_cold, f1_cold


@pytest.mark.parametrize("seed", [1, 2])
def test_force_spectral_density_mode_and_damping_are_recovered(seed):
    det, f1_cold = _record(seed)
    mode = fit_mode(det, FS, 82.0)
    omega1 = math.sqrt((1 + P) / (1 + EPS))
    zeta_phys = (XI1 + XI2 * math.sqrt(EPS * P)) / ((1 + EPS) * omega1)  # Eq. 3's damping ratio
    assert abs(mode.f_mode_hz - omega1 * f1_cold) < 3 * mode.f_mode_stderr_hz
    assert abs(mode.zeta - zeta_phys) < 3 * mode.zeta_stderr
    f = force_psd(mode, k1_n_per_m=K1, p=P, s_hz_per_m=S, rise=RISE)
    # within 10 % (measured 1-3 % low: the first-order hold of the synthetic force loses ~1 % at the mode)
    assert f.s0_n2_per_hz == pytest.approx(S0, rel=0.10)
    assert "Young's modulus rise 0.155" in f.assumptions and "stuck" in f.assumptions


def test_cold_cavity_scaling():
    assert cold_detuning_factor(0.155) == pytest.approx(1 / 1.155)
    assert cold_frequency_factor(0.155) == pytest.approx(math.sqrt(1.155))  # 7.5 % on the frequency
    with pytest.raises(InputError):
        cold_detuning_factor(-0.1)


def test_a_record_too_short_for_the_mode_fit_is_refused():
    det, _ = _record(3, seconds=0.5)
    with pytest.raises(InputError, match="too short"):
        fit_mode(det, FS, 82.0)
    with pytest.raises(InputError, match="outside the record's usable band"):
        fit_mode(np.random.default_rng(1).standard_normal(5000), FS, 1500.0)
