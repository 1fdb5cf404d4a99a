# Example bench campaign: a 106 MHz QWR on the test bench, three damper weights.
# The data were made by `benchfit synth` from the true parameters in example_106mhz/truth.json
# (near the paper's: eps 0.073, p 0.34, xi1 0.0013, xi2 0.006, mu 0.35); the report shows
# the fitted values next to that truth.
schema_version: 1

campaign:
  name: "Example 106 MHz QWR bench campaign (synthetic)"
  cavity_id: "spare-106-01"
  notes: "Made by benchfit synth, seed 1. Damper weights 120, 85 and 60 g; the 120 g sweep repeated, and one frequency sweep."

output:
  runs_dir: ../runs            # relative to this file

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
    file: example_106mhz/calibration.tsv
    columns: {offset_hz: offset_Hz, detector_v: detector_mV}
    units: {detector_v: mV}
  fit_loaded_q: auto
  reading: line                # DSA readings are line amplitudes of the detector output

constants:
  k1_n_per_m: {value: 1.11e5, stderr: 2.0e3}
  m1_kg: {value: 0.61, stderr: 0.01}
  phi_d: {value: 0.31, stderr: 0.005}
  detuning_sensitivity_hz_per_m: {value: 4.3e6, stderr: 0.05e6}
  eps: {value: 0.073, stderr: 0.007}
  p: {value: 0.34, stderr: 0.03}

damper_off:
  resonance:
    file: example_106mhz/damper_off_resonance.tsv
    columns: {freq_hz: freq_Hz, reading_v: line_Vrms}
    units: {reading_v: Vrms}
  ringdown:
    file: example_106mhz/damper_off_ringdown.tsv
    columns: {time_s: time_s, reading_v: envelope_mV}
    units: {reading_v: mV}
  drive_sweep:
    file: example_106mhz/damper_off_drive.tsv
    columns: {drive_v: source_mV, reading_v: line_Vrms, freq_hz: freq_Hz}
    units: {drive_v: mV, reading_v: Vrms}

common_mode:
  file: example_106mhz/common_mode.tsv
  columns: {freq_hz: freq_Hz, reading_v: line_Vrms}
  units: {reading_v: Vrms}

dampers:
  normal_load_is_weight: true
  sweeps:
    - weight_g: 120
      file: example_106mhz/damper_on_120g.tsv
      columns: {drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}
      units: {reading_v: Vrms}
    - weight_g: 85
      file: example_106mhz/damper_on_85g.tsv
      columns: {drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}
      units: {reading_v: Vrms}
    - weight_g: 60
      file: example_106mhz/damper_on_60g.tsv
      columns: {drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}
      units: {reading_v: Vrms}
    - weight_g: 120                # a repeat: its own gain factor, the same friction
      file: example_106mhz/damper_on_120g_repeat1.tsv
      columns: {drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}
      units: {reading_v: Vrms}

  frequency_sweeps:            # damper-on frequency sweeps at one drive
    - weight_g: 120
      drive_v: 0.205434
      direction: up
      file: example_106mhz/damper_on_120g_fsweep1.tsv
      columns: {freq_hz: freq_Hz, reading_v: line_Vrms}
      units: {reading_v: Vrms}

fit:
  model: exact
  contact: auto           # compare the rigid slider with an elastic contact and choose (fits/contact.py)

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
    - name: cav1
      file: example_106mhz/online_cav1.tsv
      columns: {phase_v: 0}
      sample_rate_hz: 1000
    - name: cav2
      file: example_106mhz/online_cav2.tsv
      columns: {phase_v: 0}
      sample_rate_hz: 1000
    - name: cav3
      file: example_106mhz/online_cav3.tsv
      columns: {phase_v: 0}
      sample_rate_hz: 1000
    - name: cav4                 # strongly excited, made by the exact simulator: the 120 g damper slips
      file: example_106mhz/online_cav4.tsv
      columns: {phase_v: 0}
      sample_rate_hz: 1000

truth: example_106mhz/truth.json

operation:                     # each candidate under the excitation the online records show (1D and 2D Monte Carlo)
  realisations: 4              # few, to keep the example quick; 20 is the default
  scales: [1, 5]
  seed: 1

rf:                            # the RF loop under each candidate's detuning (docs/rf_loop.md)
  amplifier_max_w: 300         # the cavity's amplifier
  realisations: 2              # of operation.realisations, at the safety factor: few, to keep the example quick
