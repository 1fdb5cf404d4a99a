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
boundary case: half a chi-square with one degree of freedom). kappa's interval is where the profile rises by
3.84; where it does not rise that much towards the rigid contact, the data cannot tell the contact from rigid
and only a lower bound (the one-sided 95 % point, a rise of 2.71) is given.
"""

import dataclasses
import math

import lmfit
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.stats import chi2 as chi2_dist

from benchfit.errors import ComputationError
from benchfit.fits.damper_data import DamperData, points_where
from benchfit.fits.damper_model import plateau_q
from benchfit.fits.residuals import _minimize, _noise_scale, _Prepared, robust
from benchfit.fits.shape_response import TRUST_STEPS, shape_at, step_of
from benchfit.model import elastic
from benchfit.pools import process_pool

#: the contacts u = 1 / kappa the profile starts from (0 is the rigid slider); it is refined about its minimum
U_GRID = (0.0, 1 / 60, 1 / 25, 1 / 12, 1 / 7, 1 / 4.5, 1 / 3.2, 1 / 2.4, 1 / 1.7, 1 / 1.2)
#: the likelihood ratio's p value below which the elastic contact is preferred (and BIC must agree)
LR_P_MAX = 0.01
Q_LEVELS = 24


def peak_view(data: DamperData):
    """The peak-tracked points only (what the contact comparison's master curves model)."""
    return points_where(data, lambda kinds: kinds == "peak", drop_empty=True)


class Curves:
    """Exact master curves A(q) at any contact u = 1 / kappa, computed on demand (cached in memory and on
    disk): each on its own drives (:func:`_row_drives`), monotone cubic in log q between them and the stuck
    line below the slip onset. No interpolation across kappa: the curve's features (a steep rise where the
    slip pattern changes, near q ~ 0.1 for kappa ~ 3) move with kappa, so every kappa the fit evaluates is
    simulated. ``smooth`` (omega_c, xi1, c) solves a curve at another smooth shape than the reference one (for
    the slopes of :class:`Slopes`)."""

    def __init__(self, eps, omega_c, xi1, c, q_lo, q_hi, workers=None):
        self.args = (eps, omega_c, xi1, c)
        self.q_lo, self.q_hi = q_lo, q_hi
        self.workers = workers
        self._rows = {}
        self._funcs = {}
        self.solved = 0

    def _key(self, u, smooth=None):
        return (round(float(u), 10), None if smooth is None else tuple(round(float(x), 14) for x in smooth))

    def prefetch(self, us, smooth=None):
        """Solve the curves of several contacts at once (in parallel processes); ``us`` may hold (u, smooth)
        pairs."""
        from benchfit.simulate.cache import cached, lookup

        todo = []
        for item in us:
            u, sm = item if isinstance(item, tuple) else (item, smooth)
            k = self._key(u, sm)
            if k in self._rows or any(t[0] == k for t in todo):
                continue
            shape, kc, q, key = self._job(u, sm)
            got = lookup("master_curve_contact", key)
            if got is None:
                todo.append((k, shape, kc, q, key))
            else:
                self._rows[k] = (np.asarray(got["q"], float) if "q" in got else q, got)
        for (k, _shape, _kc, _q, key), curve in zip(todo, _solve_rows([(t[1], t[2], t[3]) for t in todo],
                                                                   self.workers), strict=True):
            got = cached("master_curve_contact", key, lambda curve=curve: curve)
            self._rows[k] = (np.asarray(got["q"], float), got)
            self.solved += 1

    def _job(self, u, smooth=None):
        kappa = math.inf if u <= 0 else 1.0 / u
        eps = self.args[0]
        shape = shape_at(kappa, eps, *(self.args[1:] if smooth is None else smooth))
        kc = None if math.isinf(kappa) else kappa
        q = _row_drives(shape, kc, self.q_lo, self.q_hi)
        return shape, kc, q, {"shape": shape, "kappa": str(kappa), "q": q, "method": _row_method(kc),
                              "jumps": "bisected"}

    def row(self, u, smooth=None):
        """log A as a function of log q for the contact u (built once per contact)."""
        k = self._key(u, smooth)
        if k in self._funcs:
            return self._funcs[k]
        if k not in self._rows:
            self.prefetch([(u, smooth)])
        q, got = self._rows[k]
        amp = np.asarray(got["amplitude"], float)
        if not np.all(np.isfinite(amp)):
            bad = q[~np.isfinite(amp)]
            kappa = math.inf if u <= 0 else 1.0 / u
            raise ComputationError(f"exact master curve at kappa_contact {kappa:g}: no converged peak at "
                                   f"q = {', '.join(f'{v:.3g}' for v in bad[:4])}")
        lq, la = np.log(q), np.log(amp)
        spline = PchipInterpolator(lq, la, extrapolate=True)

        def log_amp(x):
            return np.where(x < lq[0], la[0] + (x - lq[0]), spline(x))

        self._funcs[k] = log_amp
        return log_amp

    def amplitude(self, q, u):
        """A at drives q for the contact u = 1 / kappa (u = 0: rigid)."""
        return np.exp(self.row(u)(np.log(np.asarray(q, float))))


#: the smooth shape parameters the profile refits at every contact (kappa's correlations with them reach its
#: interval)
SMOOTH = ("omega1", "xi1", "c")


class Slopes:
    """d log A / d theta of the smooth shape parameters (omega_c, xi1, c) at the contact ``u_ref``, by forward
    differences (:data:`benchfit.fits.shape_response.STEPS`) about the curves' reference shape, as functions of
    log q; the profile borrows them at the contacts near ``u_ref``."""

    def __init__(self, curves: Curves, u_ref):
        eps, om, xi1, c = curves.args
        self.ref = {"omega1": om, "xi1": xi1, "c": c}
        self.u_ref = float(u_ref)
        self.steps = {n: step_of(n, self.ref) for n in SMOOTH}
        self.smooths = {n: tuple(self.ref[m] + (self.steps[n] if m == n else 0.0) for m in SMOOTH) for n in SMOOTH}
        self.curves = curves

    def jobs(self):
        return [(self.u_ref, sm) for sm in self.smooths.values()]

    def offset(self, log_q, theta):
        """log A(theta) - log A(reference) at log q, to first order."""
        base = self.curves.row(self.u_ref)(log_q)
        out = 0.0
        for n in SMOOTH:
            d = theta[n] - self.ref[n]
            if d != 0.0:
                out = out + (self.curves.row(self.u_ref, self.smooths[n])(log_q) - base) / self.steps[n] * d
        return out


#: levels just above the stability boundary q3, at q3 (1 + geomspace(ABOVE_Q3)): the large-motion branch rises from
#: the plateau there, steeply at first (on q3 * linspace(0.9, 1.1, 9) the rigid row was 5.6 % low at q = 1.30 and
#: 0.5-0.7 % low from 1.45 to 1.8)
ABOVE_Q3 = (0.003, 0.6, 12)
#: and below it, at q3 (1 - geomspace(BELOW_Q3)): the fold levels and the plateau's end about 4/pi
BELOW_Q3 = (0.003, 0.3, 10)


def _row_drives(shape, kappa, q_lo, q_hi):
    """Drives of one tabulated curve: its slip onset q1 (below it the stuck response is a straight line in
    log-log, used exactly), Q_LEVELS levels from q1 to q_hi, and more about the stability boundary q3, where
    the curve jumps to the large-motion branch, and along that branch's steep rise (ABOVE_Q3)."""
    from benchfit.model import instability_drive, slip_onset_drive

    q1 = slip_onset_drive(*shape) if kappa is None else elastic.slip_onset(*shape, kappa)["q1"]
    q1 = min(max(q1, q_lo), q_hi / 1.5)
    q = q1 * np.geomspace(1.0, q_hi / q1, Q_LEVELS + 1)
    q3 = instability_drive(*shape)
    near = q3 * np.concatenate([1.0 - np.geomspace(*BELOW_Q3), [1.0], 1.0 + np.geomspace(*ABOVE_Q3)])
    q = np.concatenate([q, near[(near > q1 * 1.01) & (near < q_hi)]])
    return np.unique(q)


#: a step of log A between two levels beyond this, and steeper than three times both neighbouring steps, is a
#: jump of the curve: it is located by bisection
JUMP_LOG_A = 0.01
JUMP_BISECTIONS = 7


def _jumps(q, amp):
    """Indices i where A jumps between levels i - 1 and i in partial slip (below 0.95 * 4/pi): log A rises by
    more than JUMP_LOG_A and its slope in log q is over three times both neighbouring steps'."""
    from benchfit.model import FOUR_OVER_PI

    lq, la = np.log(q), np.log(amp)
    slope = np.diff(la) / np.diff(lq)
    out = []
    for i in range(1, slope.size - 1):
        if q[i + 1] >= 0.95 * FOUR_OVER_PI or not np.all(np.isfinite(slope[i - 1:i + 2])):
            continue
        if la[i + 1] - la[i] > JUMP_LOG_A and slope[i] > 3 * max(slope[i - 1], slope[i + 1], 0.0):
            out.append(i + 1)
    return out


def _row_method(kappa):
    """The rigid contact's curve is tracked from level to level; an elastic contact's is searched at every
    level: in partial slip a second peak can overtake the tracked one without a fold the tracker would see
    (kappa ~ 5: the tracked curve was 4.6 % low over q 0.28-0.44 at kappa 4.97 and right at 5.01, which made
    the profile ragged there). The search costs about 1.7 times the tracking on these curves."""
    return "track" if kappa is None else "search"


def _solve_row(job):
    """One tabulated contact: the peak over frequency at every level, tracked for the rigid contact
    (:mod:`benchfit.simulate.tracking`) and searched for an elastic one (:func:`_row_method`).

    An elastic contact's curve can jump in partial slip (about 5 % near q ~ 0.1 at kappa 3: the slip pattern
    changes at the same frequency). Interpolated across one grid step, such a jump puts an error of a few % on
    the points inside it, which moves with kappa and made the profile ragged (contacts 2 % apart 66 apart in
    chi-square); so each jump (:func:`_jumps`) is located by bisection with the peak search (JUMP_BISECTIONS
    levels: to 1/128 of the step) and its sides are tabulated."""
    from benchfit.simulate import master_curve
    from benchfit.simulate.sweep import peak_over_frequency

    shape, kappa, q = job
    curve = master_curve(*shape, q, method=_row_method(kappa), workers=1, kappa_contact=kappa)
    rows = [(float(qq), r.amplitude if r.converged else math.nan, r.omega) for qq, r in zip(q, curve, strict=True)]
    extra = []
    for i in _jumps(np.asarray(q, float), np.array([t[1] for t in rows])):
        lo, hi = rows[i - 1], rows[i]
        for _ in range(JUMP_BISECTIONS):
            m = math.sqrt(lo[0] * hi[0])
            r = peak_over_frequency(*shape, m, kappa_contact=kappa)
            if not r.converged:
                break
            mid = (m, r.amplitude, r.omega)
            extra.append(mid)
            # the jump is on the side whose log A differs more from the midpoint's
            if abs(math.log(r.amplitude / lo[1])) < abs(math.log(hi[1] / r.amplitude)):
                lo = mid
            else:
                hi = mid
    rows = sorted(rows + extra)
    return {"q": [t[0] for t in rows], "amplitude": [t[1] for t in rows], "omega": [t[2] for t in rows]}


def _solve_rows(jobs, workers):
    """The missing curves, one per process (every core by default)."""
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(jobs) <= 1:
        return [_solve_row(j) for j in jobs]
    from benchfit.simulate import compile_ahead

    compile_ahead.ready("elastic")  # so that the workers load the kernel, not compile it each
    with process_pool(min(workers, len(jobs))) as pool:
        return list(pool.map(_solve_row, jobs))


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
        u = float(min(max(u, 0.0), U_GRID[-1]))
        key = round(u, 10)
        if key not in self.fits:
            sl = self.slopes[min(self.slopes, key=lambda r: abs(r - u))] if self.slopes else None
            self.fits[key] = _fit(self.prep, self.curves, self.data, self.start, u, sl)
        return self.fits[key]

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
    prof.noise = _noise_scale(_raw(prep, curves, richer), richer.n_params, view.loss)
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


#: relative steps about the profile's minimum in u at which the interval is read (both sides)
INTERVAL_STEPS = (0.02, 0.05, 0.1, 0.2, 0.35, 0.6)


#: parabolic steps of the minimum's refinement between the best contact's neighbours
MINIMUM_STEPS = 4
#: grid contacts within this of the grid's best chi-square are explored too (the profile is bumpy where the
#: partial-slip jump sweeps across the data's drives: at kappa 10, 88.7 at 10, 105 at 12, 94.7 at 16.5)
CANDIDATE_RISE = 20.0
#: the second round of midpoints: between solved neighbours more than this ratio apart in u, beside a contact within
#: REFINE_RISE of the best
REFINE_RATIO = 1.2
REFINE_RISE = 8.0


def _minimum(prof, curves):
    """u at the profile's minimum: the coarse grid; the geometric midpoints on both sides of every grid contact
    within CANDIDATE_RISE of the best (solved together); a finer round of midpoints between solved neighbours
    near the best (REFINE_RATIO, REFINE_RISE); then MINIMUM_STEPS steps of successive parabolic interpolation
    about the best contact so far, between its grid neighbours. The interval's scan then refines it
    (:func:`_kappa_interval`)."""
    chi = {u: prof.chi2(u) for u in U_GRID}
    best = min(U_GRID, key=chi.get)
    if best == 0.0:
        # the rigid contact is the best of the grid: the stiff contacts between it and the grid's stiffest are
        # the costliest curves and cannot lower chi-square by much (the comparison then reads p = 0.5)
        return 0.0
    mids = set()
    for i, u in enumerate(U_GRID):
        if u > 0 and chi[u] <= chi[best] + CANDIDATE_RISE:
            for j in (i - 1, i + 1):
                if 0 < j < len(U_GRID):
                    mids.add(math.sqrt(u * U_GRID[j]))
                elif j == 0:  # towards the rigid contact: halfway in u
                    mids.add(0.5 * u)
    curves.prefetch(sorted(mids))
    for u in mids:
        prof.chi2(u)
    # a second, finer round: between every pair of neighbouring contacts solved so far that are still wider apart
    # than REFINE_RATIO and of which one lies within REFINE_RISE of the best, the geometric midpoint (a narrow
    # minimum sits between the first round's points: kappa 10, seed 3 had 97.1 at 12 and 97.4 at 9.2, 88.2 at 10.5)
    best_x = min(x for u, x in prof.table() if u > 0)
    solved = sorted(u for u, _ in prof.table() if u > 0)
    finer = {math.sqrt(a * b) for a, b in zip(solved[:-1], solved[1:], strict=True)
             if b / a > REFINE_RATIO and min(prof.chi2(a), prof.chi2(b)) <= best_x + REFINE_RISE}
    curves.prefetch(sorted(finer))
    for u in finer:
        prof.chi2(u)
    best = min((u for u, _ in prof.table() if u > 0), key=prof.chi2)
    below, above = [u for u in U_GRID if u < best], [u for u in U_GRID if u > best]
    lo, hi = (below[-1] if below else best), (above[0] if above else best)

    def bracketed():  # the contacts solved in [lo, hi] (the profile keys contacts rounded to 1e-10)
        return sorted(u for u, _ in prof.table() if lo - 1e-9 <= u <= hi + 1e-9)

    for _ in range(MINIMUM_STEPS):
        pts = bracketed()
        x0 = min(pts, key=prof.chi2)
        j = pts.index(x0)
        if len(pts) < 2:
            break
        if j == 0 or j == len(pts) - 1:  # at an end of the bracket: halve towards it
            u = 0.5 * (x0 + pts[1 if j == 0 else -2])
        else:
            a, b = pts[j - 1], pts[j + 1]
            ya, y0, yb = prof.chi2(a), prof.chi2(x0), prof.chi2(b)
            den = (x0 - a) * (y0 - yb) - (x0 - b) * (y0 - ya)
            u = x0 - 0.5 * ((x0 - a) ** 2 * (y0 - yb) - (x0 - b) ** 2 * (y0 - ya)) / den if den else 0.5 * (a + x0)
            tiny = 0.02 * (b - a)
            if not (a + tiny < u < b - tiny) or min(abs(u - p) for p in pts) < tiny:
                # off the bracket or on a point already solved: bisect the wider side
                u = 0.5 * (x0 + (a if x0 - a > b - x0 else b))
        if u <= 0:
            break
        curves.prefetch([u])
        prof.chi2(u)
    return min(bracketed(), key=prof.chi2)


def _kappa_interval(prof, el):
    """kappa's value, a curvature error and its 95 % interval: the outermost contacts about the minimum where
    the profile has risen by less than 3.84 (read on INTERVAL_STEPS, walked outwards on both sides together
    until it has risen past 3.84 on each, solved in parallel, linearly interpolated
    to the crossing); where it does not rise that much towards the rigid contact, a lower bound on kappa (the
    one-sided 95 % point, a rise of 2.71)."""
    u0 = el.u
    steps = np.array(INTERVAL_STEPS)
    # relative steps about the minimum, continued by the coarse grid's contacts beyond them
    ups = sorted({*(u0 * (1 + steps) if u0 > 0 else []), *(u for u in U_GRID if u > u0 * (1 + steps[-1]))})
    downs = sorted({*(u0 * (1 - steps) if u0 > 0 else []), *(u for u in U_GRID if u < u0 * (1 - steps[-1]))},
                   reverse=True)
    # outwards on both sides together (in parallel), each side until the profile has risen past 3.84 there
    up, down = list(ups), list(downs)
    while up or down:
        batch = [(side, side.pop(0)) for side in (up, down) if side]
        prof.curves.prefetch([u for _, u in batch])
        values = [(side, prof.chi2(u)) for side, u in batch]
        best_now = min(x for _, x in prof.table())
        for side, x in values:
            if x - best_now > 3.84:
                side.clear()
    table = prof.table()  # every contact evaluated so far, by u; the minimum may have moved
    u0, best = min(table, key=lambda t: t[1])
    us = np.array([t[0] for t in table])
    d = np.array([t[1] for t in table]) - best
    i0 = int(np.argmin(d))

    def edge(target, side):
        """The crossing of best + target walking from the minimum towards larger (side > 0) or smaller u,
        interpolated linearly; None when the profile stays below it to the end of what was evaluated."""
        k = i0
        while 0 <= k + side < us.size:
            if d[k + side] > target:
                return us[k] + (us[k + side] - us[k]) * (target - d[k]) / (d[k + side] - d[k])
            k += side
        return None

    lo_u = edge(3.84, -1) if u0 > 0 else None
    closes_at_rigid = u0 > 0 and lo_u is not None and lo_u > 0
    hi_u = edge(3.84, +1)
    kappa = 1.0 / u0 if u0 > 0 else math.inf
    stderr = None
    inside = [(u, x - best) for u, x in table if x - best <= 4.0]
    if u0 > 0 and len(inside) >= 3:
        x = np.array([t[0] for t in inside])
        y = np.array([t[1] for t in inside])
        a2 = np.polyfit(x - u0, y, 2)[0] if np.ptp(x) > 0 else 0.0
        if a2 > 0:
            stderr = float(1.0 / math.sqrt(a2) / u0**2)  # chi2 ~ a2 (u - u0)^2: sigma_u = 1 / sqrt(a2)
    doc = {"value": None if math.isinf(kappa) else kappa, "stderr": stderr, "fixed": False,
           "lo95": None if not hi_u else 1.0 / hi_u, "hi95": 1.0 / lo_u if closes_at_rigid else None,
           # determined only where the profile rises past 3.84 on both sides: a minimum at the search's soft edge
           # (the profile still falling beyond the last contact evaluated) is a bound, not a value
           "determined": bool(closes_at_rigid and hi_u is not None),
           "at_bound": bool(u0 == 0 or hi_u is None)}
    if not closes_at_rigid:  # only a one-sided statement: kappa above this at 95 %
        one = edge(2.71, +1)
        if one is not None:  # read the crossing on two more contacts between its grid neighbours
            right = min((u for u in us if u > one), default=one)
            left = max((u for u in us if u < one), default=0.0)
            extra = list(np.linspace(left, right, 4)[1:-1])
            prof.curves.prefetch(extra)
            for u in extra:
                prof.chi2(u)
            table = prof.table()
            us = np.array([t[0] for t in table])
            d = np.array([t[1] for t in table]) - best
            i0 = int(np.argmin(d))
            one = edge(2.71, +1)
        doc["lower_bound"] = None if not one else 1.0 / one
        doc["lo95"] = doc["lower_bound"]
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
    return plateau_q({"xi1": fit.value("xi1"), "c": fit.value("c"), "omega1": fit.value("omega1")})


def plateau_stderr(out, rigid_fit):
    """The elastic plateau's standard error from kappa's 95 % profile interval (its half-width / 1.96), or None
    when the interval does not close."""
    k = out.get("kappa_contact") or {}
    if not k.get("lo95"):
        return None
    curves = out["curves"]
    q = np.array([plateau_centre(rigid_fit)])
    u_hi = 1.0 / k["lo95"]
    u_lo = 1.0 / k["hi95"] if k.get("hi95") else 0.0
    a_hi, a_lo = float(curves.amplitude(q, u_hi)[0]), float(curves.amplitude(q, u_lo)[0])
    return abs(a_hi - a_lo) / (2 * 1.96)
