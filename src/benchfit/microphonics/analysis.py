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

from benchfit.calibration import DetectorCalibration, detuning_small_angle_hz
from benchfit.errors import InputError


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

    def to_dict(self, with_arrays=False):
        d = asdict(self)
        if not with_arrays:
            d.pop("histogram")
            d.pop("psd")
        return d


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
    """Welch PSD and its most prominent peaks above f_min (frequency refined by a parabola in log PSD)."""
    x = np.asarray(detuning_hz, dtype=float)
    nperseg = nperseg or int(min(x.size, max(256, 2 ** int(math.log2(fs * 8)))))
    f, p = signal.welch(x - x.mean(), fs=fs, nperseg=nperseg)
    f_max = f_max or fs / 2
    band = (f >= f_min) & (f <= f_max)
    lp = 10 * np.log10(np.maximum(p, 1e-300))
    idx, props = signal.find_peaks(lp, prominence=6.0)
    idx = [i for i in idx if band[i]]
    prom = {i: pr for i, pr in zip(signal.find_peaks(lp, prominence=6.0)[0], props["prominences"], strict=True)}
    idx.sort(key=lambda i: -p[i])
    peaks = []
    df = f[1] - f[0]
    for i in idx[:n_peaks]:
        shift = 0.0
        if 0 < i < len(f) - 1:
            y0, y1, y2 = lp[i - 1], lp[i], lp[i + 1]
            den = y0 - 2 * y1 + y2
            shift = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        peaks.append({"freq_hz": float(f[i] + shift * df), "psd_hz2_per_hz": float(p[i]),
                      "prominence_db": float(prom[i]), "resolution_hz": float(df)})
    return f, p, peaks


def analyse_record(name, phase_v, sample_rate_hz, detector: DetectorCalibration, n_peaks=5):
    """Everything the record says on its own (no bench model)."""
    phase_v = np.asarray(phase_v, dtype=float)
    if phase_v.size < 64:
        raise InputError(f"{name}: {phase_v.size} samples, at least 64 needed for a spectrum")
    det = record_detuning(phase_v, detector)
    phase = (phase_v - detector.offset_v) / detector.k_v_per_rad
    small = detuning_small_angle_hz(phase, detector.loaded_q, detector.f_r_hz)
    res, hist = gaussian_fit(det)
    sig = res.params["sigma"]
    f, p, peaks = spectrum_peaks(det, sample_rate_hz, n_peaks=n_peaks)
    absd = np.abs(det - det.mean())
    k = int(np.argmax(absd))
    peak = float(absd[k])
    peak_small = float(abs(small[k] - small.mean()))
    keep = slice(None, None, max(1, len(f) // 2000))
    return RecordAnalysis(
        name=name, n_samples=int(det.size), duration_s=det.size / sample_rate_hz, sample_rate_hz=sample_rate_hz,
        mean_hz=float(det.mean()), rms_hz=float(np.sqrt(np.mean((det - det.mean()) ** 2))),
        sigma_hz=float(abs(sig.value)), sigma_stderr_hz=float(sig.stderr) if sig.stderr else None,
        peak_hz=peak, p99_hz=float(np.percentile(absd, 99)), p999_hz=float(np.percentile(absd, 99.9)),
        sigma_small_angle_hz=float(np.std(small)), peak_small_angle_hz=peak_small,
        small_angle_error_at_peak_pct=100.0 * (peak_small / peak - 1.0) if peak > 0 else 0.0,
        peaks=peaks, histogram=hist, psd={"f_hz": f[keep].tolist(), "psd": p[keep].tolist()},
        gaussian_fit_success=bool(res.success),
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
