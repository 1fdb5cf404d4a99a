"""Synthetic damper-on campaigns made by the exact simulator, shared by the fit tests.

The exact peak responses are computed once per test session; each seed only adds noise.
"""

import dataclasses
import functools

import numpy as np

from benchfit import model
from benchfit.fits.damper import DamperData, Prior, WeightCurve, damper_off_detuning
from benchfit.simulate import master_curve
from benchfit.synth import TrueParameters

TRUTH = TrueParameters()
DRIVES = np.geomspace(1e-3, 1.1, 30)
# the lightest weight is driven past its stability boundary (q3 at ~0.82 V), the others are not
DRIVES_LIGHT = np.concatenate([DRIVES, [1.4]])


def drives_for(weight_g, reach_large=True):
    return DRIVES_LIGHT if (reach_large and weight_g == min(TRUTH.weights_g)) else DRIVES


@functools.lru_cache(maxsize=4)
def exact_amplitudes(reach_large=True, top_v=None):
    out = {}
    for w in TRUTH.weights_g:
        v = drives_for(w, reach_large)
        if top_v is not None:
            v = v[v <= top_v]
        res = master_curve(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, TRUTH.q_of_drive(v, w), workers=2)
        assert all(r.converged for r in res)
        out[w] = (v, np.array([r.amplitude for r in res]), np.array([r.omega for r in res]))
    return out


def campaign(seed, rel=0.02, reach_large=True, top_v=None, common_mode=True):
    rng = np.random.default_rng(seed)
    amps = exact_amplitudes(reach_large, top_v)
    weights = []
    for w in TRUTH.weights_g:
        v, a, _ = amps[w]
        df = TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
        weights.append(WeightCurve(w, v, df, detuning_err_hz=rel * df))
    off_v = np.geomspace(1e-3, 1.0, 20)
    off = damper_off_detuning(off_v, TRUTH.gain_hz_per_v(), TRUTH.xi1) * (1 + rel * rng.standard_normal(off_v.size))
    om1 = model.stuck_resonance(TRUTH.eps, TRUTH.p)
    xi1_err = 0.01 * TRUTH.xi1
    return DamperData(
        off_drive_v=off_v, off_detuning_hz=off, off_detuning_err_hz=rel * off, weights=weights,
        xi1=Prior(TRUTH.xi1 + xi1_err * rng.standard_normal(), xi1_err, "damper-off sweep"),
        omega1=(Prior(om1 * (1 + 3e-4 * rng.standard_normal()), 3e-4 * om1, "common mode") if common_mode
                else None),
        omega1_config=Prior(om1 * 1.01, 0.01 * om1, "configured eps, p"),
        eps=Prior(TRUTH.eps, 0.1 * TRUTH.eps),
    )


# -- a campaign as labs record it: a repeat with a gain drift, glitches, a weight swept only at a fixed
#    frequency, frequency sweeps at one drive (issue: bench realism). Exact responses cached per session.
MESSY_GAIN = 1.03  # the 120 g repeat's chain gain relative to its first sweep
MESSY_FIXED_WEIGHT = 85.0  # swept only at the stuck common-mode frequency
MESSY_FREQ_WEIGHTS = (60.0, 120.0)


def _messy_omegas(q):
    from benchfit.simulate import peak_over_frequency

    pk = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, q)
    return np.linspace(pk.omega * 0.965, pk.omega * 1.035, 25)


@functools.lru_cache(maxsize=1)
def messy_exact():
    """Exact responses of every sweep of the messy campaign (noise-free), by name."""
    from benchfit.simulate import drive_sweep_at_frequency, frequency_sweep

    shape = (TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2)
    amps = exact_amplitudes(True, None)
    om1 = model.stuck_resonance(TRUTH.eps, TRUTH.p)
    out = {}
    v = DRIVES
    res = drive_sweep_at_frequency(*shape, TRUTH.q_of_drive(v, MESSY_FIXED_WEIGHT), om1, direction="up")
    assert all(r.converged for r in res)
    out["fixed"] = (v, np.array([r.amplitude for r in res]), om1)
    t = model.thresholds(*shape)
    for w in MESSY_FREQ_WEIGHTS:
        q = float(np.sqrt(t["q1"] * t["q3"]))  # the centre of the damping-effective range
        oms = _messy_omegas(q)
        rs = frequency_sweep(*shape, q, oms, direction="up")
        assert all(r.converged for r in rs)
        drive = q * TRUTH.d_w_hz(w) / TRUTH.gain_hz_per_v()
        out[f"freq_{w:g}"] = (drive, oms, np.array([r.amplitude for r in rs]))
    out["peak"] = amps
    return out


def messy_campaign(seed, rel=0.01, glitches=3, fixed_as_peak=False, loss="soft_l1"):
    """DamperData with all four at once; returns (data, truth dict of the injected gains and glitches)."""
    from benchfit.fits.damper import SweepInfo, join_sweeps

    rng = np.random.default_rng(seed)
    ex = messy_exact()
    f0 = TRUTH.f0_hz()
    curves = {w: [] for w in TRUTH.weights_g}
    gain_idx = 0
    glitch_rng = np.random.default_rng(seed + 500)
    glitched = []
    for w in TRUTH.weights_g:
        if w == MESSY_FIXED_WEIGHT:
            v, a, om = ex["fixed"]
            df = TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
            kind = "peak" if fixed_as_peak else "fixed"
            curves[w].append(WeightCurve(w, v, df, rel * df, freq_hz=np.full(v.size, om * f0), table=f"fixed_{w:g}g",
                                         sweeps=(SweepInfo(kind, f"fixed_{w:g}g"),), omega=np.full(v.size, om)))
            continue
        v, a, _ = ex["peak"][w]
        for r, gain in enumerate((1.0, MESSY_GAIN) if w == max(TRUTH.weights_g) else (1.0,)):
            df = gain * TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
            table = f"peak_{w:g}g_{r + 1}"
            if len(glitched) < glitches:
                i = int(glitch_rng.integers(4, v.size - 2))
                df[i] *= float(glitch_rng.choice([0.3, 3.0]))
                glitched.append((table, i))
            info = SweepInfo("peak", table, gain=None if r == 0 else gain_idx)
            gain_idx += r > 0
            curves[w].append(WeightCurve(w, v, df, rel * df, table=table, sweeps=(info,),
                                         lines=np.arange(v.size) + 2.0))
        if w in MESSY_FREQ_WEIGHTS:
            drive, oms, fa = ex[f"freq_{w:g}"]
            df = TRUTH.d_w_hz(w) * fa * (1 + rel * rng.standard_normal(fa.size))
            table = f"fsweep_{w:g}g"
            curves[w].append(WeightCurve(w, np.full(oms.size, drive), df, rel * df, freq_hz=oms * f0, table=table,
                                         sweeps=(SweepInfo("frequency", table, drive_v=drive),), omega=oms))
    base = campaign(seed, rel=rel)
    weights = [join_sweeps(curves[w]) for w in TRUTH.weights_g]
    data = DamperData(off_drive_v=base.off_drive_v, off_detuning_hz=base.off_detuning_hz,
                      off_detuning_err_hz=base.off_detuning_err_hz, weights=weights, xi1=base.xi1,
                      omega1=base.omega1, omega1_config=base.omega1_config, eps=base.eps, loss=loss,
                      chain_rel_noise=rel)
    return data, {"gains": [MESSY_GAIN], "glitches": glitched}


# -- an elastic (Jenkins) contact: the truth the rigid models cannot represent (issue: contact models)
@functools.lru_cache(maxsize=8)
def elastic_amplitudes(kappa):
    """Exact peak responses per weight with the contact kappa_contact = kappa (noise-free, cached)."""
    truth = dataclasses.replace(TRUTH, kappa_contact=kappa)
    out = {}
    for w in truth.weights_g:
        v = drives_for(w, True)
        res = master_curve(truth.eps, truth.p, truth.xi1, truth.xi2, truth.q_of_drive(v, w), workers=2,
                           kappa_contact=kappa)
        assert all(r.converged for r in res)
        out[w] = (v, np.array([r.amplitude for r in res]))
    return out


def elastic_campaign(kappa, seed, rel=0.02):
    """A campaign like :func:`campaign` whose damper has the elastic contact kappa; the common mode read on
    the bench is the elastic stuck mode."""
    return _elastic_data(kappa, seed, rel, elastic_amplitudes(kappa))


def _elastic_data(kappa, seed, rel, amplitudes):
    """The elastic campaign's DamperData from its noise-free peak responses ({weight: (drives, amplitudes)})."""
    from benchfit.model import elastic

    rng = np.random.default_rng(seed)
    weights = []
    for w, (v, a) in amplitudes.items():
        df = TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
        weights.append(WeightCurve(w, v, df, detuning_err_hz=rel * df))
    off_v = np.geomspace(1e-3, 1.0, 20)
    off = damper_off_detuning(off_v, TRUTH.gain_hz_per_v(), TRUTH.xi1) * (1 + rel * rng.standard_normal(off_v.size))
    om_c = elastic.stuck_common_mode(TRUTH.eps, TRUTH.p, kappa)
    xi1_err = 0.01 * TRUTH.xi1
    return DamperData(
        off_drive_v=off_v, off_detuning_hz=off, off_detuning_err_hz=rel * off, weights=weights,
        xi1=Prior(TRUTH.xi1 + xi1_err * rng.standard_normal(), xi1_err, "damper-off sweep"),
        omega1=Prior(om_c * (1 + 3e-4 * rng.standard_normal()), 3e-4 * om_c, "common mode"),
        omega1_config=Prior(om_c * 1.01, 0.01 * om_c, "configured eps, p"),
        eps=Prior(TRUTH.eps, 0.1 * TRUTH.eps),
    )


# -- frequency sweeps up and down at a partial-slip drive and at 0.94 q3 for two weights (issue 32): the drive
#    where the response is steep, and the direction that must not matter (the steady state is unique)
SWEEP_WEIGHTS = (85.0, 60.0)
SWEEP_Q_OF_Q3 = (None, 0.94)  # None: the centre of the damping-effective range


def sweep_drives():
    """[(q, omegas)] of the frequency sweeps: the partial-slip drive and 0.94 q3, across each drive's peak."""
    from benchfit.simulate import peak_over_frequency

    t = model.thresholds(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2)
    out = []
    for f in SWEEP_Q_OF_Q3:
        q = float(np.sqrt(t["q1"] * t["q3"])) if f is None else f * t["q3"]
        pk = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, q)
        out.append((q, np.linspace(pk.omega * 0.95, pk.omega * 1.04, 19)))
    return out


@functools.lru_cache(maxsize=1)
def sweep_exact():
    """The noise-free frequency sweeps: {(weight, q index, direction): (drive V, omegas, amplitudes)}."""
    from benchfit.simulate import frequency_sweep

    out = {}
    for j, (q, oms) in enumerate(sweep_drives()):
        for direction in ("up", "down"):
            rs = frequency_sweep(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, q, oms, direction=direction)
            assert all(r.converged for r in rs)
            for w in SWEEP_WEIGHTS:
                out[(w, j, direction)] = (q * TRUTH.d_w_hz(w) / TRUTH.gain_hz_per_v(), oms,
                                          np.array([r.amplitude for r in rs]))
    return out


def sweep_campaign(seed, rel=0.01):
    """DamperData: every weight's peak-tracked drive sweep and, for SWEEP_WEIGHTS, frequency sweeps up and down
    at each of sweep_drives(); returns (data, the noise-free truth of each frequency sweep by table name)."""
    from benchfit.fits.damper import SweepInfo, join_sweeps

    rng = np.random.default_rng(seed)
    base = campaign(seed, rel=rel)
    f0 = TRUTH.f0_hz()
    truth = {}
    weights = []
    for w, peak in zip(TRUTH.weights_g, base.weights, strict=True):
        curves = [dataclasses.replace(peak, table=f"peak_{w:g}g", sweeps=(SweepInfo("peak", f"peak_{w:g}g"),),
                                      lines=np.arange(np.asarray(peak.drive_v).size) + 2.0)]
        for (w2, j, direction), (drive, oms, a) in sweep_exact().items():
            if w2 != w:
                continue
            table = f"fsweep_{w:g}g_{j}_{direction}"
            df = TRUTH.d_w_hz(w) * a * (1 + rel * rng.standard_normal(a.size))
            curves.append(WeightCurve(w, np.full(oms.size, drive), df, rel * df, freq_hz=oms * f0, table=table,
                                      sweeps=(SweepInfo("frequency", table, direction=direction, drive_v=drive),),
                                      omega=oms, lines=np.arange(oms.size) + 2.0))
            truth[table] = (w, drive, oms, a)
        weights.append(join_sweeps(curves) if len(curves) > 1 else curves[0])
    return dataclasses.replace(base, weights=weights), truth


# -- the same elastic campaign made by an integrator that shares no code with benchfit's (tests/jenkins_reference.py:
#    fixed trapezoidal steps, the return mapping, settling swept upwards), for the coverage of kappa's interval
def _independent_peak(args):
    from tests.jenkins_reference import peak

    shape, kappa, q = args
    return peak(shape, kappa, q)[0]


@functools.lru_cache(maxsize=4)
def independent_amplitudes(kappa, workers=2):
    """Peak responses per weight with the contact kappa, from the independent integrator (noise-free). Kept in
    the suite's cache folder (BENCHFIT_CACHE_DIR, seeded from tests/data/exact_cache) under a name that holds the
    integrator's source and the drives, so that a changed integrator recomputes them."""
    import hashlib
    import os
    from concurrent.futures import ProcessPoolExecutor
    from pathlib import Path

    shape = (TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2)
    jobs = [(w, v) for w in TRUTH.weights_g for v in drives_for(w, True)]
    args = [(shape, float(kappa), float(TRUTH.q_of_drive(np.array([v]), w)[0])) for w, v in jobs]
    source = (Path(__file__).parent / "jenkins_reference.py").read_bytes()
    key = hashlib.sha256(source + repr(args).encode()).hexdigest()[:16]
    folder = os.environ.get("BENCHFIT_CACHE_DIR")
    path = Path(folder) / f"independent-{key}.npz" if folder else None
    if path is not None and path.is_file():
        amps = list(np.load(path)["amplitude"])
    else:
        if workers > 1:
            _independent_peak(args[0])  # compile once here, so that the workers load the cached kernel
            with ProcessPoolExecutor(workers) as pool:
                amps = list(pool.map(_independent_peak, args, chunksize=4))
        else:
            amps = [_independent_peak(a) for a in args]
        if path is not None:
            np.savez(path, amplitude=np.array(amps))
    out = {}
    for w in TRUTH.weights_g:
        v = drives_for(w, True)
        out[w] = (v, np.array([a for (ww, _), a in zip(jobs, amps, strict=True) if ww == w]))
    return out


def independent_elastic_campaign(kappa, seed, rel=0.02):
    """:func:`elastic_campaign` with its damper-on curves from the independent integrator (the same noise)."""
    return _elastic_data(kappa, seed, rel, independent_amplitudes(kappa))
