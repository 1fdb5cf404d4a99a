"""The full-shape exact fit (benchfit.fits.exact_fit): truth recovery on a campaign the exact simulator made,
its linear response against direct solves, and the shape's uncertainty reaching D_w, the plateau and the
projection. The coverage study over eight seeds is benchmarks/bench_fit.py.
"""

import math

import numpy as np
import pytest

from benchfit.fits.analytic_fit import _fit_analytic
from benchfit.fits.damper import fit_damper
from benchfit.fits.damper_data import _analytic_view
from benchfit.fits.damper_model import plateau_q
from benchfit.fits.exact_fit import _q_grid, refit_exact
from benchfit.fits.shape_response import CHECK_TOL, LinearResponse, ShapeModel, step_of
from benchfit.projection.weights import sample_fit
from benchfit.simulate import peak_over_frequency
from tests.campaigns import TRUTH, campaign

C_TRUE = TRUTH.xi2 * math.sqrt(TRUTH.eps * TRUTH.p)
THETA_TRUE = {"xi1": TRUTH.xi1, "c": C_TRUE, "omega1": math.sqrt((1 + TRUTH.p) / (1 + TRUTH.eps))}


@pytest.fixture(scope="module")
def fits():
    data = campaign(1)
    full = fit_damper(data, model="exact", workers=2)
    held = refit_exact(data, _fit_analytic(_analytic_view(data), True), workers=2, shape="held")
    return data, full, held


def test_the_full_shape_fit_recovers_the_shape_and_the_friction_scales(fits):
    _, full, _ = fits
    f = full.free
    assert f.success and not [w for w in f.warnings if "did not settle" in w], f.warnings
    info = f.extra["full_shape"]
    assert info["parameters"] == ["xi1", "c", "omega1"] and info["check_max_log_error"] <= CHECK_TOL
    truth = {**THETA_TRUE, "g": TRUTH.gain_hz_per_v(),
             **{f"d_w{k}": TRUTH.d_w_hz(w) for k, w in enumerate(TRUTH.weights_g)}}
    for name, value in truth.items():
        p = f.params[name]
        assert not p.fixed and p.stderr > 0, name
        # within 3.5 sigma (one seed, ten parameters) and, for the friction scales, within 1.5 %
        assert abs(p.value - value) < 3.5 * p.stderr, (name, p.value, value, p.stderr)
        if name.startswith("d_w"):
            assert p.value == pytest.approx(value, rel=0.015), name


def test_the_plateau_is_derived_from_the_fitted_shape_with_an_error(fits):
    _, full, held = fits
    a1 = full.free.params["a1"]
    a1_true = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, plateau_q(THETA_TRUE)).amplitude
    assert not a1.fixed and a1.stderr > 0
    assert abs(a1.value - a1_true) < 3.5 * a1.stderr, (a1.value, a1_true, a1.stderr)
    assert held.free.params["a1"].fixed and held.free.params["a1"].stderr is None
    # the projection samples A1 through its gradient, with the others' covariance
    s = sample_fit(full.free, n=4000, seed=3)
    assert np.std(s["a1"]) == pytest.approx(a1.stderr, rel=0.1)
    grad = full.free.extra["derived"]["a1"]["gradient"]
    assert set(grad) == {"xi1", "c", "omega1"} and any(abs(v) > 0 for v in grad.values())


def test_the_shape_uncertainty_reaches_d_w(fits):
    _, full, held = fits
    for k in range(len(TRUTH.weights_g)):
        assert full.free.stderr(f"d_w{k}") >= held.free.stderr(f"d_w{k}")
    # held: only g, D_w and the gain factors vary
    assert held.free.params["c"].fixed and "c" not in held.free.extra["var_names"]
    assert "c" in full.free.extra["var_names"]


def test_the_linear_response_agrees_with_direct_solves_within_a_step():
    """log A of the master curve at half a step from the centre in each shape parameter, linear against the
    simulator solved there (rigid contact: the response is smooth in the shape)."""
    data = campaign(0)
    g0 = TRUTH.gain_hz_per_v()
    d0 = [TRUTH.d_w_hz(w) for w in TRUTH.weights_g]
    model = ShapeModel(data, TRUTH.eps, _q_grid(data, g0, d0), g0, d0, workers=2)
    lin = LinearResponse.about(model, THETA_TRUE, ["xi1", "c", "omega1"])
    q_lo, q_hi = 1e-3, 0.9  # up to q3 (the curve jumps at q3 ~ 1.28, and its position moves with the shape)
    inside = (lin.centre.log_q > math.log(q_lo) - 0.25) & (lin.centre.log_q < math.log(q_hi) + 0.25)
    for name in ("xi1", "c", "omega1"):
        theta = {**THETA_TRUE, name: THETA_TRUE[name] + 0.5 * step_of(name, THETA_TRUE)}
        direct = model.tables(theta)
        err = lin.error_against(direct, theta, q_lo, q_hi)
        moved = np.max(np.abs(direct.master_la - lin.centre.master_la)[inside])
        assert err < 1e-3 and err < 0.2 * moved, (name, err, moved)
