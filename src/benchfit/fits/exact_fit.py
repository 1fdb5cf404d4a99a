"""The exact-model damper fit: the shape and the friction scales together, against the simulator.

Every damper-on point is modelled by the steady state the bench measured (Eq. 2, solved by the event-driven
simulator): the peak over frequency for peak-tracked drive sweeps, the branch a fixed-frequency sweep follows,
the points of a frequency sweep (:mod:`benchfit.fits.exact_sweeps`). The fitted parameters are all of the
analytic fit's: g, xi1, c, Omega1 (with the ringdown's prior on xi1 and the common mode's on Omega1, as in
the analytic fit), D_w per weight (or D_w proportional to the weight) and the repeats' gains. For an elastic
contact kappa_contact comes from the contact's profile likelihood (:mod:`benchfit.fits.contact`, every other
parameter refitted at each kappa) and is held there. The shape enters through a response linear about a centre
(:mod:`benchfit.fits.shape_response`), re-centred at the fitted shape until the direct solve there agrees
with it, so the shape's uncertainty and its correlations reach D_w, the plateau and the projection.

The plateau A1 (the exact response at the centre of the damping-effective range, Eqs. 5-9's q range) is a
derived parameter: its gradient in the shape parameters is kept (``extra["derived"]``) and the projection
samples it with the others.
"""

import math

import lmfit
import numpy as np

from benchfit.errors import ComputationError
from benchfit.fitresult import Parameter
from benchfit.fits import exact_sweeps
from benchfit.fits.damper_data import DamperData
from benchfit.fits.damper_model import _frequency_sweep_curves, plateau_q
from benchfit.fits.damper_result import DamperFit, _compare, _to_result
from benchfit.fits.residuals import _minimize, _noise_scale, _Prepared, _standardised, robust
from benchfit.fits.shape_response import CHECK_TOL, STEPS, TRUST_STEPS, LinearResponse, ShapeModel, shape_of, step_of
from benchfit.model import instability_drive

#: re-centrings of the linear response before the fit says it did not settle
MAX_CENTRES = 4
#: master-curve levels across the data's drives (a factor of 3 beyond them either side)
Q_LEVELS = 48
#: and JUMP_LEVELS more from the fold levels below the stability boundary q3 through its jump to the large-motion
#: branch and that branch's steep rise (JUMP_SPAN times q3)
JUMP_SPAN = (0.75, 1.5)
JUMP_LEVELS = 17


def _q_grid(data, g0, d0, q3=None):
    """The master curve's levels: Q_LEVELS across the data's drives (a factor of 3 beyond them either side) and,
    with the start shape's stability boundary ``q3``, JUMP_LEVELS more through the jump to the large-motion branch
    and its steep rise (JUMP_SPAN times q3): on the 48 levels alone the interpolated curve missed the direct solve
    by +4.6 % at q = 1.21 and -7.4 % at 1.36 on the example (q3 = 1.28), where its lighter weights' points lie
    (their D_w intervals covered the synthetic truth in 6 and 4 of 8 campaigns); with them, within 0.14 % at every
    point of the example, and 8 of 8."""
    qs = np.concatenate([g0 * np.asarray(w.drive_v, float)[w.kinds() == "peak"] / dw
                         for w, dw in zip(data.weights, d0, strict=True)])
    if qs.size == 0:  # every drive sweep held at one frequency: the master curve only for the report
        qs = np.concatenate([g0 * np.asarray(w.drive_v, float) / dw for w, dw in zip(data.weights, d0, strict=True)])
    lo, hi = qs.min() / 3, qs.max() * 3
    grid = np.geomspace(lo, hi, Q_LEVELS)
    if q3 is not None and math.isfinite(q3):
        jump = q3 * np.geomspace(*JUMP_SPAN, JUMP_LEVELS)
        grid = np.unique(np.concatenate([grid, jump[(jump > lo) & (jump < hi)]]))
    return grid


def refit_exact(data: DamperData, fit: DamperFit, workers, contact=None, start=None, shape="full"):
    """Every parameter against the exact model, from the analytic fit ``fit`` (or the values of ``start``, a
    FitResult with the same parameters, such as the rigid exact fit).

    ``contact``: None for the rigid slider, or for an elastic contact ``{"kappa": kappa_contact, "theta": the
    smooth shape, "a1_kappa_stderr": ...}`` from :mod:`benchfit.fits.contact`'s profile likelihood, which
    determines kappa (its steep features make the response far from linear in it): kappa is held there, the
    smooth shape starts at ``theta``, and the plateau's error from kappa's interval is added independently.
    ``shape="held"`` holds the shape at the start's values and fits only g, D_w and the gains (the exact fit
    before the full-shape one; kept as the benchmarks' baseline)."""
    if shape not in ("full", "held"):
        raise ValueError(f"shape must be 'full' or 'held', got {shape!r}")
    base = start if start is not None else fit.free
    eps = data.eps.value
    theta0 = {"xi1": base.value("xi1"), "c": base.value("c"), "omega1": base.value("omega1")}
    if contact is not None:
        theta0.update({k: float(v) for k, v in (contact.get("theta") or {}).items()})
        theta0["log_kappa"] = math.log(contact["kappa"])
    names = ["xi1", "c", "omega1"] if shape == "full" else []
    g0 = base.value("g")
    d0 = base.extra["d_w_hz"]
    gains0 = [base.value(f"gain{j}") for j in range(data.n_gains)]
    model = ShapeModel(data, eps, _q_grid(data, g0, d0, instability_drive(*shape_of(theta0, eps)[0])), g0, d0,
                       workers)
    try:
        lin0 = LinearResponse.about(model, theta0, names)
    except ComputationError as err:
        if data.needs_exact or contact is not None:
            raise
        base.warnings.append(f"{err}; the analytic fit is kept")
        return fit
    prep = _Prepared.of(data)
    om_prior = data.omega1 or data.omega1_config
    f_scale = base.extra.get("data_noise_scale") or 1.0  # the robust loss's scale: the analytic fit's noise
    elastic = contact is not None
    label = "exact stick-slip" if not elastic else "exact stick-slip, elastic contact"

    def minimise(lin, proportional, noise, start):
        """Data residuals divided by the noise level (as in the analytic fit), so that the priors weigh in their
        own units; the covariance unscaled."""
        centre = lin.centre.theta
        pp = lmfit.Parameters()
        pp.add("g", value=start["g"], min=g0 / 10, max=g0 * 10)
        for n in names:
            h = abs(step_of(n, centre)) * TRUST_STEPS
            lo, hi = centre[n] - h, centre[n] + h
            if n in ("xi1", "c"):
                lo = max(lo, 1e-9)
            pp.add(n, value=min(max(start["theta"][n], lo), hi), min=lo, max=hi)
        for n in theta0:
            if n not in names:  # held
                pp.add(n, value=theta0[n], vary=False)
        prep.add_friction_scales(pp, start["d"], proportional, 10.0)
        prep.add_gains(pp, start["gains"])

        def residual(par):
            theta = {n: par[n].value for n in theta0}
            amps = lin.at(data, theta)[0]
            parts = prep.data_residual(par["g"].value, theta["xi1"], prep.friction_scales(par, proportional), amps,
                                       noise=noise, gains=prep.gains(par))
            parts = [robust(r, data.loss) for r in parts]
            if names:
                parts.append(np.array([(theta["xi1"] - data.xi1.value) / data.xi1.stderr,
                                       (theta["omega1"] - om_prior.value) / om_prior.stderr]))
            parts.append(prep.gain_priors(par, data.gain_prior_rel))
            return np.concatenate(parts)

        return _minimize(residual, pp, scale_covar=False)

    def values(res, proportional):
        return {"g": res.params["g"].value, "d": prep.friction_scales(res.params, proportional),
                "gains": list(prep.gains(res.params)), "theta": {n: res.params[n].value for n in theta0}}

    def run(proportional, lin):
        start = {"g": g0, "d": d0, "gains": gains0, "theta": theta0}
        checks = []
        for attempt in range(MAX_CENTRES):
            res = minimise(lin, proportional, f_scale, start)
            v = values(res, proportional)
            amps = lin.at(data, v["theta"])[0]
            raw = _standardised(prep, prep.log_residuals(v["g"], v["theta"]["xi1"], v["d"], amps, gains=v["gains"]))
            noise = _noise_scale(raw, res.nvarys, data.loss)
            res = minimise(lin, proportional, noise, v)
            res.benchfit_noise = noise
            v = values(res, proportional)
            qs = np.concatenate([v["g"] * np.asarray(w.drive_v, float) / dw
                                 for w, dw in zip(data.weights, v["d"], strict=True)])
            direct = model.tables(v["theta"])
            checks.append(lin.error_against(direct, v["theta"], qs.min(), qs.max()))
            if checks[-1] <= CHECK_TOL or attempt == MAX_CENTRES - 1:
                break  # settled, or not within MAX_CENTRES (the result says so)
            lin = LinearResponse.about(model, v["theta"], names, reuse=lin)
            start = v
        return res, v, lin, direct, checks

    def result(proportional, lin):
        res, v, lin, direct, checks = run(proportional, lin)
        theta, g_fit, d_fit, gains = v["theta"], v["g"], v["d"], v["gains"]
        amps, peak, tables = lin.at(data, theta)
        lr = prep.log_residuals(g_fit, theta["xi1"], d_fit, amps, gains=gains)
        out = _to_result(data, res, d_fit, proportional, False, True, (2 if names else 0) + prep.n_gains,
                         fit.identifiability["regimes"], log_residuals=lr, model_name=label)
        kappa = math.exp(theta["log_kappa"]) if elastic else None
        out.name += (" (exact stick-slip master curve, full shape)" if not elastic
                     else f" (exact stick-slip master curve, full shape, elastic contact kappa_contact = {kappa:.3g})")
        out.model = ("exact stick-slip steady states (event-driven simulator"
                     + (", rigid Coulomb contact" if not elastic else
                        ", elastic contact kt / k1 = kappa_contact in series with the slider")
                     + "): peak over frequency for peak-tracked sweeps, the fixed-frequency branch for the others; "
                     "shape (xi1, c, Omega1) fitted with the friction scales through the response linear in it "
                     "about the fitted shape" + ("; kappa_contact from the contact's profile likelihood"
                                                  if elastic else "") + "; log residuals")
        _add_plateau(out, lin, data, theta, (contact or {}).get("a1_kappa_stderr"))
        _add_shape_notes(out, elastic, held=not names)
        out.extra["full_shape"] = {
            "parameters": names, "steps": {n: step_of(n, lin.centre.theta) for n in names},
            "step_rule": {n: STEPS[n] for n in names},
            "check_max_log_error": checks[-1], "check_tol": CHECK_TOL, "centres": len(checks),
            "checks": checks, "tables_solved": len(model.solved),
            "note": "the linear response's largest |log A| difference from the simulator solved at the fitted "
                    "shape, over the data's drives"}
        if checks[-1] > CHECK_TOL:
            out.warnings.append(f"the full-shape exact fit did not settle: at the fitted shape the linear response "
                                f"differs from the simulator by {checks[-1]:.2g} in log A (tolerance {CHECK_TOL:g}) "
                                f"after {len(checks)} centres")
        ok = np.isfinite(direct.master_la)
        out.extra["exact_curve"] = {"q": np.exp(direct.log_q[ok]).tolist(),
                                    "amplitude": np.exp(direct.master_la[ok]).tolist(),
                                    "omega": direct.master_omega[ok].tolist()}
        eps_, p, xi1, xi2 = direct.shape
        out.extra["shape"] = {"eps": eps_, "p": p, "xi1": xi1, "xi2": xi2, "kappa_contact": kappa}
        if elastic:
            from benchfit.model import elastic as elastic_model

            out.extra["slip_onset_q"] = elastic_model.slip_onset(*direct.shape, kappa)["q1"]
        out.extra["frequency_sweeps"] = _frequency_sweep_curves(data, g_fit, d_fit, amps, gains)
        bad, n_direct = exact_sweeps.account_points(data, tables, direct.shape, g_fit, d_fit, kappa)
        out.extra["unconverged_points"] = bad
        out.extra["points_solved_directly"] = n_direct
        if bad:
            out.warnings.append(f"{len(bad)} model value(s) could not be trusted at the fitted parameters "
                                f"(fit.json unconverged_points), e.g. {bad[0]['table']} line {bad[0]['line']}: "
                                f"{bad[0]['reason']}")
        for lab in exact_sweeps.outside_grid(data, tables, g_fit, d_fit):
            out.warnings.append(f"{lab}: the fitted drive left the tabulated exact response (extrapolated); "
                                f"the analytic start was far off")
        return out, lin

    exact_free, lin = result(False, lin0)
    exact_prop = result(True, lin)[0] if fit.proportional is not None else None
    comparison = _compare(exact_free, exact_prop, data, "exact") if exact_prop is not None else {}
    ident = dict(fit.identifiability)
    ident["model"] = ("exact: every parameter refitted against the simulated steady states (the shape through the "
                      "response linear about the fitted shape); the analytic fit is kept as 'analytic_free' for "
                      "comparison" + ("; it reads fixed-frequency drive sweeps as if peak-tracked and leaves out "
                                      "frequency sweeps, so it serves only as the start" if data.needs_exact else ""))
    out = DamperFit(free=exact_free, proportional=exact_prop, a1_free=fit.a1_free, identifiability=ident,
                    weights_g=fit.weights_g, comparison=comparison)
    out.comparison["analytic_free"] = fit.free.to_dict()
    return out


def _add_plateau(out, lin, data, theta, kappa_stderr=None):
    """A1, the exact plateau: the response at the centre of the damping-effective range, with its gradient in
    the shape parameters (a derived parameter the projection samples through it) and its standard error; with
    an elastic contact, ``kappa_stderr`` (the plateau's error from kappa's interval) is added independently."""

    def a1_of(th):
        return float(lin.peak_amplitude(th)(np.array([plateau_q(th)]))[0])

    a1 = a1_of(theta)
    grad = {}
    for n in lin.names:
        h = 1e-4 * abs(step_of(n, theta))
        grad[n] = (a1_of({**theta, n: theta[n] + h}) - a1_of({**theta, n: theta[n] - h})) / (2 * h)
    names = out.extra.get("var_names") or []
    cov = out.extra.get("covar")
    stderr = None
    if cov is not None:
        j = np.array([grad.get(n, 0.0) for n in names])
        stderr = float(math.sqrt(max(j @ np.asarray(cov) @ j, 0.0) + (kappa_stderr or 0.0) ** 2))
    q_mid = plateau_q(theta)
    sampled = bool(lin.names) or kappa_stderr is not None
    out.params["a1"] = Parameter(a1, stderr if sampled else None, fixed=not sampled,
                                 note=f"exact plateau: the response at q = {q_mid:.3g}, the geometric centre of the "
                                      "damping-effective range (q1, q3); derived from the shape parameters")
    out.extra.setdefault("derived", {})["a1"] = {"gradient": grad, "independent_stderr": kappa_stderr}


def _add_shape_notes(out, elastic, held=False):
    import dataclasses

    for n in ("xi1", "c", "omega1"):
        note = "held at the start's value" if held else "fitted against the exact model"
        if elastic:
            note += ("; with the elastic contact Omega1 is its stuck common mode and p, xi2 follow from it and the "
                     "stuck peak")
        out.params[n] = dataclasses.replace(out.params[n], note=note)
    if elastic and "log_kappa" in out.params:
        lk = out.params.pop("log_kappa")
        out.params["kappa_contact"] = Parameter(math.exp(lk.value), None, fixed=True,
                                                note="kt / k1, held at the contact profile's minimum (its interval "
                                                     "is fit.json's kappa_contact)")
