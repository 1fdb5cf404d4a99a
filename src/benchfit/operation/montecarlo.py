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

The samples' variance is raised by 1 / sinc^4(f_mode / fs), the first-order hold's loss at the mode, so that
the force the solvers see has the inferred density there. Every realisation first runs WARMUP_DECAYS decay
times of the stuck mode that are then dropped, so that the kept record is stationary; its force is the same for
every weight, scale and dimension (common random numbers, :func:`realisation_forces`). Where the friction the
stuck damper would have to transmit never reaches mu N (:mod:`benchfit.operation.linear`, with a margin for its
peaks between samples), the exact response is the stuck filter's and no solver runs.

Per weight and excitation scale (the force multiplied by ``scale``): the detuning rms, 99th
percentile of |df| and peak; the fraction of time slipping; the fraction of time |df| exceeds the
loaded half-bandwidth at each margin (lock-loss risk); and the fraction of time the motion's amplitude
(|u|, or the radius in 2D) exceeds 1.25 times the plateau amplitude (well past the plateau, where the damper
no longer limits it: "uncontrolled"). Each is the mean over the realisations corrected by two control variates,
the same figure of the stuck and of the freely sliding linear system under the same force, whose means are
closed forms (:mod:`benchfit.operation.estimate`), with its confidence interval. At a stated precision
(:class:`~benchfit.operation.estimate.Precision`) realisations are added in batches until the rms, the p99 and
the slip fraction meet it, or MAX_REALISATIONS are done (``precision_met`` says which); with a fixed count, that
many. With ``hist_edges_hz``, the detuning histogram pooled over the realisations (a density) as well. And per
margin the excursions beyond the half-bandwidth per hour, with a 95 % interval, pooled over the first
EXCURSION_RECORDS realisations: counted where they are many, from Rice's formula where the damper stayed stuck
(the detuning is Gaussian), else from a tail fit (:mod:`benchfit.operation.excursions`).
"""

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from benchfit.config.schema import PRECISION_FIRST_BATCH, default_of
from benchfit.errors import InputError
from benchfit.model import stuck_resonance
from benchfit.operation.estimate import Estimate, Precision, mean_interval
from benchfit.operation.excursions import excursion_rates
from benchfit.operation.linear import P99_SIGMAS, gaussian_exceedance, linear_limits, warmup_seconds
from benchfit.simulate.forced import simulate_forced
from benchfit.simulate.forced2d import simulate_forced_2d
from benchfit.simulate.jenkins2d import simulate_elastic_2d

#: |u| beyond this multiple of the plateau amplitude counts as motion the damper no longer controls
UNCONTROLLED_OVER_PLATEAU = 1.25
#: the 2D solver's slip tolerance for the statistics (trajectories within ~1e-4 of the tight solution over a 140 s
#: record, the rms within ~1e-6; twice as fast as the solver's default 1e-9; tests/test_operation_mc.py checks it)
RTOL_2D = 1e-7
#: realisations of the first batch at a stated precision, and the least each further batch adds
FIRST_BATCH = PRECISION_FIRST_BATCH
BATCH = 8
#: the most realisations a row runs to meet the precision (operation.max_realisations)
MAX_REALISATIONS = default_of("operation", "max_realisations")
#: the realisations whose records the excursion estimates pool (each a record's length)
EXCURSION_RECORDS = 48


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
    """One weight at one excitation scale: each figure's Monte Carlo estimate (the mean over the realisations, with
    the linear limits as control variates) and its confidence interval at the precision's level."""

    weight_g: float
    scale: float
    dim: int
    n_realisations: int
    rms_hz: float
    rms_lo_hz: float
    rms_hi_hz: float
    rms_spread_lo_hz: float  # the 2.5-97.5 % range of one realisation's rms (what one record may show)
    rms_spread_hi_hz: float
    p99_hz: float
    p99_lo_hz: float
    p99_hi_hz: float
    peak_hz: float
    slip_fraction: float
    slip_fraction_lo: float
    slip_fraction_hi: float
    uncontrolled_fraction: float
    precision_met: bool = True
    #: the mean square's variance without the control variates over its variance with them
    variance_reduction: float = 1.0
    #: realisations in which the damper never slipped (their response is the stuck filter's, exactly)
    stuck_realisations: int = 0
    over_bandwidth_fraction: dict = field(default_factory=dict)  # margin -> fraction
    over_bandwidth_interval: dict = field(default_factory=dict)  # margin -> (lo, hi)
    #: margin -> {"rate", "lo", "hi", "method", "events", "hours"}: excursions beyond the half-bandwidth per hour
    excursions_per_hour: dict = field(default_factory=dict)
    histogram: dict | None = None  # {"edges_hz", "density", "outside_fraction"}: pooled over the realisations
    #: the first realisations' detuning records (Hz), when asked for (the RF loop runs on them); not in the row
    detunings: list | None = None
    #: whether each of those realisations stayed stuck throughout (its detuning is then the linear stuck response)
    stuck: list | None = None
    #: the figures of the first ``n`` realisations alone, when asked for (``first_figures``): what a fixed-count run
    #: of n realisations at this scale gives (the same seeds, the same forces), for the scale searches; not in the row
    first: dict | None = None

    def to_row(self):
        d = {f.name: getattr(self, f.name) for f in fields(self)
             if f.name not in ("histogram", "detunings", "stuck", "first")}
        if math.isinf(d["variance_reduction"]):
            d["variance_reduction"] = None  # the residuals vanished: every realisation stayed stuck
        intervals = d.pop("over_bandwidth_interval")
        for m, v in d.pop("over_bandwidth_fraction").items():
            d[f"over_bandwidth_fraction_m{m:g}"] = v
            lo, hi = intervals.get(m, (v, v))
            d[f"over_bandwidth_fraction_lo_m{m:g}"] = lo
            d[f"over_bandwidth_fraction_hi_m{m:g}"] = hi
        for m, v in d.pop("excursions_per_hour").items():
            d[f"excursions_per_hour_m{m:g}"] = v["rate"]
            d[f"excursions_per_hour_lo_m{m:g}"] = v["lo"]
            d[f"excursions_per_hour_hi_m{m:g}"] = v["hi"]
            d[f"excursion_method_m{m:g}"] = v["method"]
        return d

    def to_stored(self):
        """(JSON-able document, arrays) for :mod:`benchfit.operation.memo`; :meth:`from_stored` inverts it exactly."""
        from benchfit.operation.memo import encode

        doc = {f.name: encode(getattr(self, f.name)) for f in fields(self) if f.name != "detunings"}
        arrays = {} if self.detunings is None else {"detunings": np.stack(self.detunings)}
        return doc, arrays

    @classmethod
    def from_stored(cls, doc, arrays):
        from benchfit.operation.memo import decode

        kw = {name: decode(v) for name, v in doc.items()}
        kw["detunings"] = list(arrays["detunings"]) if "detunings" in arrays else None
        return cls(**kw)

    def as_first(self):
        """This prediction with the figures the scale searches read (slip, uncontrolled fraction, excursions per
        hour) from its first realisations (:attr:`first`), as a fixed-count run of that many gives them; itself
        when it has none."""
        if self.first is None:
            return self
        f = self.first
        return replace(self, n_realisations=f["n"], slip_fraction=f["slip_fraction"],
                       uncontrolled_fraction=f["uncontrolled_fraction"], excursions_per_hour=f["excursions_per_hour"],
                       first=None)


def white_force(s0_n2_per_hz, fs, n, rng):
    """A white tip force of one-sided density s0 sampled at fs (N); ``n`` samples, or a shape such as (n, 2) for
    independent components of that density each."""
    return rng.standard_normal(n) * math.sqrt(s0_n2_per_hz * fs / 2.0)


def realisation_forces(s0_n2_per_hz, fs, n, seed, k, dim):
    """Realisation ``k``'s tip force (N, ``n`` samples; (n, 2) in 2D) and its unit background noise: the same
    for every weight, scale and dimension (common random numbers: the 2D force's first component is the 1D
    force). The first sample is zero, so that the record starts at rest as the solvers and the linear filters
    both assume."""
    f = white_force(s0_n2_per_hz, fs, n, np.random.default_rng([int(seed), k]))
    if dim == 2:
        f = np.c_[f, white_force(s0_n2_per_hz, fs, n, np.random.default_rng([int(seed), k, 2]))]
    f[0] = 0.0
    return f, np.random.default_rng([int(seed), k, 3]).standard_normal(n)


def _stuck_margin(lin, fs):
    """How much a sampled friction demand may fall short of its largest value between samples: a sinusoid at the
    fastest stuck mode peaks at most 1 / cos(pi f / fs) above its samples; 2 % more for the force's own part
    (the exactness is tested: tests/test_operation_precision.py). No shortcut (inf) when that mode is within a
    factor pi of the sample rate."""
    x = math.pi * lin.fastest_mode_hz / fs
    return math.inf if x >= 1.0 else 1.02 / math.cos(x)


class _Realiser:
    """One weight and scale's realisations: the exact response (or the stuck filter's, where the demand shows it
    is exact), the same figures in the linear limits, and the records kept."""

    def __init__(self, system, mu_n_n, s0, fs, n, scale, seed, background, dim, half, rtol_2d):
        self.system, self.mu_n, self.fs, self.n, self.scale, self.seed = system, mu_n_n, fs, n, scale, seed
        self.dim, self.half, self.rtol_2d = dim, half, rtol_2d
        # samples of variance s0 fs / 2 held linearly between them have the density s0 sinc^4(f / fs), not s0 (the
        # triangle's transform is sinc^2): 6 % less at a tenth of the sample rate. The force is inferred as a
        # continuous density at the mode, so the samples are raised to give it there.
        self.s0 = s0 / np.sinc(mode_frequency_hz(system) / fs) ** 4
        self.bg_sd = math.sqrt(background * fs / 2.0) if background > 0 else 0.0
        self.pmu = system.phi_d * mu_n_n
        self.d_cold = system.s_hz_per_m * self.pmu / system.k1_cold_n_per_m  # Hz per unit u
        self.dt = 2 * math.pi * system.f1_cold_hz / fs
        self.n_w = int(math.ceil(warmup_seconds(system) * fs))
        self.lin = linear_limits(system, fs)
        self.margin = _stuck_margin(self.lin, fs)
        self.a_unc = UNCONTROLLED_OVER_PLATEAU * system.plateau_amplitude * self.d_cold  # Hz, without background
        sf = math.sqrt(self.s0 * fs / 2.0) * scale
        sd = {"stuck": sf * math.sqrt(self.lin.stuck_detuning.variance_per_input),
              "free": sf * math.sqrt(self.lin.free_detuning.variance_per_input)}
        self.mu = {}
        for name, sig in sd.items():
            tot = math.hypot(sig, self.bg_sd)
            self.mu[name] = {"ms": tot**2, "p99": P99_SIGMAS * tot,
                             # the free limit's amplitude is |u| alone (its figure is not used for the radius)
                             "unc": float(gaussian_exceedance(self.a_unc, sig, dim if name == "stuck" else 1)),
                             **{("over", m): float(gaussian_exceedance(hb, tot)) for m, hb in half.items()}}

    def _figures(self, det, amplitude):
        a = np.abs(det)
        k99 = int(0.99 * (a.size - 1))
        out = {"ms": float(np.mean(det**2)), "p99": float(np.partition(a, k99)[k99]), "peak": float(a.max()),
               "unc": float(np.mean(amplitude > self.a_unc))}
        for m, hb in self.half.items():
            out[("over", m)] = float(np.mean(a > hb))
        return out

    def run(self, k):
        """Realisation k: (exact figures, {limit: figures}, detuning record, stayed stuck)."""
        sy = self.system
        f, noise = realisation_forces(self.s0, self.fs, self.n_w + self.n, self.seed, k, self.dim)
        f *= self.scale
        bg = noise[self.n_w:] * self.bg_sd
        cut = slice(self.n_w, None)
        limits = {}
        fu = f if self.dim == 1 else f[:, 0]
        lin_u = self.lin.stuck_detuning(fu)[cut]
        dem = np.abs(self.lin.stuck_demand(fu))
        if self.dim == 2:
            lin_v = self.lin.stuck_detuning(f[:, 1])[cut]
            dem = np.hypot(dem, self.lin.stuck_demand(f[:, 1]))
        stuck = float(dem.max()) * self.margin <= self.mu_n
        lin_u = lin_u - lin_u.mean()
        amp = np.abs(lin_u) if self.dim == 1 else np.hypot(lin_u, lin_v - lin_v.mean())
        limits["stuck"] = self._figures(lin_u + bg, amp)
        free = self.lin.free_detuning(fu)[cut]
        free = free - free.mean()
        limits["free"] = self._figures(free + bg, np.abs(free))
        if stuck:  # exact: the demand never reached the friction, so the damper never slipped
            figures, det, slip = dict(limits["stuck"]), lin_u + bg, 0.0
        else:
            q = f / self.pmu
            kappa = sy.kappa_contact
            shape = (sy.eps, sy.p, sy.xi1, sy.xi2)
            if self.dim == 1 and kappa is None:
                r = simulate_forced(*shape, q, self.dt)
            elif kappa is None:
                r = simulate_forced_2d(*shape, q, self.dt, rtol=self.rtol_2d)
            else:
                r = simulate_elastic_2d(*shape, kappa, q if self.dim == 2 else np.c_[q, np.zeros(q.size)], self.dt,
                                        rtol=self.rtol_2d)
            u = r.u[cut] - r.u[cut].mean()
            amplitude = np.abs(u) if self.dim == 1 else np.hypot(u, r.v[cut] - r.v[cut].mean())
            slip = float(np.sum(r.slip_time[self.n_w:-1]) / (self.dt * max(self.n - 1, 1)))
            det = self.d_cold * u + bg
            figures = self._figures(det, self.d_cold * amplitude)
        figures["slip"] = slip
        return figures, limits, det, slip == 0.0


def predict_weight(system: ColdSystem, weight_g, mu_n_n, s0_n2_per_hz, fs, seconds, *, half_bandwidths_hz,
                   scale=1.0, realisations=None, precision=None, max_realisations=MAX_REALISATIONS, seed=1,
                   background_hz2_per_hz=0.0, dim=1, hist_edges_hz=None, rtol_2d=RTOL_2D, keep_detunings=0,
                   first_figures=0):
    """The Monte Carlo for one weight (see the module docstring). ``half_bandwidths_hz``: margin -> the loaded
    half-bandwidth f_r / (2 Q_L) the detuning must stay within. ``background_hz2_per_hz``: the record's
    broadband detuning beside the mode (the mode fit's flat background), which no damper changes: added to
    every realisation as white noise of that one-sided density, unscaled. ``dim``: 1, or 2 (two independent force
    components of density s0 each). ``realisations``: a fixed count; without it realisations are added in
    batches until ``precision`` (:class:`~benchfit.operation.estimate.Precision`, its defaults without one) is
    met or ``max_realisations`` are done. ``keep_detunings``: return the first so many realisations' detuning
    records (``Prediction.detunings``, for the RF loop) and whether each stayed stuck. ``first_figures``: also
    the figures of the first so many realisations alone (``Prediction.first``, for the scale searches)."""
    if not (weight_g > 0 and mu_n_n > 0):
        raise InputError(f"weight and mu N must be > 0, got {weight_g} g, {mu_n_n} N")
    if not (scale > 0 and math.isfinite(scale)):
        raise InputError(f"the excitation scale must be > 0, got {scale}")
    if realisations is not None and realisations < 2:
        raise InputError("at least 2 realisations are needed for an interval")
    if max_realisations < FIRST_BATCH:
        raise InputError(f"max_realisations must be at least {FIRST_BATCH}, got {max_realisations}")
    if dim not in (1, 2):
        raise InputError(f"dim must be 1 or 2, got {dim}")
    n = int(round(seconds * fs))
    if n < 100:
        raise InputError(f"a record of {seconds:g} s at {fs:g} Hz is too short to simulate")
    precision = precision or Precision()
    rz = _Realiser(system, mu_n_n, s0_n2_per_hz, fs, n, scale, seed, background_hz2_per_hz, dim,
                   dict(half_bandwidths_hz), rtol_2d)
    edges = None if hist_edges_hz is None else np.asarray(hist_edges_hz, float)
    counts = None if edges is None else np.zeros(edges.size - 1)
    outside = 0
    ys, xs, records, stuck = [], [], [], []
    target = realisations if realisations is not None else FIRST_BATCH
    while True:
        for k in range(len(ys), target):
            y, x, det, st = rz.run(k)
            ys.append(y)
            xs.append(x)
            stuck.append(st)
            if k < max(EXCURSION_RECORDS, keep_detunings):
                records.append(det)
            if edges is not None:
                c, _ = np.histogram(det, edges)
                counts += c
                outside += det.size - int(c.sum())
        est = _estimates(ys, xs, rz, precision.level)
        short = precision.shortfall(est["rms"], est["p99"], est["slip"])
        if realisations is not None or short <= 1.0 or len(ys) >= max_realisations:
            break
        k = len(ys)
        target = min(max_realisations, max(k + BATCH, min(4 * k, math.ceil(1.2 * k * short**2))))
    m_hz = mode_frequency_hz(system)
    excursions = excursion_rates(records[:EXCURSION_RECORDS], fs, dict(half_bandwidths_hz), m_hz,
                                 gaussian=all(stuck), seed=int(seed))
    first = None
    if 0 < first_figures < len(ys):
        k = int(first_figures)
        sub = _estimates(ys[:k], xs[:k], rz, precision.level)
        first = {"n": k, "slip_fraction": sub["slip"].value, "uncontrolled_fraction": sub["unc"].value,
                 "excursions_per_hour": excursion_rates(records[:k], fs, dict(half_bandwidths_hz), m_hz,
                                                        gaussian=all(stuck[:k]), seed=int(seed))}
    hist = None
    if edges is not None:
        total = len(ys) * n
        hist = {"edges_hz": edges.tolist(), "density": (counts / (total * np.diff(edges))).tolist(),
                "outside_fraction": outside / total}
    rms_each = np.sqrt([y["ms"] for y in ys])
    return Prediction(
        weight_g=float(weight_g), scale=float(scale), dim=dim, n_realisations=len(ys),
        rms_hz=est["rms"].value, rms_lo_hz=est["rms"].lo, rms_hi_hz=est["rms"].hi,
        rms_spread_lo_hz=float(np.percentile(rms_each, 2.5)), rms_spread_hi_hz=float(np.percentile(rms_each, 97.5)),
        p99_hz=est["p99"].value, p99_lo_hz=est["p99"].lo, p99_hi_hz=est["p99"].hi,
        peak_hz=float(np.mean([y["peak"] for y in ys])),
        slip_fraction=est["slip"].value, slip_fraction_lo=est["slip"].lo, slip_fraction_hi=est["slip"].hi,
        uncontrolled_fraction=est["unc"].value,
        over_bandwidth_fraction={m: est[("over", m)].value for m in half_bandwidths_hz},
        over_bandwidth_interval={m: (est[("over", m)].lo, est[("over", m)].hi) for m in half_bandwidths_hz},
        precision_met=bool(short <= 1.0), variance_reduction=est["ms"].reduction,
        stuck_realisations=int(sum(stuck)), excursions_per_hour=excursions, histogram=hist,
        detunings=records[:keep_detunings] or None, stuck=stuck[:keep_detunings] or None, first=first)


def mode_frequency_hz(system):
    """The stuck mode: Eq. 3's, or the elastic contact's common mode (lower)."""
    if system.kappa_contact is None:
        return stuck_resonance(system.eps, system.p) * system.f1_cold_hz
    from benchfit.model.elastic import stuck_common_mode

    return stuck_common_mode(system.eps, system.p, system.kappa_contact) * system.f1_cold_hz


def _estimates(ys, xs, rz, level):
    """Every figure's estimate (:func:`benchfit.operation.estimate.mean_interval`), the linear limits as control
    variates."""
    def get(key, bounds, limits=("stuck", "free")):
        y = [r[key] for r in ys]
        controls = [([x[lim][key] for x in xs], rz.mu[lim][key]) for lim in limits]
        return mean_interval(y, controls, level, bounds)

    out = {"ms": get("ms", (0.0, math.inf)), "p99": get("p99", (0.0, math.inf)),
           "slip": get("slip", (0.0, 1.0), ()), "unc": get("unc", (0.0, 1.0), ("stuck",))}
    for key in ys[0]:
        if isinstance(key, tuple):
            out[key] = get(key, (0.0, 1.0))
    ms = out["ms"]
    out["rms"] = Estimate(math.sqrt(ms.value), math.sqrt(ms.lo), math.sqrt(ms.hi), ms.n, ms.reduction)
    return out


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
