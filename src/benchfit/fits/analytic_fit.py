"""The global fit of the analytic model (Eqs. 4, 5, 9, 10) to the damper-off and every damper-on sweep: start values,
the two passes (the data's noise from the first), A1 freed when the data reach large motion, and the model's bias
against the exact dynamics."""

import math

import lmfit
import numpy as np

from benchfit.errors import InputError
from benchfit.fitresult import FitResult, Parameter
from benchfit.fits.damper_data import DamperData
from benchfit.fits.damper_model import _analytic_amplitude, _classify, exact_shape_parameters, model_a1
from benchfit.fits.damper_result import DamperFit, _compare, _to_result
from benchfit.fits.residuals import _analytic_log_residuals, _minimize, _noise_scale, _Prepared, _standardised, robust
from benchfit.model import FOUR_OVER_PI


def _start_values(data: DamperData):
    off_slope = float(np.median(np.asarray(data.off_detuning_hz) / np.asarray(data.off_drive_v)))
    xi1 = data.xi1.value
    g = 2.0 * xi1 * off_slope
    om = data.omega1 or data.omega1_config
    omega1 = om.value
    # the stick branch: the lowest drives of every weight
    low = []
    for w in data.weights:
        order = np.argsort(w.drive_v)
        k = order[: max(2, len(order) // 8)]
        low.extend(np.asarray(w.detuning_hz)[k] / np.asarray(w.drive_v)[k])
    s_stick = float(np.median(low))
    zeta = g / (2.0 * s_stick * omega1)
    c = max(zeta - xi1, 1e-3 * xi1)
    a1 = float(model_a1(omega1, c))
    d0 = []
    for w in data.weights:
        v, y = np.asarray(w.drive_v, float), np.asarray(w.detuning_hz, float)
        # one drive sweep of the weight (repeats would repeat its drives; frequency sweeps hold one)
        first = next(k for k, s in enumerate(w.sweep_list()) if s.kind != "frequency")
        sel = w.sweep_of_point() == first
        v, y = v[sel], y[sel]
        order = np.argsort(v)
        v, y = v[order], y[order]
        slope = np.gradient(np.log(y), np.log(v))
        flat = y[slope < 0.5]
        d0.append(float(np.median(flat)) / a1 if flat.size else 2.0 * y.max() / a1)
    return g, xi1, c, omega1, a1, d0


def _fit_once(data: DamperData, proportional, a1_free, start, omega1_vary):
    """Fit once; the data residuals are scaled by their own noise estimate, the priors are not.

    lmfit's usual covariance scaling by the reduced chi-square would shrink the priors' widths
    along with the data's (an undetermined Omega1 would come out far more precise than its
    prior). Instead the data residuals are divided by their rms from a first pass (the noise
    level in log detuning, or the Birge ratio when per-point errors are given), and the
    covariance is used unscaled.
    """
    # first pass: residuals in log units (or in their given errors); a robust loss then needs a scale,
    # the chain's noise from the damper-off drive sweep
    weighted = data.off_detuning_err_hz is not None and all(w.detuning_err_hz is not None for w in data.weights)
    f1 = 1.0 if weighted or not data.chain_rel_noise else max(data.chain_rel_noise, 1e-3)
    result, dv, n_prior = _fit_scaled(data, proportional, a1_free, start, omega1_vary, 1.0, f_scale=f1)
    prep = _Prepared.of(data)
    raw = _standardised(prep, _analytic_log_residuals(data, result.params, dv, a1_free))
    noise = _noise_scale(raw, result.nvarys, data.loss)
    start2 = tuple(result.params[k].value for k in ("g", "xi1", "c", "omega1", "a1")) + (dv, prep.gains(result.params))
    result, dv, n_prior = _fit_scaled(data, proportional, a1_free, start2, omega1_vary, noise)
    result.benchfit_noise = noise
    return result, dv, n_prior


def _fit_scaled(data: DamperData, proportional, a1_free, start, omega1_vary, noise, f_scale=1.0):
    g0, xi10, c0, om0, a10, d0 = start[:6]
    prep = _Prepared.of(data)
    p = lmfit.Parameters()
    p.add("g", value=g0, min=g0 * 1e-3, max=g0 * 1e3)
    p.add("xi1", value=xi10, min=1e-6, max=0.5)
    p.add("c", value=c0, min=0.0, max=0.5)
    p["c"].user_data = {"scale": xi10}  # what "at its bound 0" is measured against (c ~ xi1 on a real bench)
    om_prior = data.omega1 or data.omega1_config
    p.add("omega1", value=om0, min=1.0 + 1e-6, max=10.0, vary=omega1_vary)
    p.add("a1", value=a10, min=1e-3, max=1e4, vary=a1_free)
    prep.add_friction_scales(p, d0, proportional, 1e3)
    prep.add_gains(p, start[6] if len(start) > 6 else None)

    def residual(pp):
        g, xi1, c, om = pp["g"].value, pp["xi1"].value, pp["c"].value, pp["omega1"].value
        amp = _analytic_amplitude(xi1, c, om, pp["a1"].value if a1_free else None)
        parts = [f_scale * robust(r / f_scale, data.loss)
                 for r in prep.data_residual(g, xi1, prep.friction_scales(pp, proportional), amp, noise,
                                             gains=prep.gains(pp))]
        # priors as extra residuals (Gaussian penalties), not scaled by the data noise nor robustified
        parts.append(np.array([(xi1 - data.xi1.value) / data.xi1.stderr]))
        if omega1_vary:
            parts.append(np.array([(om - om_prior.value) / om_prior.stderr]))
        parts.append(prep.gain_priors(pp, data.gain_prior_rel))
        return np.concatenate(parts)

    result = _minimize(residual, p, scale_covar=False)
    n_prior = 1 + (1 if omega1_vary else 0) + prep.n_gains
    return result, prep.friction_scales(result.params, proportional), n_prior


def _fit_analytic(data: DamperData, fit_proportional):
    """The analytic fit of already validated data (:func:`fit_damper` validates)."""
    start = _start_values(data)
    measured = data.omega1 is not None
    if not measured and data.omega1_config is None:
        raise InputError("no common-mode frequency measured and no eps, p in the configuration: "
                         "Omega1 cannot be fixed")
    # Omega1 always varies within its prior: the common-mode value, or the configuration's eps and p
    # with their uncertainty, so that an undetermined Omega1 still carries its uncertainty into every result
    omega1_vary = True
    # first pass with A1 tied to the model, to see which regimes the data reach
    res0, d_fit, n_prior0 = _fit_once(data, False, False, start, omega1_vary)
    pp = res0.params
    regimes = _classify(data, pp["g"].value, d_fit, pp["xi1"].value, pp["c"].value, pp["omega1"].value,
                        float(model_a1(pp["omega1"].value, pp["c"].value)))
    large = [r for r in regimes if r["large_motion"] >= 2]
    a1_free = bool(large)
    start2 = (pp["g"].value, pp["xi1"].value, pp["c"].value, pp["omega1"].value,
              float(model_a1(pp["omega1"].value, pp["c"].value)), d_fit, _Prepared.of(data).gains(pp))
    if a1_free:
        res, d_fit, n_prior = _fit_once(data, False, True, start2, omega1_vary)
    else:
        res, n_prior = res0, n_prior0
    free = _to_result(data, res, d_fit, False, a1_free, omega1_vary, n_prior, regimes)
    prior = data.omega1 or data.omega1_config
    post = free.stderr("omega1")
    if measured:
        om_text = f"fitted with the common-mode prior {prior.value:.5g} +/- {prior.stderr:.2g}"
    else:
        om_text = (f"no common-mode frequency measured: constrained by the prior from the configured eps and p, "
                   f"{prior.value:.5g} +/- {prior.stderr:.2g}, which carries its uncertainty into every result")
        if post is not None and post > 0.5 * prior.stderr:
            om_text += " (the bench curves barely constrain it)"
        free.params["omega1"] = Parameter(free.value("omega1"), post, fixed=False,
                                          note="prior from the configuration (eps, p), not measured")
    ident = {
        "regimes": regimes,
        "a1": ("fitted as an effective plateau amplitude: large-motion points at "
               + ", ".join(f"{r['weight_g']:g} g" for r in large)) if a1_free else
              "tied to the model, A1 = 1/hypot(Omega1^2 - 1, 2 c Omega1): no weight reached large motion, "
              "so the plateau fixes only D_w A1 and D_w inherits the model's A1 (the exact response ramps "
              "a few percent above A1 in partial slip, so D_w is biased high by about as much)",
        "omega1": om_text,
        "eps_p": "eps from the configuration; p = Omega1^2 (1 + eps) - 1 and xi2 = c / sqrt(eps p) follow "
                 "(the 1D bench curves determine only Omega1 and c = xi2 sqrt(eps p))",
    }
    ident["model_bias"] = _model_bias(data, free)
    never_slip = [r["weight_g"] for r in regimes if r["plateau"] + r["large_motion"] == 0]
    for w in never_slip:
        free.warnings.append(f"the {w:g} g sweep never leaves the stick branch: its friction scale is "
                             f"bounded only from below")
    prop = None
    comparison = {}
    if fit_proportional and len(data.weights) >= 2:
        s = (res.params["g"].value, res.params["xi1"].value, res.params["c"].value,
             res.params["omega1"].value, res.params["a1"].value, d_fit)
        resp, dp, npr = _fit_once(data, True, a1_free, s, omega1_vary)
        prop = _to_result(data, resp, dp, True, a1_free, omega1_vary, npr, regimes)
        comparison = _compare(free, prop, data)
    return DamperFit(free=free, proportional=prop, a1_free=a1_free, identifiability=ident,
                     weights_g=[w.weight_g for w in data.weights], comparison=comparison)


def _model_bias(data: DamperData, fit: FitResult):
    """How the analytic model departs from the exact dynamics here: the partial-slip ramp (from the
    simulator at the fitted shape) and the peak's move above Omega1 (from the tracked frequencies)."""
    out = {}
    try:
        from benchfit.simulate import peak_over_frequency

        eps, p, xi1, xi2 = exact_shape_parameters(fit, data.eps.value)
        a1 = float(model_a1(fit.value("omega1"), fit.value("c")))
        q_mid = math.sqrt(2 * (xi1 + fit.value("c")) * fit.value("omega1") * a1 * (FOUR_OVER_PI + 2 * xi1 * a1))
        peak = peak_over_frequency(eps, p, xi1, xi2, q_mid)
        if peak.converged:
            out["exact_plateau_over_a1"] = peak.amplitude / a1
            out["exact_peak_omega_over_omega1"] = peak.omega / fit.value("omega1")
            out["at_q"] = q_mid
    except InputError as exc:
        out["simulation"] = f"not simulated: {exc}"
    shifts = {}
    for w in data.weights:
        if w.freq_hz is None:
            continue
        f = np.asarray(w.freq_hz, float)
        order = np.argsort(w.drive_v)
        f = f[order]
        low = float(np.median(f[: max(2, f.size // 8)]))
        shifts[f"{w.weight_g:g} g"] = float(f.max() / low)
    if shifts:
        out["tracked_peak_frequency_rise"] = shifts
    text = ["the analytic model has a flat plateau at A1 with the resonance at Omega1"]
    if "exact_plateau_over_a1" in out:
        text.append(f"the exact response at q = {out['at_q']:.3g} is {100 * (out['exact_plateau_over_a1'] - 1):.1f} % "
                    f"above A1, at {out['exact_peak_omega_over_omega1']:.4f} Omega1")
    if shifts:
        text.append("the measured peak frequency rises with the drive by a factor of "
                    + ", ".join(f"{v:.4f} ({k})" for k, v in shifts.items()))
    out["summary"] = "; ".join(text)
    return out
