"""The YAML configuration written next to a synthetic campaign (and the example campaign's)."""

EXAMPLE = """\
# Example bench campaign: a 106 MHz QWR on the test bench, three damper weights.
# The data were made by `benchfit synth` from the true parameters in {data}/truth.json
# (near the paper's: eps 0.073, p 0.34, xi1 0.0013, xi2 0.006, mu 0.35); the report shows
# the fitted values next to that truth.
schema_version: 1

campaign:
  name: "Example 106 MHz QWR bench campaign (synthetic)"
  cavity_id: "spare-106-01"
  notes: "Made by benchfit synth, seed {seed}. Damper weights 120, 85 and 60 g."

output:
  runs_dir: {runs_dir}            # relative to this file

cavity:
  f_r_hz: 106.0e6
  bench_loaded_q: 3000         # room temperature, coupler as on the bench
  operating_loaded_q: 5.0e6    # 4.2 K, for online records
  v_acc_v: 1.0e6
  p_cavity_w: 7.0              # 7 W in the cavity at 1 MV
  r_over_q_ohm: 472.0          # puts a 20 Hz loaded bandwidth at ~100 W forward
  present_forward_power_w: 200.0

calibration:
  record:
    file: {data}/calibration.tsv
    columns: {{offset_hz: offset_Hz, detector_v: detector_mV}}
    units: {{detector_v: mV}}
  fit_loaded_q: auto
  reading: line                # DSA readings are line amplitudes of the detector output

constants:
  k1_n_per_m: {{value: 1.11e5, stderr: 2.0e3}}
  m1_kg: {{value: 0.61, stderr: 0.01}}
  phi_d: {{value: 0.31, stderr: 0.005}}
  detuning_sensitivity_hz_per_m: {{value: 4.3e6, stderr: 0.05e6}}
  eps: {{value: 0.073, stderr: 0.007}}
  p: {{value: 0.34, stderr: 0.03}}

damper_off:
  resonance:
    file: {data}/damper_off_resonance.tsv
    columns: {{freq_hz: freq_Hz, reading_v: line_Vrms}}
    units: {{reading_v: Vrms}}
  ringdown:
    file: {data}/damper_off_ringdown.tsv
    columns: {{time_s: time_s, reading_v: envelope_mV}}
    units: {{reading_v: mV}}
  drive_sweep:
    file: {data}/damper_off_drive.tsv
    columns: {{drive_v: source_mV, reading_v: line_Vrms, freq_hz: freq_Hz}}
    units: {{drive_v: mV, reading_v: Vrms}}

common_mode:
  file: {data}/common_mode.tsv
  columns: {{freq_hz: freq_Hz, reading_v: line_Vrms}}
  units: {{reading_v: Vrms}}

dampers:
  normal_load_is_weight: true
  sweeps:
{sweeps}
{frequency_sweeps}
fit:
  model: {model}
  contact: auto

projection:
  candidates_g: [45, 60, 85, 120]
  margins: [0.1, 0.3]
  reference_weight_g: 120

report:
  simulate_master_curve: true

microphonics:                  # online records from the LLRF tuner loop (synthetic here)
  k_v_per_rad: 1.0
  installed_weight_g: 120
  youngs_modulus_rise: 0.155   # Nb +15 %, steel +7 %: ~7.5 % on the mode frequency
  safety_factor: 2.0
  records:
{records}
truth: {data}/truth.json
"""

SWEEP = """\
    - weight_g: {w:g}
      file: {data}/damper_on_{w:g}g.tsv
      columns: {{drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}}
      units: {{reading_v: Vrms}}
"""


RECORD = """\
    - name: {name}
      file: {data}/online_{name}.tsv
      columns: {{phase_v: 0}}
      sample_rate_hz: 1000
"""


FIXED = """\
      tracking: fixed              # held at the stuck common mode (the freq_hz column), not peak tracked
"""

REPEAT = """\
    - weight_g: {w:g}                # a repeat: its own gain factor, the same friction
      file: {data}/{table}
      columns: {{drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}}
      units: {{reading_v: Vrms}}
"""

FSWEEP = """\
    - weight_g: {w:g}
      drive_v: {drive:.6g}
      direction: {direction}
      file: {data}/{table}
      columns: {{freq_hz: freq_Hz, reading_v: line_Vrms}}
      units: {{reading_v: Vrms}}
"""


#: the operation what-if a string of cavities gets (benchfit synth --online-records): the example's settings
OPERATION = """
operation:                     # each candidate under the excitation the online records show (1D and 2D)
  realisations: 4              # few, to keep it quick; without it each row runs to operation.precision
  scales: [1, 5]
  seed: 1
"""


def example_config_text(data_rel, weights_g, seed, record_names=("cav1", "cav2", "cav3", "cav4"), runs_dir="runs",
                        truth_doc=None, operation=False):
    """A campaign YAML for synthetic data in ``data_rel`` (relative to the config); runs go to ``runs_dir``
    relative to the config, beside it by default (the repository's example uses ``../runs``). ``truth_doc``
    (the campaign's truth.json) adds its repeats, fixed-frequency sweeps and frequency sweeps; ``operation`` an
    operation section (OPERATION)."""
    doc = truth_doc or {}
    fixed = {f["weight_g"] for f in doc.get("fixed_frequency", [])}
    sweeps = "".join(SWEEP.format(w=w, data=data_rel) + (FIXED if w in fixed else "") for w in weights_g)
    sweeps += "".join(REPEAT.format(w=r["weight_g"], data=data_rel, table=r["table"])
                      + (FIXED if r["weight_g"] in fixed else "") for r in doc.get("repeats", []))
    fs = doc.get("frequency_sweeps", [])
    fsweeps = ("  frequency_sweeps:            # damper-on frequency sweeps at one drive\n"
               + "".join(FSWEEP.format(w=f["weight_g"], data=data_rel, table=f["table"], drive=f["drive_v"],
                                       direction=f["direction"]) for f in fs)) if fs else ""
    elastic = (doc.get("parameters") or {}).get("kappa_contact") is not None
    # the analytic fit keeps synthetic campaigns quick; sweeps without an analytic form, and an elastic
    # contact (which only the exact model has), need the exact one
    model = "exact" if (fs or fixed or elastic) else "analytic"
    records = "".join(RECORD.format(name=n, data=data_rel) for n in record_names)
    text = EXAMPLE.format(data=data_rel, sweeps=sweeps, seed=seed, records=records, runs_dir=runs_dir,
                          frequency_sweeps=fsweeps, model=model)
    return text + OPERATION if operation else text
