"""Each candidate damper under the excitation measured online: a seeded Monte Carlo of the exact simulators, 1D and 2D.

For a damper of weight w the cold system has the bench-fitted shape (eps, p, xi1, xi2), its own
friction scale mu N_w, and so in Eq. (1)'s units the force q = F / (phi_d mu N_w) and the
detuning df = D_w,cold u with D_w,cold = S phi_d mu N_w / k1_cold (:mod:`benchfit.operation.excitation`
for the cold scaling). Each realisation draws a white tip force of the inferred one-sided density
S0 (N^2/Hz; sample variance S0 fs / 2) for the record's length, seeded by (seed, realisation), and runs
:func:`benchfit.simulate.forced.simulate_forced` (1D) or, with two independent components of that density
(an isotropic excitation), :func:`benchfit.simulate.forced2d.simulate_forced_2d` (2D, vector Coulomb
friction: the orthogonal motion shares the damper's friction, so it slips earlier). The detuning is the
displacement along the sensitive direction u (the orthogonal one enters the frequency only at second order).
When the bench fit chose the elastic (Jenkins) contact, both run
:func:`benchfit.simulate.jenkins2d.simulate_elastic_2d` with its kappa (1D: the force along u only).

Per weight and excitation scale (the force multiplied by ``scale``): the detuning rms, 99th
percentile of |df| and peak; the fraction of time slipping; the fraction of time |df| exceeds the
loaded half-bandwidth at each margin (lock-loss risk); and the fraction of time the motion's amplitude
(|u|, or the radius in 2D) exceeds 1.25 times the plateau amplitude (well past the plateau, where the damper
no longer limits it: "uncontrolled"). Each is the median over the realisations with the 2.5-97.5 % range.
With ``hist_edges_hz``, the detuning histogram pooled over the realisations (a density) as well. And per margin
the excursions beyond the half-bandwidth per hour, with a 95 % interval, pooled over the realisations: counted
where they are many, from Rice's formula where the damper stayed stuck (the detuning is Gaussian), else from a
tail fit (:mod:`benchfit.operation.excursions`).
"""

import math
from dataclasses import dataclass, field, fields

import numpy as np

from benchfit.errors import InputError
from benchfit.model import stuck_resonance
from benchfit.operation.excursions import excursion_rates
from benchfit.simulate.forced import simulate_forced
from benchfit.simulate.forced2d import simulate_forced_2d
from benchfit.simulate.jenkins2d import simulate_elastic_2d

#: |u| beyond this multiple of the plateau amplitude counts as motion the damper no longer controls
UNCONTROLLED_OVER_PLATEAU = 1.25
#: the 2D solver's slip tolerance for the statistics (trajectories within ~1e-4 of the tight solution over a 140 s
#: record, the rms within ~1e-6; twice as fast as the solver's default 1e-9; tests/test_operation_mc.py checks it)
RTOL_2D = 1e-7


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
    kappa_contact: float | None = None  # the fitted elastic contact (kt / k1), or None for the rigid slider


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
    #: margin -> {"rate", "lo", "hi", "method", "events", "hours"}: excursions beyond the half-bandwidth per hour
    excursions_per_hour: dict = field(default_factory=dict)
    histogram: dict | None = None  # {"edges_hz", "density", "outside_fraction"}: pooled over the realisations
    #: the first realisations' detuning records (Hz), when asked for (the RF loop runs on them); not in the row
    detunings: list | None = None
    #: whether each of those realisations stayed stuck throughout (its detuning is then the linear stuck response)
    stuck: list | None = None

    def to_row(self):
        d = {f.name: getattr(self, f.name) for f in fields(self)
             if f.name not in ("histogram", "detunings", "stuck")}
        for m, v in d.pop("over_bandwidth_fraction").items():
            d[f"over_bandwidth_fraction_m{m:g}"] = v
        for m, v in d.pop("excursions_per_hour").items():
            d[f"excursions_per_hour_m{m:g}"] = v["rate"]
            d[f"excursions_per_hour_lo_m{m:g}"] = v["lo"]
            d[f"excursions_per_hour_hi_m{m:g}"] = v["hi"]
            d[f"excursion_method_m{m:g}"] = v["method"]
        return d


def white_force(s0_n2_per_hz, fs, n, rng):
    """A white tip force of one-sided density s0 sampled at fs (N); ``n`` samples, or a shape such as (n, 2) for
    independent components of that density each."""
    return rng.standard_normal(n) * math.sqrt(s0_n2_per_hz * fs / 2.0)


def predict_weight(system: ColdSystem, weight_g, mu_n_n, s0_n2_per_hz, fs, seconds, *, half_bandwidths_hz,
                   scale=1.0, realisations=20, seed=1, background_hz2_per_hz=0.0, dim=1, hist_edges_hz=None,
                   rtol_2d=RTOL_2D, keep_detunings=0):
    """The Monte Carlo for one weight (see the module docstring). ``half_bandwidths_hz``: margin -> the loaded
    half-bandwidth f_r / (2 Q_L) the detuning must stay within. ``background_hz2_per_hz``: the record's
    broadband detuning beside the mode (the mode fit's flat background), which no damper changes: added to
    every realisation as white noise of that one-sided density, unscaled. ``dim``: 1, or 2 (two independent force
    components of density s0 each). ``keep_detunings``: return the first so many realisations' detuning records
    (``Prediction.detunings``, for the RF loop) and whether each stayed stuck."""
    if not (weight_g > 0 and mu_n_n > 0):
        raise InputError(f"weight and mu N must be > 0, got {weight_g} g, {mu_n_n} N")
    if not (scale > 0 and math.isfinite(scale)):
        raise InputError(f"the excitation scale must be > 0, got {scale}")
    if realisations < 2:
        raise InputError("at least 2 realisations are needed for an interval")
    if dim not in (1, 2):
        raise InputError(f"dim must be 1 or 2, got {dim}")
    n = int(round(seconds * fs))
    if n < 100:
        raise InputError(f"a record of {seconds:g} s at {fs:g} Hz is too short to simulate")
    pmu = system.phi_d * mu_n_n
    d_cold = system.s_hz_per_m * pmu / system.k1_cold_n_per_m  # Hz per unit u
    dt = 2 * math.pi * system.f1_cold_hz / fs
    shape = (system.eps, system.p, system.xi1, system.xi2)
    rms, p99, peak, slip, unc = [], [], [], [], []
    over = {m: [] for m in half_bandwidths_hz}
    edges = None if hist_edges_hz is None else np.asarray(hist_edges_hz, float)
    counts = None if edges is None else np.zeros(edges.size - 1)
    outside = 0
    kappa = system.kappa_contact
    loop_dets, loop_stuck = [], []
    records = []
    for k in range(realisations):
        if dim == 1:
            rng = np.random.default_rng([int(seed), k])
            force = scale * white_force(s0_n2_per_hz, fs, n, rng) / pmu
            if kappa is None:
                r = simulate_forced(*shape, force, dt)
            else:
                r = simulate_elastic_2d(*shape, kappa, np.c_[force, np.zeros(n)], dt, rtol=rtol_2d)
            u = r.u - r.u.mean()
            amplitude = np.abs(u)
        else:
            rng = np.random.default_rng([int(seed), k, 2])
            force = scale * white_force(s0_n2_per_hz, fs, (n, 2), rng) / pmu
            if kappa is None:
                r = simulate_forced_2d(*shape, force, dt, rtol=rtol_2d)
            else:
                r = simulate_elastic_2d(*shape, kappa, force, dt, rtol=rtol_2d)
            u = r.u - r.u.mean()
            amplitude = np.hypot(u, r.v - r.v.mean())
        det = d_cold * u
        if background_hz2_per_hz > 0:
            det = det + rng.standard_normal(n) * math.sqrt(background_hz2_per_hz * fs / 2.0)
        records.append(det)
        if k < keep_detunings:
            loop_dets.append(det)
            loop_stuck.append(bool(r.slip_fraction == 0.0))
        a = np.abs(det)
        rms.append(float(np.sqrt(np.mean(det**2))))
        p99.append(float(np.percentile(a, 99)))
        peak.append(float(a.max()))
        slip.append(r.slip_fraction)
        unc.append(float(np.mean(amplitude > UNCONTROLLED_OVER_PLATEAU * system.plateau_amplitude)))
        for m, hb in half_bandwidths_hz.items():
            over[m].append(float(np.mean(a > hb)))
        if edges is not None:
            c, _ = np.histogram(det, edges)
            counts += c
            outside += det.size - int(c.sum())
    if kappa is None:
        mode_hz = stuck_resonance(system.eps, system.p) * system.f1_cold_hz
    else:  # the elastic contact's stuck common mode (lower than Eq. 3's)
        from benchfit.model.elastic import stuck_common_mode

        mode_hz = stuck_common_mode(system.eps, system.p, kappa) * system.f1_cold_hz
    excursions = excursion_rates(records, fs, dict(half_bandwidths_hz), mode_hz, gaussian=max(slip) == 0.0,
                                 seed=int(seed))
    hist = None
    if edges is not None:
        total = realisations * n
        hist = {"edges_hz": edges.tolist(), "density": (counts / (total * np.diff(edges))).tolist(),
                "outside_fraction": outside / total}
    return Prediction(weight_g=float(weight_g), scale=float(scale), dim=dim, n_realisations=realisations,
                      rms_hz=float(np.median(rms)), rms_lo_hz=float(np.percentile(rms, 2.5)),
                      rms_hi_hz=float(np.percentile(rms, 97.5)), p99_hz=float(np.median(p99)),
                      peak_hz=float(np.median(peak)), slip_fraction=float(np.median(slip)),
                      slip_fraction_hi=float(np.percentile(slip, 97.5)), uncontrolled_fraction=float(np.median(unc)),
                      over_bandwidth_fraction={m: float(np.median(v)) for m, v in over.items()},
                      excursions_per_hour=excursions, histogram=hist,
                      detunings=loop_dets or None, stuck=loop_stuck or None)


def excitation_margins(predictions, threshold=0.01):
    """Per weight (of predictions in one dimension), the smallest scale at which it slips (slip fraction above
    ``threshold``) and at which it stops controlling the motion (uncontrolled fraction above it); None where the scan
    never gets there."""
    out = {}
    if len({p.dim for p in predictions}) > 1:
        raise ValueError("excitation_margins takes the predictions of one dimension at a time")
    for p in sorted(predictions, key=lambda p: (p.weight_g, p.scale)):
        d = out.setdefault(p.weight_g, {"slips_from_scale": None, "uncontrolled_from_scale": None})
        if d["slips_from_scale"] is None and p.slip_fraction > threshold:
            d["slips_from_scale"] = p.scale
        if d["uncontrolled_from_scale"] is None and p.uncontrolled_fraction > threshold:
            d["uncontrolled_from_scale"] = p.scale
    return out
