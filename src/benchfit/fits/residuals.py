"""The residuals every damper fit minimises: the data as log detunings with their relative errors, the friction
scales and gain factors as lmfit parameters, the robust losses, the data's own noise scale and the runs test."""

import math
from dataclasses import dataclass

import lmfit
import numpy as np

from benchfit.errors import InputError
from benchfit.fits.damper_data import DamperData
from benchfit.fits.damper_model import _analytic_amplitude, damper_off_detuning, model_a1


def _dkey(k):
    return f"d_w{k}"


def _runs_z(res):
    """Wald-Wolfowitz runs test z-score on residual signs (strongly negative: structure)."""
    s = np.sign(res[res != 0])
    n1, n2 = int(np.sum(s > 0)), int(np.sum(s < 0))
    if n1 < 2 or n2 < 2:
        return 0.0
    runs = 1 + int(np.sum(s[1:] != s[:-1]))
    n = n1 + n2
    mu = 2 * n1 * n2 / n + 1
    var = 2 * n1 * n2 * (2 * n1 * n2 - n) / (n**2 * (n - 1))
    return (runs - mu) / math.sqrt(var) if var > 0 else 0.0


def _standardised(prep, log_residuals):
    """Log residuals divided by their relative errors (1 when none are given), all points in one array."""
    parts = [np.asarray(log_residuals["off"]) / prep.off_s]
    parts += [np.asarray(r) / c[2] for r, c in zip(log_residuals["weights"], prep.curves, strict=True)]
    return np.concatenate(parts)


def _noise_scale(raw, nvarys, loss):
    """The data's own noise level: rms for least squares; for a robust loss the MAD (1.4826 median |r|),
    which glitches do not inflate."""
    if loss == "linear":
        return float(np.sqrt(np.sum(raw**2) / max(raw.size - nvarys, 1)))
    return float(max(1.4826 * np.median(np.abs(raw)), 1e-12))


def robust(r, loss):
    """Residuals whose sum of squares is the loss's cost: soft_l1 2(sqrt(1 + r^2) - 1), huber r^2 up to 1
    and 2|r| - 1 beyond; linear leaves them. ``r`` is in units of the loss's scale."""
    r = np.asarray(r, dtype=float)
    if loss == "linear":
        return r
    if loss == "soft_l1":
        return np.sign(r) * np.sqrt(2.0 * (np.sqrt(1.0 + r * r) - 1.0))
    if loss == "huber":
        a = np.abs(r)
        return np.where(a <= 1.0, r, np.sign(r) * np.sqrt(np.maximum(2.0 * a - 1.0, 0.0)))
    raise InputError(f"loss must be linear, soft_l1 or huber, got {loss!r}")


@dataclass(frozen=True)
class _Prepared:
    """The data as every damper fit uses them: log detunings and their relative errors, the weights' masses."""

    off_v: np.ndarray
    off_y: np.ndarray
    off_s: np.ndarray
    curves: list  # (drive V, log detuning, relative error) per weight
    masses: list  # kg
    gain_index: list  # per weight, each point's gain-factor index (-1: the reference gain 1)
    n_gains: int = 0

    @classmethod
    def of(cls, data: DamperData):
        return cls(off_v=np.asarray(data.off_drive_v, float), off_y=np.log(np.asarray(data.off_detuning_hz, float)),
                   off_s=_sig(data.off_detuning_err_hz, data.off_detuning_hz),
                   curves=[(np.asarray(w.drive_v, float), np.log(np.asarray(w.detuning_hz, float)),
                            _sig(w.detuning_err_hz, w.detuning_hz)) for w in data.weights],
                   masses=[w.weight_g * 1e-3 for w in data.weights],
                   gain_index=[w.gain_index() for w in data.weights], n_gains=data.n_gains)

    def add_gains(self, params, start=None):
        """One relative gain factor ``gain<j>`` per repeated drive sweep, within 0.5 .. 2."""
        for j in range(self.n_gains):
            params.add(f"gain{j}", value=1.0 if start is None else start[j], min=0.5, max=2.0)

    def gains(self, params):
        return np.array([params[f"gain{j}"].value for j in range(self.n_gains)])

    def gain_priors(self, params, rel):
        """The gain factors' Gaussian prior residuals, (gain - 1) / rel."""
        return (self.gains(params) - 1.0) / rel

    def add_friction_scales(self, params, d0, proportional, span):
        """D_w per weight (``d_w<k>``), or one ``d_per_kg`` with D_w = d m_w, each within start / span .. x span."""
        if proportional:
            dscale = float(np.median([dw / m for dw, m in zip(d0, self.masses, strict=True)]))
            params.add("d_per_kg", value=dscale, min=dscale / span, max=dscale * span)
        else:
            for k, dw in enumerate(d0):
                params.add(_dkey(k), value=dw, min=dw / span, max=dw * span)

    def friction_scales(self, params, proportional):
        """D_w of every weight from the parameters."""
        if proportional:
            return [params["d_per_kg"].value * m for m in self.masses]
        return [params[_dkey(k)].value for k in range(len(self.masses))]

    def data_residual(self, g, xi1, d_w, on_amplitude, noise=1.0, gains=None):
        """Log residuals, off sweep then each weight, divided by their relative errors (and ``noise``).

        ``on_amplitude(q)`` is the damper-on model's nondimensional response at drive q of every point
        (analytic, Eq. 9, or the exact simulator), or a list of such functions, one per weight:
        df = G_r D_w A(g V / D_w), with G_r the point's sweep gain factor (1 for a weight's first sweep).
        """
        parts = [(np.log(damper_off_detuning(self.off_v, g, xi1)) - self.off_y) / (self.off_s * noise)]
        amps = on_amplitude if isinstance(on_amplitude, (list, tuple)) else [on_amplitude] * len(self.curves)
        lg = np.log(np.concatenate([[1.0], gains])) if gains is not None and len(gains) else None
        for (v, ly, sg), dw, amp, gi in zip(self.curves, d_w, amps, self.gain_index, strict=True):
            lm = np.log(dw * amp(g * v / dw))
            if lg is not None:
                lm = lm + lg[gi + 1]
            parts.append((lm - ly) / (sg * noise))
        return parts

    def log_residuals(self, g, xi1, d_w, on_amplitude, gains=None):
        """Log model minus log data (unweighted), the determination gate's input."""
        parts = self.data_residual(g, xi1, d_w, on_amplitude, gains=gains)
        return {"off": (parts[0] * self.off_s).tolist(),
                "weights": [(r * c[2]).tolist() for r, c in zip(parts[1:], self.curves, strict=True)]}


def _sig(err, y):
    if err is None:
        return np.ones(np.asarray(y).size)
    return np.maximum(np.asarray(err, float) / np.asarray(y, float), 1e-9)


def _minimize(residual, params, **kw):
    """lmfit least squares; lmfit's warnings about a covariance with negative or zero variances (a square root
    of a negative number, a correlation divided by a zero error) are not repeated here: the determination gate
    reports such a covariance as not determined."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="invalid value encountered in sqrt", category=RuntimeWarning)
        warnings.filterwarnings("ignore", message="divide by zero encountered in scalar divide",
                                category=RuntimeWarning)
        return lmfit.minimize(residual, params, method="least_squares", **kw)


def _at_bounds(res):
    """Free parameters that ended at a bound: within 1e-6 of a nonzero bound, or within 1e-3 of the
    starting value's magnitude of a bound at zero."""
    out = []
    for k, p in res.params.items():
        if not p.vary or p.expr is not None:
            continue
        for b in (p.min, p.max):
            if not np.isfinite(b):
                continue
            scale = (p.user_data or {}).get("scale") if isinstance(p.user_data, dict) else None
            if scale is None:
                scale = abs(p.init_value if p.init_value is not None else p.value)
            tol = 1e-6 * abs(b) if b != 0 else 1e-3 * scale
            if abs(p.value - b) <= tol:
                out.append(f"{k} = {p.value:.4g}")
    return out


def _a1_stderr(res):
    if res.covar is None:
        return None
    names = res.var_names
    om, c = res.params["omega1"].value, res.params["c"].value
    h = 1e-7
    grad = np.zeros(len(names))
    for i, n in enumerate(names):
        if n == "omega1":
            grad[i] = (model_a1(om + h, c) - model_a1(om - h, c)) / (2 * h)
        elif n == "c":
            grad[i] = (model_a1(om, c + h) - model_a1(om, max(c - h, 0))) / (c + h - max(c - h, 0))
    return float(math.sqrt(max(grad @ res.covar @ grad, 0.0)))


def _analytic_log_residuals(data, pp, d_fit, a1_free):
    amp = _analytic_amplitude(pp["xi1"].value, pp["c"].value, pp["omega1"].value,
                              pp["a1"].value if a1_free else None)
    prep = _Prepared.of(data)
    return prep.log_residuals(pp["g"].value, pp["xi1"].value, d_fit, amp, gains=prep.gains(pp))
