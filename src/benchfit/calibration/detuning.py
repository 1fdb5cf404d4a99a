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
from benchfit.fits.result import FitResult, Parameter, from_lmfit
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
                   excluded=()):
        """Fit V = K arctan(2 Q_L df / f_r) + V0 to a calibration record (lmfit).

        ``fit_loaded_q``: True, False, or "auto" (fit Q_L as well when the record spans more
        than PHASE_SPAN_FOR_QL radians, where the arctan's curvature determines it).
        """
        check_positive("loaded_q", loaded_q)
        check_positive("f_r_hz", f_r_hz)
        df = np.asarray(offsets_hz, dtype=float)
        v = np.asarray(detector_v, dtype=float)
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
        raise ValueError(f"kind must be 'line', 'peak' or 'sample', got {kind!r}")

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
        raise ValueError(f"kind must be 'line', 'peak' or 'sample', got {kind!r}")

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
