"""The campaign configuration schema: one table of fields, from which the validator, the JSON
Schema (``benchfit schema``) and the key reference (docs/config.md) are all generated.

A field is (type, required, default, unit, description, extra checks). Sections are nested
dicts; ``LIST_OF`` marks a list of sub-sections.
"""

from dataclasses import dataclass, field

from benchfit.ranges import SEED_RANGE, WEIGHT_RANGE_G

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Field:
    type: str  # "number", "integer", "string", "boolean", "path", "list[number]", "list[choice]", "column", "choice"
    doc: str
    required: bool = False
    default: object = None
    unit: str = ""
    minimum: float | None = None
    exclusive_minimum: float | None = None
    maximum: float | None = None
    choices: tuple = ()

    def range_text(self):
        """The accepted range in words ("from 1 to 10000", "> 0", ...), or "" when unbounded."""
        lo = self.minimum if self.minimum is not None else self.exclusive_minimum
        if lo is not None and self.maximum is not None:
            return f"from {lo:g}{' (exclusive)' if self.minimum is None else ''} to {self.maximum:g}"
        if self.minimum is not None:
            return f">= {self.minimum:g}"
        if self.exclusive_minimum is not None:
            return f"> {self.exclusive_minimum:g}"
        return f"<= {self.maximum:g}" if self.maximum is not None else ""


@dataclass(frozen=True)
class Section:
    doc: str
    fields: dict
    required: bool = False
    list_of: bool = False  # a list of such sections
    one_of: tuple = ()  # groups of keys, exactly one group must be present
    free_keys: "Field | None" = None  # a mapping with arbitrary keys (e.g. column roles)
    allowed_free_keys: tuple = ()
    extra: dict = field(default_factory=dict)


def measured(doc, unit, positive=True, required=True, maximum=None):
    """A constant with its standard error: {value, stderr}."""
    return Section(doc + " ({value, stderr})", {
        "value": Field("number", f"{doc}", required=True, unit=unit, exclusive_minimum=0.0 if positive else None,
                       maximum=maximum),
        "stderr": Field("number", "standard error (0 = exact)", default=0.0, unit=unit, minimum=0.0),
    }, required=required)


def table(doc, kind, roles, required=True, with_weight=False, extra_fields=None):
    fields = {
        "file": Field("path", "data file, relative to this config file", required=True),
        "delimiter": Field("choice", "column separator", default="auto",
                           choices=("auto", "comma", "tab", "semicolon", "whitespace")),
        "comment": Field("string", "characters that start a comment line", default="#"),
        "skip_rows": Field("integer", "non-comment lines to skip before the header/data", default=0, minimum=0),
    }
    if with_weight:
        fields = {"weight_g": Field("number", "damper assembly weight", required=True, unit="g",
                                    minimum=WEIGHT_RANGE_G[0], maximum=WEIGHT_RANGE_G[1]), **fields}
    if extra_fields:
        fields = {**extra_fields, **fields}
    return Section(doc, {
        **fields,
        "columns": Section(f"column of each quantity: a header name or a 0-based index ({', '.join(roles)})",
                           {}, required=True, free_keys=Field("column", "column name or index"),
                           allowed_free_keys=tuple(roles)),
        "units": Section("unit of each column (defaults: V peak, Hz, s)", {}, free_keys=Field("string", "unit"),
                         allowed_free_keys=tuple(roles)),
        "exclude": Section("points to exclude, each listed in the results", {
            "column": Field("choice", "column role the rule tests", required=True, choices=tuple(roles)),
            "above": Field("number", "exclude values above this (canonical units)"),
            "below": Field("number", "exclude values below this (canonical units)"),
            "reason": Field("string", "why, shown in the report", default=""),
        }, list_of=True),
    }, required=required, extra={"kind": kind})


#: the realisations of a stated precision's first batch (the RF loop runs on at most these)
PRECISION_FIRST_BATCH = 8

CAMPAIGN = Section("a bench campaign", {
    "schema_version": Field("integer", "configuration format version", required=True, minimum=1, maximum=1),
    "campaign": Section("names and notes", {
        "name": Field("string", "campaign name, shown in the report", required=True),
        "cavity_id": Field("string", "which cavity", default=""),
        "notes": Field("string", "free text, shown (escaped) in the report", default=""),
    }, required=True),
    "output": Section("where runs go", {
        "runs_dir": Field("path", "directory for run directories, relative to this config file", default="runs"),
    }),
    "cavity": Section("the cavity and its RF operating point", {
        "f_r_hz": Field("number", "RF resonance frequency", required=True, unit="Hz", minimum=1.0e5, maximum=1.0e11),
        "bench_loaded_q": Field("number", "loaded Q on the bench (Eq. 24 for bench readings)", required=True,
                                minimum=1.0, maximum=1.0e12),
        "operating_loaded_q": Field("number", "loaded Q in operation (online records)", default=None,
                                    minimum=1.0, maximum=1.0e12),
        "v_acc_v": Field("number", "operating accelerating voltage", required=True, unit="V", exclusive_minimum=0.0,
                         maximum=1.0e9),
        "p_cavity_w": Field("number", "RF power dissipated in the cavity at v_acc_v (or give q0)", unit="W",
                            exclusive_minimum=0.0, maximum=1.0e7),
        "q0": Field("number", "intrinsic quality factor (or give p_cavity_w)", minimum=1.0, maximum=1.0e13),
        "r_over_q_ohm": Field("number", "R/Q, linac convention V^2/(P Q0)", required=True, unit="ohm",
                              exclusive_minimum=0.0, maximum=1.0e5),
        "present_forward_power_w": Field("number", "forward power of the present setting, for the saving", unit="W",
                                         exclusive_minimum=0.0, maximum=1.0e8),
    }, required=True, one_of=(("p_cavity_w",), ("q0",))),
    "calibration": Section("phase detector calibration: a record, or a given coefficient", {
        "record": table("calibration record: generator offsets against detector output", "calibration",
                        ("offset_hz", "detector_v"), required=False),
        "fit_loaded_q": Field("choice", "fit Q_L with the detector slope", default="auto",
                              choices=("auto", "yes", "no")),
        "k_v_per_rad": Field("number", "given detector slope (nonzero; the sign is the detector's)", unit="V/rad",
                             minimum=-1.0e6, maximum=1.0e6),
        "k_stderr": Field("number", "its standard error", default=0.0, unit="V/rad", minimum=0.0),
        "hz_per_v": Field("number", "given small-signal coefficient", unit="Hz/V", exclusive_minimum=0.0,
                          maximum=1.0e12),
        "hz_per_v_stderr": Field("number", "its standard error", default=0.0, unit="Hz/V", minimum=0.0),
        "reading": Field("choice", "what a reading is: 'line', the DSA amplitude of the detector output's line "
                         "at the drive frequency (the fundamental of K arctan(2 Q_L df/f_r), inverted exactly); "
                         "'peak', a peak detector voltage", default="line", choices=("line", "peak")),
    }, required=True, one_of=(("record",), ("k_v_per_rad",), ("hz_per_v",))),
    "constants": Section("model constants with their uncertainties", {
        "k1_n_per_m": measured("inner-conductor stiffness k1", "N/m", maximum=1.0e12),
        "m1_kg": measured("inner-conductor modal mass m1", "kg", required=False, maximum=1.0e4),
        "phi_d": measured("mode-vector modulus at the damper", "", maximum=100.0),
        "detuning_sensitivity_hz_per_m": measured("detuning per metre of tip displacement S", "Hz/m",
                                                  maximum=1.0e15),
        "eps": measured("mass ratio m2/m1 (not determined by the bench curves)", "", maximum=1.0e3),
        "p": measured("stiffness ratio k2/k1 (used when no common mode was measured)", "", required=False,
                      maximum=1.0e4),
        "g0_m_per_s2": Field("number", "gravity, for mu = mu N / (m g0)", default=9.80665, unit="m/s^2",
                             minimum=1.0, maximum=100.0),
    }, required=True),
    "damper_off": Section("damper-off measurements", {
        "resonance": table("frequency sweep at low drive", "resonance", ("freq_hz", "reading_v", "reading_err_v")),
        "ringdown": table("ringdown envelope", "ringdown", ("time_s", "reading_v"), required=False),
        "drive_sweep": table("drive sweep at the resonance", "drive_sweep",
                             ("drive_v", "reading_v", "freq_hz", "reading_err_v")),
    }, required=True),
    "common_mode": table("damper-on low-drive frequency sweep (stuck common mode)", "resonance",
                         ("freq_hz", "reading_v", "reading_err_v"), required=False),
    "dampers": Section("damper-on drive sweeps", {
        "normal_load_is_weight": Field("boolean", "the normal load is the assembly's weight (mu = mu N/(m g0))",
                                       default=True),
        "sweeps": table("drive sweeps, one or more per damper weight (a repeat of a weight gets its own gain "
                        "factor); peak tracked in frequency or held at one frequency", "drive_sweep",
                        ("drive_v", "reading_v", "freq_hz", "reading_err_v"), with_weight=True, extra_fields={
                            "tracking": Field("choice", "peak: the drive frequency follows the resonance peak; "
                                              "fixed: held at fixed_freq_hz (or the freq_hz column), modelled by "
                                              "the exact fixed-frequency steady state (needs fit.model: exact)",
                                              default="peak", choices=("peak", "fixed")),
                            "fixed_freq_hz": Field("number", "the drive frequency of a fixed-frequency sweep",
                                                   unit="Hz", exclusive_minimum=0.0, maximum=1.0e5),
                            "direction": Field("choice", "order the drive was stepped in, kept for the record: "
                                               "with viscous damping on both masses the rigid and the elastic "
                                               "contact have one steady state, so the direction changes only "
                                               "the simulator's continuation, not the modelled curve",
                                               default="up", choices=("up", "down"))}),
        "frequency_sweeps": table("damper-on frequency sweeps at one drive (the nonlinear resonance curve), "
                                  "fitted with the drive sweeps through exact steady states (needs fit.model: exact)",
                                  "frequency_sweep", ("freq_hz", "reading_v", "reading_err_v"), required=False,
                                  with_weight=True, extra_fields={
                                      "drive_v": Field("number", "the drive amplitude of the sweep", required=True,
                                                       unit="V", exclusive_minimum=0.0, maximum=1.0e3),
                                      "direction": Field("choice", "the order the frequency was stepped in, kept "
                                                         "for the record: the steady state is unique (viscous "
                                                         "damping on both masses), so up and down give one curve; "
                                                         "a jump between readings is the bench's, not the model's",
                                                         default="up", choices=("up", "down"))}),
    }, required=True),
    "fit": Section("fit settings", {
        "model": Field("choice", "response model of the global fit: exact (the event-driven stick-slip simulator's "
                       "steady states) or analytic (the paper's maximum-response model, Eqs. 4-10, quick; the exact "
                       "fit reports it alongside as the cross-check)", default="exact",
                       choices=("analytic", "exact")),
        "contact": Field("choice", "the damper's contact model (fit.model: exact): rigid (the paper's Coulomb "
                         "slider), elastic (a tangential stiffness kappa_contact = kt / k1 in series with it, fitted), "
                         "or auto (fit both, compare them by chi-square, AIC, BIC and the likelihood ratio, and "
                         "choose)", default="auto", choices=("rigid", "elastic", "auto")),
        "loss": Field("choice", "loss on the data residuals: soft_l1 and huber limit what a glitch can pull (its "
                      "scale is the data's own robust noise); points beyond 4 sigma are listed as outliers either way",
                      default="soft_l1", choices=("linear", "soft_l1", "huber")),
        "repeat_gain_prior": Field("number", "relative standard deviation of the Gaussian prior on each repeated "
                                   "drive sweep's gain factor about 1 (the chain's drift between repeats)",
                                   default=0.05, exclusive_minimum=0.0, maximum=0.5),
    }),
    "projection": Section("candidate weights", {
        "candidates_g": Field("list[number]", "weights to project", required=True, unit="g",
                              minimum=WEIGHT_RANGE_G[0], maximum=WEIGHT_RANGE_G[1]),
        "margins": Field("list[number]", "bandwidth margins over the maximum detuning", default=[0.1, 0.3],
                         minimum=0.0, maximum=10.0),
        "reference_weight_g": Field("number", "weight the reductions refer to (default: heaviest measured)",
                                    unit="g", minimum=WEIGHT_RANGE_G[0], maximum=WEIGHT_RANGE_G[1]),
    }, required=True),
    "report": Section("report settings", {
        "simulate_master_curve": Field("boolean", "add the exact simulated master curve to the report", default=True),
        "formats": Field("list[choice]", "figure files to write: png always (the report embeds it), svg on request",
                         default=["png"], choices=("png", "svg")),
    }),
    "microphonics": Section("online phase-error records from the LLRF tuner loop (optional)", {
        "loaded_q": Field("number", "loaded Q in operation for Eq. 24 (default: cavity.operating_loaded_q)",
                          minimum=1.0, maximum=1.0e12),
        "k_v_per_rad": Field("number", "LLRF phase-detector slope (nonzero)", required=True, unit="V/rad",
                             minimum=-1.0e6, maximum=1.0e6),
        "k_stderr": Field("number", "its standard error", default=0.0, unit="V/rad", minimum=0.0),
        "offset_v": Field("number", "detector offset", default=0.0, unit="V"),
        "installed_weight_g": Field("number", "damper installed online (default: projection.reference_weight_g "
                                    "or the heaviest measured)", unit="g", minimum=WEIGHT_RANGE_G[0],
                                    maximum=WEIGHT_RANGE_G[1]),
        "youngs_modulus_rise": Field("number", "relative rise of the effective Young's modulus at 4.2 K; the "
                                     "mechanical frequency rises by sqrt(1 + rise)", default=0.155, minimum=0.0,
                                     maximum=1.0),
        "safety_factor": Field("number", "stability boundary / observed excitation required of a damper",
                               default=2.0, exclusive_minimum=0.0, maximum=1.0e3),
        "mode_tolerance": Field("number", "how far (relative) the mode an online record shows may lie from the cold "
                                "stuck mode the bench predicts before the operation what-if refuses to infer a "
                                "force from it", default=0.1, exclusive_minimum=0.0, maximum=0.5),
        "records": table("one phase-error record per cavity", "phase_record", ("time_s", "phase_v"),
                         extra_fields={
                             "name": Field("string", "cavity or record name", required=True),
                             "sample_rate_hz": Field("number", "sample rate, when there is no time column "
                                                     "(an HDF5 dataset's attribute sample_rate_hz also gives it)",
                                                     unit="Hz", exclusive_minimum=0.0, maximum=1.0e9),
                             "dataset": Field("string", "the array in an .npz or HDF5 record (default: the only one)"),
                             "decimate": Field("integer", "decimate the record by this factor (anti-aliased) before "
                                               "the analysis", default=1, minimum=1, maximum=1000)}),
    }),
    "operation": Section("the operation what-if: each candidate damper under the excitation the online records show "
                         "(stick-slip Monte Carlo, 1D and 2D; needs microphonics.records)", {
        "dims": Field("list[choice]", "dimensions to simulate: 1 (the paper's back-and-forth motion), 2 (two "
                      "independent orthogonal force components of the inferred density, vector Coulomb friction)",
                      default=[1, 2], choices=(1, 2)),
        "realisations": Field("integer", "a fixed count of Monte Carlo realisations per weight and scale, instead of "
                              "the stated precision", minimum=2, maximum=10000),
        "precision": Section("what every row reaches (without realisations): realisations are added in batches "
                             "until the rms, the 99th percentile and the slip fraction are this precise, or "
                             "max_realisations are done (the row then says precision_met false)", {
            "rms_rel": Field("number", "half-width of the rms's interval, relative", default=0.01,
                             exclusive_minimum=0.0, maximum=1.0),
            "p99_rel": Field("number", "half-width of the 99th percentile's interval, relative", default=0.01,
                             exclusive_minimum=0.0, maximum=1.0),
            "slip_abs": Field("number", "half-width of the slip fraction's interval, absolute (or slip_rel, "
                              "whichever is larger)", default=0.005, exclusive_minimum=0.0, maximum=1.0),
            "slip_rel": Field("number", "half-width of the slip fraction's interval, relative to it", default=0.1,
                              exclusive_minimum=0.0, maximum=1.0),
            "level": Field("number", "confidence level of the intervals", default=0.95, exclusive_minimum=0.5,
                           maximum=0.999),
        }),
        "max_realisations": Field("integer", "the most realisations a row runs to meet the precision", default=200,
                                  minimum=PRECISION_FIRST_BATCH, maximum=10000),
        "seed": Field("integer", "seed of the force realisations (the results are reproducible from it)", default=1,
                      minimum=SEED_RANGE[0], maximum=SEED_RANGE[1]),
        "scales": Field("list[number]", "excitation scales (the inferred force times these; the safety factor and "
                        "1, where the closure is checked, are always added)", default=[1.0, 3.0, 10.0, 30.0],
                        exclusive_minimum=0.0, maximum=1000.0),
        "weights_g": Field("list[number]", "weights to predict (default: projection.candidates_g); the installed "
                           "weight is always added", unit="g", minimum=WEIGHT_RANGE_G[0], maximum=WEIGHT_RANGE_G[1]),
        "find_scales": Field("boolean", "find each weight's scale of slip onset, of lost control and of the "
                             "excursion limit by bisection to +-5 % (fixed-count runs); false: read them off the "
                             "grid of scales", default=True),
        "max_excursions_per_hour": Field("number", "the decision's limit on excursions of the detuning beyond the "
                                         "loaded half-bandwidth, per hour and cavity (0.01: a string of 40 cavities "
                                         "loses lock about once a day); a weight passes when its 95 % interval is "
                                         "below it, and is undecided within the precision when the interval "
                                         "straddles it", default=0.01, unit="1/h", exclusive_minimum=0.0,
                                         maximum=1.0e6),
    }, extra={"only_when_given": True}),
    "rf": Section("the RF loop under each candidate's detuning: the cavity envelope, a PI controller with a delay, "
                  "an amplifier with a power limit (docs/rf_loop.md; needs operation)", {
        "amplifier_max_w": Field("number", "the amplifier's saturated forward power", required=True, unit="W",
                                 exclusive_minimum=0.0, maximum=1.0e9),
        "kp": Field("number", "proportional gain on the complex field error (dimensionless; closed-loop bandwidth "
                    "about kp times the half-bandwidth)", default=100.0, minimum=0.0, maximum=1.0e6),
        "ki": Field("number", "integral gain: u = 1 + kp e + ki * integral(e dt)", default=1.0e4, unit="1/s",
                    minimum=0.0, maximum=1.0e9),
        "loop_delay_s": Field("number", "loop latency, measured field to drive (rounded to whole loop steps)",
                              default=2.0e-6, unit="s", minimum=0.0, maximum=1.0),
        "loop_sample_rate_hz": Field("number", "the controller's update rate in the simulation", default=1.0e5,
                                     unit="Hz", minimum=1.0e3, maximum=1.0e8),
        "lock_loss": Section("lock is lost when the phase or the amplitude error stays beyond its limit for longer "
                             "than hold_s", {
            "phase_deg": Field("number", "phase error limit", default=1.0, unit="deg", exclusive_minimum=0.0,
                               maximum=180.0),
            "amplitude_rel": Field("number", "amplitude error limit (relative to the set point)", default=0.01,
                                   exclusive_minimum=0.0, maximum=1.0),
            "hold_s": Field("number", "how long an error may stay beyond its limit", default=0.005, unit="s",
                            minimum=0.0, maximum=60.0),
        }),
        "lorentz_hz_per_mv2": Field("number", "Lorentz-force detuning coefficient K_L (detuning -K_L V^2, the tuner "
                                    "holding the set point on tune; 0 = off)", default=0.0, unit="Hz/MV^2",
                                    minimum=-1.0e4, maximum=1.0e4),
        "loaded_q_range": Field("list[number]", "[low, high] loaded Q searched for the least amplifier power "
                                "(default: a factor 4 either side of cavity.operating_loaded_q)",
                                exclusive_minimum=0.0, maximum=1.0e13),
        "loaded_q_points": Field("integer", "log-spaced loaded Q values of the search before its refinement",
                                 default=5, minimum=1, maximum=50),
        "realisations": Field("integer", "the Monte Carlo realisations at the safety factor the loop runs on (the "
                              "first ones; at most operation.realisations, or the first batch of 8 at a stated "
                              "precision)", default=4, minimum=1, maximum=10000),
    }, extra={"only_when_given": True}),
    "truth": Field("path", "truth.json of a synthetic campaign: the report shows fitted values next to it"),
})
# the sweep list is a list of tables
CAMPAIGN.fields["dampers"].fields["sweeps"] = Section(
    CAMPAIGN.fields["dampers"].fields["sweeps"].doc, CAMPAIGN.fields["dampers"].fields["sweeps"].fields,
    required=True, list_of=True, extra={"kind": "drive_sweep"})
_fsweeps = CAMPAIGN.fields["dampers"].fields["frequency_sweeps"]
CAMPAIGN.fields["dampers"].fields["frequency_sweeps"] = Section(_fsweeps.doc, _fsweeps.fields, required=False,
                                                                list_of=True, extra={"kind": "frequency_sweep"})
_records = CAMPAIGN.fields["microphonics"].fields["records"]
_record_fields = dict(_records.fields)
# an .npy, .npz or HDF5 record is one array: its columns are needed only for text tables
_record_fields["columns"] = Section(_record_fields["columns"].doc + "; text tables only", {}, required=False,
                                    free_keys=_record_fields["columns"].free_keys,
                                    allowed_free_keys=_record_fields["columns"].allowed_free_keys)
_record_fields["file"] = Field("path", "record file, relative to this config file: a text table, NumPy .npy/.npz "
                               "or HDF5 (.h5, .hdf5)", required=True)
CAMPAIGN.fields["microphonics"].fields["records"] = Section(_records.doc, _record_fields, required=True, list_of=True,
                                                            extra={"kind": "phase_record"})


def default_of(*keypath):
    """The schema's default of a key (``default_of("microphonics", "mode_tolerance")``): for settings recorded by
    an older benchfit that did not have the key yet."""
    node = CAMPAIGN
    for k in keypath:
        node = node.fields[k]
    return node.default


def section_defaults(name):
    """A section's keys with their schema defaults (nested sections likewise), for a section the config did not
    give: ``section_defaults("rf")``. Required keys come out as None."""
    def fill(sec):
        return {k: fill(v) if isinstance(v, Section) else v.default for k, v in sec.fields.items()}

    return fill(CAMPAIGN.fields[name])
