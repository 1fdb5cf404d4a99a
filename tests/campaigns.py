"""Synthetic damper-on campaigns made by the exact simulator, shared by the fit tests.

The exact peak responses are computed once per test session; each seed only adds noise.
"""

import functools

import numpy as np

from benchfit import model
from benchfit.fits.damper import DamperData, Prior, WeightCurve, damper_off_detuning
from benchfit.simulate import master_curve
from benchfit.synth import TrueParameters

TRUTH = TrueParameters()
DRIVES = np.geomspace(1e-3, 1.1, 30)
# the lightest weight is driven past its stability boundary (q3 at ~0.82 V), the others are not
DRIVES_LIGHT = np.concatenate([DRIVES, [1.4]])


def drives_for(weight_g, reach_large=True):
    return DRIVES_LIGHT if (reach_large and weight_g == min(TRUTH.weights_g)) else DRIVES


@functools.lru_cache(maxsize=4)
def exact_amplitudes(reach_large=True, top_v=None):
    out = {}
    for w in TRUTH.weights_g:
        v = drives_for(w, reach_large)
        if top_v is not None:
            v = v[v <= top_v]
        res = master_curve(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, TRUTH.q_of_drive(v, w), workers=2)
        assert all(r.converged for r in res)
        out[w] = (v, np.array([r.amplitude for r in res]), np.array([r.omega for r in res]))
    return out


def campaign(seed, rel=0.02, reach_large=True, top_v=None, common_mode=True):
    rng = np.random.default_rng(seed)
    amps = exact_amplitudes(reach_large, top_v)
    weights = []
    for w in TRUTH.weights_g:
        v, a, _ = amps[w]
        df = TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
        weights.append(WeightCurve(w, v, df, detuning_err_hz=rel * df))
    off_v = np.geomspace(1e-3, 1.0, 20)
    off = damper_off_detuning(off_v, TRUTH.gain_hz_per_v(), TRUTH.xi1) * (1 + rel * rng.standard_normal(off_v.size))
    om1 = model.stuck_resonance(TRUTH.eps, TRUTH.p)
    xi1_err = 0.01 * TRUTH.xi1
    return DamperData(
        off_drive_v=off_v, off_detuning_hz=off, off_detuning_err_hz=rel * off, weights=weights,
        xi1=Prior(TRUTH.xi1 + xi1_err * rng.standard_normal(), xi1_err, "damper-off sweep"),
        omega1=(Prior(om1 * (1 + 3e-4 * rng.standard_normal()), 3e-4 * om1, "common mode") if common_mode
                else None),
        omega1_config=Prior(om1 * 1.01, 0.01 * om1, "configured eps, p"),
        eps=Prior(TRUTH.eps, 0.1 * TRUTH.eps),
    )
