"""Synthetic online phase-error records through the LLRF detector (Eq. 24): a narrow-band mechanical
mode near the cold common mode plus broadband noise, scaled to a known sigma; or the exact stick-slip
response of the cold cavity with its installed damper to a white tip force of known density
(:func:`forced_online_record`), where a strong excitation makes the damper slip."""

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


def forced_online_record(truth, installed_g, stuck_rms_hz, *, fs_hz=1000.0, duration_s=60.0, seed=17,
                         youngs_modulus_rise=0.155, mode_q=40.0, broadband_hz=0.1):
    """Detuning (Hz) of the cold cavity with the installed damper under a white tip force whose stuck response
    would have rms ``stuck_rms_hz`` (the exact simulator, :mod:`benchfit.simulate.forced`), plus white
    broadband detuning of rms ``broadband_hz``; and its truth (force density, slip fraction).

    The cold cavity: k1, k2 times (1 + rise), frequencies times sqrt(1 + rise); the viscous damping scaled so the
    stuck mode has quality factor ``mode_q`` (as the other synthetic records)."""
    from benchfit.simulate.forced import simulate_forced

    eps, p, xi1, xi2 = truth.eps, truth.p, truth.xi1, truth.xi2
    k1c = truth.k1_n_per_m * (1 + youngs_modulus_rise)
    f1c = truth.f0_hz() * math.sqrt(1 + youngs_modulus_rise)
    f_m = f1c * math.sqrt((1 + p) / (1 + eps))
    zeta_on = 1.0 / (2.0 * mode_q)
    zeta_bench = (xi1 + xi2 * math.sqrt(eps * p)) / math.sqrt((1 + eps) * (1 + p))
    k = zeta_on / zeta_bench
    gain = truth.s_hz_per_m / (k1c * (1 + p))  # Hz per newton, quasi-static, of the stuck mode
    s0 = stuck_rms_hz**2 / (gain**2 * math.pi * f_m / (4 * zeta_on))  # sigma^2 = S0 |G|^2 pi f_m / (4 zeta)
    rng = np.random.default_rng(seed)
    n = int(round(fs_hz * duration_s))
    force = rng.standard_normal(n) * math.sqrt(s0 * fs_hz / 2.0)
    pmu = truth.phi_d * truth.mu_n(installed_g)
    r = simulate_forced(eps, p, xi1 * k, xi2 * k, force / pmu, 2 * math.pi * f1c / fs_hz)
    det = truth.s_hz_per_m * pmu / k1c * (r.u - r.u.mean()) + broadband_hz * rng.standard_normal(n)
    return det, {"kind": "exact stick-slip under a white tip force", "s0_n2_per_hz": s0, "installed_weight_g":
                 installed_g, "stuck_rms_hz": stuck_rms_hz, "rms_hz": float(np.std(det)),
                 "slip_fraction": r.slip_fraction, "mode_hz": f_m, "mode_q": mode_q, "sample_rate_hz": fs_hz,
                 "duration_s": duration_s, "broadband_hz": broadband_hz}


def write_record(path, name, det, fs_hz, *, loaded_q=5.0e6, f_r_hz=106.0e6, k_v_per_rad=1.0):
    """A record's detuning as the LLRF detector's phase-error volts, one column, as the other records."""
    volts = k_v_per_rad * phase_error_rad(det, loaded_q, f_r_hz)
    with Path(path).open("w", encoding="utf-8") as fh:
        fh.write(f"# LLRF tuner-loop phase error, cavity {name}, {fs_hz:g} samples/s\n# phase_error_V\n")
        fh.write("\n".join(f"{v:.7g}" for v in volts) + "\n")
