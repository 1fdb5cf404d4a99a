"""Global fit of the damper model to the damper-off and damper-on drive sweeps of all weights.

What the bench curves determine (the 1D analytic maximum response, Eqs. 4, 5, 9, 10), with
g = S kappa / k1 (Hz per drive volt) and, per weight, D_w = S phi_d mu N_w / k1 (Hz per unit
of nondimensional amplitude):

- damper off: df = g V / (2 xi1);
- damper on: df = D_w A(q), q = g V / D_w; stick branch g V / (2 zeta Omega1) (every weight),
  plateau D_w A1, large motion (g V - 4 D_w / pi) / (2 xi1).

Free shared parameters: g, xi1 (with the damper-off sweep/ringdown value as a prior),
c = xi2 sqrt(eps p) (so zeta = xi1 + c), Omega1 (with the common-mode value as a prior, or
fixed from the configuration when no common mode was measured). Per weight: D_w, or one
scale d with D_w = d m_w (normal load = the assembly's weight); both are fitted and compared.

Identifiability, decided from the data:

- In the analytic model eps, p and xi2 enter only through Omega1^2 = (1+p)/(1+eps) and
  c = xi2 sqrt(eps p): indeed p - eps Omega1^2 = Omega1^2 - 1, so A1 = 1/hypot(Omega1^2 - 1,
  2 c Omega1) (Eq. 5). eps therefore comes from the configuration (masses, with its
  uncertainty); p = Omega1^2 (1 + eps) - 1 and xi2 = c / sqrt(eps p) follow.
- Without a point past the stability boundary, the plateau fixes only D_w A1; D_w then rests
  on the model's A1. With large-motion points D_w is measured directly, and A1 is freed as an
  effective plateau amplitude (it absorbs the partial-slip ramp the exact dynamics show),
  which every weight then shares.
- A weight that never leaves the stick branch bounds D_w only from below: it is flagged.
"""

import math

import numpy as np

from benchfit.errors import ComputationError, InputError
from benchfit.fits import contact as contacts
from benchfit.fits import gate
from benchfit.fits.analytic_fit import _fit_analytic
from benchfit.fits.damper_data import (  # noqa: F401 (the public names: the damper fit's API)
    SWEEP_KINDS,
    DamperData,
    Prior,
    SweepInfo,
    WeightCurve,
    _analytic_view,
    _validate,
    join_sweeps,
    points_where,
)
from benchfit.fits.damper_model import (  # noqa: F401 (the damper fit's public API)
    damper_off_detuning,
    damper_on_detuning,
    exact_shape_parameters,
    model_a1,
)
from benchfit.fits.damper_result import DamperFit, _comparison_row, _d_per_kg
from benchfit.fits.exact_fit import refit_exact


def fit_damper(data: DamperData, *, fit_proportional=True, model="analytic", workers=None, contact="rigid"):
    """Fit both parametrisations; decide what the data determine; flag what they do not.

    ``model="exact"`` refits the friction scales (g, D_w) against the exact stick-slip master
    curve (peak over frequency, :mod:`benchfit.simulate`) computed at the analytic fit's
    shape parameters (xi1, c, Omega1 with eps from the configuration); the analytic result
    is kept alongside for comparison.

    ``contact`` (exact model only): "rigid" (the paper's slider), "elastic" or "auto" (fit both and choose,
    :mod:`benchfit.fits.contact`); with an elastic contact the returned fit is the exact fit with it, and the
    rigid exact fit is kept as ``comparison["rigid_free"]``.
    """
    if model not in ("analytic", "exact"):
        raise InputError(f"model must be 'analytic' or 'exact', got {model!r}")
    if contact not in ("rigid", "elastic", "auto"):
        raise InputError(f"contact must be 'rigid', 'elastic' or 'auto', got {contact!r}")
    if contact == "elastic" and model != "exact":
        raise InputError("an elastic contact has no analytic model: fit it with model='exact' (fit.model: exact)")
    _validate(data)
    if data.needs_exact and model != "exact":
        raise InputError("fixed-frequency drive sweeps and frequency sweeps are modelled only by the exact "
                         "simulator: fit them with model='exact' (fit.model: exact)")
    fit = _fit_analytic(_analytic_view(data), fit_proportional)
    if model == "exact":
        analytic = fit
        fit = _refit_exact(data, analytic, workers)
        fit = _choose_contact(data, analytic, fit, workers, contact)
    else:
        fit.contact = {"contact": {"model": "rigid", "reason": "the analytic model is the paper's rigid contact; "
                                   "contacts are compared with fit.model: exact"},
                       "kappa_contact": None, "model_comparison": [_comparison_row(fit.free, "rigid", "analytic")]}
    fit.gate = gate.evaluate(data, fit.free, fit.identifiability["regimes"],
                             "exact" if "exact" in fit.free.model else "analytic")
    for reason in fit.gate["not_determined"]:
        fit.free.warnings.append(f"not determined: {reason}")
    return fit


def _choose_contact(data, analytic: DamperFit, rigid: DamperFit, workers, contact):
    """The rigid exact fit, or (when the comparison picks it, or it is configured) the exact fit with the
    elastic contact; ``contact`` says which and why."""
    if contact == "rigid":
        rigid.contact = {"contact": {"model": "rigid", "reason": "configured (fit.contact: rigid)"},
                         "kappa_contact": None, "model_comparison": [_comparison_row(rigid.free, "rigid", "exact")]}
        return rigid
    try:
        choice = contacts.fit_contact(data, rigid.free, workers=workers, contact=contact)
    except ComputationError as err:
        if contact == "elastic":
            raise
        reason = f"the contacts could not be compared ({err}); the rigid contact is kept"
        rigid.free.warnings.append(f"contact model: {reason}")
        rigid.contact = {"contact": {"model": "rigid", "reason": reason}, "kappa_contact": None,
                         "model_comparison": [_comparison_row(rigid.free, "rigid", "exact")]}
        return rigid
    doc = contacts.summary(choice)
    doc["models"] = {"rigid": {"d_per_kg_hz": _d_per_kg(rigid), "a1": rigid.free.value("a1")}}
    if choice["contact"]["model"] != "elastic":
        el = choice["fits"].get("elastic")
        if el is not None:  # what the best elastic contact would give, beside the chosen rigid one
            view = contacts.peak_view(data)
            per_kg = float(np.median([d / (w.weight_g * 1e-3) for d, w in zip(el.d_w, view.weights, strict=True)]))
            a1 = float(contacts.fit_amplitude(choice["curves"], el)(np.array([contacts.plateau_centre(rigid.free)]))[0])
            doc["models"]["elastic"] = {"d_per_kg_hz": per_kg, "a1": a1,
                                        "kappa_contact": None if math.isinf(el.kappa) else el.kappa,
                                        "note": "the comparison's best elastic fit (peak-tracked points)"}
        rigid.contact = doc
        return rigid
    kappa = choice["kappa_contact"]["value"]
    if kappa is None:  # configured elastic, and the profile is lowest at the rigid limit (kappa -> infinity)
        bound = choice["kappa_contact"].get("lower_bound")
        doc["contact"]["reason"] += ("; the data prefer the rigid limit: the profile is lowest at kappa_contact -> "
                                     "infinity" + (f" (kappa_contact > {bound:.3g} at 95 %)" if bound else "")
                                     + ", so the elastic fit is the rigid one with kappa_contact at its bound, "
                                     "not determined")
        doc["kappa_contact"] = {**choice["kappa_contact"], "at_bound": True, "determined": False}
        rigid.free.extra["at_bounds"] = [*(rigid.free.extra.get("at_bounds") or []),
                                         "kappa_contact (the rigid limit: fit.contact rigid or auto fits these data)"]
        rigid.contact = doc
        return rigid
    out = _refit_exact(data, analytic, workers, start=rigid.free, contact={
        "kappa": kappa, "theta": choice["fits"]["elastic"].theta,
        "a1_kappa_stderr": contacts.plateau_stderr(choice, rigid.free)})
    out.comparison["rigid_free"] = rigid.free.to_dict()
    doc["models"]["elastic"] = {"d_per_kg_hz": _d_per_kg(out), "a1": out.free.value("a1"), "kappa_contact": kappa}
    out.contact = doc
    return out


def _refit_exact(data: DamperData, fit: DamperFit, workers, contact=None, start=None):
    """The full-shape exact fit (:func:`benchfit.fits.exact_fit.refit_exact`)."""
    return refit_exact(data, fit, workers, contact=contact, start=start)
