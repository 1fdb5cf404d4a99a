"""Damper-off fits: the inner-conductor mode (f0, Q, xi1) and the damper-on common mode.

- :func:`fit_resonance`: a driven linear oscillator's line shape over a frequency sweep,
  A(f) = A0 / sqrt((1 - (f/f0)^2)^2 + (f/(Q f0))^2), xi = 1/(2Q) (Eq. 2 with f_N = 0);
- :func:`fit_ringdown`: an exponential envelope E0 exp(-t/tau) + floor, Q = pi f0 tau;
- :func:`compare_damping`: xi1 from the sweep against xi1 from the ringdown;
- :func:`fit_drive_linearity`: df = c V^n on the damper-off drive sweep (n expected 1),
  and the slope c with n = 1;
- :func:`common_mode`: Omega1 = f_common / f0 (Eq. 3) from two resonance fits.

Residuals are in log amplitude (the data span decades and their noise is relative); given
per-point uncertainties weight them, otherwise the standard errors are scaled by the
reduced chi-square (lmfit's default).
"""

import math
from dataclasses import dataclass

import lmfit
import numpy as np

from benchfit.errors import InputError
from benchfit.fitresult import FitResult, Parameter, from_lmfit


def oscillator_amplitude(f, a0, f0, q):
    """Driven linear oscillator: a0 / sqrt((1 - (f/f0)^2)^2 + (f/(q f0))^2).

    This is lmfit's own ``damped_oscillator`` line shape with sigma = xi = 1/(2Q).
    """
    return lmfit.lineshapes.damped_oscillator(np.asarray(f, dtype=float), a0, f0, 1.0 / (2.0 * q))


def _log_sigma(y, err):
    if err is None:
        return np.ones_like(y)
    err = np.asarray(err, dtype=float)
    return np.maximum(err / y, 1e-12)


def _check_xy(x, y, name, n_min):
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise InputError(f"{name}: x and y have different lengths ({x.size} and {y.size})")
    if x.size < n_min:
        raise InputError(f"{name}: {x.size} points, at least {n_min} needed")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise InputError(f"{name}: NaN or inf in the data")
    if np.any(y <= 0):
        raise InputError(f"{name}: amplitudes must be > 0")
    return x, y


def fit_resonance(freq_hz, amplitude, amplitude_err=None, *, name="resonance", excluded=()):
    """f0, Q (and xi = 1/2Q) of a driven mode from a frequency sweep of line amplitudes."""
    f, y = _check_xy(freq_hz, amplitude, name, 4)
    k = int(np.argmax(y))
    f_peak, y_peak = f[k], y[k]
    above = f[y >= y_peak / math.sqrt(2)]
    width = above.max() - above.min() if above.size > 1 else 0.0
    q0 = f_peak / width if width > 0 else f_peak / max(np.median(np.diff(f)), 1e-9)
    q0 = float(np.clip(q0, 2.0, 1e6))
    params = lmfit.Parameters()
    params.add("f0_hz", value=f_peak, min=f.min() * 0.5, max=f.max() * 2.0)
    params.add("q", value=q0, min=0.5, max=1e8)
    params.add("a0", value=y_peak / q0, min=0.0)
    params.add("xi", expr="1/(2*q)")
    sig = _log_sigma(y, amplitude_err)
    logy = np.log(y)

    def residual(p):
        return (np.log(oscillator_amplitude(f, p["a0"].value, p["f0_hz"].value, p["q"].value)) - logy) / sig

    result = lmfit.minimize(residual, params)
    fit = from_lmfit(name, "A0/sqrt((1-(f/f0)^2)^2+(f/(Q f0))^2), log residuals", result, excluded=excluded)
    xi = result.params["xi"]
    fit.params["xi"] = Parameter(float(xi.value), _stderr(xi))
    if not (f.min() < fit.value("f0_hz") < f.max()):
        fit.warnings.append("the fitted resonance lies outside the swept range")
    n_in = int(np.sum(np.abs(f - fit.value("f0_hz")) < fit.value("f0_hz") / fit.value("q")))
    if n_in < 3:
        fit.warnings.append(f"only {n_in} points within the half-power bandwidth: Q is poorly sampled")
    return fit


def _stderr(p):
    return None if p.stderr is None or not math.isfinite(p.stderr) else float(p.stderr)


def fit_ringdown(time_s, envelope, f0_hz, f0_stderr_hz=0.0, *, name="ringdown", excluded=()):
    """tau of an exponential envelope, and Q = pi f0 tau, xi1 = 1/(2 pi f0 tau)."""
    t, y = _check_xy(time_s, envelope, name, 4)
    if f0_hz <= 0:
        raise InputError(f"{name}: f0 must be > 0, got {f0_hz}")
    t = t - t[0]
    half = max(3, t.size // 2)
    slope, icpt = np.polyfit(t[:half], np.log(y[:half]), 1)
    tau0 = -1.0 / slope if slope < 0 else (t[-1] - t[0])
    params = lmfit.Parameters()
    params.add("e0", value=float(math.exp(icpt)), min=0.0)
    params.add("tau_s", value=float(tau0), min=1e-9)
    params.add("floor", value=float(0.1 * y.min()), min=0.0)
    logy = np.log(y)

    def residual(p):
        return np.log(p["e0"] * np.exp(-t / p["tau_s"]) + p["floor"]) - logy

    result = lmfit.minimize(residual, params)
    notes = {}
    if result.params["floor"].value <= 1e-9 * y.max():
        # no measurable floor: the bound makes the covariance singular, so fix it at zero
        params["floor"].set(value=0.0, vary=False)
        result = lmfit.minimize(residual, params)
        notes["floor"] = "fixed at 0 (fitted to its bound)"
    fit = from_lmfit(name, "E0 exp(-t/tau) + floor, log residuals", result, excluded=excluded, notes=notes)
    tau, s_tau = fit.value("tau_s"), fit.stderr("tau_s") or 0.0
    q = math.pi * f0_hz * tau
    s_q = q * math.hypot(s_tau / tau, f0_stderr_hz / f0_hz)
    fit.params["q"] = Parameter(q, s_q)
    fit.params["xi"] = Parameter(1.0 / (2 * q), s_q / (2 * q * q))
    if t[-1] < 2 * tau:
        fit.warnings.append(f"the record covers {t[-1] / tau:.1f} time constants (fewer than 2)")
    return fit


def compare_damping(sweep: FitResult, ringdown: FitResult, n_sigma=2.0):
    """Agreement of xi1 from the sweep and from the ringdown: a dict, with a warning if they differ."""
    a, sa = sweep.value("xi"), sweep.stderr("xi") or 0.0
    b, sb = ringdown.value("xi"), ringdown.stderr("xi") or 0.0
    comb = math.hypot(sa, sb)
    z = abs(a - b) / comb if comb > 0 else math.inf
    out = {"xi_sweep": a, "xi_sweep_stderr": sa, "xi_ringdown": b, "xi_ringdown_stderr": sb,
           "difference_sigma": z, "agree": bool(z <= n_sigma)}
    if not out["agree"]:
        out["warning"] = (f"xi1 from the sweep ({a:.4g} +/- {sa:.2g}) and from the ringdown ({b:.4g} +/- "
                          f"{sb:.2g}) differ by {z:.1f} standard errors")
    return out


def weighted_xi(cmp):
    """Inverse-variance mean of the two xi1 estimates (the sweep's alone if the ringdown has none)."""
    vals = [(cmp["xi_sweep"], cmp["xi_sweep_stderr"]), (cmp["xi_ringdown"], cmp["xi_ringdown_stderr"])]
    vals = [(v, s) for v, s in vals if s and s > 0]
    if not vals:
        return cmp["xi_sweep"], None
    w = np.array([1 / s**2 for _, s in vals])
    v = np.array([x for x, _ in vals])
    return float(np.sum(w * v) / np.sum(w)), float(1 / math.sqrt(np.sum(w)))


def fit_drive_linearity(drive_v, detuning_hz, detuning_err=None, *, name="damper-off drive sweep",
                        excluded=()):
    """Power law df = c V^n (n should be 1) and the slope c (Hz per drive volt) with n = 1."""
    x, y = _check_xy(drive_v, detuning_hz, name, 3)
    if np.any(x <= 0):
        raise InputError(f"{name}: drive amplitudes must be > 0")
    sig = _log_sigma(y, detuning_err)
    lx, ly = np.log(x), np.log(y)
    n0, c0 = np.polyfit(lx, ly, 1)
    params = lmfit.Parameters()
    params.add("log_c", value=float(c0))
    params.add("n", value=float(n0))

    def residual(p):
        return (p["log_c"] + p["n"] * lx - ly) / sig

    power = lmfit.minimize(residual, params)
    params_lin = lmfit.Parameters()
    params_lin.add("log_c", value=float(np.mean(ly - lx)))
    params_lin.add("n", value=1.0, vary=False)
    linear = lmfit.minimize(residual, params_lin)
    fit = from_lmfit(name, "df = c V (log residuals); power law df = c V^n as the linearity check",
                     linear, excluded=excluded, notes={"n": "fixed at 1 (linear oscillator)"})
    lc, s_lc = linear.params["log_c"].value, _stderr(linear.params["log_c"]) or 0.0
    fit.params["slope_hz_per_v"] = Parameter(math.exp(lc), math.exp(lc) * s_lc)
    n, s_n = power.params["n"].value, _stderr(power.params["n"])
    fit.params["exponent"] = Parameter(float(n), s_n, note="power-law fit")
    if s_n is not None and abs(n - 1) > 3 * s_n and abs(n - 1) > 0.03:
        fit.warnings.append(f"response not linear in drive: exponent {n:.3f} +/- {s_n:.3f}")
    return fit


def common_mode(resonance_on: FitResult, resonance_off: FitResult):
    """Omega1 = f_common / f0 (Eq. 3) with its propagated standard error."""
    fc, sc = resonance_on.value("f0_hz"), resonance_on.stderr("f0_hz") or 0.0
    f0, s0 = resonance_off.value("f0_hz"), resonance_off.stderr("f0_hz") or 0.0
    om = fc / f0
    return {"f_common_hz": fc, "f_common_stderr_hz": sc, "f0_hz": f0, "f0_stderr_hz": s0,
            "omega1": om, "omega1_stderr": om * math.hypot(sc / fc, s0 / f0),
            "stiffness_ratio": om**2, "stiffness_ratio_note": "(1+p)/(1+eps) = Omega1^2 (Eq. 3)"}


@dataclass
class DamperOffResult:
    """The damper-off fits (Sec. IV) and the common mode with the damper stuck (Eq. 3).

    Attributes
    ----------
    resonance : FitResult
        f0, Q and xi1 from the low-drive frequency sweep.
    ringdown : FitResult or None
        xi1 from the ringdown envelope, when measured.
    damping_comparison : dict or None
        Sweep against ringdown: difference in standard errors and whether they agree.
    drive_linearity : FitResult
        The damper-off drive sweep: slope (Hz per drive volt) and the power-law exponent.
    xi1 : dict
        ``{"value", "stderr", "source"}``: the xi1 prior of the global fit.
    common_mode_fit : FitResult or None
        The damper-on low-drive sweep (stuck common mode), when measured.
    common_mode : dict or None
        Omega1 = f_common / f0 with its standard error.
    """

    resonance: FitResult
    drive_linearity: FitResult
    xi1: dict
    ringdown: FitResult | None = None
    damping_comparison: dict | None = None
    common_mode_fit: FitResult | None = None
    common_mode: dict | None = None

    FITS = ("resonance", "ringdown", "drive_linearity", "common_mode_fit")

    def fits(self):
        """The fits that exist, by name."""
        return {k: getattr(self, k) for k in self.FITS if getattr(self, k) is not None}

    def to_dict(self):
        out = {}
        for k in ("resonance", "ringdown", "damping_comparison", "drive_linearity", "xi1", "common_mode_fit",
                  "common_mode"):
            v = getattr(self, k)
            out[k] = v.to_dict() if isinstance(v, FitResult) else v
        return out

    @classmethod
    def from_dict(cls, d):
        kw = dict(d)
        for k in cls.FITS:
            kw[k] = FitResult.from_dict(kw[k]) if kw.get(k) else None
        return cls(**kw)
