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

import dataclasses
import math
from dataclasses import dataclass, field

import lmfit
import numpy as np

from benchfit.errors import ComputationError, InputError
from benchfit.fitresult import FitResult, Parameter, from_lmfit
from benchfit.fits import gate
from benchfit.model import FOUR_OVER_PI, branch_regime, branch_response, reduced_slip_onset_amplitude

#: what a damper-on sweep is: a drive sweep tracking the peak in frequency, a drive sweep held at one
#: frequency, or a frequency sweep at one drive
SWEEP_KINDS = ("peak", "fixed", "frequency")


@dataclass(frozen=True)
class SweepInfo:
    """One measured sweep of a weight: its kind, where it comes from, its direction and gain factor.

    ``gain`` indexes the fit's relative gain factors (a repeat of a weight's drive sweep, whose
    chain gain may have drifted); None is the reference gain 1 (the first sweep of a weight and
    every frequency sweep).
    """

    kind: str = "peak"
    table: str = ""
    direction: str = "up"
    gain: int | None = None
    omega: float | None = None  # fixed-frequency drive sweep: the drive frequency / f0
    drive_v: float | None = None  # frequency sweep: its drive


@dataclass(frozen=True)
class WeightCurve:
    """Every damper-on point of one damper weight: one drive sweep (peak tracked) by default, or several
    sweeps (repeats, fixed-frequency drive sweeps, frequency sweeps) joined by :func:`join_sweeps`."""

    weight_g: float
    drive_v: np.ndarray
    detuning_hz: np.ndarray
    detuning_err_hz: np.ndarray | None = None
    freq_hz: np.ndarray | None = None
    table: str = ""  # where the points come from, for the outlier list
    lines: np.ndarray | None = None
    reading_v: np.ndarray | None = None
    #: per point, the index into ``sweeps`` (None: every point belongs to one peak-tracked sweep)
    sweep: np.ndarray | None = None
    sweeps: tuple = ()
    #: per point, the drive frequency / f0 (fixed-frequency and frequency sweeps; NaN for peak-tracked points)
    omega: np.ndarray | None = None

    def sweep_list(self):
        return self.sweeps or (SweepInfo("peak", self.table),)

    def sweep_of_point(self):
        n = np.asarray(self.drive_v).size
        return np.zeros(n, int) if self.sweep is None else np.asarray(self.sweep, int)

    def kinds(self):
        """Each point's sweep kind."""
        names = np.array([s.kind for s in self.sweep_list()])
        return names[self.sweep_of_point()]

    def gain_index(self):
        """Each point's gain-factor index, -1 for the reference gain."""
        idx = np.array([-1 if s.gain is None else s.gain for s in self.sweep_list()])
        return idx[self.sweep_of_point()]

    def tables(self):
        """Each point's source table."""
        names = np.array([s.table or self.table for s in self.sweep_list()], dtype=object)
        return names[self.sweep_of_point()]


def join_sweeps(curves):
    """One :class:`WeightCurve` from several single-sweep curves of the same weight (``sweeps`` of length 1 each)."""
    if len(curves) == 1:
        return curves[0]
    w = curves[0].weight_g
    if any(c.weight_g != w for c in curves):
        raise InputError("join_sweeps: the curves are of different weights")

    def cat(attr, fill=np.nan):
        parts = [getattr(c, attr) for c in curves]
        if all(p is None for p in parts):
            return None
        return np.concatenate([np.asarray(p, float) if p is not None else np.full(np.asarray(c.drive_v).size, fill)
                               for p, c in zip(parts, curves, strict=True)])

    sweeps = tuple(c.sweep_list()[0] for c in curves)
    sweep = np.concatenate([np.full(np.asarray(c.drive_v).size, k) for k, c in enumerate(curves)])
    errs = [c.detuning_err_hz for c in curves]
    return WeightCurve(w, cat("drive_v"), cat("detuning_hz"),
                       detuning_err_hz=cat("detuning_err_hz") if all(e is not None for e in errs) else None,
                       freq_hz=cat("freq_hz"), table=curves[0].table, lines=cat("lines", fill=-1),
                       reading_v=cat("reading_v"), sweep=sweep, sweeps=sweeps, omega=cat("omega"))


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior (value, standard error) and where it comes from."""

    value: float
    stderr: float
    source: str = ""


@dataclass
class DamperData:
    """Everything the global fit uses, in hertz and volts."""

    off_drive_v: np.ndarray
    off_detuning_hz: np.ndarray
    weights: list
    xi1: Prior
    omega1: Prior | None  # from the common-mode sweep; None if not measured
    eps: Prior  # from the configuration (masses)
    omega1_config: Prior | None = None  # from configured eps, p when no common mode
    off_detuning_err_hz: np.ndarray | None = None
    scale_rel_err: float = 0.0  # calibration scale uncertainty (relative) of every detuning
    #: the chain's relative noise: rms scatter of the damper-off drive sweep about its line (the gate's noise model)
    chain_rel_noise: float | None = None
    #: the damper-off drive sweep's power-law check, {"exponent", "exponent_stderr"}
    off_linearity: dict | None = None
    #: "linear", "soft_l1" or "huber" on the data residuals (the priors stay Gaussian)
    loss: str = "soft_l1"
    off_table: str = "damper_off_drive"
    off_lines: np.ndarray | None = None
    off_reading_v: np.ndarray | None = None
    #: relative standard deviation of the Gaussian prior on each repeat's gain factor about 1
    gain_prior_rel: float = 0.05

    @property
    def n_gains(self):
        """How many relative gain factors the fit has (one per repeated drive sweep)."""
        idx = [s.gain for w in self.weights for s in w.sweep_list() if s.gain is not None]
        return max(idx) + 1 if idx else 0

    @property
    def needs_exact(self):
        """Whether a sweep can be modelled only by the exact simulator (fixed-frequency or frequency sweeps)."""
        return any(s.kind != "peak" for w in self.weights for s in w.sweep_list())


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


def _dkey(k):
    return f"d_w{k}"


def _validate(data: DamperData):
    if not data.weights:
        raise InputError("the damper fit needs at least one damper-on drive sweep")
    seen = set()
    for w in data.weights:
        if not (w.weight_g > 0 and math.isfinite(w.weight_g)):
            raise InputError(f"damper weight must be > 0 g, got {w.weight_g}")
        if w.weight_g in seen:
            raise InputError(f"damper weight {w.weight_g:g} g appears twice")
        seen.add(w.weight_g)
        for arr, name in ((w.drive_v, "drive"), (w.detuning_hz, "detuning")):
            a = np.asarray(arr, dtype=float)
            if a.size < 3 or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise InputError(f"damper-on sweep at {w.weight_g:g} g: {name} values must be >= 3 finite "
                                 f"numbers > 0")
        kinds = w.kinds()
        if not np.any(np.isin(kinds, ("peak", "fixed"))):
            raise InputError(f"{w.weight_g:g} g: only frequency sweeps; a frequency sweep at one drive cannot fix "
                             f"the friction scale alone (give a drive sweep of this weight)")
        for s in w.sweep_list():
            if s.kind not in SWEEP_KINDS:
                raise InputError(f"{w.weight_g:g} g: unknown sweep kind {s.kind!r} (expected {', '.join(SWEEP_KINDS)})")
            if s.direction not in ("up", "down"):
                raise InputError(f"{w.weight_g:g} g: sweep direction must be up or down, got {s.direction!r}")
        if np.any(kinds != "peak"):
            om = np.asarray(w.omega, float)[kinds != "peak"] if w.omega is not None else np.array([np.nan])
            if not np.all(np.isfinite(om)) or np.any(om <= 0):
                raise InputError(f"{w.weight_g:g} g: a fixed-frequency or frequency sweep needs its drive "
                                 f"frequency at every point")
    if data.n_gains and not (data.gain_prior_rel > 0 and math.isfinite(data.gain_prior_rel)):
        raise InputError(f"the repeats' gain prior must be > 0, got {data.gain_prior_rel}")


def _start_values(data: DamperData):
    off_slope = float(np.median(np.asarray(data.off_detuning_hz) / np.asarray(data.off_drive_v)))
    xi1 = data.xi1.value
    g = 2.0 * xi1 * off_slope
    om = data.omega1 or data.omega1_config
    omega1 = om.value
    # the stick branch: the lowest drives of every weight
    low = []
    for w in data.weights:
        order = np.argsort(w.drive_v)
        k = order[: max(2, len(order) // 8)]
        low.extend(np.asarray(w.detuning_hz)[k] / np.asarray(w.drive_v)[k])
    s_stick = float(np.median(low))
    zeta = g / (2.0 * s_stick * omega1)
    c = max(zeta - xi1, 1e-3 * xi1)
    a1 = float(model_a1(omega1, c))
    d0 = []
    for w in data.weights:
        v, y = np.asarray(w.drive_v, float), np.asarray(w.detuning_hz, float)
        # one drive sweep of the weight (repeats would repeat its drives; frequency sweeps hold one)
        first = next(k for k, s in enumerate(w.sweep_list()) if s.kind != "frequency")
        sel = w.sweep_of_point() == first
        v, y = v[sel], y[sel]
        order = np.argsort(v)
        v, y = v[order], y[order]
        slope = np.gradient(np.log(y), np.log(v))
        flat = y[slope < 0.5]
        d0.append(float(np.median(flat)) / a1 if flat.size else 2.0 * y.max() / a1)
    return g, xi1, c, omega1, a1, d0


def _classify(data, g, d, xi1, c, omega1, a1):
    """Count, per weight, the points in each regime at the given parameters (Eq. 9's branches)."""
    out = []
    for w, reg in zip(data.weights, _regime_of_points(data, g, d, xi1, c, omega1, a1), strict=True):
        reg = np.asarray(reg)
        out.append({"weight_g": w.weight_g, "stick": int(np.sum(reg == "stick")),
                    "plateau": int(np.sum(reg == "plateau")), "large_motion": int(np.sum(reg == "large_motion"))})
    return out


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


def _fit_once(data: DamperData, proportional, a1_free, start, omega1_vary):
    """Fit once; the data residuals are scaled by their own noise estimate, the priors are not.

    lmfit's usual covariance scaling by the reduced chi-square would shrink the priors' widths
    along with the data's (an undetermined Omega1 would come out far more precise than its
    prior). Instead the data residuals are divided by their rms from a first pass (the noise
    level in log detuning, or the Birge ratio when per-point errors are given), and the
    covariance is used unscaled.
    """
    # first pass: residuals in log units (or in their given errors); a robust loss then needs a scale,
    # the chain's noise from the damper-off drive sweep
    weighted = data.off_detuning_err_hz is not None and all(w.detuning_err_hz is not None for w in data.weights)
    f1 = 1.0 if weighted or not data.chain_rel_noise else max(data.chain_rel_noise, 1e-3)
    result, dv, n_prior = _fit_scaled(data, proportional, a1_free, start, omega1_vary, 1.0, f_scale=f1)
    prep = _Prepared.of(data)
    raw = _standardised(prep, _analytic_log_residuals(data, result.params, dv, a1_free))
    noise = _noise_scale(raw, result.nvarys, data.loss)
    start2 = tuple(result.params[k].value for k in ("g", "xi1", "c", "omega1", "a1")) + (dv, prep.gains(result.params))
    result, dv, n_prior = _fit_scaled(data, proportional, a1_free, start2, omega1_vary, noise)
    result.benchfit_noise = noise
    return result, dv, n_prior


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


def _analytic_amplitude(xi1, c, omega1, a1=None):
    a1 = model_a1(omega1, c) if a1 is None else a1
    return lambda q: branch_response(q, xi1 + c, omega1, a1, xi1)


def _fit_scaled(data: DamperData, proportional, a1_free, start, omega1_vary, noise, f_scale=1.0):
    g0, xi10, c0, om0, a10, d0 = start[:6]
    prep = _Prepared.of(data)
    p = lmfit.Parameters()
    p.add("g", value=g0, min=g0 * 1e-3, max=g0 * 1e3)
    p.add("xi1", value=xi10, min=1e-6, max=0.5)
    p.add("c", value=c0, min=0.0, max=0.5)
    p["c"].user_data = {"scale": xi10}  # what "at its bound 0" is measured against (c ~ xi1 on a real bench)
    om_prior = data.omega1 or data.omega1_config
    p.add("omega1", value=om0, min=1.0 + 1e-6, max=10.0, vary=omega1_vary)
    p.add("a1", value=a10, min=1e-3, max=1e4, vary=a1_free)
    prep.add_friction_scales(p, d0, proportional, 1e3)
    prep.add_gains(p, start[6] if len(start) > 6 else None)

    def residual(pp):
        g, xi1, c, om = pp["g"].value, pp["xi1"].value, pp["c"].value, pp["omega1"].value
        amp = _analytic_amplitude(xi1, c, om, pp["a1"].value if a1_free else None)
        parts = [f_scale * robust(r / f_scale, data.loss)
                 for r in prep.data_residual(g, xi1, prep.friction_scales(pp, proportional), amp, noise,
                                             gains=prep.gains(pp))]
        # priors as extra residuals (Gaussian penalties), not scaled by the data noise nor robustified
        parts.append(np.array([(xi1 - data.xi1.value) / data.xi1.stderr]))
        if omega1_vary:
            parts.append(np.array([(om - om_prior.value) / om_prior.stderr]))
        parts.append(prep.gain_priors(pp, data.gain_prior_rel))
        return np.concatenate(parts)

    result = _minimize(residual, p, scale_covar=False)
    n_prior = 1 + (1 if omega1_vary else 0) + prep.n_gains
    return result, prep.friction_scales(result.params, proportional), n_prior


def _minimize(residual, params, **kw):
    """lmfit least squares; lmfit's warnings about a covariance with negative variances are not repeated
    here: the determination gate reports such a covariance as not determined."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="invalid value encountered in sqrt", category=RuntimeWarning)
        return lmfit.minimize(residual, params, method="least_squares", **kw)


def _sig(err, y):
    if err is None:
        return np.ones(np.asarray(y).size)
    return np.maximum(np.asarray(err, float) / np.asarray(y, float), 1e-9)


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


def _comparison_row(fit: FitResult, contact, model):
    n = max(int(fit.n_used or 0), 1)
    chi2 = float(fit.chisqr)
    return {"contact": contact, "model": model, "chi2": chi2, "n_params": int(fit.nvarys),
            "aic": chi2 + 2 * fit.nvarys, "bic": chi2 + fit.nvarys * math.log(n), "kappa_contact": None}


def _d_per_kg(dfit: DamperFit):
    if dfit.proportional is not None:
        return dfit.proportional.value("d_per_kg")
    return dfit.free.extra["d_w_hz"][0] / (dfit.weights_g[0] * 1e-3)


def _choose_contact(data, analytic: DamperFit, rigid: DamperFit, workers, contact):
    """The rigid exact fit, or (when the comparison picks it, or it is configured) the exact fit with the
    elastic contact; ``contact`` says which and why."""
    if contact == "rigid":
        rigid.contact = {"contact": {"model": "rigid", "reason": "configured (fit.contact: rigid)"},
                         "kappa_contact": None, "model_comparison": [_comparison_row(rigid.free, "rigid", "exact")]}
        return rigid
    from benchfit.fits import contact as contacts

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


def points_where(data: DamperData, keep_kind, drop_empty=False):
    """The data with, for each weight, only the points whose sweep kind passes ``keep_kind(kinds)`` (a boolean
    mask per point); with ``drop_empty`` weights left with no point are dropped."""
    weights = []
    for w in data.weights:
        keep = np.asarray(keep_kind(w.kinds()), bool)
        if keep.all():
            weights.append(w)
            continue
        if drop_empty and not keep.any():
            continue

        def sub(a, keep=keep):
            return None if a is None else np.asarray(a)[keep]

        weights.append(dataclasses.replace(
            w, drive_v=sub(w.drive_v), detuning_hz=sub(w.detuning_hz), detuning_err_hz=sub(w.detuning_err_hz),
            freq_hz=sub(w.freq_hz), lines=sub(w.lines), reading_v=sub(w.reading_v), sweep=sub(w.sweep_of_point()),
            omega=sub(w.omega)))
    return dataclasses.replace(data, weights=weights)


def _analytic_view(data: DamperData):
    """The data the analytic model can take: frequency sweeps left out, fixed-frequency drive sweeps read as
    if peak-tracked (biased low in partial slip; only the exact fit's start then)."""
    if not any(np.any(w.kinds() == "frequency") for w in data.weights):
        return data
    return points_where(data, lambda kinds: kinds != "frequency")


def _fit_analytic(data: DamperData, fit_proportional):
    """The analytic fit of already validated data (:func:`fit_damper` validates)."""
    start = _start_values(data)
    measured = data.omega1 is not None
    if not measured and data.omega1_config is None:
        raise InputError("no common-mode frequency measured and no eps, p in the configuration: "
                         "Omega1 cannot be fixed")
    # Omega1 always varies within its prior: the common-mode value, or the configuration's eps and p
    # with their uncertainty, so that an undetermined Omega1 still carries its uncertainty into every result
    omega1_vary = True
    # first pass with A1 tied to the model, to see which regimes the data reach
    res0, d_fit, n_prior0 = _fit_once(data, False, False, start, omega1_vary)
    pp = res0.params
    regimes = _classify(data, pp["g"].value, d_fit, pp["xi1"].value, pp["c"].value, pp["omega1"].value,
                        float(model_a1(pp["omega1"].value, pp["c"].value)))
    large = [r for r in regimes if r["large_motion"] >= 2]
    a1_free = bool(large)
    start2 = (pp["g"].value, pp["xi1"].value, pp["c"].value, pp["omega1"].value,
              float(model_a1(pp["omega1"].value, pp["c"].value)), d_fit, _Prepared.of(data).gains(pp))
    if a1_free:
        res, d_fit, n_prior = _fit_once(data, False, True, start2, omega1_vary)
    else:
        res, n_prior = res0, n_prior0
    free = _to_result(data, res, d_fit, False, a1_free, omega1_vary, n_prior, regimes)
    prior = data.omega1 or data.omega1_config
    post = free.stderr("omega1")
    if measured:
        om_text = f"fitted with the common-mode prior {prior.value:.5g} +/- {prior.stderr:.2g}"
    else:
        om_text = (f"no common-mode frequency measured: constrained by the prior from the configured eps and p, "
                   f"{prior.value:.5g} +/- {prior.stderr:.2g}, which carries its uncertainty into every result")
        if post is not None and post > 0.5 * prior.stderr:
            om_text += " (the bench curves barely constrain it)"
        free.params["omega1"] = Parameter(free.value("omega1"), post, fixed=False,
                                          note="prior from the configuration (eps, p), not measured")
    ident = {
        "regimes": regimes,
        "a1": ("fitted as an effective plateau amplitude: large-motion points at "
               + ", ".join(f"{r['weight_g']:g} g" for r in large)) if a1_free else
              "tied to the model, A1 = 1/hypot(Omega1^2 - 1, 2 c Omega1): no weight reached large motion, "
              "so the plateau fixes only D_w A1 and D_w inherits the model's A1 (the exact response ramps "
              "a few percent above A1 in partial slip, so D_w is biased high by about as much)",
        "omega1": om_text,
        "eps_p": "eps from the configuration; p = Omega1^2 (1 + eps) - 1 and xi2 = c / sqrt(eps p) follow "
                 "(the 1D bench curves determine only Omega1 and c = xi2 sqrt(eps p))",
    }
    ident["model_bias"] = _model_bias(data, free)
    never_slip = [r["weight_g"] for r in regimes if r["plateau"] + r["large_motion"] == 0]
    for w in never_slip:
        free.warnings.append(f"the {w:g} g sweep never leaves the stick branch: its friction scale is "
                             f"bounded only from below")
    prop = None
    comparison = {}
    if fit_proportional and len(data.weights) >= 2:
        s = (res.params["g"].value, res.params["xi1"].value, res.params["c"].value,
             res.params["omega1"].value, res.params["a1"].value, d_fit)
        resp, dp, npr = _fit_once(data, True, a1_free, s, omega1_vary)
        prop = _to_result(data, resp, dp, True, a1_free, omega1_vary, npr, regimes)
        comparison = _compare(free, prop, data)
    return DamperFit(free=free, proportional=prop, a1_free=a1_free, identifiability=ident,
                     weights_g=[w.weight_g for w in data.weights], comparison=comparison)


def _model_bias(data: DamperData, fit: FitResult):
    """How the analytic model departs from the exact dynamics here: the partial-slip ramp (from the
    simulator at the fitted shape) and the peak's move above Omega1 (from the tracked frequencies)."""
    out = {}
    try:
        from benchfit.simulate import peak_over_frequency

        eps, p, xi1, xi2 = exact_shape_parameters(fit, data.eps.value)
        a1 = float(model_a1(fit.value("omega1"), fit.value("c")))
        q_mid = math.sqrt(2 * (xi1 + fit.value("c")) * fit.value("omega1") * a1 * (FOUR_OVER_PI + 2 * xi1 * a1))
        peak = peak_over_frequency(eps, p, xi1, xi2, q_mid)
        if peak.converged:
            out["exact_plateau_over_a1"] = peak.amplitude / a1
            out["exact_peak_omega_over_omega1"] = peak.omega / fit.value("omega1")
            out["at_q"] = q_mid
    except InputError as exc:
        out["simulation"] = f"not simulated: {exc}"
    shifts = {}
    for w in data.weights:
        if w.freq_hz is None:
            continue
        f = np.asarray(w.freq_hz, float)
        order = np.argsort(w.drive_v)
        f = f[order]
        low = float(np.median(f[: max(2, f.size // 8)]))
        shifts[f"{w.weight_g:g} g"] = float(f.max() / low)
    if shifts:
        out["tracked_peak_frequency_rise"] = shifts
    text = ["the analytic model has a flat plateau at A1 with the resonance at Omega1"]
    if "exact_plateau_over_a1" in out:
        text.append(f"the exact response at q = {out['at_q']:.3g} is {100 * (out['exact_plateau_over_a1'] - 1):.1f} % "
                    f"above A1, at {out['exact_peak_omega_over_omega1']:.4f} Omega1")
    if shifts:
        text.append("the measured peak frequency rises with the drive by a factor of "
                    + ", ".join(f"{v:.4f} ({k})" for k, v in shifts.items()))
    out["summary"] = "; ".join(text)
    return out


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


def _regime_of_points(data, g, d, xi1, c, omega1, a1):
    """Each point's regime at the given parameters: stick, plateau or large_motion (Eqs. 7, 10)."""
    return [branch_regime(g * np.asarray(w.drive_v, float) / dw, xi1 + c, omega1, a1, xi1).tolist()
            for w, dw in zip(data.weights, d, strict=True)]


def _analytic_log_residuals(data, pp, d_fit, a1_free):
    amp = _analytic_amplitude(pp["xi1"].value, pp["c"].value, pp["omega1"].value,
                              pp["a1"].value if a1_free else None)
    prep = _Prepared.of(data)
    return prep.log_residuals(pp["g"].value, pp["xi1"].value, d_fit, amp, gains=prep.gains(pp))


#: a point whose standardised residual exceeds this is listed as an outlier (never dropped)
OUTLIER_SIGMA = 4.0


def _flag_outliers(data, fit, res):
    """List the points whose residual, in units of the data's own (robust) noise, exceeds OUTLIER_SIGMA."""
    prep = _Prepared.of(data)
    raw = _standardised(prep, fit.extra["log_residuals"])
    noise = getattr(res, "benchfit_noise", None) or _noise_scale(raw, res.nvarys, data.loss)
    z = raw / noise
    sizes = [prep.off_v.size] + [c[0].size for c in prep.curves]
    blocks = np.split(z, np.cumsum(sizes)[:-1])
    out = []
    n_off = prep.off_v.size
    sources = [(np.full(n_off, data.off_table, dtype=object), None, data.off_lines, prep.off_v, data.off_reading_v,
                np.zeros(n_off, bool))]
    for w in data.weights:
        freq_points = w.kinds() == "frequency"
        x = np.asarray(w.drive_v, float).copy()
        if freq_points.any() and w.freq_hz is not None:
            x[freq_points] = np.asarray(w.freq_hz, float)[freq_points]
        tables = w.tables() if (w.sweeps or w.table) else np.full(x.size, f"damper_{w.weight_g:g}g", dtype=object)
        sources.append((tables, w.weight_g, w.lines, x, w.reading_v, freq_points))
    for (tables, weight, lines, x, reading, is_freq), zb in zip(sources, blocks, strict=True):
        for i in np.flatnonzero(np.abs(zb) > OUTLIER_SIGMA):
            line = lines[i] if lines is not None else None
            out.append({"table": str(tables[i]), "line": int(line) if line is not None and line >= 0 else None,
                        "x": float(x[i]), "x_is": "freq_hz" if is_freq[i] else "drive_v",
                        "reading_v": float(reading[i]) if reading is not None else None,
                        "residual_sigma": float(zb[i]), "weight_g": weight})
    fit.extra["outliers"] = out
    fit.extra["outlier_mask"] = {"off": (np.abs(blocks[0]) > OUTLIER_SIGMA).tolist(),
                                 "weights": [(np.abs(b) > OUTLIER_SIGMA).tolist() for b in blocks[1:]]}
    fit.extra["loss"] = data.loss
    fit.extra["residual_noise_scale"] = noise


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


def _repeats(data, fit):
    """Each repeated drive sweep: its weight, table and fitted relative gain (the first sweep has gain 1)."""
    out = []
    for w in data.weights:
        for s in w.sweep_list():
            if s.gain is None:
                continue
            p = fit.params.get(f"gain{s.gain}")
            out.append({"weight_g": w.weight_g, "table": s.table, "gain_index": s.gain,
                        "gain": p.value if p is not None else None, "gain_stderr": p.stderr if p is not None else None,
                        "prior_rel": data.gain_prior_rel})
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


def _refit_exact(data: DamperData, fit: DamperFit, workers, contact=None, start=None):
    """The full-shape exact fit (:func:`benchfit.fits.exact_fit.refit_exact`)."""
    from benchfit.fits.exact_fit import refit_exact

    return refit_exact(data, fit, workers, contact=contact, start=start)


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
