"""The campaign's computing stages as functions from typed inputs to result objects.

ingest -> calibrate -> fit (damper off, common mode, global damper fit) -> project.
No file is written here: the runner owns the run directory and writes the artifacts.
"""

import math

import numpy as np

from benchfit.calibration import DetectorCalibration
from benchfit.config import CampaignConfig
from benchfit.config.load import SweepSpec
from benchfit.errors import InputError
from benchfit.fits import common_mode, compare_damping, fit_drive_linearity, fit_resonance, fit_ringdown, weighted_xi
from benchfit.fits.damper import (
    DamperData,
    Prior,
    SweepInfo,
    WeightCurve,
    fit_damper,
    join_sweeps,
)
from benchfit.fits.damper_off import DamperOffResult
from benchfit.ingest import read_table
from benchfit.ingest.records import check_record
from benchfit.microphonics.analysis import decimation
from benchfit.projection import Constants, Measured, fit_json, weight_results


def ingest(cfg: CampaignConfig):
    """Read and check every table of the campaign; an online record also has a sample rate and, after its
    decimation, enough samples for a spectrum (what ``validate`` passes, ``run`` does not reject later)."""
    tables = {name: read_table(spec) for name, spec in cfg.tables.items()}
    for rec in (cfg.settings.get("microphonics") or {}).get("records", []):
        check_record(rec, tables[f"record_{rec['name']}"], decimation(rec))
    return tables


def calibrate(cfg: CampaignConfig, tables):
    """The detector calibration, and every DSA table converted to detuning (Eq. 24 exactly)."""
    s = cfg.settings
    cav = s["cavity"]
    c = s["calibration"]
    if "calibration" in tables:
        t = tables["calibration"]
        fit_q = {"auto": "auto", "yes": True, "no": False}[c["fit_loaded_q"]]
        try:
            cal = DetectorCalibration.fit_record(t.column("offset_hz"), t.column("detector_v"),
                                                 loaded_q=cav["bench_loaded_q"], f_r_hz=cav["f_r_hz"],
                                                 fit_loaded_q=fit_q, excluded=t.excluded, lines=t.lines)
        except InputError as exc:
            raise InputError(f"{t.path}: {exc}") from None
    else:
        cal = DetectorCalibration.from_coefficient(
            loaded_q=cav["bench_loaded_q"], f_r_hz=cav["f_r_hz"], k_v_per_rad=c["k_v_per_rad"],
            k_stderr=c["k_stderr"], hz_per_v=c["hz_per_v"], hz_per_v_stderr=c["hz_per_v_stderr"])
    converted = {}
    for name, t in tables.items():
        if name == "calibration" or t.kind == "phase_record":
            continue  # online records are converted at the operating Q_L by the microphonics stage
        df = t.data.copy()
        try:
            det, err = cal.apply(df["reading_v"].to_numpy(), kind=s["calibration"]["reading"])
        except InputError as exc:
            raise InputError(f"{t.path}: {exc}") from None
        df["detuning_hz"] = det
        # the calibration's scale error is common to all points: kept apart, see scale_rel_err
        df["detuning_cal_err_hz"] = err
        if "reading_err_v" in df:
            df["detuning_err_hz"] = df["reading_err_v"] / df["reading_v"] * det
        df["line"] = t.lines
        converted[name] = df
    return cal, converted


def scale_rel_err(cal: DetectorCalibration):
    """Relative uncertainty of every detuning from the calibration (K, and Q_L when fitted)."""
    cov = np.asarray(cal.cov)
    rel_k = math.sqrt(cov[0, 0]) / abs(cal.k_v_per_rad)
    rel_q = math.sqrt(cov[2, 2]) / cal.loaded_q
    return math.hypot(rel_k, rel_q)


def fit_damper_off(cfg: CampaignConfig, conv, tables) -> DamperOffResult:
    """f0, Q, xi1 from the sweep (and ringdown), the drive linearity, and the common mode.

    Parameters
    ----------
    cfg : CampaignConfig
    conv : dict
        The converted tables (:func:`calibrate`), by name.
    tables : dict
        The checked tables (for their excluded points).

    Returns
    -------
    DamperOffResult
    """
    res_t = conv["resonance"]
    resonance = fit_resonance(res_t["freq_hz"], res_t["detuning_hz"], res_t.get("detuning_err_hz"),
                              name="damper-off resonance", excluded=tables["resonance"].excluded)
    ringdown = damping = None
    xi = (resonance.value("xi"), resonance.stderr("xi"))
    if "ringdown" in conv:
        r = conv["ringdown"]
        ringdown = fit_ringdown(r["time_s"], r["detuning_hz"], resonance.value("f0_hz"),
                                resonance.stderr("f0_hz") or 0.0, excluded=tables["ringdown"].excluded)
        damping = compare_damping(resonance, ringdown)
        xi = weighted_xi(damping)
    d = conv["drive_sweep"]
    linearity = fit_drive_linearity(d["drive_v"], d["detuning_hz"], d.get("detuning_err_hz"),
                                    excluded=tables["drive_sweep"].excluded)
    xi1 = {"value": xi[0], "stderr": xi[1] if xi[1] else 0.1 * xi[0],
           "source": "inverse-variance mean of sweep and ringdown" if "ringdown" in conv else "sweep"}
    cm_fit = cm = None
    if "common_mode" in conv:
        cm_t = conv["common_mode"]
        cm_fit = fit_resonance(cm_t["freq_hz"], cm_t["detuning_hz"], cm_t.get("detuning_err_hz"),
                               name="common mode (damper stuck)", excluded=tables["common_mode"].excluded)
        cm = common_mode(cm_fit, resonance)
    return DamperOffResult(resonance=resonance, drive_linearity=linearity, xi1=xi1, ringdown=ringdown,
                           damping_comparison=damping, common_mode_fit=cm_fit, common_mode=cm)


def damper_data(cfg: CampaignConfig, conv, off, cal):
    """The global fit's input: every sweep in hertz and volts, the priors, the chain's noise.

    Parameters
    ----------
    cfg : CampaignConfig
    conv : dict
        Converted tables by name (:func:`calibrate`).
    off : DamperOffResult
        The damper-off fits (xi1 prior, common mode, drive linearity).
    cal : DetectorCalibration

    Returns
    -------
    DamperData
    """
    s = cfg.settings
    k = s["constants"]
    eps = Prior(k["eps"]["value"], k["eps"]["stderr"], "configuration")
    om_cfg = None
    if k.get("p"):
        p, sp = k["p"]["value"], k["p"]["stderr"]
        e, se = eps.value, eps.stderr
        om = math.sqrt((1 + p) / (1 + e))
        s_om = 0.5 * om * math.hypot(sp / (1 + p), se / (1 + e))
        om_cfg = Prior(om, max(s_om, 1e-6), "configured eps and p")
    om_meas = None
    if off.common_mode is not None:
        cm = off.common_mode
        om_meas = Prior(cm["omega1"], max(cm["omega1_stderr"], 1e-9), "common-mode sweep")
    weights = _weight_curves(cfg, conv, off.resonance.value("f0_hz"))
    d = conv["drive_sweep"]
    lin = off.drive_linearity
    v_off, y_off = d["drive_v"].to_numpy(float), d["detuning_hz"].to_numpy(float)
    r_off = np.log(y_off) - np.log(lin.value("slope_hz_per_v") * v_off)
    chain_noise = float(np.sqrt(np.sum(r_off**2) / max(r_off.size - 1, 1)))
    return DamperData(
        loss=s["fit"]["loss"], gain_prior_rel=s["fit"]["repeat_gain_prior"],
        off_table=_file_name(cfg, "drive_sweep"), off_lines=_column(d, "line"),
        off_reading_v=_column(d, "reading_v"),
        chain_rel_noise=chain_noise,
        off_linearity={"exponent": lin.value("exponent"), "exponent_stderr": lin.stderr("exponent")},
        off_drive_v=d["drive_v"].to_numpy(), off_detuning_hz=d["detuning_hz"].to_numpy(),
        off_detuning_err_hz=d["detuning_err_hz"].to_numpy() if "detuning_err_hz" in d else None,
        weights=weights, xi1=Prior(off.xi1["value"], off.xi1["stderr"], off.xi1["source"]),
        omega1=om_meas, omega1_config=om_cfg, eps=eps, scale_rel_err=scale_rel_err(cal))


def _weight_curves(cfg: CampaignConfig, conv, f0_hz):
    """One :class:`WeightCurve` per weight, joining its drive sweeps (repeats, fixed-frequency) and its
    frequency sweeps; Omega = f / f0 for every sweep not tracking the peak."""
    sweeps = cfg.sweeps or tuple(SweepSpec(f"damper_{w:g}g", w, "peak") for w in cfg.weights_g)
    gains = {}
    out = []
    for w in cfg.weights_g:
        curves = []
        for sp in (x for x in sweeps if x.weight_g == w):
            t = conv[sp.table]
            n = len(t)
            freq = _column(t, "freq_hz")
            if sp.kind == "fixed" and sp.fixed_freq_hz is not None:
                freq = np.full(n, sp.fixed_freq_hz)
            drive = t["drive_v"].to_numpy() if sp.kind != "frequency" else np.full(n, sp.drive_v)
            gain = None
            if sp.kind != "frequency" and sp.repeat > 0:
                gain = gains.setdefault(sp.table, len(gains))
            info = SweepInfo(sp.kind, _file_name(cfg, sp.table), sp.direction, gain,
                             omega=float(np.median(freq)) / f0_hz if sp.kind == "fixed" else None,
                             drive_v=sp.drive_v)
            curves.append(WeightCurve(
                w, drive, t["detuning_hz"].to_numpy(),
                t["detuning_err_hz"].to_numpy() if "detuning_err_hz" in t else None, freq,
                table=_file_name(cfg, sp.table), lines=_column(t, "line"), reading_v=_column(t, "reading_v"),
                sweeps=(info,), omega=None if sp.kind == "peak" else np.asarray(freq, float) / f0_hz))
        out.append(join_sweeps(curves))
    return out


def _file_name(cfg, table):
    spec = cfg.tables.get(table)
    return spec.path.name if spec is not None else table


def _column(df, name):
    return df[name].to_numpy() if name in df else None


def constants(cfg: CampaignConfig, cal):
    """The configuration's physical constants (k1, phi_d, S, g0) and the calibration's scale error.

    Returns
    -------
    Constants
    """
    k = cfg.settings["constants"]

    def m(key):
        return Measured(k[key]["value"], k[key]["stderr"])

    return Constants(k1_n_per_m=m("k1_n_per_m"), phi_d=m("phi_d"), s_hz_per_m=m("detuning_sensitivity_hz_per_m"),
                     normal_load_is_weight=cfg.settings["dampers"]["normal_load_is_weight"],
                     scale_rel_err=scale_rel_err(cal), g0_m_per_s2=k["g0_m_per_s2"])


def fit_global(cfg: CampaignConfig, data: DamperData, workers=None):
    """The global damper fit with the configured model (``fit.model``), gate included.

    Returns
    -------
    DamperFit
    """
    f = cfg.settings["fit"]
    contact = f["contact"] if f["model"] == "exact" else "rigid"
    return fit_damper(data, model=f["model"], workers=workers, contact=contact)


def results_json(cfg: CampaignConfig, dfit, const):
    """The ``fit.json`` document: shared parameters, per-weight results with errors, the determination."""
    k = cfg.settings["constants"]
    weights = weight_results(dfit, const)
    return fit_json(dfit, weights, k["eps"]["value"], k["eps"]["stderr"])
