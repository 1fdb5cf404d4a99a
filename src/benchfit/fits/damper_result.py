"""A damper fit's result (:class:`DamperFit`: both parametrisations and what they mean), built from lmfit's, and the
comparison of the free and the proportional fits."""

import math
from dataclasses import dataclass, field

import numpy as np

from benchfit.fitresult import FitResult, Parameter, from_lmfit
from benchfit.fits import gate
from benchfit.fits.damper_model import _regime_of_points, model_a1
from benchfit.fits.outliers import _flag_outliers, _repeats
from benchfit.fits.residuals import _a1_stderr, _analytic_log_residuals, _at_bounds, _runs_z


@dataclass
class DamperFit:
    """Both fits (free D_w per weight, and D_w proportional to the weight) and what they mean."""

    free: FitResult
    proportional: FitResult | None
    a1_free: bool
    identifiability: dict
    weights_g: list
    comparison: dict = field(default_factory=dict)
    #: the determination gate (:mod:`benchfit.fits.gate`): what the data determine, check by check
    gate: dict = field(default_factory=dict)
    #: which contact the fit assumes and why (:mod:`benchfit.fits.contact`): ``contact``, ``kappa_contact``,
    #: ``model_comparison`` (fit.json's keys) and ``models`` (each contact's friction scale and plateau)
    contact: dict = field(default_factory=dict)

    @property
    def determined(self):
        """The optimiser converged and the fit passed every check of the determination gate."""
        return bool(self.free.success) and bool(self.gate.get("determined", False))

    @property
    def params(self):
        """Name -> {"value", "stderr", "fixed"} of the free fit, with D_w per weight as ``d_w_<w>g_hz``."""
        out = {}
        for k, p in self.free.plain_params.items():
            if k.startswith("d_w") and k[3:].isdigit():
                k = f"d_w_{self.weights_g[int(k[3:])]:g}g_hz"
            out[k] = p
        return out

    def fit_report(self, min_correl=0.1):
        """lmfit-style text: the free fit, the determination gate check by check, and D_w per weight."""
        names = {f"d_w{i}": f"d_w_{w:g}g_hz" for i, w in enumerate(self.weights_g)}
        text = self.free.fit_report(min_correl, names=names)
        text = text.replace("    reduced chi-square =", "    reduced chi-square (data scaled by their own noise) =")
        gate_lines = ["[[Determination]]",
                      f"    determined by the data = {'yes' if self.determined else 'NO'}"]
        gate_lines += [f"    {'pass' if c['passed'] else 'FAIL'}  {c['check']}: {c['detail']}"
                       for c in self.gate.get("checks", [])]
        head, _, rest = text.partition("[[Variables]]")
        return head + "\n".join(gate_lines) + "\n[[Variables]]" + rest

    def __str__(self):
        return self.fit_report()

    def _repr_html_(self):
        import html

        return f"<pre>{html.escape(self.fit_report())}</pre>"

    def to_dict(self):
        return {"free": self.free.to_dict(),
                "proportional": self.proportional.to_dict() if self.proportional else None,
                "a1_free": self.a1_free, "identifiability": self.identifiability,
                "weights_g": self.weights_g, "comparison": self.comparison, "gate": self.gate,
                "contact": self.contact}

    @classmethod
    def from_dict(cls, d):
        return cls(free=FitResult.from_dict(d["free"]),
                   proportional=FitResult.from_dict(d["proportional"]) if d["proportional"] else None,
                   a1_free=d["a1_free"], identifiability=d["identifiability"], weights_g=d["weights_g"],
                   comparison=d.get("comparison", {}), gate=d.get("gate", {}), contact=d.get("contact", {}))


def _to_result(data, res, d_fit, proportional, a1_free, omega1_vary, n_prior, regimes, log_residuals=None,
               model_name="analytic"):
    notes = {}
    if not omega1_vary:
        notes["omega1"] = "fixed from the configuration (eps, p)"
    if not a1_free:
        notes["a1"] = "tied to the model (Eq. 5)"
    name = "damper fit, D_w proportional to weight" if proportional else "damper fit, free D_w per weight"
    fit = from_lmfit(name, "analytic maximum response, 1D (Eqs. 4, 5, 9, 10); log residuals", res, notes=notes)
    pp = res.params
    if not a1_free:
        a1 = float(model_a1(pp["omega1"].value, pp["c"].value))
        fit.params["a1"] = Parameter(a1, _a1_stderr(res), fixed=False, note="derived from Omega1 and c (Eq. 5)")
    names = [n for n in res.var_names]
    cov = res.covar if res.covar is not None else None
    fit.extra["var_names"] = names
    fit.extra["covar"] = cov.tolist() if cov is not None else None
    fit.extra["d_w_hz"] = [float(x) for x in d_fit]
    fit.extra["proportional"] = proportional
    fit.extra["n_prior_terms"] = n_prior
    fit.extra["at_bounds"] = _at_bounds(res)
    fit.extra["log_residuals"] = (log_residuals if log_residuals is not None
                                  else _analytic_log_residuals(data, pp, d_fit, a1_free))
    _flag_outliers(data, fit, res)
    a1_cls = pp["a1"].value if a1_free else float(model_a1(pp["omega1"].value, pp["c"].value))
    fit.extra["regime_of_point"] = _regime_of_points(data, pp["g"].value, d_fit, pp["xi1"].value, pp["c"].value,
                                                     pp["omega1"].value, a1_cls)
    noise = getattr(res, "benchfit_noise", None)
    if noise is not None:
        fit.extra["data_noise_scale"] = noise
        weighted = data.off_detuning_err_hz is not None and all(w.detuning_err_hz is not None for w in data.weights)
        fit.extra["data_noise_meaning"] = ("Birge ratio of the given per-point uncertainties" if weighted
                                           else "rms of the log-detuning residuals (relative noise)")
        if weighted and noise > 2.0:
            fit.warnings.append(f"residuals are {noise:.1f} times the given uncertainties: errors underestimated "
                                f"or model misfit")
    resid = np.asarray(res.residual[:-n_prior]) if n_prior else np.asarray(res.residual)
    fit.residuals = [float(r) for r in resid]
    fit.n_used = int(resid.size)
    # the runs test reads residuals in order of the drive within each sweep, whatever the file's row order
    # (frequency sweeps in frequency, every sweep of a weight on its own)
    keys = [(np.asarray(data.off_drive_v, float), np.zeros(np.asarray(data.off_drive_v).size, int))]
    for w in data.weights:
        x = np.asarray(w.drive_v, float).copy()
        fp = w.kinds() == "frequency"
        if fp.any():
            x[fp] = np.asarray(w.omega, float)[fp]
        keys.append((x, w.sweep_of_point()))
    starts = np.cumsum([0] + [k[0].size for k in keys[:-1]])
    order = np.concatenate([s0 + np.lexsort((x, sw)) for s0, (x, sw) in zip(starts, keys, strict=True)])
    z = _runs_z(resid[order]) if order.size == resid.size else _runs_z(resid)
    fit.extra["runs_z"] = z
    if z < -3:
        fit.warnings.append(f"residual structure beyond the noise (runs test z = {z:.1f}): the {model_name} "
                            f"model misses a systematic shape")
    if not res.success:
        fit.warnings.append(f"the fit did not converge: {res.message}")
    fit.extra["repeats"] = _repeats(data, fit)
    return fit


def _compare(free: FitResult, prop: FitResult, data, kind="analytic"):
    """Is the plateau proportional to the weight (Fig. 12)? Both fits' chi-square against the determination
    gate's noise model (the chain's noise and the ``kind`` model's form allowance,
    :func:`benchfit.fits.gate.noise_model_chisqr`, the free fit's outliers left out of both) and their AIC
    (chi-square + 2 k, the noise known): proportional is consistent unless the free fit's AIC is lower by more
    than 2. Judged against the fits' own scatter instead, the few-tenths-of-a-percent systematics of an exact
    model read as significant on precise data (a proportional truth was called "not proportional")."""
    k_f, k_p = free.nvarys, prop.nvarys
    mask = free.extra.get("outlier_mask")
    got_f, got_p = gate.noise_model_chisqr(data, free, kind, mask), gate.noise_model_chisqr(data, prop, kind, mask)
    ratios = [d / (w.weight_g * 1e-3) for d, w in zip(free.extra["d_w_hz"], data.weights, strict=True)]
    spread = float(np.std(ratios) / np.mean(ratios))
    out = {"chisqr_free": free.chisqr, "chisqr_proportional": prop.chisqr,
           "d_per_kg_by_weight": ratios, "d_per_kg_spread_rel": spread}
    if got_f is not None and got_p is not None:
        chi_f, chi_p = got_f[0], got_p[0]
        aic_f, aic_p = chi_f + 2 * k_f, chi_p + 2 * k_p
        out.update({"chisqr_free_noise_model": chi_f, "chisqr_proportional_noise_model": chi_p,
                    "noise_model": f"chain noise and the {kind} model's {100 * gate.SIGMA_MODEL[kind]:g} % form "
                                   "allowance (the determination gate's)"})
    else:  # no log residuals: the fits' own chi-square (scatter-scaled)
        n = free.n_used
        aic_f = n * math.log(free.chisqr / n) + 2 * k_f
        aic_p = n * math.log(prop.chisqr / n) + 2 * k_p
    out.update({"aic_free": aic_f, "aic_proportional": aic_p,
                "verdict": ("consistent with proportional to the weight" if aic_p <= aic_f + 2 else
                            "not proportional to the weight (the free fit is clearly better)")})
    return out


def _comparison_row(fit: FitResult, contact, model):
    n = max(int(fit.n_used or 0), 1)
    chi2 = float(fit.chisqr)
    return {"contact": contact, "model": model, "chi2": chi2, "n_params": int(fit.nvarys),
            "aic": chi2 + 2 * fit.nvarys, "bic": chi2 + fit.nvarys * math.log(n), "kappa_contact": None}


def _d_per_kg(dfit: DamperFit):
    if dfit.proportional is not None:
        return dfit.proportional.value("d_per_kg")
    return dfit.free.extra["d_w_hz"][0] / (dfit.weights_g[0] * 1e-3)
