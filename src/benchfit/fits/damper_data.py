"""The bench data the damper fit takes: each weight's damper-on sweeps (drive sweeps tracking the peak, drive
sweeps at one frequency, frequency sweeps, repeats), the damper-off sweep and the priors, checked before any fit."""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from benchfit.errors import InputError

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
