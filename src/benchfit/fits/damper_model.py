"""The analytic maximum response the damper fit compares with the bench curves (Eqs. 4, 5, 9, 10), each point's
regime on it, the nondimensional shape behind a fit, and the fitted frequency-sweep curves for the report."""

import math

import numpy as np

from benchfit.errors import InputError
from benchfit.fitresult import FitResult
from benchfit.model import FOUR_OVER_PI, branch_regime, branch_response, reduced_slip_onset_amplitude


def model_a1(omega1, c):
    """A1 = 1 / hypot(Omega1^2 - 1, 2 c Omega1)  (Eq. 5 with p - eps Omega1^2 = Omega1^2 - 1)."""
    return reduced_slip_onset_amplitude(omega1, c)


def damper_on_detuning(drive_v, g, d_w, xi1, c, omega1, a1=None):
    """df = D_w A(g V / D_w) for one weight, in Hz."""
    a1 = model_a1(omega1, c) if a1 is None else a1
    q = g * np.asarray(drive_v, dtype=float) / d_w
    return d_w * branch_response(q, xi1 + c, omega1, a1, xi1)


def damper_off_detuning(drive_v, g, xi1):
    """df = g V / (2 xi1) at the inner-conductor resonance."""
    return g * np.asarray(drive_v, dtype=float) / (2.0 * xi1)


def _analytic_amplitude(xi1, c, omega1, a1=None):
    a1 = model_a1(omega1, c) if a1 is None else a1
    return lambda q: branch_response(q, xi1 + c, omega1, a1, xi1)


def _regime_of_points(data, g, d, xi1, c, omega1, a1):
    """Each point's regime at the given parameters: stick, plateau or large_motion (Eqs. 7, 10)."""
    return [branch_regime(g * np.asarray(w.drive_v, float) / dw, xi1 + c, omega1, a1, xi1).tolist()
            for w, dw in zip(data.weights, d, strict=True)]


def _classify(data, g, d, xi1, c, omega1, a1):
    """Count, per weight, the points in each regime at the given parameters (Eq. 9's branches)."""
    out = []
    for w, reg in zip(data.weights, _regime_of_points(data, g, d, xi1, c, omega1, a1), strict=True):
        reg = np.asarray(reg)
        out.append({"weight_g": w.weight_g, "stick": int(np.sum(reg == "stick")),
                    "plateau": int(np.sum(reg == "plateau")), "large_motion": int(np.sum(reg == "large_motion"))})
    return out


def exact_shape_parameters(fit: FitResult, eps):
    """(eps, p, xi1, xi2) of the nondimensional model behind a fit (eps from the configuration): the exact fit's
    own shape when it has one (with an elastic contact p and xi2 follow from its stuck common mode, not the
    rigid relation), else p = Omega1^2 (1 + eps) - 1 and xi2 = c / sqrt(eps p)."""
    sh = fit.extra.get("shape")
    if sh:
        return sh["eps"], sh["p"], sh["xi1"], sh["xi2"]
    om, c, xi1 = fit.value("omega1"), fit.value("c"), fit.value("xi1")
    p = om**2 * (1 + eps) - 1
    if p <= eps:
        raise InputError(f"fitted Omega1 = {om:.5g} with eps = {eps:g} gives p = {p:.4g} <= eps")
    xi2 = c / math.sqrt(eps * p)
    return eps, p, xi1, min(max(xi2, 1e-9), 0.99)


def _frequency_sweep_curves(data, g, d_w, amps, gains):
    """Measured and fitted detuning of every frequency sweep (for the report), in Hz."""
    out = []
    lg = np.concatenate([[1.0], gains])
    for w, dw, amp in zip(data.weights, d_w, amps, strict=True):
        if not np.any(w.kinds() == "frequency"):
            continue
        a = amp(g * np.asarray(w.drive_v, float) / dw) * dw * lg[w.gain_index() + 1]
        of_point = w.sweep_of_point()
        for s_idx, s in enumerate(w.sweep_list()):
            idx = np.flatnonzero(of_point == s_idx)
            if s.kind != "frequency" or idx.size == 0:
                continue
            order = idx[np.argsort(np.asarray(w.omega, float)[idx])]
            f = np.asarray(w.freq_hz, float)[order] if w.freq_hz is not None else np.asarray(w.omega)[order]
            out.append({"weight_g": w.weight_g, "table": s.table, "drive_v": float(np.asarray(w.drive_v)[idx[0]]),
                        "direction": s.direction, "freq_hz": f.tolist(),
                        "measured_hz": np.asarray(w.detuning_hz, float)[order].tolist(),
                        "fitted_hz": a[order].tolist()})
    return out


def plateau_q(theta):
    """q at the geometric centre of the damping-effective range (q1, q3) of the rigid model (Eqs. 5, 10)."""
    xi1, c, om = theta["xi1"], theta["c"], theta["omega1"]
    a1m = float(model_a1(om, c))
    return math.sqrt(2 * (xi1 + c) * om * a1m * (FOUR_OVER_PI + 2 * xi1 * a1m))
