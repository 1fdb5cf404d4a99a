"""Phase detector to detuning: Eq. (24), tan(dphi) = 2 Q_L df / f_r, used exactly.

On the bench (room temperature, low Q_L) Eq. (24) is nearly linear; online at 4.2 K with
Q_L ~ 5e6, 20 Hz of detuning is a phase error of ~60 degrees and the small-angle line is
wrong by tens of percent. benchfit always inverts the tangent.

A calibration (the contract every detuning calibration follows):

- ``DetectorCalibration.fit(offsets_hz, detector_v, ...)`` from a calibration record, or
  ``DetectorCalibration.from_coefficient(...)`` from a given coefficient and its uncertainty;
- ``apply(raw_v) -> (detuning_hz, stderr_hz)`` and ``inverse(detuning_hz) -> raw_v``, with
  ``inverse(apply(x)) == x`` (the round-trip test).

Three kinds of raw value: ``"line"``, a DSA line amplitude (peak volts of the detector output's
line at the drive frequency: for a sinusoidal detuning the fundamental of K arctan(a sin wt),
which is 2 K tan(arctan(a)/2), not K arctan(a)); ``"peak"``, a peak detector voltage; and
``"sample"``, an instantaneous detector voltage (offset removed). The offset never enters a
line or peak amplitude.
"""

from dataclasses import dataclass

import lmfit
import numpy as np

from benchfit.errors import InputError, ParameterError
from benchfit.fitresult import FitResult, Parameter, from_lmfit
from benchfit.model.validation import check_positive

#: phase span (rad) of a calibration record above which Q_L is fitted with K ("auto")
PHASE_SPAN_FOR_QL = 0.3


def phase_error_rad(detuning_hz, loaded_q, f_r_hz):
    """Phase error of a detuned cavity, dphi = arctan(2 Q_L df / f_r)  (Eq. 24)."""
    return np.arctan(2.0 * loaded_q * np.asarray(detuning_hz, dtype=float) / f_r_hz)


def detuning_from_phase_hz(phase_rad, loaded_q, f_r_hz):
    """Detuning from a phase error, df = f_r tan(dphi) / (2 Q_L)  (Eq. 24 inverted exactly)."""
    phase = np.asarray(phase_rad, dtype=float)
    if np.any(np.abs(phase) >= np.pi / 2):
        raise InputError("phase error reaches +-90 degrees: outside the range of Eq. 24")
    return f_r_hz * np.tan(phase) / (2.0 * loaded_q)


def detuning_small_angle_hz(phase_rad, loaded_q, f_r_hz):
    """The small-angle line df = f_r dphi / (2 Q_L): for comparison only, never for conversion."""
    return f_r_hz * np.asarray(phase_rad, dtype=float) / (2.0 * loaded_q)


def half_bandwidth_hz(loaded_q, f_r_hz):
    """f_r / (2 Q_L): the detuning at which Eq. (24) gives 45 degrees."""
    return f_r_hz / (2.0 * loaded_q)


def _robust_noise(v_sorted):
    """Noise of a smooth record from its second differences (MAD, Gaussian-consistent)."""
    d2 = np.diff(v_sorted, 2)
    if d2.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def _line_ranges(lines):
    lines = sorted(int(x) for x in lines)
    out, start, prev = [], lines[0], lines[0]
    for n in lines[1:]:
        if n != prev + 1:
            out.append((start, prev))
            start = n
        prev = n
    out.append((start, prev))
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)


def saturated_points(offsets_hz, detector_v, loaded_q, f_r_hz):
    """Indices of calibration points where the detector output is clipped (flat ends).

    A detector that saturates holds its rail while the offset keeps growing: at an end of the
    offset range, three or more consecutive points sit within twice the record's noise of the
    extreme reading. Such a run is accepted as saturation only if a fit of Eq. (24) to the other
    points puts them beyond the rail by more than five noise levels (a dense record near its
    turning point is not flagged).
    """
    df = np.asarray(offsets_hz, dtype=float)
    v = np.asarray(detector_v, dtype=float)
    a_nominal = 2.0 * loaded_q / f_r_hz
    order = np.argsort(df)
    vs = v[order]
    sigma = _robust_noise(vs)
    span = float(np.ptp(vs))
    tol = max(2.0 * sigma, 1e-9 * span)
    flagged = []
    sign = 1.0 if vs[-1] >= vs[0] else -1.0  # the record rises (K > 0) or falls with the offset
    for end, extreme in ((-1, max if sign > 0 else min), (0, min if sign > 0 else max)):
        ref = extreme(vs)
        idx = list(range(vs.size - 1, -1, -1)) if end == -1 else list(range(vs.size))
        run = []
        for i in idx:
            if abs(vs[i] - ref) <= tol:
                run.append(i)
            else:
                break
        if len(run) >= 3:
            flagged.extend(run)
    if not flagged:
        return np.array([], dtype=int)
    keep = np.setdiff1d(np.arange(vs.size), flagged)
    if keep.size < 4:
        return order[np.array(sorted(flagged))]
    x = df[order][keep]
    # Eq. (24) on the other points: V = K arctan(a df) + V0, linear in (K, V0) for a given a = 2 Q_L / f_r,
    # with a scanned about the configured value (Q_L may be refined by the fit)
    best = None
    for a in a_nominal * np.geomspace(0.25, 4.0, 41):
        basis = np.column_stack([np.arctan(a * x), np.ones_like(x)])
        coef, *_ = np.linalg.lstsq(basis, vs[keep], rcond=None)
        ss = float(np.sum((basis @ coef - vs[keep]) ** 2))
        if best is None or ss < best[0]:
            best = (ss, a, coef)
    _, a, coef = best
    pred = coef[0] * np.arctan(a * df[order][flagged]) + coef[1]
    beyond = np.abs(pred - vs[flagged]) > 5.0 * max(sigma, 1e-12 * span)
    return order[np.array(sorted(np.array(flagged)[beyond]))] if beyond.any() else np.array([], dtype=int)


@dataclass(frozen=True)
class DetectorCalibration:
    """Detector slope K (V/rad) and offset (V), with Q_L and f_r, and their covariance.

    ``cov`` is the 3x3 covariance of (K, offset, Q_L); rows of fixed quantities are zero.
    """

    k_v_per_rad: float
    offset_v: float
    loaded_q: float
    f_r_hz: float
    cov: tuple  # 3x3 as nested tuples (frozen)
    source: str  # "record" or "coefficient"
    loaded_q_fitted: bool = False
    fit: FitResult | None = None

    # -- construction -----------------------------------------------------------------
    @classmethod
    def fit_record(cls, offsets_hz, detector_v, *, loaded_q, f_r_hz, fit_loaded_q="auto",
                   excluded=(), lines=None):
        """Fit V = K arctan(2 Q_L df / f_r) + V0 to a calibration record (lmfit).

        ``fit_loaded_q``: True, False, or "auto" (fit Q_L as well when the record spans more
        than PHASE_SPAN_FOR_QL radians, where the arctan's curvature determines it).
        ``lines``: the source line of each point, named in errors.

        Raises :class:`InputError` for a record that cannot calibrate: a detector column with no
        spread, or a detector that saturates (clipped flat ends would bias K low, every detuning
        and friction force high by as much).
        """
        check_positive("loaded_q", loaded_q)
        check_positive("f_r_hz", f_r_hz)
        df = np.asarray(offsets_hz, dtype=float)
        v = np.asarray(detector_v, dtype=float)
        lines = np.arange(1, v.size + 1) if lines is None else np.asarray(lines)
        if v.size < 3:
            raise InputError(f"calibration record: expected at least 3 points, got {v.size}")
        if np.ptp(df) <= 0:
            raise InputError(f"calibration record: the offset column has no spread (every offset {df[0]:g} Hz)")
        if np.ptp(v) <= 1e-12 * max(float(np.max(np.abs(v))), 1e-300):
            raise InputError(f"calibration record: the detector column has no spread (every reading {v[0]:g} V): "
                             f"the detector did not respond to the offsets")
        sat = saturated_points(df, v, loaded_q, f_r_hz)
        if sat.size:
            rails = ", ".join(f"{x * 1e3:.4g} mV" for x in sorted({float(np.round(v[k], 12)) for k in
                                                                  (sat[0], sat[-1])}))
            raise InputError(f"calibration record: the detector output saturates (flat at {rails}; lines "
                             f"{_line_ranges(lines[sat])}): clipped points would bias K low and every "
                             f"detuning high; exclude them (exclude: on offset_hz) or re-record within the "
                             f"detector's range")
        span = float(np.max(np.abs(phase_error_rad(df, loaded_q, f_r_hz))))
        free_q = (span > PHASE_SPAN_FOR_QL) if fit_loaded_q == "auto" else bool(fit_loaded_q)
        # starting values from the data: the slope near zero offset
        slope = np.polyfit(phase_error_rad(df, loaded_q, f_r_hz), v, 1)
        params = lmfit.Parameters()
        params.add("k_v_per_rad", value=float(slope[0]) or 1.0)
        params.add("offset_v", value=float(slope[1]))
        params.add("loaded_q", value=float(loaded_q), vary=free_q, min=0.0)

        def residual(p):
            return p["k_v_per_rad"] * np.arctan(2 * p["loaded_q"] * df / f_r_hz) + p["offset_v"] - v

        result = lmfit.minimize(residual, params)
        notes = {} if free_q else {"loaded_q": "from the configuration"}
        fit = from_lmfit("detector calibration", "V = K arctan(2 Q_L df/f_r) + V0 (Eq. 24)", result,
                         excluded=excluded, notes=notes)
        fit.extra["phase_span_rad"] = span
        if free_q and fit.stderr("loaded_q") is not None and fit.stderr("loaded_q") > 0.2 * fit.value("loaded_q"):
            fit.warnings.append("Q_L poorly determined by the record (stderr > 20%); consider fixing it")
        names = ["k_v_per_rad", "offset_v", "loaded_q"]
        cov = np.zeros((3, 3))
        if result.covar is not None:
            idx = [names.index(n) for n in result.var_names]
            for a, i in enumerate(idx):
                for b, j in enumerate(idx):
                    cov[i, j] = result.covar[a, b]
        return cls(
            k_v_per_rad=fit.value("k_v_per_rad"), offset_v=fit.value("offset_v"),
            loaded_q=fit.value("loaded_q"), f_r_hz=float(f_r_hz),
            cov=tuple(map(tuple, cov)), source="record", loaded_q_fitted=free_q, fit=fit,
        )

    @classmethod
    def from_coefficient(cls, *, loaded_q, f_r_hz, k_v_per_rad=None, k_stderr=0.0,
                         hz_per_v=None, hz_per_v_stderr=0.0, offset_v=0.0):
        """A given detector slope K (V/rad), or a small-signal coefficient in Hz per volt.

        ``hz_per_v`` is the slope of detuning against detector volts near zero; it fixes
        K = f_r / (2 Q_L hz_per_v), and the conversion still inverts Eq. (24) exactly.
        """
        check_positive("loaded_q", loaded_q)
        check_positive("f_r_hz", f_r_hz)
        if (k_v_per_rad is None) == (hz_per_v is None):
            raise ParameterError("give exactly one of k_v_per_rad and hz_per_v")
        if k_v_per_rad is not None:
            k, sk = float(k_v_per_rad), float(k_stderr)
            if k == 0:
                raise ParameterError("k_v_per_rad must be nonzero")
        else:
            c = float(check_positive("hz_per_v", hz_per_v))
            k = f_r_hz / (2.0 * loaded_q * c)
            sk = k * float(hz_per_v_stderr) / c
        if sk < 0:
            raise ParameterError("a coefficient's stderr must be >= 0")
        cov = np.zeros((3, 3))
        cov[0, 0] = sk**2
        fit = FitResult(name="detector calibration", model="given coefficient", success=True,
                        params={"k_v_per_rad": Parameter(k, sk, fixed=True, note="given"),
                                "offset_v": Parameter(float(offset_v), 0.0, fixed=True, note="given"),
                                "loaded_q": Parameter(float(loaded_q), None, fixed=True,
                                                      note="from the configuration")})
        return cls(k_v_per_rad=k, offset_v=float(offset_v), loaded_q=float(loaded_q),
                   f_r_hz=float(f_r_hz), cov=tuple(map(tuple, cov)), source="coefficient", fit=fit)

    # -- conversion -------------------------------------------------------------------
    def _phase(self, raw_v, kind):
        """Peak phase error of each raw value, and d(phase)/dK and d(phase)/d(offset)."""
        raw = np.asarray(raw_v, dtype=float)
        k = self.k_v_per_rad
        if kind == "line":
            r = np.abs(raw / k)
            phase = 2.0 * np.arctan(r / 2.0)
            return phase, raw, -(r / k) / (1.0 + r**2 / 4.0), np.zeros_like(r)
        if kind == "peak":
            phase = np.abs(raw / k)
            return phase, raw, -phase / k, np.zeros_like(phase)
        if kind == "sample":
            phase = (raw - self.offset_v) / k
            return phase, raw, -phase / k, np.full_like(phase, -1.0 / k)
        raise ParameterError(f"kind must be 'line', 'peak' or 'sample', got {kind!r}")

    def apply(self, raw_v, kind="line"):
        """Detuning (Hz) and its standard error from the calibration, per point (Eq. 24 inverted exactly).

        ``kind``: ``"line"``, a DSA line amplitude (the fundamental of K arctan(2 Q_L df/f_r) for a
        sinusoidal detuning, 2 K tan(phi/2) with phi the peak phase error); ``"peak"``, a peak
        detector voltage K phi; ``"sample"``, an instantaneous detector voltage K phi + offset.
        """
        phase, raw, dphase_dk, dphase_doff = self._phase(raw_v, kind)
        if np.any(np.abs(phase) >= np.pi / 2):
            k = int(np.argmax(np.abs(phase)))
            raise InputError(f"reading {raw.flat[k]:g} V is beyond the detector's +-90 degree range "
                             f"(|K| = {abs(self.k_v_per_rad):.4g} V/rad)")
        half_bw = half_bandwidth_hz(self.loaded_q, self.f_r_hz)
        det = half_bw * np.tan(phase)
        sec2 = 1.0 / np.cos(phase) ** 2
        # gradients of det with respect to (K, offset, Q_L)
        grads = np.stack([half_bw * sec2 * dphase_dk, half_bw * sec2 * dphase_doff, -det / self.loaded_q], axis=-1)
        var = np.einsum("...i,ij,...j->...", grads, np.asarray(self.cov), grads)
        return det, np.sqrt(np.maximum(var, 0.0))

    def inverse(self, detuning_hz, kind="line"):
        """Raw detector volts of a detuning (Eq. 24 forward): the inverse of :meth:`apply`."""
        phase = phase_error_rad(detuning_hz, self.loaded_q, self.f_r_hz)
        if kind == "line":
            return np.abs(2.0 * np.tan(phase / 2.0) * self.k_v_per_rad)
        if kind == "peak":
            return np.abs(phase * self.k_v_per_rad)
        if kind == "sample":
            return phase * self.k_v_per_rad + self.offset_v
        raise ParameterError(f"kind must be 'line', 'peak' or 'sample', got {kind!r}")

    def small_signal_hz_per_v(self):
        """Slope of detuning against detector volts at zero: f_r / (2 Q_L |K|)."""
        return half_bandwidth_hz(self.loaded_q, self.f_r_hz) / abs(self.k_v_per_rad)

    def to_dict(self):
        return {
            "k_v_per_rad": self.k_v_per_rad, "offset_v": self.offset_v, "loaded_q": self.loaded_q,
            "f_r_hz": self.f_r_hz, "cov": [list(r) for r in self.cov], "source": self.source,
            "loaded_q_fitted": self.loaded_q_fitted, "fit": self.fit.to_dict() if self.fit else None,
        }

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["cov"] = tuple(tuple(r) for r in d["cov"])
        d["fit"] = FitResult.from_dict(d["fit"]) if d.get("fit") else None
        return cls(**d)


def relative_small_angle_error(detuning_hz, loaded_q, f_r_hz):
    """How wrong the small-angle line is at a detuning: (df_small - df)/df."""
    phase = phase_error_rad(detuning_hz, loaded_q, f_r_hz)
    small = detuning_small_angle_hz(phase, loaded_q, f_r_hz)
    return (small - np.asarray(detuning_hz, dtype=float)) / np.asarray(detuning_hz, dtype=float)
