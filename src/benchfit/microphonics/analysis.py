"""Online microphonics: phase-error records from the LLRF tuner loop -> detuning, and what they say.

A record (detector volts against time) is converted sample by sample with Eq. (24) inverted
exactly at the operating Q_L (~5e6, where a few hertz is tens of degrees); then

- the detuning histogram and its Gaussian fit (sigma, Fig. 13) next to the rms;
- the spectrum (Welch PSD, Fig. 14) with its mechanical peaks found and listed;
- the peak and high-percentile detuning;
- where the record sits on the fitted bench response: regime (stick below the slip-onset
  detuning, the plateau D_w A1), margin to slip onset, and the implied excitation.

The small-angle conversion is computed alongside, only to show how wrong it would be.
"""

import math
from dataclasses import asdict, dataclass, field

import lmfit
import numpy as np
from scipy import signal

from benchfit.calibration import DetectorCalibration
from benchfit.config.typed import section_or_defaults, typed
from benchfit.errors import InputError
from benchfit.ingest.records import MIN_RECORD_SAMPLES
from benchfit.microphonics.gaussianity import gaussianity, peak_kind


@dataclass
class RecordAnalysis:
    name: str
    n_samples: int
    duration_s: float
    sample_rate_hz: float
    mean_hz: float
    rms_hz: float
    sigma_hz: float
    sigma_stderr_hz: float | None
    peak_hz: float
    p99_hz: float
    p999_hz: float
    sigma_small_angle_hz: float
    peak_small_angle_hz: float
    small_angle_error_at_peak_pct: float
    peaks: list = field(default_factory=list)  # [{"freq_hz", "psd_hz2_per_hz", "prominence_db"}]
    histogram: dict = field(default_factory=dict)
    psd: dict = field(default_factory=dict)
    placement: dict = field(default_factory=dict)
    gaussian_fit_success: bool = True
    gaussianity: dict = field(default_factory=dict)  # skewness, kurtosis, Anderson-Darling, verdict
    spectrogram: dict = field(default_factory=dict)  # coarse, in dB: {"t_s", "f_hz", "db"}
    decimation: int = 1

    @property
    def non_gaussian(self):
        return bool(self.gaussianity.get("non_gaussian", False))

    def to_dict(self, with_arrays=False):
        d = asdict(self)
        if not with_arrays:
            d.pop("histogram")
            d.pop("psd")
            d.pop("spectrogram")
        return d

    @classmethod
    def from_dict(cls, d):
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


def record_detuning(phase_v, detector: DetectorCalibration):
    """Detuning samples (Hz) of detector samples, Eq. (24) inverted exactly (offset removed)."""
    det, _ = detector.apply(np.asarray(phase_v, dtype=float), kind="sample")
    return det


def gaussian_fit(detuning_hz, bins=None):
    """Histogram of the detuning and a Gaussian fitted to it (lmfit): mean, sigma and errors."""
    x = np.asarray(detuning_hz, dtype=float)
    n = x.size
    bins = bins or int(np.clip(np.sqrt(n) / 2, 20, 200))
    counts, edges = np.histogram(x, bins=bins)
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = edges[1] - edges[0]
    model = lmfit.models.GaussianModel()
    params = model.make_params(amplitude=n * width, center=float(np.mean(x)), sigma=float(np.std(x)))
    weights = 1.0 / np.sqrt(np.maximum(counts, 1.0))
    res = model.fit(counts, params, x=centres, weights=weights)
    return res, {"centres": centres.tolist(), "counts": counts.tolist(), "width": float(width)}


def spectrum_peaks(detuning_hz, fs, n_peaks=5, f_min=5.0, f_max=None, nperseg=None):
    """Welch PSD and its most prominent peaks above f_min (frequency refined by a parabola in log PSD),
    each named a narrow line or a broadband mode from its half-power width.

    A peak is 6 dB prominent and 10 dB above the local median background (+-20 Hz).
    """
    x = np.asarray(detuning_hz, dtype=float)
    nperseg = nperseg or int(min(x.size, max(256, 2 ** int(math.log2(fs * 8)))))
    f, p = signal.welch(x - x.mean(), fs=fs, nperseg=nperseg)
    f_max = f_max or fs / 2
    band = (f >= f_min) & (f <= f_max)
    lp = 10 * np.log10(np.maximum(p, 1e-300))
    idx, props = signal.find_peaks(lp, prominence=6.0)
    prom = dict(zip(idx, props["prominences"], strict=True))
    # a peak must also stand 10 dB above the local background (the median over +-20 Hz), or a noise
    # fluctuation of the Welch estimate would be listed as a line
    from scipy.ndimage import median_filter

    df_bin = f[1] - f[0]
    background = median_filter(p, size=max(3, int(40.0 / df_bin) | 1), mode="nearest")
    idx = [i for i in idx if band[i] and p[i] >= 10.0 * background[i]]
    idx.sort(key=lambda i: -p[i])
    peaks = []
    df = f[1] - f[0]
    for i in idx[:n_peaks]:
        shift = 0.0
        if 0 < i < len(f) - 1:
            y0, y1, y2 = lp[i - 1], lp[i], lp[i + 1]
            den = y0 - 2 * y1 + y2
            shift = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        kind, width, q = peak_kind(f, p, i, df)
        peaks.append({"freq_hz": float(f[i] + shift * df), "psd_hz2_per_hz": float(p[i]),
                      "prominence_db": float(prom[i]), "resolution_hz": float(df), "kind": kind,
                      "width_hz": width, "q": q})
    return f, p, peaks


def coarse_spectrogram(detuning_hz, fs, f_max=None, n_times=64, n_freqs=128):
    """A spectrogram (scipy.signal) reduced to at most n_times x n_freqs cells, in dB of Hz^2/Hz: enough to
    see a mode wander or a line come and go, small enough to keep with the results."""
    x = np.asarray(detuning_hz, dtype=float)
    nperseg = int(min(x.size // 4, max(256, 2 ** int(math.log2(max(fs * 2, 2))))))
    nperseg = max(nperseg, 16)
    f, t, sxx = signal.spectrogram(x - x.mean(), fs=fs, nperseg=nperseg, noverlap=nperseg // 2)
    f_max = min(f_max or fs / 2, fs / 2)
    keep = f <= f_max
    f, sxx = f[keep], sxx[keep]
    ft = max(1, int(math.ceil(f.size / n_freqs)))
    tt = max(1, int(math.ceil(t.size / n_times)))
    nf, nt = f.size // ft, t.size // tt
    sxx = sxx[: nf * ft, : nt * tt].reshape(nf, ft, nt, tt).mean(axis=(1, 3))
    db = np.round(10 * np.log10(np.maximum(sxx, 1e-30)), 1)
    return {"t_s": t[: nt * tt].reshape(nt, tt).mean(axis=1).tolist(),
            "f_hz": f[: nf * ft].reshape(nf, ft).mean(axis=1).tolist(), "db": db.tolist()}


def decimate(x, factor):
    """Anti-aliased decimation by an integer factor (scipy.signal.decimate, in stages of at most 10)."""
    x = np.asarray(x, dtype=float)
    factor = int(factor)
    if factor < 1:
        raise InputError(f"decimation factor must be >= 1, got {factor}")
    if x.size // factor < MIN_RECORD_SAMPLES:
        raise InputError(f"decimating {x.size} samples by {factor} leaves {x.size // factor}: at least "
                         f"{MIN_RECORD_SAMPLES} are needed for a spectrum")
    try:
        while factor > 1:
            divisors = [k for k in range(min(factor, 10), 1, -1) if factor % k == 0]
            if not divisors:  # a prime above 10: one FIR stage
                return signal.decimate(x, factor, ftype="fir", zero_phase=True)
            x = signal.decimate(x, divisors[0], zero_phase=True)
            factor //= divisors[0]
    except ValueError as exc:  # a stage's filter is longer than what is left of the record
        raise InputError(f"the record is too short to decimate by {factor} ({exc})") from None
    return x


#: scipy.signal.decimate's anti-alias filter passes up to this share of the decimated Nyquist frequency (its
#: Chebyshev I filter's cutoff, 0.8 / factor of the input's Nyquist); above it the record is attenuated
DECIMATION_PASSBAND = 0.8


def usable_band_hz(sample_rate_hz, decimation=1):
    """The highest frequency a record at ``sample_rate_hz`` (after ``decimation``) represents faithfully: the
    Nyquist frequency, or below the decimation filter's transition band."""
    return sample_rate_hz / 2 * (DECIMATION_PASSBAND if decimation > 1 else 1.0)


def check_mode_in_band(name, f_mode_hz, tolerance, sample_rate_hz, decimation=1):
    """Refuse a record whose band cannot hold the mode the bench predicts (``f_mode_hz`` within ``tolerance``):
    above the Nyquist frequency, or in the decimation filter's transition band. ``sample_rate_hz`` is the rate
    after decimation."""
    top = usable_band_hz(sample_rate_hz, decimation)
    if f_mode_hz * (1 + tolerance) > top:
        why = (f"the decimation filter's edge at {top:.4g} Hz (decimated by {decimation} to {sample_rate_hz:.4g} Hz)"
               if decimation > 1 else f"the Nyquist frequency {top:.4g} Hz")
        raise InputError(f"{name}: the bench puts the cold mode at {f_mode_hz:.4g} Hz (+/- {100 * tolerance:g} %), "
                         f"beyond {why}: the record cannot show it" + ("; decimate less" if decimation > 1 else ""))


def analyse_record(name, phase_v, sample_rate_hz, detector: DetectorCalibration, n_peaks=5, decimation=1,
                   spectrogram_f_max_hz=None):
    """Everything the record says on its own (no bench model).

    Parameters
    ----------
    name : str
    phase_v : array
        Detector volts, one per sample.
    sample_rate_hz : float
    detector : DetectorCalibration
        The LLRF detector at the operating Q_L (Eq. 24 inverted exactly).
    decimation : int
        Decimate (anti-aliased) by this factor before the analysis.
    spectrogram_f_max_hz : float, optional
        Upper frequency of the kept spectrogram (default: the Nyquist frequency).

    Returns
    -------
    RecordAnalysis

    Raises
    ------
    InputError
        Too few samples, or a reading beyond the detector's range.
    """
    det = record_detuning(phase_v, detector)
    fs = float(sample_rate_hz)
    if decimation > 1:
        try:
            det = decimate(det, decimation)
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        fs /= decimation
    if det.size < MIN_RECORD_SAMPLES:
        raise InputError(f"{name}: {det.size} samples, at least {MIN_RECORD_SAMPLES} needed for a spectrum")
    if not np.ptp(det) > 0:
        raise InputError(f"{name}: the record is constant ({det[0]:g} Hz in all {det.size} samples): a dead "
                         "channel, nothing to analyse")
    res, hist = gaussian_fit(det)
    sig = res.params["sigma"]
    f, p, peaks = spectrum_peaks(det, fs, n_peaks=n_peaks)
    mean = float(det.mean())
    absd = np.abs(det - mean)
    k = int(np.argmax(absd))
    peak = float(absd[k])
    # the small-angle line is linear in the phase: its spread and its value at the peak sample
    small_per_rad = detector.f_r_hz / (2.0 * detector.loaded_q)
    phase = np.arctan(det * (2.0 * detector.loaded_q / detector.f_r_hz))
    phase_std, phase_mean, phase_k = float(np.std(phase)), float(np.mean(phase)), float(phase[k])
    del phase
    peak_small = abs(small_per_rad * (phase_k - phase_mean))
    p99, p999 = (float(v) for v in np.percentile(absd, [99, 99.9]))
    rms = float(np.sqrt(np.mean(absd**2)))
    del absd
    keep = slice(None, None, max(1, len(f) // 2000))
    return RecordAnalysis(
        name=name, n_samples=int(det.size), duration_s=det.size / fs, sample_rate_hz=fs,
        mean_hz=mean, rms_hz=rms,
        sigma_hz=float(abs(sig.value)), sigma_stderr_hz=float(sig.stderr) if sig.stderr else None,
        peak_hz=peak, p99_hz=p99, p999_hz=p999,
        sigma_small_angle_hz=small_per_rad * phase_std, peak_small_angle_hz=peak_small,
        small_angle_error_at_peak_pct=100.0 * (peak_small / peak - 1.0) if peak > 0 else 0.0,
        peaks=peaks, histogram=hist, psd={"f_hz": f[keep].tolist(), "psd": p[keep].tolist()},
        gaussian_fit_success=bool(res.success), gaussianity=gaussianity(det),
        spectrogram=coarse_spectrogram(det, fs, spectrogram_f_max_hz), decimation=int(decimation),
    )


def place_on_bench_curve(analysis: RecordAnalysis, slip_onset_detuning_hz, stick_slope_hz_per_v=None,
                         force_per_hz_n=None, safety_percentile="p999_hz"):
    """Regime and margin of a record against the fitted bench response of the installed damper.

    slip_onset_detuning_hz: the detuning at which the damper starts to slip (the plateau D_w A1).
    stick_slope_hz_per_v: bench detuning per drive volt on the stick branch (implied drive level).
    force_per_hz_n: force at the inner-conductor tip per hertz of detuning in stick at resonance
    (k1 2 zeta Omega1 / S), for the implied excitation in newtons.
    """
    level = getattr(analysis, safety_percentile)
    regime = "stick" if analysis.peak_hz < slip_onset_detuning_hz else "partial slip (the damper slips)"
    out = {
        "slip_onset_detuning_hz": slip_onset_detuning_hz,
        "regime": regime,
        "margin_to_slip_onset": slip_onset_detuning_hz / analysis.peak_hz if analysis.peak_hz > 0 else math.inf,
        "margin_basis": "slip-onset detuning / peak detuning of the record",
        "level_used": safety_percentile,
    }
    if stick_slope_hz_per_v:
        out["implied_drive_v_rms"] = analysis.rms_hz / stick_slope_hz_per_v
        out["implied_drive_v_peak"] = analysis.peak_hz / stick_slope_hz_per_v
    if force_per_hz_n:
        out["implied_force_n_peak"] = analysis.peak_hz * force_per_hz_n
        out["implied_force_n_level"] = level * force_per_hz_n
    analysis.placement = out
    return out


def lightest_safe_weight(excitation_force_n, mu_n_per_kg, phi_d, safety_factor, candidates_g):
    """Lightest weight whose stability boundary 4 phi_d mu N / pi stays above safety x excitation."""
    need = safety_factor * excitation_force_n
    rows = []
    for w in sorted(candidates_g):
        boundary = 4.0 * phi_d * mu_n_per_kg * w * 1e-3 / math.pi
        rows.append({"weight_g": w, "stability_boundary_force_n": boundary, "required_force_n": need,
                     "safe": bool(boundary >= need)})
    safe = [r for r in rows if r["safe"]]
    m_min = math.pi * need / (4.0 * phi_d * mu_n_per_kg) * 1e3
    return {"lightest_safe_g": safe[0]["weight_g"] if safe else None, "minimum_weight_g": m_min, "candidates": rows,
            "required_force_n": need,
            "safety_factor": safety_factor, "excitation_force_n": excitation_force_n}


def mode_tolerance(cfg):
    """How far the online mode may lie from the bench's cold stuck mode (``microphonics.mode_tolerance``; the
    schema's default for settings recorded before the key existed)."""
    return float(section_or_defaults(cfg.settings, "microphonics").mode_tolerance)


def decimation(rec):
    """A record's decimation factor (``microphonics.records[].decimate``; the schema's default where its settings
    predate the key)."""
    return typed(rec, ("microphonics", "records")).decimate
