"""Physical results of a damper fit, and projections to candidate weights, with intervals.

Uncertainties are propagated by sampling: the fitted parameters are drawn from a
multivariate normal with the fit's covariance (seeded, reproducible), the configuration's
constants (k1, phi_d, S) from independent normals with their stated standard errors, and
the calibration's scale uncertainty multiplies every detuning. Each output is reported as
the value at the best fit, the standard deviation of the samples, and the 2.5 / 97.5
percentiles (a 95 % interval).
"""

import math
from dataclasses import dataclass

import numpy as np

from benchfit.fitresult import FitResult
from benchfit.fits.damper import DamperFit
from benchfit.model import FOUR_OVER_PI, STANDARD_GRAVITY
from benchfit.model import reduced_slip_onset_amplitude as model_a1
from benchfit.projection import rf

N_SAMPLES = 4000


@dataclass(frozen=True)
class Measured:
    """A constant from the configuration with its standard error."""

    value: float
    stderr: float = 0.0


@dataclass(frozen=True)
class Constants:
    """The configuration's physical constants with their errors, to turn D_w into mu N (Sec. IV)."""

    k1_n_per_m: Measured
    phi_d: Measured
    s_hz_per_m: Measured
    normal_load_is_weight: bool = True
    scale_rel_err: float = 0.0  # calibration scale uncertainty of the detuning
    g0_m_per_s2: float = STANDARD_GRAVITY  # for mu = mu N / (m g0)


@dataclass(frozen=True)
class Cavity:
    """RF numbers for the power projection."""

    f_r_hz: float
    v_acc_v: float
    r_over_q_ohm: float
    q0: float
    present_forward_power_w: float | None = None


def sample_fit(fit: FitResult, n=N_SAMPLES, seed=0):
    """Samples of every parameter of a fit (fixed ones constant), from its covariance."""
    rng = np.random.default_rng(seed)
    names = fit.extra.get("var_names") or []
    cov = fit.extra.get("covar")
    best = {k: p.value for k, p in fit.params.items()}
    out = {k: np.full(n, v) for k, v in best.items()}
    if names and cov is not None:
        mean = np.array([best[k] for k in names])
        # a covariance that is not positive semi-definite has already failed the determination gate; its
        # samples are for diagnosis only, so numpy's warning about it adds nothing
        draws = rng.multivariate_normal(mean, np.asarray(cov), size=n, method="eigh", check_valid="ignore")
        for i, k in enumerate(names):
            out[k] = draws[:, i]
        # derived parameters (the exact plateau A1): linear in the draws through their gradient
        for k, d in (fit.extra.get("derived") or {}).items():
            grad = d.get("gradient") or {}
            out[k] = best[k] + sum(grad[n] * (draws[:, i] - mean[i]) for i, n in enumerate(names) if n in grad)
    for k, d in (fit.extra.get("derived") or {}).items():
        if d.get("independent_stderr"):  # an error the covariance does not hold (the elastic plateau's kappa)
            out[k] = out[k] + d["independent_stderr"] * rng.standard_normal(n)
    return out


def _sampled(fit, name):
    return name in (fit.extra.get("var_names") or []) or name in (fit.extra.get("derived") or {})


def _summ(best, samples, note=""):
    s = samples[np.isfinite(samples)]
    lo, hi = (np.percentile(s, [2.5, 97.5]) if s.size else (math.nan, math.nan))
    return {"value": float(best), "stderr": float(np.std(s)) if s.size else None, "fixed": False,
            "lo95": float(lo), "hi95": float(hi), **({"note": note} if note else {})}


def _slip_onset_q(fit, zeta, om, a1m):
    """Drive q at the slip onset: 2 zeta Omega1 A1 (Eq. 5), or the elastic contact's (|f| reaches mu N at the
    stuck peak, :func:`benchfit.model.elastic.slip_onset`) when the fit has one."""
    q1 = fit.extra.get("slip_onset_q")
    return q1 if q1 is not None else 2 * zeta * om * a1m


def _shape(fit, s):
    """Per-sample zeta, Omega1, xi1, A1 (plateau) and A1 (model, for the corners)."""
    xi1, c, om = s["xi1"], s["c"], s["omega1"]
    a1_model = model_a1(om, c)
    a1_plateau = s["a1"] if _sampled(fit, "a1") else (a1_model if not fit.params["a1"].fixed else s["a1"])
    return xi1 + c, om, xi1, a1_plateau, a1_model


def weight_results(dfit: DamperFit, constants: Constants, seed=0):
    """Per measured weight: mu N, mu, plateau, slip-onset and stability-boundary drives."""
    fit = dfit.free
    s = sample_fit(fit, seed=seed)
    best = {k: np.array([p.value]) for k, p in fit.params.items()}
    rng = np.random.default_rng(seed + 1)
    k1 = constants.k1_n_per_m.value * (1 + constants.k1_n_per_m.stderr / constants.k1_n_per_m.value
                                       * rng.standard_normal(N_SAMPLES))
    phi = constants.phi_d.value * (1 + constants.phi_d.stderr / constants.phi_d.value * rng.standard_normal(N_SAMPLES))
    sens = constants.s_hz_per_m.value * (1 + constants.s_hz_per_m.stderr / constants.s_hz_per_m.value
                                         * rng.standard_normal(N_SAMPLES))
    scale = 1 + constants.scale_rel_err * rng.standard_normal(N_SAMPLES)
    out = []
    for k, w in enumerate(dfit.weights_g):
        key = f"d_w{k}"
        vals = {}
        for label, src in (("best", best), ("samp", s)):
            zeta, om, xi1, a1p, a1m = _shape(fit, src)
            d = src[key] * (scale if label == "samp" else 1.0)
            g = src["g"] * (scale if label == "samp" else 1.0)
            kk, pp, ss = (k1, phi, sens) if label == "samp" else (
                constants.k1_n_per_m.value, constants.phi_d.value, constants.s_hz_per_m.value)
            mu_n = d * kk / (ss * pp)
            vals[label] = {
                "d_w_hz": d,
                "mu_n": mu_n,
                "mu": mu_n / (w * 1e-3 * constants.g0_m_per_s2),
                "plateau_hz": d * a1p,
                "slip_onset_drive_v": _slip_onset_q(fit, zeta, om, a1m) * d / g,
                "instability_drive_v": (FOUR_OVER_PI + 2 * xi1 * a1m) * d / g,
                "instability_drive_2d_v": (1.0 + 2 * xi1 * a1m) * d / g,
            }
        row = {"weight_g": float(w)}
        for name in vals["best"]:
            note = "mu N / (m_w g0): the normal load is the assembly's weight" if name == "mu" else ""
            if name == "mu" and not constants.normal_load_is_weight:
                note = "normal load is not the assembly's weight in this configuration: mu not meaningful"
            row[name] = _summ(vals["best"][name][0], vals["samp"][name], note)
        out.append(row)
    return out


def mu_n_per_kg(dfit: DamperFit, constants):
    """mu N per kilogram of damper (the plateau is proportional to the weight, Fig. 12): from the proportional
    fit, or the first weight's D_w; mu N = D_w k1 / (S phi_d)."""
    d_per_kg = (dfit.proportional.value("d_per_kg") if dfit.proportional is not None
                else dfit.free.extra["d_w_hz"][0] / (dfit.weights_g[0] * 1e-3))
    return d_per_kg * constants.k1_n_per_m.value / (constants.s_hz_per_m.value * constants.phi_d.value)


def _d_per_kg_samples(dfit: DamperFit, seed):
    """d = D_w / m_w for candidate weights: the proportional fit if there is one."""
    if dfit.proportional is not None:
        s = sample_fit(dfit.proportional, seed=seed)
        return dfit.proportional, dfit.proportional.params["d_per_kg"].value, s["d_per_kg"], s
    fit = dfit.free
    s = sample_fit(fit, seed=seed)
    m = dfit.weights_g[0] * 1e-3
    return fit, fit.params["d_w0"].value / m, s["d_w0"] / m, s


def two_dimensional(fit: FitResult, shape, ellipse_dq_fraction=0.1):
    """2D drives in quadrature at the centre of the damping-effective range (Eqs. 11-23).

    Returns nondimensional amplitudes: the analytic plateau A1 (Eq. 15), the exact circular
    response (co-rotating closed form of :mod:`benchfit.simulate.twod`, peak over frequency)
    and the elliptical correction dA (Eq. 23) for unequal drives q, q - dq with
    dq = ``ellipse_dq_fraction`` q.
    """
    from benchfit.model import ellipse_amplitude
    from benchfit.simulate import circular_peak

    eps, p, xi1, xi2 = shape
    kappa = (fit.extra.get("shape") or {}).get("kappa_contact")
    if kappa is not None:  # the elastic contact's own shape (p and xi2 follow from its common mode)
        sh = fit.extra["shape"]
        eps, p, xi1, xi2 = sh["eps"], sh["p"], sh["xi1"], sh["xi2"]
    a1 = float(model_a1(fit.value("omega1"), fit.value("c")))
    zeta, om = fit.value("xi1") + fit.value("c"), fit.value("omega1")
    q_mid = math.sqrt(2 * zeta * om * a1 * (1.0 + 2 * fit.value("xi1") * a1))
    circ = circular_peak(eps, p, xi1, xi2, q_mid, kappa_contact=kappa)
    return {"q": q_mid, "a1": a1, "circular_exact": circ.amplitude if circ else math.nan,
            "ellipse_da": float(ellipse_amplitude(ellipse_dq_fraction * q_mid, eps, p, xi1, xi2)),
            "ellipse_dq_fraction": ellipse_dq_fraction}


def project(dfit: DamperFit, constants: Constants, cavity: Cavity, candidates_g, margins, reference_g=None,
            seed=0, shape=None):
    """Rows of the projection table: a row per candidate weight and margin.

    With ``shape`` (eps, p, xi1, xi2), each row also carries the 2D predictions of
    :func:`two_dimensional` in hertz.
    """
    fit, d_best, d_samp, s = _d_per_kg_samples(dfit, seed)
    twod = two_dimensional(fit, shape) if shape is not None else None
    rng = np.random.default_rng(seed + 2)
    scale = 1 + constants.scale_rel_err * rng.standard_normal(d_samp.size)
    best = {k: np.array([p.value]) for k, p in fit.params.items()}
    ref = reference_g if reference_g is not None else max(dfit.weights_g)
    rows = []
    for w in candidates_g:
        m = w * 1e-3
        res = {}
        for label, src, d in (("best", best, np.array([d_best])), ("samp", s, d_samp * scale)):
            zeta, om, xi1, a1p, a1m = _shape(fit, src)
            dw = d * m
            g = src["g"] * (scale if label == "samp" else 1.0)
            res[label] = {
                "max_detuning_hz": dw * a1p,
                "slip_onset_drive_v": _slip_onset_q(fit, zeta, om, a1m) * dw / g,
                "instability_drive_v": (FOUR_OVER_PI + 2 * xi1 * a1m) * dw / g,
                "instability_drive_2d_v": (1.0 + 2 * xi1 * a1m) * dw / g,
            }
        md = res["best"]["max_detuning_hz"][0]
        lo, hi = np.percentile(res["samp"]["max_detuning_hz"], [2.5, 97.5])
        reduction = 100.0 * (1.0 - w / ref)
        for margin in margins:
            bw = rf.required_bandwidth_hz(md, margin)
            ql = rf.loaded_q_for_bandwidth(cavity.f_r_hz, bw)
            # a bandwidth narrower than critical coupling's (Q_L = Q0/2) gains nothing: the forward power is
            # least near beta = 1, so such a weight is run critically coupled, with bandwidth to spare
            limited = bool(ql > cavity.q0 / 2)
            if limited:
                ql = cavity.q0 / 2
                bw = cavity.f_r_hz / ql
            pf = rf.forward_power_w(cavity.v_acc_v, cavity.r_over_q_ohm, cavity.q0, ql, cavity.f_r_hz)
            pf_edge = rf.forward_power_w(cavity.v_acc_v, cavity.r_over_q_ohm, cavity.q0, ql, cavity.f_r_hz, md)
            row = {
                "weight_g": float(w), "margin": float(margin), "max_detuning_hz": float(md),
                "max_detuning_hz_lo": float(lo), "max_detuning_hz_hi": float(hi),
                "reduction_pct": float(reduction),
                "slip_onset_drive_v": float(res["best"]["slip_onset_drive_v"][0]),
                "instability_drive_v": float(res["best"]["instability_drive_v"][0]),
                "instability_drive_2d_v": float(res["best"]["instability_drive_2d_v"][0]),
                "loaded_bandwidth_hz": float(bw), "loaded_q": float(ql), "forward_power_w": float(pf),
                "critically_coupled": limited,
                "forward_power_at_max_detuning_w": float(pf_edge),
                "power_saving_pct": (float(100.0 * (1 - pf / cavity.present_forward_power_w))
                                     if cavity.present_forward_power_w else None),
            }
            models = (dfit.contact or {}).get("models") or {}
            row["contact"] = ((dfit.contact or {}).get("contact") or {}).get("model", "rigid")
            for name in ("rigid", "elastic"):
                mdl = models.get(name)
                row[f"max_detuning_hz_{name}"] = (float(mdl["d_per_kg_hz"] * m * mdl["a1"]) if mdl else None)
            if twod is not None:
                dw = d_best * m
                row["max_detuning_2d_analytic_hz"] = float(dw * twod["a1"])
                row["max_detuning_2d_exact_hz"] = float(dw * twod["circular_exact"])
                row["ellipse_extra_detuning_hz"] = float(dw * twod["ellipse_da"])
            rows.append(row)
    return rows


PROJECTION_COLUMNS = [
    "weight_g", "margin", "max_detuning_hz", "max_detuning_hz_lo", "max_detuning_hz_hi", "reduction_pct",
    "slip_onset_drive_v", "instability_drive_v", "loaded_bandwidth_hz", "loaded_q", "forward_power_w",
    "instability_drive_2d_v", "forward_power_at_max_detuning_w", "power_saving_pct",
    "max_detuning_2d_analytic_hz", "max_detuning_2d_exact_hz", "ellipse_extra_detuning_hz", "critically_coupled",
    "contact", "max_detuning_hz_rigid", "max_detuning_hz_elastic",
]


def derived_ratios(fit: FitResult, eps_value, eps_stderr, n=N_SAMPLES, seed=0):
    """eps (configuration), p = Omega1^2 (1 + eps) - 1 and xi2 = c / sqrt(eps p), with errors."""
    s = sample_fit(fit, n=n, seed=seed)
    rng = np.random.default_rng(seed + 3)
    eps_s = eps_value + eps_stderr * rng.standard_normal(n)
    p_s = s["omega1"] ** 2 * (1 + eps_s) - 1
    with np.errstate(invalid="ignore"):
        xi2_s = s["c"] / np.sqrt(eps_s * p_s)
    om, c = fit.value("omega1"), fit.value("c")
    p_best = om**2 * (1 + eps_value) - 1
    xi2_best = c / math.sqrt(eps_value * p_best) if p_best > 0 else math.nan
    note_p = "derived: p = Omega1^2 (1 + eps) - 1"
    return {
        "eps": {"value": eps_value, "stderr": eps_stderr, "fixed": True,
                "note": "from the configuration: the 1D bench curves do not determine eps"},
        "p": {"value": p_best, "stderr": float(np.nanstd(p_s)), "fixed": False, "note": note_p},
        "xi2": {"value": xi2_best, "stderr": float(np.nanstd(xi2_s)), "fixed": False,
                "note": "derived: xi2 = c / sqrt(eps p)"},
    }


def _repeats_json(fit, gate):
    """Each repeated drive sweep: its gain factor, and whether it follows the weight's shared curve (the gate)."""
    checks = [c for c in (gate or {}).get("checks", []) if c["check"] == "repeats_agree"]
    out = []
    for r in fit.extra.get("repeats") or []:
        c = next((c for c in checks if r["table"] in c["detail"] and c.get("weight_g") == r["weight_g"]), None)
        out.append({**r, "agrees": bool(c["passed"]) if c else None, "agreement": c["detail"] if c else ""})
    return out


def _kappa_json(k):
    """kappa_contact as a parameter object {value, stderr, fixed, lo95, hi95} (null for the rigid contact), with
    its 95 % ``intervals`` (one per basin of the profile, their hull lo95-hi95) and the profile's roughness."""
    if not k:
        return None
    out = {"value": k.get("value"), "stderr": k.get("stderr"), "fixed": bool(k.get("fixed", False)),
           "lo95": k.get("lo95"), "hi95": k.get("hi95"), "determined": k.get("determined")}
    for key in ("intervals", "basins", "profile_roughness"):
        if key in k:
            out[key] = k[key]
    return out


def fit_json(dfit: DamperFit, weights, eps_value, eps_stderr):
    """The fit.json contract: parameter objects {value, stderr, fixed} and per-weight results."""
    fit = dfit.free
    out = {
        "model": fit.model,
        "fit_name": fit.name,
        "xi1": fit.params["xi1"].to_dict(),
        "omega1": fit.params["omega1"].to_dict(),
        "A1": fit.params["a1"].to_dict(),
        "gain_hz_per_v": fit.params["g"].to_dict(),
        "xi2_sqrt_eps_p": fit.params["c"].to_dict(),
        **derived_ratios(fit, eps_value, eps_stderr),
        "weights": list(weights),
        "statistics": {"redchi": fit.redchi, "chisqr": fit.chisqr, "n_points": fit.n_used,
                       "nvarys": fit.nvarys, "success": fit.success, "runs_z": fit.extra.get("runs_z")},
        "converged": dfit.determined,
        "determination": dfit.gate,
        "warnings": list(fit.warnings) + (list(dfit.proportional.warnings) if dfit.proportional else []),
        "identifiability": dfit.identifiability,
        "full_shape": fit.extra.get("full_shape"),
        "loss": fit.extra.get("loss", "linear"),
        "outliers": list(fit.extra.get("outliers") or []),
        "repeats": _repeats_json(fit, dfit.gate),
        "frequency_sweeps": list(fit.extra.get("frequency_sweeps") or []),
        # exact fits: the tabulated model values that could not be trusted at the fitted parameters (None: analytic)
        "unconverged_points": fit.extra.get("unconverged_points"),
        "points_solved_directly": fit.extra.get("points_solved_directly"),
        "proportional_fit": ({"d_per_kg_hz": dfit.proportional.params["d_per_kg"].to_dict(),
                              "redchi": dfit.proportional.redchi} if dfit.proportional else None),
        "comparison": {k: v for k, v in dfit.comparison.items() if k not in ("analytic_free", "rigid_free")},
        "contact": (dfit.contact or {}).get("contact"),
        "kappa_contact": _kappa_json((dfit.contact or {}).get("kappa_contact")),
        "model_comparison": list((dfit.contact or {}).get("model_comparison") or []),
        "contact_detail": {k: v for k, v in (dfit.contact or {}).items()
                           if k not in ("contact", "kappa_contact", "model_comparison")},
        "uncertainty_method": "sampling from the fit covariance and the configured constants' standard errors "
                              f"({N_SAMPLES} seeded draws); 95 % intervals are the 2.5/97.5 percentiles",
    }
    return out
