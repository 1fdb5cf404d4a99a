"""The microphonics stage: online records against the fitted bench model (paper Sec. V).

For each record: the exact Eq. 24 conversion at the operating Q_L, histogram and Gaussian
fit, spectrum peaks, and the record's place on the installed damper's fitted response. Over
all records: the seven-cavity style summary, the cold common-mode frequency projected from
the bench (Young's modulus rise) against the spectra, and the damper choice: the lightest
weight whose stability boundary stays above the observed excitation times a safety factor,
with the forward power it allows.
"""

import math

import numpy as np

from benchfit.calibration import DetectorCalibration
from benchfit.errors import InputError
from benchfit.ingest.records import sample_rate
from benchfit.microphonics import analyse_record, lightest_safe_weight, place_on_bench_curve
from benchfit.microphonics.analysis import check_mode_in_band, decimation, mode_tolerance
from benchfit.progress import progress
from benchfit.projection.campaign import cavity, project_campaign
from benchfit.projection.weights import mu_n_per_kg


def online_detector(cfg):
    """The LLRF phase detector at the operating loaded Q (Eq. 24 for online records)."""
    s = cfg.settings
    mic, cav = s["microphonics"], s["cavity"]
    return DetectorCalibration.from_coefficient(loaded_q=mic["loaded_q"] or cav["operating_loaded_q"],
                                                f_r_hz=cav["f_r_hz"], k_v_per_rad=mic["k_v_per_rad"],
                                                k_stderr=mic["k_stderr"], offset_v=mic["offset_v"])


def cold_common_mode_hz(cfg, dfit, off):
    """The stuck common mode at 4.2 K: the bench value times sqrt(1 + Young's modulus rise)."""
    f_bench = (off.common_mode["f_common_hz"] if off.common_mode
               else off.resonance.value("f0_hz") * dfit.free.value("omega1"))
    ratio = math.sqrt(1.0 + cfg.settings["microphonics"]["youngs_modulus_rise"])
    return f_bench, ratio, f_bench * ratio


def analyse_one(rec, table, detector, f_cold_hz, tolerance=None):
    """One record on its own (what a batch workflow runs per record): :class:`RecordAnalysis`.

    With ``tolerance``, a record whose band (after decimation) cannot hold the cold mode at ``f_cold_hz`` is refused
    (:func:`benchfit.microphonics.analysis.check_mode_in_band`)."""
    fs = sample_rate(table, rec)
    k = decimation(rec)
    try:
        if tolerance is not None:
            check_mode_in_band(rec["name"], f_cold_hz, tolerance, fs / k, k)
        return analyse_record(rec["name"], table.column("phase_v"), fs, detector,
                              decimation=k, spectrogram_f_max_hz=3.0 * f_cold_hz)
    except InputError as exc:
        raise InputError(f"{table.path}: {exc}") from None


def analyse_online(cfg, tables, dfit, fitjson, const, off, analysed=None, quiet=True):
    """Every online record against the fitted bench model; returns records, summary, cold frequency, choice.

    ``analysed``: record name -> :class:`RecordAnalysis` already computed (a batch workflow's per-record
    results); the others are analysed here, with a progress bar on long surveys unless ``quiet``.
    """
    s = cfg.settings
    mic = s["microphonics"]
    cav = s["cavity"]
    detector = online_detector(cfg)
    loaded_q = detector.loaded_q
    installed = mic["installed_weight_g"] or s["projection"]["reference_weight_g"] or max(cfg.weights_g)
    row = project_campaign(cfg, dfit, const, cavity(cfg), [installed], [0.0])[0]
    f = dfit.free
    g, xi1, c, om = f.value("g"), f.value("xi1"), f.value("c"), f.value("omega1")
    stick_slope = g / (2 * (xi1 + c) * om)  # Hz per bench drive volt at the stuck resonance
    force_per_hz = const.k1_n_per_m.value * 2 * (xi1 + c) * om / const.s_hz_per_m.value
    f_bench, ratio, f_cold = cold_common_mode_hz(cfg, dfit, off)
    analysed = analysed or {}
    records = []
    for rec in progress(mic["records"], "records", quiet):
        ra = analysed.get(rec["name"]) or analyse_one(rec, tables[f"record_{rec['name']}"], detector, f_cold,
                                                      mode_tolerance(cfg))
        place_on_bench_curve(ra, row["max_detuning_hz"], stick_slope, force_per_hz)
        records.append(ra)
    cold = {"f_common_bench_hz": f_bench, "frequency_ratio": ratio, "f_common_cold_hz": f_cold,
            "youngs_modulus_rise": mic["youngs_modulus_rise"], "records": []}
    for ra in records:
        near = min(ra.peaks, key=lambda p: abs(p["freq_hz"] - f_cold)) if ra.peaks else None
        cold["records"].append({"name": ra.name, "nearest_peak_hz": near["freq_hz"] if near else None,
                                "difference_hz": (near["freq_hz"] - f_cold) if near else None})
    # damper choice against the largest observed excitation
    excitation = max(ra.placement["implied_force_n_level"] for ra in records)
    cands = sorted(set(s["projection"]["candidates_g"]) | {installed})
    choice = lightest_safe_weight(excitation, mu_n_per_kg(dfit, const), const.phi_d.value, mic["safety_factor"],
                                  cands)
    proj = {r["weight_g"]: r for r in project_campaign(cfg, dfit, const, cavity(cfg), cands,
                                                             [s["projection"]["margins"][0]])}
    for r in choice["candidates"]:
        p = proj[r["weight_g"]]
        r.update(max_detuning_hz=p["max_detuning_hz"], forward_power_w=p["forward_power_w"],
                 loaded_bandwidth_hz=p["loaded_bandwidth_hz"], margin=p["margin"])
    if choice["lightest_safe_g"] is not None:
        choice["forward_power_w"] = proj[choice["lightest_safe_g"]]["forward_power_w"]
    summary = {
        "n_records": len(records),
        "mean_rms_hz": float(np.mean([r.rms_hz for r in records])),
        "mean_sigma_hz": float(np.mean([r.sigma_hz for r in records])),
        "max_peak_hz": float(max(r.peak_hz for r in records)),
        "all_stick": all(r.placement["regime"] == "stick" for r in records),
        "non_gaussian": [r.name for r in records if r.non_gaussian],
        "installed_weight_g": installed,
        "slip_onset_detuning_hz": row["max_detuning_hz"],
        "operating_loaded_q": loaded_q,
        "half_bandwidth_hz": cav["f_r_hz"] / (2 * loaded_q),
    }
    return {"records": records, "summary": summary, "cold_frequency": cold, "damper_choice": choice,
            "detector": detector.to_dict()}


def to_json(result, with_arrays=False):
    """The microphonics result as JSON-ready data (``with_arrays``: histograms and spectra too)."""
    return {"records": [r.to_dict(with_arrays=with_arrays) for r in result["records"]],
            "summary": result["summary"], "cold_frequency": result["cold_frequency"],
            "damper_choice": result["damper_choice"], "detector": result["detector"]}


def record_series(cfg, tables, dfit, off, names=None, analysed=None):
    """(name, detuning Hz, sample rate, RecordAnalysis) of the campaign's online records (all, or ``names``),
    from the checked tables: the operation what-if's input. ``analysed``: record name -> RecordAnalysis the
    microphonics stage already made (not analysed again)."""
    from benchfit.microphonics.analysis import decimate, record_detuning

    mic = cfg.settings.get("microphonics")
    if not mic:
        raise InputError(f"{cfg.path}: no microphonics records in the config (the operation what-if reads them)")
    detector = online_detector(cfg)
    f_cold = cold_common_mode_hz(cfg, dfit, off)[2]
    out = []
    for rec in mic["records"]:
        if names and rec["name"] not in names:
            continue
        table = tables[f"record_{rec['name']}"]
        fs = sample_rate(table, rec)
        det = record_detuning(table.column("phase_v"), detector)
        k = decimation(rec)
        if k > 1:
            try:
                det, fs = decimate(det, k), fs / k
            except InputError as exc:
                raise InputError(f"{table.path}: {rec['name']}: {exc}") from None
        ra = (analysed or {}).get(rec["name"]) or analyse_one(rec, table, detector, f_cold, mode_tolerance(cfg))
        out.append((rec["name"], det, fs, ra))
    return out


def analyses_of(microphonics_doc):
    """RecordAnalysis by name from a microphonics result (``microphonics.json``), or {} without one."""
    from benchfit.microphonics import RecordAnalysis

    return {r["name"]: RecordAnalysis.from_dict(r) for r in (microphonics_doc or {}).get("records", [])}
