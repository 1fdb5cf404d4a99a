"""Synthetic online phase-error records: a narrow-band mechanical mode near the cold common
mode plus broadband noise, scaled to a known sigma, through the LLRF detector (Eq. 24)."""

import json
import math
from pathlib import Path

import numpy as np
from scipy import signal

from benchfit.calibration.detuning import phase_error_rad


def detuning_record(sigma_hz, f_mode_hz, fs_hz, duration_s, rng, mode_q=40.0, broadband_share=0.4):
    """A Gaussian detuning record with the given sigma: a resonator-filtered noise at f_mode plus white noise."""
    n = int(round(fs_hz * duration_s))
    w0 = 2 * math.pi * f_mode_hz / fs_hz
    r = math.exp(-w0 / (2 * mode_q))
    narrow = signal.lfilter([1.0], [1.0, -2 * r * math.cos(w0), r * r], rng.standard_normal(n + 2000))[2000:]
    z = narrow / np.std(narrow) + broadband_share * rng.standard_normal(n)
    z = z - z.mean()
    return sigma_hz * z / np.std(z)


def make_online_records(out_dir, f_common_bench_hz, names_sigmas, *, f_r_hz=106.0e6, loaded_q=5.0e6,
                        k_v_per_rad=1.0, youngs_modulus_rise=0.155, fs_hz=1000.0, duration_s=60.0, seed=7):
    """Write one record per (name, sigma); return {name: path} and the truth of each record."""
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    f_mode = f_common_bench_hz * math.sqrt(1 + youngs_modulus_rise)
    files, truth = {}, {}
    for name, sigma in names_sigmas:
        det = detuning_record(sigma, f_mode, fs_hz, duration_s, rng)
        volts = k_v_per_rad * phase_error_rad(det, loaded_q, f_r_hz)
        path = out / f"online_{name}.tsv"
        with path.open("w", encoding="utf-8") as fh:
            fh.write(f"# LLRF tuner-loop phase error, cavity {name}, {fs_hz:g} samples/s\n# phase_error_V\n")
            fh.write("\n".join(f"{v:.7g}" for v in volts) + "\n")
        files[name] = path
        truth[name] = {"sigma_hz": float(sigma), "mode_hz": f_mode, "sample_rate_hz": fs_hz,
                       "duration_s": duration_s, "loaded_q": loaded_q}
    (out / "online_truth.json").write_text(json.dumps(truth, indent=2))
    return files, truth


def make_survey(out_dir, n_records=40, *, seed=11, fs_hz=1000.0, duration_s=40.0, f_mode_hz=81.5,
                f_r_hz=106.0e6, loaded_q=5.0e6, k_v_per_rad=1.0):
    """A synthetic microphonics survey of a cryomodule string, with its truth (survey_truth.json).

    Every record is the Gaussian mode-plus-broadband detuning of :func:`detuning_record` with its own
    sigma (0.6-1.6 Hz), except as marked in the truth:

    - a narrow 60 Hz line (a pump) at a quarter of the record's sigma: the histogram stays Gaussian,
      the spectrum shows the line (every fifth record, from the second);
    - non-Gaussian by bursts: the mode's amplitude modulated slowly by a factor exp(+-0.8) (heavy tails);
    - non-Gaussian by a strong deterministic line (amplitude 3 sigma: a flattened histogram);
    - the last record slips: sigma 2.5 Hz, its detuning held to the plateau (soft-clipped at 1.3 sigma).

    Records are NumPy .npy files, every tenth an HDF5 file whose dataset ``phase_v`` carries
    ``sample_rate_hz``; all at ``fs_hz`` (``--sample-rate``).
    """
    import h5py

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    files, truth = {}, {}
    for i in range(n_records):
        name = f"cav{i + 1:02d}"
        sigma = float(rng.uniform(0.6, 1.6))
        kind = "gaussian"
        slipping = i == n_records - 1
        if slipping:
            sigma, kind = 2.5, "slipping (held at the plateau)"
        det = detuning_record(sigma, f_mode_hz, fs_hz, duration_s, rng)
        t = np.arange(det.size) / fs_hz
        line_hz = None
        if slipping:
            plateau = 1.3 * sigma
            det = plateau * np.tanh(det / plateau)
        elif i % 7 == 3:
            kind = "bursts"
            det = det * np.exp(0.8 * np.sin(2 * math.pi * t / 20.0 + rng.uniform(0, 2 * math.pi)))
        elif i % 11 == 6:
            kind, line_hz = "strong line", 60.0
            det = det + 3.0 * sigma * np.sin(2 * math.pi * 60.0 * t + rng.uniform(0, 2 * math.pi))
        elif i % 5 == 1:
            kind, line_hz = "narrow line", 60.0
            det = det + 0.25 * sigma * np.sin(2 * math.pi * 60.0 * t + rng.uniform(0, 2 * math.pi))
        volts = k_v_per_rad * phase_error_rad(det, loaded_q, f_r_hz)
        if i % 10 == 9:
            path = out / f"{name}.h5"
            with h5py.File(path, "w") as f:
                ds = f.create_dataset("phase_v", data=volts)
                ds.attrs["sample_rate_hz"] = fs_hz
        else:
            path = out / f"{name}.npy"
            np.save(path, volts)
        files[name] = path
        truth[name] = {"file": path.name, "sigma_hz": sigma, "kind": kind, "line_hz": line_hz,
                       "non_gaussian": kind in ("bursts", "strong line") or slipping, "slipping": slipping,
                       "rms_hz": float(np.std(det))}
    doc = {"sample_rate_hz": fs_hz, "duration_s": duration_s, "mode_hz": f_mode_hz, "loaded_q": loaded_q,
           "f_r_hz": f_r_hz, "k_v_per_rad": k_v_per_rad, "seed": seed, "records": truth}
    (out / "survey_truth.json").write_text(json.dumps(doc, indent=2))
    return files, doc
