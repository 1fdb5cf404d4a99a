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


def fit_mode(detuning_hz, fs, f_guess_hz, *, band=(0.7, 1.3), seconds_per_segment=None):
    """Fit the mode near ``f_guess_hz`` of a detuning record sampled at ``fs`` (see the module docstring)."""
    x = np.asarray(detuning_hz, float)
    if x.size < 64 or not np.all(np.isfinite(x)):
        raise InputError(f"the record is too short or not finite for a mode fit ({x.size} samples)")
    if not (0 < f_guess_hz < fs / 2):
        raise InputError(f"the mode guess {f_guess_hz:g} Hz is outside the record's band (0, {fs / 2:g}) Hz")
    f, p, k = welch_psd(x, fs, seconds_per_segment)
    sel = (f >= band[0] * f_guess_hz) & (f <= band[1] * f_guess_hz) & (p > 0)
    df = f[1] - f[0]
    if sel.sum() < 12:
        raise InputError(f"the record is too short for a mode fit: {int(sel.sum())} spectral lines within "
                         f"{band[0] * f_guess_hz:.3g}-{band[1] * f_guess_hz:.3g} Hz (need 12; resolution "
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
    return ModeFit(f_mode_hz=pp["f_mode"].value, f_mode_stderr_hz=widen * se("f_mode"), zeta=zeta,
                   zeta_stderr=widen * zeta * se("log_zeta"), level_hz2_per_hz=level,
                   level_stderr=widen * level * se("log_level"), background_hz2_per_hz=bg, n_segments=k,
                   band_hz=(float(fs_[0]), float(fs_[-1])), redchi=float(res.redchi), success=bool(res.success))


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
