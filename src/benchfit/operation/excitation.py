"""The excitation a cryomodule really sees, inferred from an online detuning record.

With the installed damper stuck the cavity is linear, so the online detuning spectrum is the
tip-force spectrum through the stuck transfer of the bench-fitted model, moved to 4.2 K:

- **Cold cavity.** Young's modulus rises by ``rise`` on cooling: k1 and k2 rise by (1 + rise)
  (p unchanged), the masses, mu N, phi_d and S do not. The mechanical frequencies rise by
  sqrt(1 + rise), and detuning per unit force falls by 1 / (1 + rise): the cold stick response
  and the cold plateau are the bench values divided by (1 + rise) (:func:`cold_detuning_factor`).
  The paper carries the bench plateau into operation unchanged; benchfit uses the physical
  scaling by default and says so.
- **Stuck transfer.** Detuning per tip force (Eq. 3 in physical units), with the online mode
  frequency f_m and damping zeta that the record's spectrum shows:
  df / F = S / (k1_cold (1 + p)) / (1 - r^2 + 2 i zeta r),  r = f / f_m.
- **Mode fit** (:func:`fit_mode`): the one-sided Welch spectrum of the detuning near the mode is
  fitted by a second-order resonance on a flat background, L / ((1 - r^2)^2 + (2 zeta r)^2) + B,
  in log units with the Welch estimator's own scatter (1/sqrt(segments)), with lmfit: f_m, zeta,
  L and B with standard errors.
- **Force spectral density** (:func:`force_psd`): S_F(f) = (S_df(f) - B) |k1_cold (1 + p) / S|^2
  |1 - r^2 + 2 i zeta r|^2, which for the fitted resonance is the constant
  S_F = L (k1_cold (1 + p) / S)^2 (N^2/Hz, one-sided): a white force near the mode.
- **Checks** (:func:`assess_mode`): a least-squares fit finds a "resonance" in any spectrum, white noise
  included, so the inferred force is used only when the fit earns it: it succeeded, f_m, zeta and L are
  determined (finite errors, relative errors of zeta and L at most 1/2, f_m known to within its own
  half-width), nothing sits at a bound, the reduced chi-square is at most 4, f_m lies within the stated
  tolerance of the cold stuck mode the bench predicts, the resonance stands 10 dB above its background, and
  it is broadband (wider than three lines of the spectrum, and not a line the microphonics stage names
  narrow). A record that fails any check is unreliable, with the checks that failed.
"""

import math
from dataclasses import dataclass

import lmfit
import numpy as np
from scipy import signal

from benchfit.errors import InputError


def cold_detuning_factor(rise):
    """Detuning per unit force (and the plateau) at 4.2 K over the bench value: 1 / (1 + rise)."""
    if not (rise >= 0 and math.isfinite(rise)):
        raise InputError(f"the Young's modulus rise must be >= 0, got {rise}")
    return 1.0 / (1.0 + rise)


def cold_frequency_factor(rise):
    """Mechanical frequencies at 4.2 K over the bench values: sqrt(1 + rise)."""
    return math.sqrt(1.0 / cold_detuning_factor(rise))


@dataclass(frozen=True)
class ModeFit:
    """The mode of an online detuning spectrum: frequency, damping ratio, level and background, with errors."""

    f_mode_hz: float
    f_mode_stderr_hz: float
    zeta: float
    zeta_stderr: float
    level_hz2_per_hz: float  # L: the resonance's spectral density scale (Hz^2/Hz at r -> 0)
    level_stderr: float
    background_hz2_per_hz: float
    n_segments: int
    band_hz: tuple
    redchi: float
    success: bool
    resolution_hz: float = math.nan  # the Welch estimate's line spacing
    at_bound: tuple = ()  # parameters that ended at a bound of the fit

    @property
    def peak_over_background(self):
        """The resonance's peak density L / (2 zeta)^2 over the flat background (inf with no background)."""
        peak = self.level_hz2_per_hz / (2 * self.zeta) ** 2
        return peak / self.background_hz2_per_hz if self.background_hz2_per_hz > 0 else math.inf

    @property
    def width_hz(self):
        """The resonance's half-power width, 2 zeta f_m."""
        return 2 * self.zeta * self.f_mode_hz

    def psd(self, f):
        r = np.asarray(f, float) / self.f_mode_hz
        return self.level_hz2_per_hz / ((1 - r**2) ** 2 + (2 * self.zeta * r) ** 2) + self.background_hz2_per_hz


def welch_psd(detuning_hz, fs, seconds_per_segment=None):
    """One-sided Welch spectral density (Hz^2/Hz) with Hann windows, half overlapping; returns (f, psd, K)
    with K the number of segments (the estimator's relative scatter is about 1/sqrt(K))."""
    x = np.asarray(detuning_hz, float)
    n = x.size
    # default: eight segments (15 half-overlapping), long enough to resolve a mode of Q ~ 200 at tens of Hz
    nper = int(seconds_per_segment * fs) if seconds_per_segment else max(256, n // 8)
    nper = min(nper, n)
    f, p = signal.welch(x - x.mean(), fs=fs, nperseg=nper, noverlap=nper // 2, window="hann")
    k = max(1, int((n - nper) // (nper // 2) + 1))
    return f, p, k


def fit_mode(detuning_hz, fs, f_guess_hz, *, band=(0.7, 1.3), seconds_per_segment=None, usable_max_hz=None):
    """Fit the mode near ``f_guess_hz`` of a detuning record sampled at ``fs`` (see the module docstring).

    ``usable_max_hz``: the highest frequency the record represents faithfully (below a decimation filter's
    edge; default the Nyquist frequency): the fitted band stops there.

    Raises
    ------
    InputError
        A record that is not finite, constant (a dead channel), too short to resolve the band, or whose band
        around ``f_guess_hz`` lies beyond ``usable_max_hz``.
    """
    x = np.asarray(detuning_hz, float)
    if x.size < 64 or not np.all(np.isfinite(x)):
        raise InputError(f"the record is too short or not finite for a mode fit ({x.size} samples)")
    if not np.ptp(x) > 0:
        raise InputError(f"the record is constant ({x[0]:g} Hz in all {x.size} samples): a dead channel")
    top = fs / 2 if usable_max_hz is None else min(fs / 2, usable_max_hz)
    if not (0 < f_guess_hz < top):
        raise InputError(f"the mode guess {f_guess_hz:g} Hz is outside the record's usable band (0, {top:g}) Hz")
    f, p, k = welch_psd(x, fs, seconds_per_segment)
    hi = min(band[1] * f_guess_hz, top)
    sel = (f >= band[0] * f_guess_hz) & (f <= hi) & (p > 0)
    df = f[1] - f[0]
    if sel.sum() < 12:
        raise InputError(f"the record is too short for a mode fit: {int(sel.sum())} spectral lines within "
                         f"{band[0] * f_guess_hz:.3g}-{hi:.3g} Hz (need 12; resolution "
                         f"{df:.3g} Hz)")
    fs_, ps = f[sel], p[sel]
    i = int(np.argmax(ps))
    f0 = fs_[i]
    # half-power width for the start
    half = ps > ps[i] / 2
    width = max(df, float(np.sum(half)) * df)
    zeta0 = max(width / (2 * f0), df / (4 * f0))
    bg0 = float(np.median(np.sort(ps)[: max(3, ps.size // 5)]))
    level0 = max(ps[i] - bg0, ps[i] * 1e-3) * (2 * zeta0) ** 2
    params = lmfit.Parameters()
    params.add("f_mode", value=f0, min=fs_[0], max=fs_[-1])
    params.add("log_zeta", value=math.log(zeta0), min=math.log(1e-5), max=math.log(0.5))
    params.add("log_level", value=math.log(level0))
    params.add("log_bg", value=math.log(max(bg0, 1e-30)))
    sigma = 1.0 / math.sqrt(k)  # Welch: relative scatter of each line about 1/sqrt(K)

    def model(pp, f_, with_bg=True):
        r = f_ / pp["f_mode"].value
        z = math.exp(pp["log_zeta"].value)
        bg = math.exp(pp["log_bg"].value) if with_bg else 0.0
        return math.exp(pp["log_level"].value) / ((1 - r**2) ** 2 + (2 * z * r) ** 2) + bg

    def resid(pp, with_bg=True):
        return (np.log(model(pp, fs_, with_bg)) - np.log(ps)) / sigma

    res = lmfit.minimize(resid, params, method="least_squares")
    pp = res.params
    if math.exp(pp["log_bg"].value) < 1e-3 * float(np.min(model(pp, fs_, with_bg=False))):
        # no noise floor in the band: the background is not determined, fit the resonance alone
        pp["log_bg"].set(value=-math.inf, vary=False)
        res = lmfit.minimize(resid, pp, method="least_squares", kws={"with_bg": False})
        pp = res.params

    def se(name):
        return pp[name].stderr if pp[name].stderr is not None else math.nan

    zeta = math.exp(pp["log_zeta"].value)
    # a fit in log units sits low by the log of a chi-square mean: E ln(chi2_2K / 2K) = psi(K) - ln K (~ -1/2K)
    from scipy.special import digamma

    log_bias = float(digamma(k) - math.log(k))
    level = math.exp(pp["log_level"].value - log_bias)
    bg = math.exp(pp["log_bg"].value - log_bias) if pp["log_bg"].vary else 0.0
    # neighbouring lines of a Hann-windowed, half-overlapping Welch estimate are correlated: the independent
    # lines are about half as many as the lines fitted, so the least-squares errors are widened by sqrt(2)
    widen = math.sqrt(2.0)
    at_bound = []
    if min(pp["f_mode"].value - fs_[0], fs_[-1] - pp["f_mode"].value) < df:
        at_bound.append("f_mode")
    if min(pp["log_zeta"].value - pp["log_zeta"].min, pp["log_zeta"].max - pp["log_zeta"].value) < 1e-2:
        at_bound.append("zeta")
    return ModeFit(f_mode_hz=pp["f_mode"].value, f_mode_stderr_hz=widen * se("f_mode"), zeta=zeta,
                   zeta_stderr=widen * zeta * se("log_zeta"), level_hz2_per_hz=level,
                   level_stderr=widen * level * se("log_level"), background_hz2_per_hz=bg, n_segments=k,
                   band_hz=(float(fs_[0]), float(fs_[-1])), redchi=float(res.redchi), success=bool(res.success),
                   resolution_hz=float(df), at_bound=tuple(at_bound))


#: the checks a mode fit must pass before a force is inferred from it (:func:`assess_mode`)
MAX_MODE_REDCHI = 4.0  # as the determination gate's reduced chi-square (fits/gate.py)
MAX_RELATIVE_STDERR = 0.5  # zeta and L determined to at least two standard errors
MIN_PEAK_OVER_BACKGROUND = 10.0  # 10 dB, as a listed spectral peak (microphonics.analysis.spectrum_peaks)
MIN_WIDTH_LINES = 3.0  # wider than the spectral window: a broadband mode, not a line (gaussianity.peak_kind)


def assess_mode(mode: ModeFit, f_guess_hz, tolerance, narrow_lines_hz=()):
    """Every check a mode fit must pass (see the module docstring): a list of ``{"check", "passed", "detail"}``.

    ``f_guess_hz``: the cold stuck mode the bench predicts; ``tolerance``: the relative distance allowed from it;
    ``narrow_lines_hz``: frequencies the microphonics stage names narrow lines in the record."""
    def rel(err, value):
        return err / value if (value > 0 and err is not None and math.isfinite(err)) else math.inf

    checks = []

    def check(name, passed, detail):
        checks.append({"check": name, "passed": bool(passed), "detail": detail})

    check("converged", mode.success, "the least-squares fit " + ("converged" if mode.success else "did not converge"))
    errs = (mode.f_mode_stderr_hz, mode.zeta_stderr, mode.level_stderr)
    finite = all(e is not None and math.isfinite(e) and e > 0 for e in errs)
    check("errors_finite", finite, "standard errors of f_m, zeta and L " + ("finite" if finite else "not finite"))
    rz, rl = rel(mode.zeta_stderr, mode.zeta), rel(mode.level_stderr, mode.level_hz2_per_hz)
    check("damping_determined", rz <= MAX_RELATIVE_STDERR,
          f"zeta {mode.zeta:.3g} +/- {100 * rz:.3g} % (at most {100 * MAX_RELATIVE_STDERR:g} %)")
    check("level_determined", rl <= MAX_RELATIVE_STDERR,
          f"resonance level +/- {100 * rl:.3g} % (at most {100 * MAX_RELATIVE_STDERR:g} %)")
    half = mode.zeta * mode.f_mode_hz
    check("frequency_determined", mode.f_mode_stderr_hz <= half,
          f"f_m {mode.f_mode_hz:.4g} +/- {mode.f_mode_stderr_hz:.3g} Hz (at most the half-width {half:.3g} Hz)")
    check("not_at_bound", not mode.at_bound,
          "no parameter at a bound" if not mode.at_bound else f"{', '.join(mode.at_bound)} at a bound of the fit")
    check("chi_square", mode.redchi <= MAX_MODE_REDCHI,
          f"reduced chi-square {mode.redchi:.3g} (at most {MAX_MODE_REDCHI:g})")
    off = mode.f_mode_hz / f_guess_hz - 1
    check("where_the_bench_predicts", abs(off) <= tolerance,
          f"f_m {mode.f_mode_hz:.4g} Hz is {100 * off:+.3g} % from the cold stuck mode the bench predicts "
          f"({f_guess_hz:.4g} Hz; tolerance {100 * tolerance:g} %)")
    ratio = mode.peak_over_background
    check("stands_out", ratio >= MIN_PEAK_OVER_BACKGROUND,
          f"the resonance peaks {10 * math.log10(ratio) if ratio > 0 else -math.inf:.3g} dB over its background "
          f"(at least {10 * math.log10(MIN_PEAK_OVER_BACKGROUND):g} dB)")
    lines = mode.width_hz / mode.resolution_hz if mode.resolution_hz > 0 else math.nan
    check("broadband", lines >= MIN_WIDTH_LINES,
          f"half-power width {mode.width_hz:.3g} Hz = {lines:.3g} lines of {mode.resolution_hz:.3g} Hz (at least "
          f"{MIN_WIDTH_LINES:g}: narrower is a line, or a record too short to resolve the mode)")
    inside = [f for f in narrow_lines_hz if abs(f - mode.f_mode_hz) <= max(half, mode.resolution_hz)]
    check("not_a_named_line", not inside,
          "no narrow line inside the mode's half-power band" if not inside else
          f"the microphonics stage names a narrow line at {inside[0]:.4g} Hz inside the mode's half-power band")
    return checks


def failed_checks(checks):
    """The details of the checks that failed (empty: the mode fit is accepted)."""
    return [c["detail"] for c in checks if not c["passed"]]


@dataclass(frozen=True)
class ForceSpectrum:
    """The tip-force spectral density inferred near the mode (one-sided, N^2/Hz) and what was assumed."""

    s0_n2_per_hz: float
    s0_stderr: float
    k1_cold_n_per_m: float
    assumptions: str

    def to_dict(self):
        return {"s0_n2_per_hz": self.s0_n2_per_hz, "s0_stderr": self.s0_stderr,
                "k1_cold_n_per_m": self.k1_cold_n_per_m, "assumptions": self.assumptions}


def force_psd(mode: ModeFit, *, k1_n_per_m, p, s_hz_per_m, rise, kappa_contact=None):
    """S_F = L (k1_cold (1 + p) / S)^2 from a mode fit and the bench-fitted model (see the module docstring).

    With an elastic contact (``kappa_contact`` = kt / k1) the stuck tube's spring p k1 acts through the contact's
    kt in series: the static stiffness at the tip is k1 (1 + p kappa / (p + kappa)) in place of k1 (1 + p)."""
    if not (k1_n_per_m > 0 and s_hz_per_m > 0 and p > 0):
        raise InputError("k1, S and p must be > 0 for the force inference")
    if kappa_contact is not None and not (kappa_contact > 0):
        raise InputError(f"kappa_contact must be > 0, got {kappa_contact}")
    k1c = k1_n_per_m / cold_detuning_factor(rise)
    p_static = p if kappa_contact is None else p * kappa_contact / (p + kappa_contact)
    scale = (k1c * (1 + p_static) / s_hz_per_m) ** 2
    s0 = mode.level_hz2_per_hz * scale
    text = (("damper stuck (the linear stuck transfer, Eq. 3" if kappa_contact is None else
             f"damper stuck behind the elastic contact (kappa_contact {kappa_contact:.3g}: the lower stuck mode as one "
             "resonance") + f"); k1 and k2 raised by the Young's modulus rise "
            f"{rise:g} (k1 at 4.2 K {k1c:.4g} N/m), masses, S and p unchanged; the online mode frequency "
            f"{mode.f_mode_hz:.4g} Hz and damping ratio {mode.zeta:.3g} from the record's spectrum; a white tip force "
            f"near the mode")
    return ForceSpectrum(s0_n2_per_hz=float(s0), s0_stderr=float(mode.level_stderr * scale), k1_cold_n_per_m=k1c,
                         assumptions=text)
