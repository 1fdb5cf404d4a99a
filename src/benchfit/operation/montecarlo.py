"""Each candidate damper under the excitation measured online: a seeded Monte Carlo of the exact 1D simulator.

For a damper of weight w the cold system has the bench-fitted shape (eps, p, xi1, xi2), its own
friction scale mu N_w, and so in Eq. (1)'s units the force q = F / (phi_d mu N_w) and the
detuning df = D_w,cold u with D_w,cold = S phi_d mu N_w / k1_cold (:mod:`benchfit.operation.excitation`
for the cold scaling). Each realisation draws a white tip force of the inferred one-sided density
S0 (N^2/Hz; sample variance S0 fs / 2) for the record's length, seeded by (seed, realisation),
and runs :func:`benchfit.simulate.forced.simulate_forced`.

Per weight and excitation scale (the force multiplied by ``scale``): the detuning rms, 99th
percentile of |df| and peak; the fraction of time slipping; the fraction of time |df| exceeds the
loaded half-bandwidth at each margin (lock-loss risk); and the fraction of time |u| exceeds 1.25
times the plateau amplitude (the motion well past the plateau, where the damper no longer limits
it: "uncontrolled"). Each is the median over the realisations with the 2.5-97.5 % range.
"""

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from benchfit.errors import InputError
from benchfit.simulate.forced import simulate_forced

#: |u| beyond this multiple of the plateau amplitude counts as motion the damper no longer controls
UNCONTROLLED_OVER_PLATEAU = 1.25


@dataclass(frozen=True)
class ColdSystem:
    """What the Monte Carlo needs of the cavity at 4.2 K."""

    eps: float
    p: float
    xi1: float
    xi2: float
    f1_cold_hz: float  # the inner conductor's uncoupled frequency at 4.2 K (time unit 1/omega_1)
    k1_cold_n_per_m: float
    s_hz_per_m: float
    phi_d: float
    plateau_amplitude: float  # nondimensional plateau (exact A at the centre of the damping-effective range)


@dataclass
class Prediction:
    """One weight at one excitation scale: medians over the realisations and their 2.5-97.5 % ranges."""

    weight_g: float
    scale: float
    dim: int
    n_realisations: int
    rms_hz: float
    rms_lo_hz: float
    rms_hi_hz: float
    p99_hz: float
    peak_hz: float
    slip_fraction: float
    slip_fraction_hi: float
    uncontrolled_fraction: float
    over_bandwidth_fraction: dict = field(default_factory=dict)  # margin -> fraction

    def to_row(self):
        d = asdict(self)
        for m, v in d.pop("over_bandwidth_fraction").items():
            d[f"over_bandwidth_fraction_m{m:g}"] = v
        return d


def white_force(s0_n2_per_hz, fs, n, rng):
    """A white tip force of one-sided density s0 sampled at fs (N)."""
    return rng.standard_normal(n) * math.sqrt(s0_n2_per_hz * fs / 2.0)


def predict_weight(system: ColdSystem, weight_g, mu_n_n, s0_n2_per_hz, fs, seconds, *, half_bandwidths_hz,
                   scale=1.0, realisations=20, seed=1, background_hz2_per_hz=0.0):
    """The Monte Carlo for one weight (see the module docstring). ``half_bandwidths_hz``: margin -> the loaded
    half-bandwidth f_r / (2 Q_L) the detuning must stay within. ``background_hz2_per_hz``: the record's
    broadband detuning beside the mode (the mode fit's flat background), which no damper changes: added to
    every realisation as white noise of that one-sided density, unscaled."""
    if not (weight_g > 0 and mu_n_n > 0):
        raise InputError(f"weight and mu N must be > 0, got {weight_g} g, {mu_n_n} N")
    if not (scale > 0 and math.isfinite(scale)):
        raise InputError(f"the excitation scale must be > 0, got {scale}")
    if realisations < 2:
        raise InputError("at least 2 realisations are needed for an interval")
    n = int(round(seconds * fs))
    if n < 100:
        raise InputError(f"a record of {seconds:g} s at {fs:g} Hz is too short to simulate")
    pmu = system.phi_d * mu_n_n
    d_cold = system.s_hz_per_m * pmu / system.k1_cold_n_per_m  # Hz per unit u
    dt = 2 * math.pi * system.f1_cold_hz / fs
    rms, p99, peak, slip, unc = [], [], [], [], []
    over = {m: [] for m in half_bandwidths_hz}
    for k in range(realisations):
        rng = np.random.default_rng([int(seed), k])
        force = scale * white_force(s0_n2_per_hz, fs, n, rng)
        r = simulate_forced(system.eps, system.p, system.xi1, system.xi2, force / pmu, dt)
        det = d_cold * (r.u - r.u.mean())
        if background_hz2_per_hz > 0:
            det = det + rng.standard_normal(n) * math.sqrt(background_hz2_per_hz * fs / 2.0)
        a = np.abs(det)
        rms.append(float(np.sqrt(np.mean(det**2))))
        p99.append(float(np.percentile(a, 99)))
        peak.append(float(a.max()))
        slip.append(r.slip_fraction)
        unc.append(float(np.mean(np.abs(r.u - r.u.mean()) > UNCONTROLLED_OVER_PLATEAU * system.plateau_amplitude)))
        for m, hb in half_bandwidths_hz.items():
            over[m].append(float(np.mean(a > hb)))
    return Prediction(weight_g=float(weight_g), scale=float(scale), dim=1, n_realisations=realisations,
                      rms_hz=float(np.median(rms)), rms_lo_hz=float(np.percentile(rms, 2.5)),
                      rms_hi_hz=float(np.percentile(rms, 97.5)), p99_hz=float(np.median(p99)),
                      peak_hz=float(np.median(peak)), slip_fraction=float(np.median(slip)),
                      slip_fraction_hi=float(np.percentile(slip, 97.5)), uncontrolled_fraction=float(np.median(unc)),
                      over_bandwidth_fraction={m: float(np.median(v)) for m, v in over.items()})


def excitation_margins(predictions, threshold=0.01):
    """Per weight, the smallest scale at which it slips (slip fraction above ``threshold``) and at which it stops
    controlling the motion (uncontrolled fraction above it); None where the scan never gets there."""
    out = {}
    for p in sorted(predictions, key=lambda p: (p.weight_g, p.scale)):
        d = out.setdefault(p.weight_g, {"slips_from_scale": None, "uncontrolled_from_scale": None})
        if d["slips_from_scale"] is None and p.slip_fraction > threshold:
            d["slips_from_scale"] = p.scale
        if d["uncontrolled_from_scale"] is None and p.uncontrolled_fraction > threshold:
            d["uncontrolled_from_scale"] = p.scale
    return out
