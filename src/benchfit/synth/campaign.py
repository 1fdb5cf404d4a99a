"""Write a synthetic bench campaign: data files as instruments export them, a config, the truth.

The damper-on readings are the exact simulator's peak-over-frequency responses (the bench
tracks the resonance), passed through the measurement chain of :mod:`benchfit.synth.chain`
with seeded noise. Nothing here is used by the fit: it only makes inputs for it.
"""

import json
import math
from pathlib import Path

import numpy as np

from benchfit import model
from benchfit.errors import ComputationError
from benchfit.simulate import drive_sweep_at_frequency, frequency_sweep, master_curve, peak_over_frequency
from benchfit.synth.chain import Chain, TrueParameters
from benchfit.synth.online import forced_online_record, make_online_records, write_record

DAMPER_OFF_DRIVE_V = 0.05
#: online records (name, sigma in Hz): about 1 Hz rms on average, as over the paper's seven cavities
ONLINE_RECORDS = (("cav1", 0.8), ("cav2", 1.0), ("cav3", 1.2))
#: a strongly excited cavity (stuck rms in Hz) made by the exact simulator with the installed damper: it slips
STRONG_RECORD = ("cav4", 6.0)
COMMON_MODE_DRIVE_V = 0.002


def online_sigmas(n, seed=1):
    """(name, rms in Hz) of the n - 1 weakly excited online records: ONLINE_RECORDS for n = 4, else cav1 .. cav{n-1}
    drawn log-normally about 1 Hz (a factor 1.3 spread, seeded), as over a string of cavities."""
    if n == len(ONLINE_RECORDS) + 1:
        return ONLINE_RECORDS
    rng = np.random.default_rng([int(seed), 300])
    return tuple((f"cav{k + 1}", float(np.round(np.exp(rng.normal(0.0, math.log(1.3))), 3))) for k in range(n - 1))


def _write(path: Path, header_lines, columns, rows):
    with path.open("w", encoding="utf-8") as fh:
        for h in header_lines:
            fh.write(f"# {h}\n")
        fh.write("\t".join(columns) + "\n")
        for r in rows:
            fh.write("\t".join(f"{v:.8g}" for v in r) + "\n")


def default_drives(truth: TrueParameters, weight_g):
    """30 levels over three decades; the lightest weight is also driven past its stability boundary."""
    v = list(np.geomspace(1e-3, 1.1, 30))
    if weight_g == min(truth.weights_g):
        v += [1.25, 1.4]
    return np.array(v)


def make_campaign(out_dir, truth: TrueParameters | None = None, chain: Chain | None = None, seed=1,
                  workers=None, progress=None, glitches=0, repeats=0, fixed_frequency=(), frequency_sweeps=0,
                  online_records=4):
    """Write the data files and truth.json into ``out_dir``; return a dict of what was written.

    ``repeats``: that many extra drive sweeps (heaviest weight first), each with its chain gain
    drawn within +/- 4 %; ``fixed_frequency``: weights whose drive sweep is held at the stuck
    common-mode frequency instead of tracking the peak; ``frequency_sweeps``: that many damper-on
    frequency sweeps at one drive in the damping-effective range. All recorded in truth.json.
    ``online_records``: how many online records (at least 2): the last is the strongly excited one the installed
    damper slips in; the others, about 1 Hz rms each (:func:`online_sigmas`).
    """
    if online_records < 2:
        raise ComputationError(f"at least 2 online records (the last one slipping), got {online_records}")
    unknown = [w for w in fixed_frequency if w not in truth.weights_g] if truth else []
    if unknown:
        raise ComputationError(f"fixed-frequency weights {unknown} are not among the weights {truth.weights_g}")
    truth = truth or TrueParameters()
    chain = chain or Chain()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    f0 = truth.f0_hz()
    om1 = truth.common_mode()
    kc = {"kappa_contact": truth.contact}
    files = {}
    export = ["Synthetic export made by benchfit synth", f"seed {seed}"]

    # calibration record: generator offsets against detector output (instantaneous volts)
    offsets = np.linspace(-2000.0, 2000.0, 41)
    det = chain.calibration_record(offsets, rng)
    files["calibration"] = out / "calibration.tsv"
    _write(files["calibration"], export + ["Detector calibration: generator offset steps"],
           ["offset_Hz", "detector_mV"], zip(offsets, det * 1e3, strict=True))

    def reading(df):
        return chain.reading_v(np.asarray(df, dtype=float), rng)

    # damper off: resonance sweep at constant drive, ringdown, drive sweep at the resonance
    g = truth.gain_hz_per_v()
    f_sweep = np.linspace(f0 * (1 - 4e-3 * 1.5), f0 * (1 + 4e-3 * 1.5), 41)
    df_sweep = g * DAMPER_OFF_DRIVE_V * model.damper_off_response(1.0, f_sweep / f0, truth.xi1)
    files["resonance"] = out / "damper_off_resonance.tsv"
    _write(files["resonance"], export + [f"Damper off, source {DAMPER_OFF_DRIVE_V} V, frequency sweep"],
           ["freq_Hz", "line_Vrms"], zip(f_sweep, reading(df_sweep) / math.sqrt(2), strict=True))

    tau = 1.0 / (2 * truth.xi1 * math.pi * f0)
    t = np.linspace(0.0, 4.5 * tau, 160)
    env = g * DAMPER_OFF_DRIVE_V / (2 * truth.xi1) * np.exp(-t / tau)
    files["ringdown"] = out / "damper_off_ringdown.tsv"
    _write(files["ringdown"], export + ["Damper off ringdown envelope after the drive is switched off"],
           ["time_s", "envelope_mV"], zip(t, reading(env) * 1e3, strict=True))

    v_off = np.geomspace(1e-3, 1.0, 20)
    df_off = g * v_off / (2 * truth.xi1)
    files["drive_sweep"] = out / "damper_off_drive.tsv"
    _write(files["drive_sweep"], export + [f"Damper off drive sweep at {f0:.3f} Hz"],
           ["source_mV", "line_Vrms", "freq_Hz"],
           zip(v_off * 1e3, reading(df_off) / math.sqrt(2), np.full(v_off.size, f0), strict=True))

    # common mode: damper on (heaviest), low drive, stuck
    w_ref = max(truth.weights_g)
    q_cm = float(truth.q_of_drive(COMMON_MODE_DRIVE_V, w_ref))
    f_cm = np.linspace(f0 * om1 * (1 - 0.012), f0 * om1 * (1 + 0.012), 41)
    if truth.contact is None:
        df_cm = truth.d_w_hz(w_ref) * model.stick_response(q_cm, f_cm / f0, truth.eps, truth.p, truth.xi1, truth.xi2)
    else:
        from benchfit.model import elastic

        df_cm = truth.d_w_hz(w_ref) * np.abs(elastic.stuck_amplitudes(q_cm, f_cm / f0, truth.eps, truth.p, truth.xi1,
                                                                       truth.xi2, truth.contact)[0])
    files["common_mode"] = out / "common_mode.tsv"
    _write(files["common_mode"], export + [f"Damper on ({w_ref:g} g), source {COMMON_MODE_DRIVE_V} V, stuck"],
           ["freq_Hz", "line_Vrms"], zip(f_cm, reading(df_cm) / math.sqrt(2), strict=True))

    # damper on: exact peak response over frequency at each drive, per weight
    exact = {}
    sweeps = {}
    shape = (truth.eps, truth.p, truth.xi1, truth.xi2)
    for w in truth.weights_g:
        v = default_drives(truth, w)
        if w in fixed_frequency:
            res = drive_sweep_at_frequency(*shape, truth.q_of_drive(v, w), om1, direction="up", **kc)
            om = np.full(v.size, om1)
        else:
            res = master_curve(*shape, truth.q_of_drive(v, w), workers=workers, progress=progress, **kc)
            om = np.array([r.omega for r in res])
        bad = [r.q for r in res if not r.converged]
        if bad:
            raise ComputationError(f"simulator did not converge at q = {bad} for {w:g} g")
        amp = np.array([r.amplitude for r in res])
        df = truth.d_w_hz(w) * amp
        files[f"damper_{w:g}g"] = out / f"damper_on_{w:g}g.tsv"
        how = (f"held at {om1 * f0:.4f} Hz (the stuck common mode)" if w in fixed_frequency else "peak tracked")
        head = export + [f"Damper on, {w:g} g assembly, drive sweep, {how}"]
        readings = reading(df) / math.sqrt(2)
        sweeps[w] = (files[f"damper_{w:g}g"], head, v, readings, om * f0)
        exact[w] = {"drive_v": v.tolist(), "q": truth.q_of_drive(v, w).tolist(), "amplitude": amp.tolist(),
                    "omega": om.tolist(), "tracking": "fixed" if w in fixed_frequency else "peak"}

    # glitches: single readings off by a factor (a DSA range change, a missed peak), recorded in the truth
    glitch_truth = []
    grng = np.random.default_rng(seed + 1000)
    order = list(sweeps)
    for k in range(int(glitches)):
        w = order[k % len(order)]
        path, head, v, readings, fr = sweeps[w]
        i = int(grng.integers(5, v.size - 2))
        while any(g["weight_g"] == w and g["index"] == i for g in glitch_truth):
            i = int(grng.integers(5, v.size - 2))
        factor = float(grng.choice([0.3, 3.0]))
        readings[i] *= factor
        glitch_truth.append({"table": path.name, "weight_g": w, "index": i, "line": len(head) + 2 + i,
                             "drive_v": float(v[i]), "factor": factor})
    for path, head, v, readings, fr in sweeps.values():
        _write(path, head, ["source_V", "line_Vrms", "peak_freq_Hz"], zip(v, readings, fr, strict=True))

    # repeats: the same sweep again later, the chain's gain drifted by a few percent
    repeat_truth = []
    rrng = np.random.default_rng(seed + 2000)
    by_weight = sorted(truth.weights_g, reverse=True)
    for k in range(int(repeats)):
        w = by_weight[k % len(by_weight)]
        n = 1 + sum(1 for r in repeat_truth if r["weight_g"] == w)
        path0, head0, v, _, fr = sweeps[w]
        gain = float(1.0 + rrng.uniform(-0.04, 0.04))
        path = out / f"damper_on_{w:g}g_repeat{n}.tsv"
        df = truth.d_w_hz(w) * np.asarray(exact[w]["amplitude"]) * gain
        _write(path, head0 + [f"Repeat {n} of the sweep (later the same day)"], ["source_V", "line_Vrms",
               "peak_freq_Hz"], zip(v, reading(df) / math.sqrt(2), fr, strict=True))
        files[f"damper_{w:g}g_repeat{n}"] = path
        repeat_truth.append({"weight_g": w, "table": path.name, "gain": gain,
                             "tracking": exact[w]["tracking"], "fixed_freq_hz": om1 * f0
                             if exact[w]["tracking"] == "fixed" else None})

    # frequency sweeps at one drive, across the resonance, in the damping-effective range
    fsweep_truth = []
    t = model.thresholds(*shape)
    q_mid = math.sqrt(t["q1"] * t["q3"])
    for k in range(int(frequency_sweeps)):
        w = by_weight[k % len(by_weight)]
        q = q_mid * (1.0, 0.35, 2.0)[(k // len(by_weight)) % 3]
        drive = q * truth.d_w_hz(w) / truth.gain_hz_per_v()
        pk = peak_over_frequency(*shape, q, **kc)
        oms = np.linspace(pk.omega * 0.965, pk.omega * 1.035, 25)
        res = frequency_sweep(*shape, q, oms, direction="up", **kc)
        if not all(r.converged for r in res):
            raise ComputationError(f"simulator did not converge along the frequency sweep at {w:g} g")
        amp = np.array([r.amplitude for r in res])
        n = 1 + sum(1 for r in fsweep_truth if r["weight_g"] == w)
        path = out / f"damper_on_{w:g}g_fsweep{n}.tsv"
        _write(path, export + [f"Damper on, {w:g} g assembly, frequency sweep up at source {drive:.6g} V"],
               ["freq_Hz", "line_Vrms"], zip(oms * f0, reading(truth.d_w_hz(w) * amp) / math.sqrt(2), strict=True))
        files[f"damper_{w:g}g_fsweep{n}"] = path
        fsweep_truth.append({"weight_g": w, "table": path.name, "drive_v": drive, "q": q, "direction": "up",
                             "omega": oms.tolist(), "amplitude": amp.tolist()})

    rec_files, rec_truth = make_online_records(out, f0 * om1, online_sigmas(online_records, seed), f_r_hz=chain.f_r_hz,
                                               seed=seed + 100)
    name, stuck_rms = f"cav{online_records}", STRONG_RECORD[1]
    det, rec_truth[name] = forced_online_record(truth, max(truth.weights_g), stuck_rms, seed=seed + 200)
    rec_files[name] = out / f"online_{name}.tsv"
    write_record(rec_files[name], name, det, rec_truth[name]["sample_rate_hz"], f_r_hz=chain.f_r_hz)
    (out / "online_truth.json").write_text(json.dumps(rec_truth, indent=2))
    for name, path in rec_files.items():
        files[f"record_{name}"] = path

    truth_doc = truth_summary(truth, chain, seed, exact)
    truth_doc["online_records"] = rec_truth
    truth_doc["glitches"] = glitch_truth
    truth_doc["repeats"] = repeat_truth
    truth_doc["frequency_sweeps"] = fsweep_truth
    truth_doc["fixed_frequency"] = [{"weight_g": w, "freq_hz": om1 * f0} for w in fixed_frequency]
    files["truth"] = out / "truth.json"
    files["truth"].write_text(json.dumps(truth_doc, indent=2))
    return files


def exact_plateau_amplitude(truth: TrueParameters):
    """Exact peak response at the centre of the damping-effective range (where a plateau is read)."""
    t = model.thresholds(truth.eps, truth.p, truth.xi1, truth.xi2)
    q_mid = math.sqrt(t["q1"] * t["q3"])
    return q_mid, peak_over_frequency(truth.eps, truth.p, truth.xi1, truth.xi2, q_mid,
                                      kappa_contact=truth.contact).amplitude


def truth_summary(truth: TrueParameters, chain: Chain, seed, exact=None, candidates_g=(45.0, 60.0, 85.0, 120.0)):
    t = model.thresholds(truth.eps, truth.p, truth.xi1, truth.xi2)
    q_mid, a_mid = exact_plateau_amplitude(truth)
    per_w = []
    for w in sorted(set(truth.weights_g) | set(candidates_g)):
        per_w.append({
            "weight_g": w, "mu_n": truth.mu_n(w), "mu": truth.mu, "d_w_hz": truth.d_w_hz(w),
            "plateau_hz_analytic": truth.d_w_hz(w) * t["A1"],
            "plateau_hz_exact": truth.d_w_hz(w) * a_mid,
            "slip_onset_drive_v": t["q1"] * truth.d_w_hz(w) / truth.gain_hz_per_v(),
            "instability_drive_v": t["q3"] * truth.d_w_hz(w) / truth.gain_hz_per_v(),
            "measured": w in truth.weights_g,
        })
    return {
        "parameters": truth.to_dict(), "chain": chain.to_dict(), "seed": seed,
        "derived": {"f0_hz": truth.f0_hz(), "gain_hz_per_v": truth.gain_hz_per_v(), **t,
                    "f_common_hz": truth.f0_hz() * truth.common_mode(),
                    "xi2_sqrt_eps_p": truth.xi2 * math.sqrt(truth.eps * truth.p),
                    "q_plateau_centre": q_mid, "exact_plateau_amplitude": a_mid},
        "weights": per_w,
        "exact_curves": exact or {},
    }
