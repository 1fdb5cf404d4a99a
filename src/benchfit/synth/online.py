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
