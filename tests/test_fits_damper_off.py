"""Damper-off fits recover known parameters from simulated data with seeded noise.

Tolerance: over several seeds, most estimates within 2 reported standard errors and all
within 3.5 (a fixed-seed version of "within the reported uncertainty").
"""

import json
import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.fits import (
    FitResult,
    common_mode,
    compare_damping,
    fit_drive_linearity,
    fit_resonance,
    fit_ringdown,
    oscillator_amplitude,
)

F0, Q, A0 = 68.0, 378.0, 0.012
SEEDS = range(8)


def _pulls_ok(pulls):
    pulls = np.abs(np.asarray(pulls))
    assert np.mean(pulls <= 2.0) >= 0.75, pulls
    assert np.all(pulls <= 3.5), pulls


def _sweep(rng, f0=F0, q=Q, a0=A0, rel=0.02, n=41):
    f = np.linspace(f0 * (1 - 4 / q), f0 * (1 + 4 / q), n)
    y = oscillator_amplitude(f, a0, f0, q) * (1 + rel * rng.standard_normal(n))
    return f, y


def test_resonance_recovers_f0_and_q():
    pf, pq = [], []
    for s in SEEDS:
        f, y = _sweep(np.random.default_rng(s))
        fit = fit_resonance(f, y)
        assert fit.success
        pf.append((fit.value("f0_hz") - F0) / fit.stderr("f0_hz"))
        pq.append((fit.value("q") - Q) / fit.stderr("q"))
        assert fit.value("xi") == pytest.approx(1 / (2 * fit.value("q")))
    _pulls_ok(pf)
    _pulls_ok(pq)


def test_resonance_with_given_uncertainties():
    rng = np.random.default_rng(11)
    f, y = _sweep(rng, rel=0.03)
    fit = fit_resonance(f, y, amplitude_err=0.03 * y)
    assert fit.redchi == pytest.approx(1.0, abs=0.5)
    assert abs(fit.value("q") - Q) < 3 * fit.stderr("q")


def _ringdown(rng, tau, n=60, rel=0.02, floor=1e-4):
    t = np.linspace(0, 4 * tau, n)
    e = (1.0 * np.exp(-t / tau) + floor) * (1 + rel * rng.standard_normal(n))
    return t, e


def test_ringdown_recovers_xi1_and_agrees_with_the_sweep():
    tau = Q / (math.pi * F0)
    pulls = []
    for s in SEEDS:
        rng = np.random.default_rng(50 + s)
        t, e = _ringdown(rng, tau)
        sweep = fit_resonance(*_sweep(rng))
        ring = fit_ringdown(t, e, sweep.value("f0_hz"), sweep.stderr("f0_hz"))
        assert ring.success
        pulls.append((ring.value("xi") - 1 / (2 * Q)) / ring.stderr("xi"))
        assert abs(ring.value("tau_s") - tau) < 4 * ring.stderr("tau_s")
    _pulls_ok(pulls)


def test_disagreement_between_sweep_and_ringdown_is_warned():
    rng = np.random.default_rng(5)
    sweep = fit_resonance(*_sweep(rng))
    ring_ok = fit_ringdown(*_ringdown(rng, Q / (math.pi * F0)), F0)
    assert compare_damping(sweep, ring_ok)["agree"]
    ring_bad = fit_ringdown(*_ringdown(rng, 0.6 * Q / (math.pi * F0)), F0)
    cmp = compare_damping(sweep, ring_bad)
    assert not cmp["agree"]
    assert "differ by" in cmp["warning"]


def test_drive_linearity_and_slope():
    c = 55.0  # Hz per drive volt at the resonance
    pulls, slopes = [], []
    for s in SEEDS:
        rng = np.random.default_rng(200 + s)
        v = np.geomspace(1e-3, 1.0, 25)
        y = c * v * (1 + 0.03 * rng.standard_normal(v.size))
        fit = fit_drive_linearity(v, y)
        pulls.append((fit.value("exponent") - 1.0) / fit.stderr("exponent"))
        slopes.append((fit.value("slope_hz_per_v") - c) / fit.stderr("slope_hz_per_v"))
        assert not fit.warnings
    _pulls_ok(pulls)
    _pulls_ok(slopes)
    v = np.geomspace(1e-3, 1.0, 25)
    bent = fit_drive_linearity(v, c * v**0.8)
    assert any("not linear" in w for w in bent.warnings)


def test_common_mode_omega1():
    rng = np.random.default_rng(9)
    om1 = math.sqrt(1.34 / 1.073)
    off = fit_resonance(*_sweep(rng))
    on = fit_resonance(*_sweep(rng, f0=F0 * om1, q=1 / (2 * 0.002245)))
    cm = common_mode(on, off)
    assert abs(cm["omega1"] - om1) < 3 * cm["omega1_stderr"]
    assert cm["omega1_stderr"] < 1e-3


def test_fit_result_round_trips_to_json():
    fit = fit_resonance(*_sweep(np.random.default_rng(3)))
    again = FitResult.from_json(fit.to_json())
    assert again.to_dict() == json.loads(fit.to_json())
    assert again.summary() == fit.summary()
    assert "f0_hz" in fit.summary() and "converged" in fit.summary()


def test_bad_fit_inputs():
    with pytest.raises(InputError, match="at least 4 needed"):
        fit_resonance([1, 2, 3], [1, 2, 1])
    with pytest.raises(InputError, match="NaN or inf"):
        fit_resonance([1, 2, 3, 4], [1, np.nan, 1, 1])
    with pytest.raises(InputError, match="amplitudes must be > 0"):
        fit_drive_linearity([1, 2, 3], [1, 0, 1])
