"""Which contact the damper has: the rigid slider of the paper, or an elastic (Jenkins) one, from the data.

A contact of tangential stiffness kt in series with the slider (kappa_contact = kt / k1) lets the amplitude
climb faster in partial slip than the rigid model allows (paper Sec. IV, Fig. 11). There is no closed-form
plateau for it: the model is the exact master curve A(q; kappa) (:mod:`benchfit.simulate.jenkins`), simulated
at every contact u = 1 / kappa the fit evaluates (u = 0 is the rigid contact; :class:`Curves`).

At every u the curves are solved at the rigid exact fit's stuck common mode (the elastic lower mode, not
sqrt((1 + p)/(1 + eps))): p follows from it (:func:`benchfit.model.elastic.p_for_common_mode`), and xi2 from
the stuck peak's height, with the rigid fit's xi1. The smooth shape (omega_c, xi1, c) is refitted at every u
through its slopes (:class:`Slopes`, forward differences taken at the rigid contact and at the best contact of
a first pass with the shape held), with the ringdown's prior on xi1 and the common mode's on omega_c.

The fit: at each u, g, D_w per weight, the repeats' gains and the smooth shape by least squares on the
peak-tracked points (and the damper-off sweep) with the campaign's loss; u minimises that profile chi-square,
a profile likelihood in kappa with every other parameter refitted. The rigid model is the
profile at u = 0, so the two are nested and compared by chi-square, AIC, BIC and the likelihood ratio (the
boundary case: half a chi-square with one degree of freedom). The comparison and kappa's interval count
chi-square in the larger of the richer fit's own residual scale and the determination gate's noise model (the
chain's noise and the exact model's 1 % form allowance). kappa's interval is where the profile rises by 3.84,
widened to a smooth curve through its basin and joined by every other basin as low (the profile is rough:
:mod:`benchfit.fits.contact_profile`); where it does not rise that much towards the rigid contact, the data
cannot tell the contact from rigid and only a lower bound (the one-sided 95 % point, a rise of 2.71) is given.
"""

import dataclasses
import math

import lmfit
import numpy as np
from scipy.stats import chi2 as chi2_dist

from benchfit.errors import ComputationError
from benchfit.fits.contact_curves import SMOOTH, U_GRID, Curves, Slopes
from benchfit.fits.contact_profile import _kappa_interval, _minimum
from benchfit.fits.damper_data import DamperData, points_where
from benchfit.fits.damper_model import plateau_q
from benchfit.fits.residuals import _minimize, _noise_scale, _Prepared, robust
from benchfit.fits.shape_response import TRUST_STEPS

#: the likelihood ratio's p value below which the elastic contact is preferred (and BIC must agree)
LR_P_MAX = 0.01


def peak_view(data: DamperData):
    """The peak-tracked points only (what the contact comparison's master curves model)."""
    return points_where(data, lambda kinds: kinds == "peak", drop_empty=True)


@dataclasses.dataclass
class ContactFit:
    """One contact model fitted: its parameters, chi-square (in the common noise units) and size."""

    contact: str
    u: float
    g: float
    d_w: list
    gains: list
    n_params: int
    n_points: int
    xi1: float
    result: object = None
    chi2: float = math.nan  # at the common noise level (set by the comparison)
    theta: dict | None = None  # the smooth shape (omega1, xi1, c) when refitted
    slopes: object = None

    @property
    def kappa(self):
        return math.inf if self.u <= 0 else 1.0 / self.u


def _amplitude(curves, u, slopes, theta):
    """A(q) at the contact u and the smooth shape theta (the reference shape when ``slopes`` is None)."""
    row = curves.row(u)
    if slopes is None:
        return lambda q: np.exp(row(np.log(q)))
    return lambda q: np.exp(row(np.log(q)) + slopes.offset(np.log(q), theta))


def fit_amplitude(curves, fit: "ContactFit"):
    """A(q) of a contact fit: its contact's curve at its fitted smooth shape."""
    return _amplitude(curves, fit.u, fit.slopes, fit.theta)


def _shape_priors(data, theta):
    om_prior = data.omega1 or data.omega1_config
    return np.array([(theta["xi1"] - data.xi1.value) / data.xi1.stderr,
                     (theta["omega1"] - om_prior.value) / om_prior.stderr])


def _fit(prep, curves, data, start, u, slopes=None):
    """g, D_w per weight and the repeats' gains at the contact u (least squares, the campaign's loss); with
    ``slopes`` the smooth shape (omega_c, xi1, c) too, with the ringdown's and the common mode's priors."""

    pp = lmfit.Parameters()
    pp.add("g", value=start["g"], min=start["g"] / 10, max=start["g"] * 10)
    for k, dw in enumerate(start["d_w"]):
        pp.add(f"d{k}", value=dw, min=dw / 10, max=dw * 10)
    prep.add_gains(pp, start.get("gains"))
    if slopes is not None:
        th0 = start.get("theta") or slopes.ref
        for n in SMOOTH:
            h = abs(slopes.steps[n]) * TRUST_STEPS
            lo, hi = slopes.ref[n] - h, slopes.ref[n] + h
            pp.add(n, value=min(max(th0[n], lo), hi), min=max(lo, 1e-9), max=hi)

    def theta_of(par):
        return {n: par[n].value for n in SMOOTH} if slopes is not None else None

    def residual(par):
        d_w = [par[f"d{k}"].value for k in range(len(start["d_w"]))]
        theta = theta_of(par)
        xi1 = theta["xi1"] if theta else start["xi1"]
        parts = prep.data_residual(par["g"].value, xi1, d_w, _amplitude(curves, u, slopes, theta),
                                   gains=prep.gains(par))
        parts = [robust(r, data.loss) for r in parts]
        if prep.n_gains:
            parts.append(prep.gain_priors(par, data.gain_prior_rel))
        if theta:
            parts.append(_shape_priors(data, theta))
        return np.concatenate(parts)

    res = _minimize(residual, pp)
    d_w = [res.params[f"d{k}"].value for k in range(len(start["d_w"]))]
    theta = theta_of(res.params)
    n = int(sum(c[0].size for c in prep.curves) + prep.off_v.size)
    return ContactFit(contact="rigid" if u == 0.0 else "elastic", u=float(u), g=res.params["g"].value, d_w=d_w,
                      gains=list(prep.gains(res.params)), n_params=res.nvarys + (0 if u == 0.0 else 1), n_points=n,
                      xi1=theta["xi1"] if theta else start["xi1"], result=res, theta=theta, slopes=slopes)


class _Profile:
    """chi-square against u, each point the fit at that contact (fits, curves and costs kept); ``noise`` is the
    common noise level the costs are in. With ``slopes`` ({u_ref: Slopes}) the smooth shape is refitted at every
    contact, through the slopes of the nearest reference contact."""

    def __init__(self, prep, curves, data, start, noise, slopes=None):
        self.prep, self.curves, self.data, self.start, self.noise = prep, curves, data, start, noise
        self.slopes = slopes or {}
        self.fits = {}
        self._costs = {}

    def fit(self, u):
        """The fit at the contact u: started from the nearest contact solved on each side (warm starts; the
        configured start when there is none), the lower chi-square kept, so that a profile point is the minimum
        over the other parameters and not the end of one descent."""
        u = float(min(max(u, 0.0), U_GRID[-1]))
        key = round(u, 10)
        if key not in self.fits:
            sl = self.slopes[min(self.slopes, key=lambda r: abs(r - u))] if self.slopes else None
            below = [k for k in self.fits if k < key]
            above = [k for k in self.fits if k > key]
            near = ([max(below)] if below else []) + ([min(above)] if above else [])
            starts = [self._start_of(self.fits[k]) for k in near] or [self.start]
            fits = [_fit(self.prep, self.curves, self.data, st, u, sl) for st in starts]
            self.fits[key] = fits[0] if len(fits) == 1 else min(
                fits, key=lambda f: _chi2(self.prep, self.curves, self.data, f, self.noise))
        return self.fits[key]

    def _start_of(self, f):
        return {**self.start, "g": f.g, "d_w": list(f.d_w), "gains": list(f.gains) if self.prep.n_gains else None,
                "theta": f.theta or self.start.get("theta")}

    def chi2(self, u):
        f = self.fit(u)
        key = (f.u, self.noise)
        if key not in self._costs:
            self._costs[key] = _chi2(self.prep, self.curves, self.data, f, self.noise)
        return self._costs[key]

    def table(self):
        return sorted((u, self.chi2(u)) for u in self.fits)


def fit_contact(data: DamperData, exact_fit, workers=None, contact="auto"):
    """Fit the rigid and (for ``auto`` and ``elastic``) the elastic contact; return the ``contact``,
    ``kappa_contact`` and ``model_comparison`` entries of fit.json and the per-model fits.

    ``exact_fit`` is the rigid exact :class:`~benchfit.fits.damper.DamperData` fit's ``free`` result (its
    g, D_w, xi1, c, Omega1 are the start and the shape). The elastic contact's u = 1 / kappa is found by
    minimising the profile chi-square (g, D_w, the gains and the smooth shape refitted at each u, every u
    simulated), first on U_GRID, then about the best grid points and on a scan about the minimum
    (:func:`_minimum`, :func:`_kappa_interval`); kappa's 95 % interval is where the profile rises by 3.84."""
    if contact not in ("rigid", "elastic", "auto"):
        raise ValueError(f"contact must be rigid, elastic or auto, got {contact!r}")
    view = peak_view(data)
    if not view.weights:
        raise ComputationError("the contact comparison needs peak-tracked drive sweeps; there are none")
    base = exact_fit
    eps = data.eps.value
    omega_c, c, xi1, g0 = base.value("omega1"), base.value("c"), base.value("xi1"), base.value("g")
    d_all = dict(zip([w.weight_g for w in data.weights], base.extra["d_w_hz"], strict=True))
    d0 = [d_all[w.weight_g] for w in view.weights]
    qs = np.concatenate([g0 * np.asarray(w.drive_v, float) / dw for w, dw in zip(view.weights, d0, strict=True)])
    curves = Curves(eps, omega_c, xi1, c, qs.min() / 3, qs.max() * 3, workers=workers)
    prep = _Prepared.of(view)
    start = {"g": g0, "d_w": d0, "xi1": xi1,
             "gains": [base.value(f"gain{j}") for j in range(view.n_gains)] if view.n_gains else None}
    if contact == "rigid":
        curves.prefetch([0.0, *Slopes(curves, 0.0).jobs()])
    else:
        curves.prefetch(U_GRID)
    held = _fit(prep, curves, view, start, 0.0)
    # where the shape's slopes are taken: the rigid contact, and (elastic, auto) the best contact of the coarse
    # grid with the shape held; every contact borrows the nearest one's
    refs = [0.0]
    if contact != "rigid":
        held_prof = _Profile(prep, curves, view, {**start, "g": held.g, "d_w": held.d_w},
                             _noise_scale(_raw(prep, curves, held), held.n_params, view.loss))
        held_prof.fits[0.0] = held
        best = min(U_GRID, key=held_prof.chi2)
        if best > 0:
            refs.append(best)
    slopes = {u: Slopes(curves, u) for u in refs}
    curves.prefetch([job for sl in slopes.values() for job in sl.jobs()])
    rigid = _fit(prep, curves, view, {**start, "g": held.g, "d_w": held.d_w}, 0.0, slopes[0.0])
    # chi-squares in the units of the rigid fit's own noise while searching; the comparison then uses the
    # richer model's
    prof = _Profile(prep, curves, view, {**start, "g": rigid.g, "d_w": rigid.d_w, "theta": rigid.theta},
                    _noise_scale(_raw(prep, curves, rigid), rigid.n_params, view.loss), slopes)
    prof.fits[0.0] = rigid
    fits = {"rigid": rigid}
    if contact != "rigid":
        fits["elastic"] = prof.fit(_minimum(prof, curves))
    richer = fits.get("elastic", rigid)
    prof.noise = max(_noise_scale(_raw(prep, curves, richer), richer.n_params, view.loss), _gate_noise(prep, view))
    comparison = []
    for name, f in fits.items():
        f.chi2 = prof.chi2(f.u)
        comparison.append({"contact": name, "model": "exact", "chi2": f.chi2, "n_params": f.n_params,
                           "aic": f.chi2 + 2 * f.n_params, "bic": f.chi2 + f.n_params * math.log(f.n_points),
                           "kappa_contact": None if math.isinf(f.kappa) else f.kappa})
    out = {"model_comparison": comparison, "fits": fits, "curves": curves, "noise": prof.noise}
    if contact == "rigid":
        out["contact"] = {"model": "rigid", "reason": "configured (fit.contact: rigid)"}
        out["kappa_contact"] = None
        return out
    kappa_param = _kappa_interval(prof, fits["elastic"])
    u_min = min(prof.table(), key=lambda t: t[1])[0]
    if u_min != fits["elastic"].u:  # the interval's scan found a lower point: the elastic fit is there
        fits["elastic"] = prof.fit(u_min)
        fits["elastic"].chi2 = prof.chi2(u_min)
        row = comparison[1]
        row.update(chi2=fits["elastic"].chi2, aic=fits["elastic"].chi2 + 2 * row["n_params"],
                   bic=fits["elastic"].chi2 + row["n_params"] * math.log(fits["elastic"].n_points),
                   kappa_contact=None if math.isinf(fits["elastic"].kappa) else fits["elastic"].kappa)
    el = fits["elastic"]
    out["profile"] = [{"kappa_contact": None if u == 0 else 1.0 / u, "u": u, "chi2": x} for u, x in prof.table()]
    out["curves_solved"] = curves.solved
    delta = rigid.chi2 - el.chi2
    p_lr = 0.5 * float(chi2_dist.sf(max(delta, 0.0), 1))
    bic_better = comparison[1]["bic"] < comparison[0]["bic"]
    out["likelihood_ratio"] = {"delta_chi2": delta, "p_value": p_lr}
    if contact == "elastic":
        choice, reason = "elastic", "configured (fit.contact: elastic)"
    elif p_lr < LR_P_MAX and bic_better:
        choice = "elastic"
        reason = (f"the elastic contact fits better: chi-square lower by {delta:.1f} for one parameter "
                  f"(likelihood ratio p = {p_lr:.2g}), BIC lower by {comparison[0]['bic'] - comparison[1]['bic']:.1f}")
    else:
        choice = "rigid"
        bound = kappa_param.get("lower_bound")
        reason = (f"the data cannot tell the contact from rigid (likelihood ratio p = {p_lr:.2g}"
                  f"{', BIC prefers rigid' if not bic_better else ''})"
                  + (f"; kappa_contact > {bound:.3g} at 95 %" if bound else ""))
    out["contact"] = {"model": choice, "reason": reason}
    out["kappa_contact"] = kappa_param if choice == "elastic" else None
    out["kappa_contact_elastic"] = kappa_param
    return out


def _gate_noise(prep, data):
    """The determination gate's noise model (the chain's noise and the exact model's form allowance,
    :func:`benchfit.fits.gate.chain_noise`, SIGMA_MODEL) as one scale in the units of ``prep``'s residuals (the
    log residuals over each point's relative error, where the tables give them): the rms over the points."""
    from benchfit.fits.gate import SIGMA_MODEL, chain_noise

    s_off, s_w = chain_noise(data)
    sm = SIGMA_MODEL["exact"]
    parts = [np.hypot(s_off, sm) / prep.off_s] + [np.hypot(s, sm) / c[2] for s, c in zip(s_w, prep.curves,
                                                                                           strict=True)]
    return float(np.sqrt(np.mean(np.concatenate(parts) ** 2)))


def _raw(prep, curves, f):
    """Data residuals of a fit at unit noise (before the robust transform)."""
    return np.concatenate(prep.data_residual(f.g, f.xi1, f.d_w, _amplitude(curves, f.u, f.slopes, f.theta),
                                             gains=np.array(f.gains)))


def _chi2(prep, curves, data, f, noise):
    """The fit's cost at the common noise level: squared (robust) residuals plus the gain and shape priors."""
    cost = float(np.sum(robust(_raw(prep, curves, f) / noise, data.loss) ** 2))
    if prep.n_gains:
        cost += float(np.sum(((np.array(f.gains) - 1.0) / data.gain_prior_rel) ** 2))
    if f.theta:
        cost += float(np.sum(_shape_priors(data, f.theta) ** 2))
    return cost


def summary(out):
    """The JSON part of :func:`fit_contact`'s result (fit.json's ``contact``, ``kappa_contact``,
    ``model_comparison``, with the likelihood ratio and kappa's profile)."""
    doc = {"contact": out["contact"], "kappa_contact": out.get("kappa_contact"),
           "model_comparison": out["model_comparison"], "noise_scale": out["noise"],
           "points": "peak-tracked drive sweeps and the damper-off sweep"}
    for key in ("likelihood_ratio", "profile", "kappa_contact_elastic"):
        if key in out:
            doc[key] = out[key]
    return doc


def plateau_centre(fit):
    """q at the geometric centre of the damping-effective range (q1, q3), as the exact fit reads the plateau."""
    return plateau_q({"xi1": fit.value("xi1"), "c": fit.value("c"), "omega1": fit.value("omega1")})


def plateau_stderr(out, rigid_fit):
    """The elastic plateau's standard error from kappa's 95 % profile interval (the spread of the plateau over the
    ends of every basin's interval, / (2 * 1.96)), or None when the interval does not close."""
    k = out.get("kappa_contact") or {}
    if not k.get("lo95"):
        return None
    curves = out["curves"]
    q = np.array([plateau_centre(rigid_fit)])
    spans = k.get("intervals") or [[k["lo95"], k.get("hi95")]]
    us = {1.0 / kk if kk else 0.0 for span in spans for kk in span}
    amps = [float(curves.amplitude(q, u)[0]) for u in sorted(us)]
    return (max(amps) - min(amps)) / (2 * 1.96)
