"""Which contact the damper has: the rigid slider of the paper, or an elastic (Jenkins) one, from the data.

A contact of tangential stiffness kt in series with the slider (kappa_contact = kt / k1) lets the amplitude
climb faster in partial slip than the rigid model allows (paper Sec. IV, Fig. 11). There is no closed-form
plateau for it: the model is the exact master curve A(q; kappa) (:mod:`benchfit.simulate.jenkins`), computed
on a grid of u = 1 / kappa (u = 0 is the rigid contact) and interpolated in (log q, u).

At every u the stuck common mode is held at the measured one (the elastic lower mode, not
sqrt((1 + p)/(1 + eps))): p follows from it (:func:`benchfit.model.elastic.p_for_common_mode`), xi1 and the
tube's damping c = xi2 sqrt(eps p) are the exact fit's.

The fit: g, D_w per weight, the repeats' gains and u, by least squares on the peak-tracked points (and the
damper-off sweep) with the campaign's loss; the rigid model is the same fit with u = 0, so the two are
nested and compared by chi-square, AIC, BIC and the likelihood ratio (the boundary case: half a chi-square
with one degree of freedom). kappa's interval is the profile likelihood's; where the profile does not rise
by 3.84 towards the rigid contact, the data cannot tell the contact from rigid and only a lower bound
(the one-sided 95 % point, a rise of 2.71) is given.
"""

import dataclasses
import math

import lmfit
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.stats import chi2 as chi2_dist

from benchfit.errors import ComputationError
from benchfit.fits.damper import DamperData, _minimize, _noise_scale, _Prepared, robust
from benchfit.model import elastic

#: kappa_contact values tabulated (u = 1 / kappa; infinity is the rigid contact)
KAPPA_GRID = (math.inf, 100.0, 50.0, 30.0, 20.0, 14.0, 10.0, 7.0, 5.0, 3.8, 3.0, 2.4, 1.9, 1.5, 1.2, 1.0)
#: the likelihood ratio's p value below which the elastic contact is preferred (and BIC must agree)
LR_P_MAX = 0.01
Q_LEVELS = 36
DENSE_Q, DENSE_U = 1441, 801


def peak_view(data: DamperData):
    """The peak-tracked points only (what the tabulated master curves model)."""
    weights = []
    for w in data.weights:
        keep = w.kinds() == "peak"
        if keep.all():
            weights.append(w)
            continue

        def sub(a, keep=keep):
            return None if a is None else np.asarray(a)[keep]

        weights.append(dataclasses.replace(
            w, drive_v=sub(w.drive_v), detuning_hz=sub(w.detuning_hz), detuning_err_hz=sub(w.detuning_err_hz),
            freq_hz=sub(w.freq_hz), lines=sub(w.lines), reading_v=sub(w.reading_v), sweep=sub(w.sweep_of_point()),
            omega=sub(w.omega)))
    return dataclasses.replace(data, weights=[w for w in weights if np.asarray(w.drive_v).size])


def shape_at(kappa, eps, omega_c, xi1, c):
    """(eps, p, xi1, xi2) of the contact kappa that keep what the stuck regime measured: the common mode at
    omega_c (p from it) and the stuck peak's height (xi2 from it; the rigid model's peak with damping c)."""
    from scipy.optimize import brentq

    p = elastic.p_for_common_mode(omega_c, eps, kappa)
    if p <= eps:
        raise ComputationError(f"kappa_contact {kappa:g}: the common mode {omega_c:.5g} needs p = {p:.4g} <= eps")
    p_rigid = elastic.p_for_common_mode(omega_c, eps, math.inf)
    xi2_rigid = min(max(c / math.sqrt(eps * p_rigid), 1e-9), 0.99)
    if math.isinf(kappa):
        return eps, p, xi1, xi2_rigid
    target = elastic.stuck_peak(eps, p_rigid, xi1, xi2_rigid, 1e12)[1]

    def gap(log_xi2):
        return math.log(elastic.stuck_peak(eps, p, xi1, math.exp(log_xi2), kappa)[1] / target)

    lo, hi = math.log(1e-6), math.log(0.9)
    if gap(lo) * gap(hi) > 0:
        raise ComputationError(f"kappa_contact {kappa:g}: no tube damping reproduces the stuck peak")
    return eps, p, xi1, math.exp(brentq(gap, lo, hi, xtol=1e-10))


class Surface:
    """log A(log q, u) from exact master curves on the KAPPA_GRID, cached on disk per shape."""

    def __init__(self, eps, omega_c, xi1, c, q_lo, q_hi, workers=None):
        from benchfit.simulate.cache import cached

        self.q = np.geomspace(q_lo, q_hi, Q_LEVELS)
        self.u = np.array([0.0 if math.isinf(k) else 1.0 / k for k in KAPPA_GRID])
        jobs = [(shape_at(k, eps, omega_c, xi1, c), None if math.isinf(k) else k) for k in KAPPA_GRID]
        keys = [{"shape": shape, "kappa": str(k), "q": self.q, "method": "track"}
                for (shape, _), k in zip(jobs, KAPPA_GRID, strict=True)]
        got = [_lookup(key) for key in keys]
        missing = [i for i, g in enumerate(got) if g is None]
        for i, curve in zip(missing, _solve_rows([(jobs[i][0], jobs[i][1], self.q) for i in missing], workers),
                            strict=True):
            got[i] = cached("master_curve_contact", keys[i], lambda curve=curve: curve)
        rows, omegas = [], []
        for kappa, g in zip(KAPPA_GRID, got, strict=True):
            amp = np.asarray(g["amplitude"], float)
            if not np.all(np.isfinite(amp)):
                bad = self.q[~np.isfinite(amp)]
                raise ComputationError(f"exact master curve at kappa_contact {kappa:g}: no converged peak at "
                                       f"q = {', '.join(f'{v:.3g}' for v in bad[:4])}")
            rows.append(np.log(amp))
            omegas.append(np.asarray(g["omega"], float))
        self.log_amp = np.array(rows)
        self.omega = np.array(omegas)
        # monotone cubic in log q along each curve (the slip onset is a kink a spline would ring at), then
        # monotone cubic across u, evaluated once on a dense grid that the fit reads bilinearly (the
        # interpolation error of the dense grid is below 1e-5 in log A)
        lq = np.log(self.q)
        self._lq = np.linspace(lq[0], lq[-1], DENSE_Q)
        order = np.argsort(self.u)
        along_q = np.array([PchipInterpolator(lq, r)(self._lq) for r in self.log_amp[order]])
        self._u = np.linspace(0.0, self.u.max(), DENSE_U)
        self._table = PchipInterpolator(self.u[order], along_q, axis=0)(self._u)

    def amplitude(self, q, u):
        """A at drives q (extrapolated flat outside the tabulated range) for the contact u = 1 / kappa."""
        lq = np.clip(np.log(np.asarray(q, float)), self._lq[0], self._lq[-1])
        x = float(np.clip(u, 0.0, self._u[-1])) / self._u[-1] * (self._u.size - 1)
        i = min(int(x), self._u.size - 2)
        f = x - i
        row = (1.0 - f) * self._table[i] + f * self._table[i + 1]
        return np.exp(np.interp(lq, self._lq, row))


class _Missing(Exception):
    pass


def _lookup(key):
    """A cached curve, or None."""
    from benchfit.simulate.cache import cached

    def missing():
        raise _Missing

    try:
        return cached("master_curve_contact", key, missing)
    except _Missing:
        return None


def _solve_row(job):
    """One tabulated contact: the peak over frequency tracked along q (:mod:`benchfit.simulate.tracking`, which
    searches where it cannot track; equal to the search within 6e-5 on these curves)."""
    from benchfit.simulate import master_curve

    shape, kappa, q = job
    curve = master_curve(*shape, q, method="track", kappa_contact=kappa)
    return {"amplitude": [r.amplitude if r.converged else math.nan for r in curve], "omega": [r.omega for r in curve]}


def _solve_rows(jobs, workers):
    """The missing curves, one per process (every core by default)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if workers <= 1 or len(jobs) <= 1:
        return [_solve_row(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_solve_row, jobs))


@dataclasses.dataclass
class ContactFit:
    """One contact model fitted: its parameters, chi-square (in the common noise units) and size."""

    contact: str
    u: float
    g: float
    d_w: list
    gains: list
    chi2_raw: float  # sum of squared (robust) residuals at unit noise
    n_params: int
    n_points: int
    xi1: float
    result: object = None
    chi2: float = math.nan  # at the common noise level (set by the comparison)

    @property
    def kappa(self):
        return math.inf if self.u <= 0 else 1.0 / self.u


def _fit(prep, surface, data, start, u_fixed=None, noise=1.0):
    pp = lmfit.Parameters()
    pp.add("g", value=start["g"], min=start["g"] / 10, max=start["g"] * 10)
    for k, dw in enumerate(start["d_w"]):
        pp.add(f"d{k}", value=dw, min=dw / 10, max=dw * 10)
    prep.add_gains(pp, start.get("gains"))
    pp.add("u", value=start.get("u", 0.2) if u_fixed is None else u_fixed, min=0.0, max=1.0, vary=u_fixed is None)
    xi1 = start["xi1"]

    def residual(par):
        u = par["u"].value
        d_w = [par[f"d{k}"].value for k in range(len(start["d_w"]))]
        parts = prep.data_residual(par["g"].value, xi1, d_w, lambda q: surface.amplitude(q, u), noise=noise,
                                   gains=prep.gains(par))
        parts = [robust(r, data.loss) for r in parts]
        if prep.n_gains:
            parts.append(prep.gain_priors(par, data.gain_prior_rel))
        return np.concatenate(parts)

    res = _minimize(residual, pp)
    d_w = [res.params[f"d{k}"].value for k in range(len(start["d_w"]))]
    n = int(sum(c[0].size for c in prep.curves) + prep.off_v.size)
    return ContactFit(contact="rigid" if u_fixed == 0.0 else "elastic", u=res.params["u"].value,
                      g=res.params["g"].value, d_w=d_w, gains=list(prep.gains(res.params)),
                      chi2_raw=float(np.sum(residual(res.params) ** 2)), n_params=res.nvarys, n_points=n,
                      xi1=xi1, result=res)


def fit_contact(data: DamperData, exact_fit, workers=None, contact="auto"):
    """Fit the rigid and (for ``auto`` and ``elastic``) the elastic contact; return the ``contact``,
    ``kappa_contact`` and ``model_comparison`` entries of fit.json and the per-model fits.

    ``exact_fit`` is the rigid exact :class:`~benchfit.fits.damper.DamperData` fit's ``free`` result (its
    g, D_w, xi1, c, Omega1 are the start and the shape)."""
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
    surface = Surface(eps, omega_c, xi1, c, qs.min() / 3, qs.max() * 3, workers=workers)
    prep = _Prepared.of(view)
    start = {"g": g0, "d_w": d0, "xi1": xi1,
             "gains": [base.value(f"gain{j}") for j in range(view.n_gains)] if view.n_gains else None}
    # the noise level of the richer model's residuals sets the units of every chi-square
    rigid = _fit(prep, surface, view, start, u_fixed=0.0)
    fits = {"rigid": rigid}
    if contact != "rigid":
        best = None
        for u0 in (0.05, 0.3, 0.7):
            f = _fit(prep, surface, view, {**start, "u": u0, "g": rigid.g, "d_w": rigid.d_w})
            if best is None or f.chi2_raw < best.chi2_raw:
                best = f
        fits["elastic"] = best
    richer = fits.get("elastic", rigid)
    noise = _noise_scale(_raw(prep, surface, richer), richer.n_params, view.loss)
    comparison = []
    for name, f in fits.items():
        chi2 = _chi2(prep, surface, view, f, noise)
        f.chi2 = chi2
        comparison.append({"contact": name, "model": "exact", "chi2": chi2, "n_params": f.n_params,
                           "aic": chi2 + 2 * f.n_params, "bic": chi2 + f.n_params * math.log(f.n_points),
                           "kappa_contact": None if math.isinf(f.kappa) else f.kappa})
    out = {"model_comparison": comparison, "fits": fits, "surface": surface, "noise": noise}
    if contact == "rigid":
        out["contact"] = {"model": "rigid", "reason": "configured (fit.contact: rigid)"}
        out["kappa_contact"] = None
        return out
    el = fits["elastic"]
    profile = _profile(prep, surface, view, el, noise)
    out["profile"] = profile
    kappa_param = _kappa_interval(el, profile)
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


def _raw(prep, surface, f):
    """Data residuals of a fit at unit noise (before the robust transform)."""
    return np.concatenate(prep.data_residual(f.g, f.xi1, f.d_w, lambda q: surface.amplitude(q, f.u),
                                             gains=np.array(f.gains)))


def _chi2(prep, surface, data, f, noise):
    """The fit's cost at the common noise level: squared (robust) residuals plus the gain priors."""
    cost = float(np.sum(robust(_raw(prep, surface, f) / noise, data.loss) ** 2))
    if prep.n_gains:
        cost += float(np.sum(((np.array(f.gains) - 1.0) / data.gain_prior_rel) ** 2))
    return cost


def _profile(prep, surface, data, el, noise):
    """chi-square (common noise units) minimised over the other parameters at each tabulated u."""
    rows = []
    for u in np.unique(np.concatenate([surface.u, np.linspace(0.0, min(1.0, 3 * el.u + 0.05), 25)])):
        f = _fit(prep, surface, data, {"g": el.g, "d_w": el.d_w, "xi1": el.xi1, "gains": el.gains or None},
                 u_fixed=float(u))
        rows.append({"kappa_contact": None if u == 0 else 1.0 / u, "u": float(u),
                     "chi2": _chi2(prep, surface, data, f, noise)})
    return rows


def _kappa_interval(el, profile):
    """kappa's value, a curvature error and the 95 % profile interval; a lower bound where the profile does
    not close towards the rigid contact."""
    u = np.array([r["u"] for r in profile])
    chi = np.array([r["chi2"] for r in profile])
    best = min(float(np.min(chi)), el.chi2)
    fine = np.linspace(0.0, u.max(), 2001)
    prof = np.interp(fine, u, chi)
    inside = fine[prof - best <= 3.84]
    one_sided = fine[prof - best <= 2.71]
    kappa = el.kappa if el.u > 1e-6 else math.inf  # u at its bound 0: the rigid contact
    stderr = None
    err_u = el.result.params["u"].stderr
    if err_u and not math.isinf(kappa):
        stderr = float(err_u / el.u**2)
    closes_at_rigid = prof[0] - best > 3.84
    hi_u, lo_u = float(inside.max()), float(inside.min())
    doc = {"value": None if math.isinf(kappa) else kappa, "stderr": stderr, "fixed": False,
           "lo95": None if hi_u <= 0 else 1.0 / hi_u, "hi95": None if lo_u <= 0 else 1.0 / lo_u,
           "determined": bool(closes_at_rigid)}
    if not closes_at_rigid:
        doc["hi95"] = None
        hi1 = float(one_sided.max())
        doc["lower_bound"] = None if hi1 <= 0 else 1.0 / hi1
    return doc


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
    from benchfit.fits.damper import model_a1
    from benchfit.model import FOUR_OVER_PI

    xi1, c, om = fit.value("xi1"), fit.value("c"), fit.value("omega1")
    a1m = float(model_a1(om, c))
    return math.sqrt(2 * (xi1 + c) * om * a1m * (FOUR_OVER_PI + 2 * xi1 * a1m))


def plateau_stderr(out, rigid_fit):
    """The elastic plateau's standard error from kappa's 95 % profile interval (its half-width / 1.96), or None
    when the interval does not close."""
    k = out.get("kappa_contact") or {}
    if not k.get("lo95"):
        return None
    surface = out["surface"]
    q = np.array([plateau_centre(rigid_fit)])
    u_hi = 1.0 / k["lo95"]
    u_lo = 1.0 / k["hi95"] if k.get("hi95") else 0.0
    a_hi, a_lo = float(surface.amplitude(q, u_hi)[0]), float(surface.amplitude(q, u_lo)[0])
    return abs(a_hi - a_lo) / (2 * 1.96)
