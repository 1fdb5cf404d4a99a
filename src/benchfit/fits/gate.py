"""The determination gate: a damper fit is called converged only when the data determine it.

An optimiser that stops is not a fit that means something: least squares "converges" on
lognormal noise or on constant readings as readily as on a damper curve, and the global fit
scales its data residuals by their own rms, so its reduced chi-square is ~1 by construction.
The gate therefore judges the fit against an *independent* noise model and against what the
model claims about the data. Every check is recorded, passed or not, with the numbers:

- ``damper_off_linear``: the damper-off drive sweep is a linear response (power-law exponent
  within 0.1 of 1, scatter below 20 %): it sets the gain g and the chain's noise.
- ``goodness_of_fit``: the reduced chi-square of the log residuals against the noise model
  sigma_i^2 = sigma_chain,i^2 + sigma_model^2 is at most 4 (residuals at most twice the noise
  model), overall and for every weight. sigma_chain is the per-point relative error when the
  tables give one, else the rms scatter of the damper-off drive sweep about its line (the same
  chain, the same DSA); sigma_model is the model-form allowance, 5 % for the analytic model (its
  flat plateau misses the partial-slip ramp, Sec. IV) and 1 % for the exact simulator.
- ``covariance``: the covariance exists, is finite with positive variances, and no two free
  parameters are correlated beyond |r| = 0.9995 (a singular direction is not a determination).
- ``within_bounds``: no free parameter ended at a bound of the fit.
- ``branches_present``: each regime the fit assigns points to is in the data: the points it
  calls stick grow like the drive (log-log slope within 0.25 + 3 se of 1, Eq. 4), the points it
  calls plateau stay flat (slope below 0.5, Eq. 9).
- ``repeats_agree``: each repeated drive sweep, with its fitted gain factor, follows the weight's
  shared curve (reduced chi-square at most 4 on its own points).
- ``finite``: every reported value and standard error is finite.
- ``model_values`` (exact fits): every model value at the fitted parameters is accounted for; a value read
  from a tabulated sweep where the interpolation's error estimate is large, or next to a level the simulator
  did not converge at, is solved directly, and those that still cannot be trusted are listed (``fit.json``
  ``unconverged_points``); more than MAX_UNCONVERGED fail the gate.
- ``outliers``: points beyond 4 sigma of the data's own robust noise are listed (``fit.json``
  ``outliers``) and left out of the checks above; more than 10 % of a sweep is not a glitch.

A weight whose sweep never leaves the stick branch does not fail the gate: its friction scale is
reported as a lower bound (a warning), which is what such a sweep determines.
"""

import math

import numpy as np

#: model-form allowance in relative detuning per model (see the module docstring)
SIGMA_MODEL = {"analytic": 0.05, "exact": 0.01}
REDCHI_MAX = 4.0
CORRELATION_MAX = 0.9995
OFF_EXPONENT_TOL = 0.1
OFF_SCATTER_MAX = 0.2
STICK_SLOPE_TOL = 0.25
PLATEAU_SLOPE_MAX = 0.5
MAX_OUTLIER_SHARE = 0.1
#: model values that could not be trusted (fit.json unconverged_points) the gate lets pass
MAX_UNCONVERGED = 3


def _check(name, passed, detail, weight_g=None):
    out = {"check": name, "passed": bool(passed), "detail": detail}
    if weight_g is not None:
        out["weight_g"] = weight_g
    return out


def _slope(lx, ly):
    """Least-squares slope of ly on lx and its standard error."""
    n = lx.size
    sxx = float(np.sum((lx - lx.mean()) ** 2))
    if n < 3 or sxx <= 0:
        return None, None
    b = float(np.sum((lx - lx.mean()) * (ly - ly.mean())) / sxx)
    r = ly - ly.mean() - b * (lx - lx.mean())
    s2 = float(np.sum(r**2) / (n - 2))
    return b, math.sqrt(s2 / sxx)


def _kept_points(data, mask):
    """Boolean arrays, off sweep and each weight: the points that are not listed outliers."""
    if not mask:
        return (np.ones(np.asarray(data.off_drive_v).size, bool),
                [np.ones(np.asarray(w.drive_v).size, bool) for w in data.weights])
    return ~np.asarray(mask["off"], bool), [~np.asarray(m, bool) for m in mask["weights"]]


def _peak_tracked(w):
    """The points of a weight's peak-tracked drive sweeps."""
    return np.asarray(w.kinds() == "peak", bool)


def chain_noise(data):
    """The per-point relative noise of the chain, for the off sweep and each weight.

    Per-point errors where the tables give them; otherwise the damper-off drive sweep's rms
    scatter about its line (``data.chain_rel_noise``), floored at 0.1 %.
    """
    base = max(data.chain_rel_noise or 0.0, 1e-3)

    def per_point(err, y):
        if err is None:
            return np.full(np.asarray(y).size, base)
        return np.maximum(np.asarray(err, float) / np.asarray(y, float), 1e-9)

    return (per_point(data.off_detuning_err_hz, data.off_detuning_hz),
            [per_point(w.detuning_err_hz, w.detuning_hz) for w in data.weights])


def noise_model_chisqr(data, fit, kind, outlier_mask=None):
    """(chi-square, points) of ``fit``'s log residuals against the gate's noise model (the chain's noise and
    the ``kind`` model's form allowance, SIGMA_MODEL), leaving out the listed outliers (``outlier_mask``, by
    default the fit's own); None when the fit has no log residuals."""
    lr = fit.extra.get("log_residuals")
    if lr is None:
        return None
    sm = SIGMA_MODEL[kind]
    keep_off, keep_w = _kept_points(data, outlier_mask if outlier_mask is not None else fit.extra.get("outlier_mask"))
    s_off, s_w = chain_noise(data)
    parts = [((np.asarray(lr["off"]) ** 2) / (s_off**2 + sm**2))[keep_off]]
    parts += [((np.asarray(r) ** 2) / (s**2 + sm**2))[keep]
              for r, s, keep in zip(lr["weights"], s_w, keep_w, strict=True)]
    z2 = np.concatenate(parts)
    return float(np.sum(z2)), int(z2.size)


def evaluate(data, fit, regimes, kind):
    """Run every check on the free fit; return ``{"determined", "checks", "not_determined", ...}``.

    ``fit`` is the free-D_w :class:`~benchfit.fitresult.FitResult` with ``extra["log_residuals"]``
    (``{"off": [...], "weights": [[...], ...]}``, log model minus log data) and
    ``extra["at_bounds"]``; ``regimes`` the per-weight point counts at the fitted parameters with
    ``extra["regime_of_point"]`` giving each point's regime; ``kind`` "analytic" or "exact".
    """
    checks = []
    sm = SIGMA_MODEL[kind]

    # -- the damper-off drive sweep: the gain and the chain's noise
    lin = data.off_linearity or {}
    n_exp, s_exp = lin.get("exponent"), lin.get("exponent_stderr")
    scatter = data.chain_rel_noise
    if n_exp is not None:
        ok = abs(n_exp - 1.0) <= OFF_EXPONENT_TOL and (scatter is None or scatter <= OFF_SCATTER_MAX)
        checks.append(_check("damper_off_linear", ok,
                             f"damper-off drive sweep: exponent {n_exp:.3f}"
                             + (f" +/- {s_exp:.2g}" if s_exp is not None else "")
                             + (f", scatter {100 * scatter:.2g} %" if scatter is not None else "")
                             + ("" if ok else " (a linear oscillator has exponent 1: the gain g is not determined)")))

    # -- goodness of fit against the independent noise model
    lr = fit.extra.get("log_residuals")
    keep_off, keep_w = _kept_points(data, fit.extra.get("outlier_mask"))
    if lr is not None:
        s_off, s_w = chain_noise(data)
        z2_off = ((np.asarray(lr["off"]) ** 2) / (s_off**2 + sm**2))[keep_off]
        total, n_tot = float(np.sum(z2_off)), z2_off.size
        per_weight = []
        for w, r, s, keep in zip(data.weights, lr["weights"], s_w, keep_w, strict=True):
            z2 = ((np.asarray(r) ** 2) / (s**2 + sm**2))[keep]
            r = np.asarray(r)[keep]
            total += float(np.sum(z2))
            n_tot += z2.size
            rc = float(np.mean(z2))
            rms = float(np.sqrt(np.mean(np.asarray(r) ** 2)))
            per_weight.append((w.weight_g, rc, rms))
        dof = max(n_tot - fit.nvarys, 1)
        redchi = total / dof
        noise_text = (f"noise model: chain {100 * float(np.median(np.concatenate([s_off, *s_w]))):.2g} % "
                      f"({'per-point errors' if data.off_detuning_err_hz is not None else 'damper-off drive sweep'})"
                      f" and {100 * sm:g} % for the {kind} model's form")
        ok = math.isfinite(redchi) and redchi <= REDCHI_MAX
        n_out = len(fit.extra.get("outliers") or [])
        checks.append(_check("goodness_of_fit", ok,
                             f"reduced chi-square {redchi:.3g} against the {noise_text} (at most {REDCHI_MAX:g})"
                             + (f"; {n_out} listed outliers left out" if n_out else "")))
        shares = [(data.off_table, 1 - keep_off.mean(), None)]
        shares += [(w.table or f"{w.weight_g:g} g", 1 - k.mean(), w.weight_g)
                   for w, k in zip(data.weights, keep_w, strict=True)]
        worst_table, worst, worst_weight = max(shares, key=lambda t: t[1])
        ok = worst <= MAX_OUTLIER_SHARE
        checks.append(_check("outliers", ok,
                             f"{n_out} points beyond 4 sigma of the data's own noise: glitches, or where the model "
                             f"misses the data (listed in fit.json, kept in the data)"
                             + (f"; the most in {worst_table}: {100 * worst:.0f} %" if n_out else "")
                             + ("" if ok else f" (more than {100 * MAX_OUTLIER_SHARE:.0f} %: not glitches, the sweep "
                                              "does not follow the model)"),
                             weight_g=None if ok else worst_weight))
        for wg, rc, rms in per_weight:
            okw = math.isfinite(rc) and rc <= REDCHI_MAX
            checks.append(_check("goodness_of_fit", okw,
                                 f"{wg:g} g sweep: reduced chi-square {rc:.3g}, residual rms {100 * rms:.3g} %"
                                 + ("" if okw else " (the sweep does not follow the damper model)"), weight_g=wg))

    # -- repeats: with its gain factor, each repeat follows the same curve as the weight's other sweeps
    if lr is not None:
        for w, r, s, keep in zip(data.weights, lr["weights"], s_w, keep_w, strict=True):
            of_point = w.sweep_of_point()
            for s_idx, info in enumerate(w.sweep_list()):
                if info.gain is None:
                    continue
                sel = (of_point == s_idx) & keep
                z2 = (np.asarray(r)[sel] ** 2) / (s[sel] ** 2 + sm**2)
                rc = float(np.mean(z2)) if z2.size else math.nan
                bias = float(np.mean(np.asarray(r)[sel])) if z2.size else math.nan
                ok = math.isfinite(rc) and rc <= REDCHI_MAX
                checks.append(_check("repeats_agree", ok,
                                     f"{w.weight_g:g} g repeat {info.table}: with its gain factor, reduced "
                                     f"chi-square {rc:.3g} about the weight's shared curve, mean residual "
                                     f"{100 * bias:+.2g} %" + ("" if ok else " (the repeat does not follow the same "
                                                               "curve: the damper changed between the sweeps?)"),
                                     weight_g=w.weight_g))

    # -- covariance
    cov = fit.extra.get("covar")
    names = fit.extra.get("var_names") or []
    if cov is None:
        checks.append(_check("covariance", False, "no covariance: the parameters' uncertainties could not be "
                                                  "estimated (singular problem)"))
    else:
        c = np.asarray(cov, dtype=float)
        diag = np.diag(c) if c.ndim == 2 else np.array([])
        if c.ndim != 2 or not np.all(np.isfinite(c)) or np.any(diag <= 0):
            checks.append(_check("covariance", False, "the covariance is not finite and positive"))
        else:
            corr = c / np.sqrt(np.outer(diag, diag))
            np.fill_diagonal(corr, 0.0)
            # the upper triangle only: the covariance is symmetric to rounding, and (i, j) against (j, i) must not
            # depend on the last bit
            corr = np.triu(corr)
            i, j = np.unravel_index(int(np.argmax(np.abs(corr))), corr.shape)
            worst = float(abs(corr[i, j])) if corr.size else 0.0
            ok = worst <= CORRELATION_MAX
            pair = f"{names[i]}|{names[j]}" if names and corr.size else ""
            checks.append(_check("covariance", ok, f"largest correlation {worst:.5f} ({pair})"
                                 + ("" if ok else ": a degenerate direction, these parameters are not separately "
                                                  "determined")))

    # -- bounds
    at = fit.extra.get("at_bounds") or []
    checks.append(_check("within_bounds", not at,
                         "no free parameter at a bound" if not at else
                         "at a bound of the fit: " + ", ".join(at) + " (the data push it out of the physical range)"))

    # -- branches the model claims are in the data
    regime_of_point = fit.extra.get("regime_of_point")
    if regime_of_point is not None:
        for w, reg, keep in zip(data.weights, regime_of_point, keep_w, strict=True):
            keep = keep & _peak_tracked(w)  # the branches are those of the peak response (Eqs. 4, 9)
            v = np.asarray(w.drive_v, float)[keep]
            y = np.asarray(w.detuning_hz, float)[keep]
            reg = np.asarray(reg)[keep]
            stick = reg == "stick"
            if stick.sum() >= 3 and v[stick].max() >= 1.5 * v[stick].min():
                b, se = _slope(np.log(v[stick]), np.log(y[stick]))
                if b is not None:
                    ok = abs(b - 1.0) <= STICK_SLOPE_TOL + 3 * se
                    checks.append(_check("branches_present", ok,
                                         f"{w.weight_g:g} g stick branch ({int(stick.sum())} points): log-log slope "
                                         f"{b:.3f} +/- {se:.2g}, expected 1 (Eq. 4)"
                                         + ("" if ok else ": the readings do not grow with the drive"),
                                         weight_g=w.weight_g))
            plat = reg == "plateau"
            if plat.sum() >= 3 and v[plat].max() >= 1.5 * v[plat].min():
                b, se = _slope(np.log(v[plat]), np.log(y[plat]))
                if b is not None:
                    ok = b <= PLATEAU_SLOPE_MAX
                    checks.append(_check("branches_present", ok,
                                         f"{w.weight_g:g} g plateau ({int(plat.sum())} points): log-log slope "
                                         f"{b:.3f} +/- {se:.2g}, expected about 0 (Eq. 9)"
                                         + ("" if ok else ": the readings keep rising, no plateau"),
                                         weight_g=w.weight_g))

    # -- finite values
    bad = [k for k, p in fit.params.items()
           if not math.isfinite(p.value) or (not p.fixed and p.stderr is not None and not math.isfinite(p.stderr))]
    missing = [k for k, p in fit.params.items() if not p.fixed and p.stderr is None]
    checks.append(_check("finite", not bad and not missing,
                         "every value and standard error finite" if not (bad or missing) else
                         "not finite: " + ", ".join(bad + [f"{k} (no standard error)" for k in missing])))

    # -- every model value accounted for (the exact fit's tabulated sweeps)
    unconverged = fit.extra.get("unconverged_points")
    if unconverged is not None:
        n = len(unconverged)
        checks.append(_check("model_values", n <= MAX_UNCONVERGED,
                             f"{fit.extra.get('points_solved_directly', 0)} point(s) solved directly; "
                             + ("every model value accounted for" if n == 0 else
                                f"{n} could not be trusted (fit.json unconverged_points; at most "
                                f"{MAX_UNCONVERGED} allowed)")))

    failed = [c for c in checks if not c["passed"]]
    return {
        "determined": not failed,
        "checks": checks,
        "not_determined": [c["detail"] for c in failed],
        "sigma_model": sm,
        "redchi_max": REDCHI_MAX,
        "method": "log residuals against sigma_chain (per-point errors, or the damper-off drive sweep's scatter) "
                  "and a model-form allowance; see benchfit.fits.gate",
    }
