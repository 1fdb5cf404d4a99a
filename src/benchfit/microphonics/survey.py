"""Many cavities side by side: the survey table, sorted worst first (the view LLRF engineers use).

A row per record: rms, Gaussian sigma, 99th percentile and peak detuning, the dominant spectral
peaks (named narrow line or broadband mode), where the record sits on the installed damper's
fitted bench curve (regime, margin to slip onset) when a bench run is given, and whether the
histogram is Gaussian. Worst first: the smallest margin to slip onset when the records are
placed on a bench curve, else the largest peak detuning.
"""

import math

import pandas as pd

SURVEY_COLUMNS = ["cavity", "rms_hz", "sigma_hz", "p99_hz", "peak_hz", "dominant_peaks", "regime",
                  "margin_to_slip_onset", "non_gaussian", "non_gaussian_reasons", "duration_s", "sample_rate_hz"]


def describe_peaks(peaks, n=3):
    """'82.1 Hz broadband mode (Q 41); 60.0 Hz narrow line' for the n largest peaks."""
    out = []
    for p in peaks[:n]:
        q = p.get("q")
        extra = f" (Q {q:.0f})" if p.get("kind") == "broadband mode" and q and math.isfinite(q) else ""
        out.append(f"{p['freq_hz']:.1f} Hz {p.get('kind', 'peak')}{extra}")
    return "; ".join(out)


def survey_table(records):
    """The survey as a DataFrame (columns :data:`SURVEY_COLUMNS`), worst first.

    Parameters
    ----------
    records : list of dict or RecordAnalysis
        Analysed records (``RecordAnalysis.to_dict()`` form or the objects).
    """
    rows = []
    for r in records:
        r = r if isinstance(r, dict) else r.to_dict()
        g = r.get("gaussianity") or {}
        pl = r.get("placement") or {}
        rows.append({"cavity": r["name"], "rms_hz": r["rms_hz"], "sigma_hz": r["sigma_hz"], "p99_hz": r["p99_hz"],
                     "peak_hz": r["peak_hz"], "dominant_peaks": describe_peaks(r.get("peaks") or []),
                     "regime": pl.get("regime", ""), "margin_to_slip_onset": pl.get("margin_to_slip_onset"),
                     "non_gaussian": bool(g.get("non_gaussian", False)),
                     "non_gaussian_reasons": "; ".join(g.get("reasons") or []) if g.get("non_gaussian") else "",
                     "duration_s": r["duration_s"], "sample_rate_hz": r["sample_rate_hz"]})
    df = pd.DataFrame(rows, columns=SURVEY_COLUMNS)
    if df.empty:
        return df
    if df["margin_to_slip_onset"].notna().all():
        df = df.sort_values(["margin_to_slip_onset", "peak_hz"], ascending=[True, False], kind="stable")
    else:
        df = df.sort_values("peak_hz", ascending=False, kind="stable")
    return df.reset_index(drop=True)
