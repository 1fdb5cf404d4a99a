"""Glitches in bench data: a robust loss with the data's own noise as its scale, and every point beyond
4 sigma listed (never dropped). Recovery from exact-simulator campaigns with injected glitches."""

import dataclasses

import numpy as np
import pytest

from benchfit.fits.damper import fit_damper
from tests import campaigns

TRUTH = campaigns.TRUTH
SEEDS = (0, 1, 2)


def _glitched(seed):
    """The seeded campaign with one glitch per weight: a reading x3 or x0.3 (a range change, a missed peak)."""
    data = campaigns.campaign(seed=seed)
    rng = np.random.default_rng(50 + seed)
    weights, injected = [], set()
    for k, w in enumerate(data.weights):
        y = w.detuning_hz.copy()
        i = int(rng.integers(5, y.size - 3))
        y[i] *= rng.choice([0.3, 3.0])
        injected.add((f"w{k}", i + 1))
        weights.append(dataclasses.replace(w, detuning_hz=y, lines=np.arange(1, y.size + 1), table=f"w{k}"))
    return dataclasses.replace(data, weights=weights), injected


def _errors(fit, data):
    return [dw / TRUTH.d_w_hz(w.weight_g) - 1 for dw, w in zip(fit.free.extra["d_w_hz"], data.weights, strict=True)]


@pytest.fixture(scope="module")
def fits():
    out = {}
    for seed in SEEDS:
        data, injected = _glitched(seed)
        for loss in ("soft_l1", "linear"):
            out[seed, loss] = (fit_damper(dataclasses.replace(data, loss=loss), model="exact", fit_proportional=False),
                               data, injected)
    return out


def test_robust_fit_flags_every_glitch_and_no_clean_point(fits):
    clean_flagged = 0
    for seed in SEEDS:
        fit, data, injected = fits[seed, "soft_l1"]
        flagged = {(o["table"], o["line"]) for o in fit.free.extra["outliers"]}
        assert injected <= flagged, (seed, injected - flagged)
        clean_flagged += bool(flagged - injected)
        assert max(abs(e) for e in _errors(fit, data)) < 0.05, seed  # mu N per weight within 5 %
        assert fit.determined, fit.gate["not_determined"]
        for o in fit.free.extra["outliers"]:
            assert abs(o["residual_sigma"]) > 4 and o["x"] > 0
    assert clean_flagged <= 0.1 * len(SEEDS)


def test_least_squares_is_pulled_by_the_glitches(fits):
    """With numbers: the same data under loss linear, mean |D_w error| against the robust fit's."""
    lin = [abs(e) for s in SEEDS for e in _errors(fits[s, "linear"][0], fits[s, "linear"][1])]
    rob = [abs(e) for s in SEEDS for e in _errors(fits[s, "soft_l1"][0], fits[s, "soft_l1"][1])]
    assert np.mean(lin) > 0.10 and np.mean(rob) < 0.02, (np.mean(lin), np.mean(rob))
    assert np.mean(lin) > 5 * np.mean(rob)
    # and the gate says so: a fit pulled by glitches does not pass as determined
    assert not any(fits[s, "linear"][0].determined for s in SEEDS)
