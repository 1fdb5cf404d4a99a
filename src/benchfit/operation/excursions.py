"""Excursions of the detuning beyond the loaded half-bandwidth, per hour: counted, and extrapolated below the
Monte Carlo's direct reach (issue 27, item 3).

An **excursion** is one passage of the mode's envelope above the level (a margin's loaded half-bandwidth):
the mode rings at f_mode under an envelope that wanders on its damping time, and each passage of the envelope
beyond the half-bandwidth is one stretch the RF loop has to ride out. (Counting the carrier's half-cycles
beyond the level instead would multiply the rate by about f_mode times the stretch's length.) The envelope is
the modulus of the analytic signal of the record restricted to the mode's band (:func:`envelope`, BAND times
f_mode): the broadband rest (the record's background, the far tails of the resonance, a slipping damper's
harmonics) is left out, since it only adds a fast jitter to the envelope that splits one passage into many
near the level (on a white-noise-driven resonance at 70 Hz, the full-band envelope passed a high threshold 71
times where the mode's envelope passed it 14 times). The time fractions beyond the half-bandwidth
(``over_bandwidth_fraction``) keep the whole record.

Three estimates, one chosen per row (:func:`excursion_rate`):

- **counted**: the envelope's upcrossings of the level in every realisation, pooled; the rate per hour with its
  exact Poisson (Garwood) 95 % interval. Used when at least MIN_COUNT events were seen.
- **Rice** (a stuck damper: the system is linear, so under a Gaussian force the detuning is a stationary
  Gaussian process): the envelope R of a zero-mean Gaussian process with one-sided spectral moments
  lambda_k = int omega^k G(omega) d omega (over the mode's band) is Rayleigh with variance lambda0, and its
  slope is independent of it with variance lambda2 - lambda1^2 / lambda0 (Cramer and Leadbetter, Stationary
  and Related Stochastic Processes, 1967, Sec. 9.5), so its upcrossing rate of r is
  nu(r) = (r / lambda0) exp(-r^2 / (2 lambda0)) sqrt((lambda2 - lambda1^2 / lambda0) / (2 pi)).
  The moments come from the realisations' periodograms. The rate's uncertainty is that of lambda0 (the
  exponent makes the rate about (r^2 / 2 lambda0) times as sensitive to it): for a Gaussian process observed
  for T seconds, var(lambda0) = (2 pi / T) int G^2 d omega, and the interval is the rate at lambda (1 -/+ 1.96
  sd) (the excitation's intensity uncertain, the spectrum's shape kept).
- **tail** (a slipping damper, not Gaussian): peaks over a threshold. The envelope's maxima above a threshold u
  (one per passage) follow a generalised Pareto law in their excess (Pickands 1975); with u's passage rate
  nu_u, nu(r) = nu_u (1 + xi (r - u) / sigma)^(-1 / xi) for the fitted shape xi and scale sigma (the
  exponential, xi = 0, unless the data reject it). The interval
  from a parametric bootstrap (the count above u drawn Poisson, the excesses from the fitted law, refitted).

Where none applies (too few passages even above the threshold) the counted rate is reported, its interval the
Garwood one (from zero when nothing was seen).
"""

import math

import numpy as np
from scipy import stats

from benchfit.rfloop.fastpath import rate_per_hour

#: at least this many counted events make the count the estimate
MIN_COUNT = 30
#: the peaks-over-threshold fit needs at least this many passages above its threshold
MIN_EXCEEDANCES = 25
#: the threshold is the level the envelope passes about this many times in the pooled records (at least
#: MIN_EXCEEDANCES), never above the level asked for: the highest such level, since a slipping damper's envelope
#: has a lighter tail above the slip than a fit from below it extrapolates (against a long run of a damper slipping
#: 1.7 % of the time, 2 records at 60 passages put a rate 5.2 times below their reach 5.6 times too high and
#: covered it 33 % of the time; at 30, 1.68 times and always; tests/test_excursions.py, and 40 hours of it in
#: benchmarks/bench_excursions.py)
TAIL_PASSAGES = 30
#: resamples of the tail's interval
BOOTSTRAP = 200
#: the mode's band, as multiples of its frequency (a slipping damper's mode sits between the inner conductor's
#: frequency and the stuck common mode, about 0.9 to 1 of the latter)
BAND = (0.8, 1.2)
SECONDS_PER_HOUR = 3600.0


#: rates below this (one in 114 years) are written as "< 1e-06", not as a long exponent
SMALLEST_SHOWN = 1e-6


def per_hour_text(rate):
    """An excursion rate for a sentence or a table: two digits, or "< 1e-06" below SMALLEST_SHOWN."""
    return f"< {SMALLEST_SHOWN:g}" if rate < SMALLEST_SHOWN else f"{rate:.2g}"


def _band_spectrum(x, fs, band_hz):
    """The record's one-sided FFT and frequencies, zero outside ``band_hz`` (mean removed)."""
    x = np.asarray(x, float)
    X = np.fft.rfft(x - x.mean())
    f = np.fft.rfftfreq(x.size, 1.0 / fs)
    X[(f < band_hz[0]) | (f > band_hz[1])] = 0.0
    return X, f


def envelope(x, fs, band_hz):
    """The envelope of a record in a band: the modulus of the analytic signal of its part within ``band_hz``."""
    n = np.asarray(x).size
    X, _ = _band_spectrum(x, fs, band_hz)
    Z = np.zeros(n, complex)
    Z[:X.size] = X
    Z[1:X.size] *= 2.0
    if n % 2 == 0:
        Z[X.size - 1] = X[-1]  # the Nyquist bin once (it is zero unless the band reaches it)
    return np.abs(np.fft.ifft(Z))


def upcrossings(r, level):
    """Indices where ``r`` passes from at most ``level`` to above it (each a start of an excursion)."""
    above = np.asarray(r) > level
    return np.flatnonzero(~above[:-1] & above[1:]) + 1


def spectral_moments(x, fs, band_hz):
    """(lambda0, lambda1, lambda2, int G^2 d omega) of a record over ``band_hz``: int omega^k G(omega) d omega of
    its one-sided periodogram G (per rad/s, omega in rad/s); lambda0 is the band's variance, the last term sets
    lambda0's sampling variance (:func:`rice_interval`)."""
    X, f = _band_spectrum(x, fs, band_hz)
    n = np.asarray(x).size
    w = 2 * math.pi * f
    dw = 2 * math.pi * fs / n
    g = 2.0 * np.abs(X) ** 2 / (n * n * dw)  # one-sided: sum g dw = the band's variance
    # the raw periodogram's square overstates int G^2 (each ordinate is chi-square 2): halve it, and smooth
    g2 = 0.5 * g**2
    return float(np.sum(g) * dw), float(np.sum(w * g) * dw), float(np.sum(w * w * g) * dw), float(np.sum(g2) * dw)


def rice_rate(moments, level):
    """The envelope's upcrossing rate of ``level`` (per second) for a Gaussian process with these spectral
    moments (lambda0, lambda1, lambda2, ...: module docstring)."""
    l0, l1, l2 = moments[:3]
    delta = max(l2 - l1 * l1 / l0, 0.0)
    return (level / l0) * math.exp(-level * level / (2 * l0)) * math.sqrt(delta / (2 * math.pi))


def rice_interval(moments, level, seconds, z=1.96):
    """(lo, hi) of :func:`rice_rate` (per second) from lambda0's sampling error over ``seconds`` of record:
    every moment scaled by 1 -/+ z sd(lambda0) / lambda0, sd^2 = (2 pi / T) int G^2 d omega."""
    l0, g2 = moments[0], moments[3]
    rel = min(z * math.sqrt(2 * math.pi * g2 / seconds) / l0, 0.9)
    lo, hi = (rice_rate(tuple(m * (1 - rel) for m in moments[:3]), level),
              rice_rate(tuple(m * (1 + rel) for m in moments[:3]), level))
    return min(lo, hi), max(lo, hi)


def _passage_maxima(r, threshold):
    """The largest envelope value of every passage above ``threshold`` (a passage open at the record's end
    counts up to there; one open at its start is left out, its rise was not seen)."""
    above = r > threshold
    starts = np.flatnonzero(~above[:-1] & above[1:]) + 1
    ends = np.flatnonzero(above[:-1] & ~above[1:]) + 1
    out = []
    for s in starts:
        e = ends[ends > s]
        out.append(float(r[s:e[0]].max() if e.size else r[s:].max()))
    return np.asarray(out)


def _gpd_fit(excess):
    """(shape, scale) of the excesses: the generalised Pareto law by probability-weighted moments (Hosking and
    Wallis, Technometrics 29, 1987: closed form, so the bootstrap refits cost nothing), or the exponential
    (shape 0, scale the mean excess) when the likelihood-ratio test does not reject it at 5 % (a short record's
    negative shape would otherwise end the tail below a level the process does reach). ``excess``: one sample,
    or rows of samples (arrays of shapes and scales then)."""
    x = np.sort(np.atleast_2d(np.asarray(excess, float)), axis=1)
    n = x.shape[1]
    a0 = x.mean(axis=1)
    a1 = (x * ((n - 1 - np.arange(n)) / (n - 1))).mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        valid = (a0 > 2 * a1) & (a1 > 0)
        c = np.where(valid, 2.0 - a0 / (a0 - 2 * a1), 0.0)  # Hosking's k = -shape
        scale = np.where(valid, 2 * a0 * a1 / (a0 - 2 * a1), a0)
        z = 1.0 + c[:, None] * x / scale[:, None]
        ll_gpd = np.where(np.all(z > 0, axis=1),
                          -n * np.log(scale) - (1.0 + 1.0 / c) * np.sum(np.log(np.where(z > 0, z, 1.0)), axis=1),
                          -np.inf)
        ll_exp = -n * np.log(a0) - x.sum(axis=1) / a0
    use = valid & (c != 0) & np.isfinite(ll_gpd) & (2.0 * (ll_gpd - ll_exp) >= stats.chi2.ppf(0.95, 1))
    c, scale = np.where(use, c, 0.0), np.where(use, scale, a0)
    if np.ndim(excess) == 1:
        return float(c[0]), float(scale[0])
    return c, scale


def _gpd_sf(excess, c, scale):
    """The generalised Pareto survival of an excess (exponential at shape 0; 0 past a bounded tail's end);
    vectorised over (c, scale)."""
    c, scale = np.asarray(c, float), np.asarray(scale, float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = 1.0 + c * excess / scale
        power = np.where(z > 0, np.exp(-np.log(np.where(z > 0, z, 1.0)) / np.where(c != 0, c, 1.0)), 0.0)
        return np.where(c == 0, np.exp(-excess / scale), power)


def excursion_rate(records, fs, level, mode_hz, *, gaussian, seed=0):
    """Excursions beyond ``level`` per hour from the detuning ``records`` (realisations sampled at ``fs``) of a
    mode at ``mode_hz``: ``{"rate", "lo", "hi", "method", "events", "hours"}`` with the estimate chosen as the
    module docstring says (``gaussian``: every realisation stayed stuck, so the detuning is Gaussian)."""
    return excursion_rates(records, fs, {"level": level}, mode_hz, gaussian=gaussian, seed=seed)["level"]


def excursion_rates(records, fs, levels, mode_hz, *, gaussian, seed=0):
    """:func:`excursion_rate` at each of ``levels`` (a dict: key -> level), the envelopes and spectra computed
    once; a dict with the same keys."""
    band = (BAND[0] * mode_hz, BAND[1] * mode_hz)
    env = [envelope(x, fs, band) for x in records]
    seconds = sum(e.size for e in env) / fs
    hours = seconds / SECONDS_PER_HOUR
    pooled = None
    if gaussian:
        n = np.array([np.asarray(x).size for x in records], float)
        mom = np.array([spectral_moments(x, fs, band) for x in records])
        pooled = tuple(np.sum(mom * n[:, None], axis=0) / n.sum())
    out = {}
    for key, level in levels.items():
        events = int(sum(upcrossings(e, level).size for e in env))
        rate, lo, hi = rate_per_hour(events, hours)
        got = {"rate": rate, "lo": lo, "hi": hi, "method": "counted", "events": events, "hours": hours}
        if events >= MIN_COUNT:
            pass
        elif gaussian:
            lo_s, hi_s = rice_interval(pooled, level, seconds)
            got.update({"rate": rice_rate(pooled, level) * SECONDS_PER_HOUR, "lo": lo_s * SECONDS_PER_HOUR,
                        "hi": hi_s * SECONDS_PER_HOUR, "method": "Rice (Gaussian, stuck)"})
        else:
            got = _tail(env, level, hours, got, np.random.default_rng(seed))
        out[key] = got
    return out


def _tail(env, level, hours, counted, rng):
    """The peaks-over-threshold estimate (module docstring), or ``counted`` when the passages are too few."""
    pooled = np.concatenate(env)
    threshold = None
    for qtl in (0.999, 0.998, 0.995, 0.99, 0.98, 0.95, 0.9, 0.8):
        u = float(np.quantile(pooled, qtl))
        if u < level and sum(upcrossings(e, u).size for e in env) >= TAIL_PASSAGES:
            threshold = u
            break
    if threshold is None:
        return counted
    maxima = np.concatenate([_passage_maxima(e, threshold) for e in env])
    if maxima.size < MIN_EXCEEDANCES:
        return counted
    c, scale = _gpd_fit(maxima - threshold)
    rate = maxima.size / hours * float(_gpd_sf(level - threshold, c, scale))
    # the parametric bootstrap: samples of the fitted law refitted, and the count above u drawn Poisson
    samples = stats.genpareto.rvs(c, loc=0.0, scale=scale, size=(BOOTSTRAP, maxima.size), random_state=rng)
    cb, sb = _gpd_fit(samples)
    boot = rng.poisson(maxima.size, BOOTSTRAP) / hours * _gpd_sf(level - threshold, cb, sb)
    return {**counted, "rate": rate, "lo": float(np.percentile(boot, 2.5)), "hi": float(np.percentile(boot, 97.5)),
            "method": f"tail (generalised Pareto above {threshold:.4g} Hz, {maxima.size} passages)",
            "threshold_hz": threshold}
