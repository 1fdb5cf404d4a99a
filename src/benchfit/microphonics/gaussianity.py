"""Is a detuning record Gaussian? (a non-Gaussian histogram means a deterministic source, or slip)

A microphonics record is a strongly correlated series (a narrow-band mechanical mode), so the
textbook standard errors of its moments, sqrt(6/n) and sqrt(24/n), are far too small. benchfit
uses effective sample counts n / (1 + 2 sum_k |rho_k|^m), with rho the autocorrelation of the
record's Gaussian null (its spectrum without narrow lines): m = 3 for the skewness, 4 for the
kurtosis, 2 for the tail fraction and for the decimation of the Anderson-Darling test, which
assumes independent samples.

A record is flagged non-Gaussian when any of these exceeds its threshold:

- excess kurtosis or skewness beyond 5 of their standard errors (and beyond 0.1 in absolute value,
  so a very long record does not flag a physically irrelevant departure);
- the Anderson-Darling test of the decimated series at p <= 0.01;
- the fraction of samples beyond 2.5 sigma away from the Gaussian's 1.24 % by more than 5 of its
  binomial standard errors (on n_eff samples).
"""

import math

import numpy as np
from scipy import stats

GAUSS_FRACTION_BEYOND_2P5 = float(2 * stats.norm.sf(2.5))  # 1.24 %
N_SIGMA = 5.0
MIN_MOMENT = 0.1


def effective_samples(x, max_lag=None, power=2):
    """n / (1 + 2 sum_{k>=1} |rho_k|^power), with rho the autocorrelation of the record's Gaussian null.

    For a Gaussian process the variance of the sample variance scales with sum rho^2, of the sample
    skewness with sum |rho|^3 and of the sample kurtosis with sum rho^4 (``power`` 2, 3, 4).

    The null is the record's own spectrum with its narrow lines removed (periodogram bins more than ten
    times their local median, over +-20 bins, are brought down to it): a deterministic line is what the
    test is to find, not part of the process it is tested against. rho^2 is summed until its envelope
    (the running maximum over 64 lags, since rho of a mode oscillates) has decayed into its noise, 2/n.
    """
    from scipy.ndimage import maximum_filter1d, median_filter

    x = np.asarray(x, dtype=float) - np.mean(x)
    n = x.size
    if n < 8 or not np.any(x):
        return float(n)
    m = 1 << (2 * n - 1).bit_length()
    spec = np.abs(np.fft.rfft(x, m)) ** 2
    local = median_filter(spec, size=41, mode="nearest")
    spec = np.minimum(spec, 10.0 * local)
    acf = np.fft.irfft(spec, m)[:n]
    acf /= acf[0]
    max_lag = max_lag or min(n // 4, 200_000)
    rho2 = acf[1:max_lag] ** 2
    envelope = maximum_filter1d(rho2, size=64, origin=-31)  # the maximum over the next 64 lags
    below = np.flatnonzero(envelope < 2.0 / n)
    cut = max(below[0] if below.size else rho2.size, 1)
    terms = np.abs(acf[1:cut + 1]) ** power
    return float(n / (1.0 + 2.0 * np.sum(terms)))


def _anderson(x):
    """Anderson-Darling statistic against a fitted normal and its p-value (tabulated: 0.15 means >= 0.15)."""
    try:
        res = stats.anderson(x, dist="norm", method="interpolate")  # SciPy >= 1.17
        return float(res.statistic), float(res.pvalue)
    except TypeError:  # older SciPy: critical values at 15, 10, 5, 2.5 and 1 %
        res = stats.anderson(x, dist="norm")
        levels = [lvl / 100 for lvl in res.significance_level]
        passed = [lvl for lvl, c in zip(levels, res.critical_values, strict=True) if res.statistic > c]
        return float(res.statistic), float(min(passed)) if passed else 0.15


def gaussianity(detuning_hz):
    """Skewness, excess kurtosis, Anderson-Darling and the 2.5-sigma fraction, each with its verdict.

    Returns
    -------
    dict
        ``skewness``, ``skewness_stderr``, ``excess_kurtosis``, ``excess_kurtosis_stderr``,
        ``anderson_darling`` (statistic, 1 % critical value, decimation), ``fraction_beyond_2p5_sigma``
        (and the Gaussian's, and its standard error), ``n_effective``, ``non_gaussian`` and ``reasons``.
    """
    x = np.asarray(detuning_hz, dtype=float)
    x = x - x.mean()
    n = x.size
    sd = float(np.std(x))
    n_eff = effective_samples(x)
    n_eff3, n_eff4 = effective_samples(x, power=3), effective_samples(x, power=4)
    if sd == 0 or n < 16:
        return {"n_samples": n, "n_effective": n_eff, "non_gaussian": False, "reasons": ["too few or constant samples"],
                "tested": False}
    z = x / sd
    skew = float(np.mean(z**3))
    kurt = float(np.mean(z**4) - 3.0)
    se_skew = math.sqrt(6.0 / n_eff3)
    se_kurt = math.sqrt(24.0 / n_eff4)
    step = max(1, int(round(n / n_eff)))
    dec = z[::step]
    ad_stat, ad_p = _anderson(dec)
    frac = float(np.mean(np.abs(z) > 2.5))
    se_frac = math.sqrt(GAUSS_FRACTION_BEYOND_2P5 * (1 - GAUSS_FRACTION_BEYOND_2P5) / n_eff)
    reasons = []
    if abs(kurt) > max(N_SIGMA * se_kurt, MIN_MOMENT):
        reasons.append(f"excess kurtosis {kurt:+.2f} +/- {se_kurt:.2f} ("
                       + ("heavy tails: bursts" if kurt > 0 else "flattened: a strong line or clipping") + ")")
    if abs(skew) > max(N_SIGMA * se_skew, MIN_MOMENT):
        reasons.append(f"skewness {skew:+.2f} +/- {se_skew:.2f}")
    if ad_p <= 0.01:  # SciPy's tabulated p-values stop at 0.01
        reasons.append(f"Anderson-Darling {ad_stat:.2f}, p <= 0.01 ({dec.size} decorrelated samples)")
    if abs(frac - GAUSS_FRACTION_BEYOND_2P5) > N_SIGMA * se_frac:
        reasons.append(f"{100 * frac:.2f} % beyond 2.5 sigma against the Gaussian's "
                       f"{100 * GAUSS_FRACTION_BEYOND_2P5:.2f} %")
    return {
        "n_samples": n, "n_effective": n_eff, "tested": True,
        "skewness": skew, "skewness_stderr": se_skew,
        "excess_kurtosis": kurt, "excess_kurtosis_stderr": se_kurt,
        "anderson_darling": {"statistic": ad_stat, "p_value": ad_p, "decimation": step, "n_used": int(dec.size)},
        "fraction_beyond_2p5_sigma": frac, "fraction_gaussian": GAUSS_FRACTION_BEYOND_2P5,
        "fraction_stderr": se_frac,
        "non_gaussian": bool(reasons), "reasons": reasons,
    }


#: a spectrum coarser than this cannot tell a line from a mechanical mode: a QWR mode of Q 50 at 75 Hz is 1.5 Hz wide,
#: three lines of 0.5 Hz
MAX_LINE_RESOLUTION_HZ = 0.5


def peak_kind(f_hz, psd, index, resolution_hz):
    """"narrow line" (a pump, the mains: as wide as the spectral window) or "broadband mode" (a resonance
    wider than a few bins), from the peak's half-power width; also the width and Q = f / width. A peak as wide
    as the window of a spectrum coarser than MAX_LINE_RESOLUTION_HZ is "unresolved": the record is too short to
    say which."""
    p = np.asarray(psd, dtype=float)
    half = p[index] / 2.0
    lo = index
    while lo > 0 and p[lo] > half:
        lo -= 1
    hi = index
    while hi < p.size - 1 and p[hi] > half:
        hi += 1

    def cross(i, j):  # linear interpolation of the half-power point between bins i (below) and j (above)
        if p[j] == p[i]:
            return float(f_hz[i])
        return float(f_hz[i] + (half - p[i]) / (p[j] - p[i]) * (f_hz[j] - f_hz[i]))

    width = cross(hi, hi - 1) - cross(lo, lo + 1) if hi > lo + 1 else float(resolution_hz)
    width = max(width, float(resolution_hz))
    if width > 3.0 * resolution_hz:
        kind = "broadband mode"
    else:
        kind = "narrow line" if resolution_hz <= MAX_LINE_RESOLUTION_HZ else "unresolved (record too short)"
    return kind, width, float(f_hz[index] / width) if width > 0 else math.inf
