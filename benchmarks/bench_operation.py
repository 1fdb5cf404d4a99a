"""Benchmark: the operation what-if with and without the RF loop, and the loop's fast path against exact stepping.

Run: python benchmarks/bench_operation.py [--repeat N] [--json]

- ``loop_over_mechanics``: the example's operation stage with its rf: section, minus the same stage without it,
  over the stage without it (the mechanical Monte Carlo): what the RF loop adds, in units of the mechanics. Each
  repeat is a ``benchfit run --force`` in a fresh process with every CPU; the stage times come from the manifest.
- ``fast_over_exact``: one 60 s record of a stuck mode (3 Hz rms) at the example's operating loaded Q with the
  amplifier at 150 W (saturating at the peaks): the fast path (linear response plus exact stretches) against
  stepping the whole record exactly, in the same process.
- ``kernel_over_solve_ivp``: the exact stepper against scipy's ``solve_ivp`` (RK45, rtol 1e-8) integrating the
  open cavity's envelope equation over 2 s of the same detuning, in the same process, with their largest field
  difference.

Issue 27's figures (each a ``benchfit run --force`` in a fresh process with every CPU; the stage's wall time from
the manifest, after a first run that compiles the kernels and caches the fit):

- ``two_record_default_s``: a synthetic campaign (``benchfit synth --online-records 2``: one record of about 1 Hz rms,
  one strongly excited, 60 s at 1 kHz each) with five candidate weights and the default ``operation:`` section (the
  stated precision, scales 1, 3, 10, 30 and the safety factor, dims 1 and 2, the scales found by bisection).
- ``fixed_count_s``: the same campaign at the previous defaults (20 realisations per row, margins from the grid),
  timed on a share of its jobs (one candidate beside the installed weight) and scaled by the jobs' count.
- ``example_operation_s``: the example campaign's operation stage as configured.
- ``example_rerun_s``: the whole ``benchfit run --force`` of the unchanged example with every cache, the
  what-if's results read back (:mod:`benchfit.operation.memo`): the warm rerun. Every other figure here turns that
  cache off (``BENCHFIT_NO_CACHE=operation``), so that the stage is computed.
- ``string40_operation_s``: ``benchfit synth --online-records 40`` with the example's operation section
  (``--skip-string40`` leaves it out).
- ``variance_reduction``: in the two-record run, the median over the rows that slip a little (0 < slip fraction
  < 5 %) of the mean square's variance without the control variates over with them.
- ``twod_over_oned``: a 140 s record at 2 kHz of a damper slipping about a fifth of the time in 2D: the 2D solver's
  time over the 1D solver's on the same force, in the same process (median of ``--repeat``).
Prints medians; ``--json`` adds one JSON object, last.
"""

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _stage_seconds(cfg, tmp, memo=False, wall=False):
    """The operation stage's wall time of a ``benchfit run --force`` (``wall``: the whole command's). The what-if's
    own cache of results (operation/memo.py) is off unless ``memo``, so that the stage is computed, not read back;
    the exact-response cache and the compiled kernels are used."""
    env = dict(os.environ)
    if not memo:
        env["BENCHFIT_NO_CACHE"] = "operation"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "benchfit.cli", "run", str(cfg), "--force", "--quiet"], check=True,
                   capture_output=True, env=env)
    elapsed = time.perf_counter() - t0
    run = sorted((tmp / "runs" / cfg.stem).glob("run-*"))[-1]
    return elapsed if wall else json.loads((run / "manifest.json").read_text())["stages"]["operation"]["wall_s"]


def _campaign_ratio(repeat):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp / "example_106mhz")
        text = (ROOT / "bench_configs" / "example_106mhz.yaml").read_text().replace("../runs", "runs")
        with_loop = tmp / "with_loop.yaml"
        with_loop.write_text(text)
        head, sep, _ = text.partition("\nrf:")
        assert sep, "the example has an rf section"
        without = tmp / "without_loop.yaml"
        without.write_text(head + "\n")
        _stage_seconds(without, tmp)  # kernels compiled, exact responses cached
        _stage_seconds(with_loop, tmp)
        mech, full = [], []
        for _ in range(repeat):
            mech.append(_stage_seconds(without, tmp))
            full.append(_stage_seconds(with_loop, tmp))
    m, f = statistics.median(mech), statistics.median(full)
    return {"operation_without_loop_s": m, "operation_with_loop_s": f, "loop_over_mechanics": (f - m) / m}


def _record(seconds, fs=1000.0, rms=3.0, seed=1):
    from scipy import signal

    w0 = 2 * math.pi * 95.0
    b, a, _ = signal.cont2discrete(([w0**2], [1, 2 * 0.005 * w0, w0**2]), 1 / fs, method="bilinear")
    x = signal.lfilter(b.ravel(), a, np.random.default_rng(seed).standard_normal(int(seconds * fs)))
    return x / np.std(x) * rms


def _loop_figures(repeat):
    from scipy.integrate import solve_ivp

    from benchfit.rfloop import fastpath as fp
    from benchfit.rfloop import kernel
    from benchfit.rfloop.settings import LoopSettings, RFCavity, make_loop

    rfc = RFCavity(106e6, 1e6, 472.0, 1e12 / (7 * 472.0))
    s = LoopSettings(amplifier_max_w=150.0, kp=100.0, ki=1e4, loop_delay_s=2e-6, loop_sample_rate_hz=1e5,
                     lock_phase_deg=1.0, lock_amplitude_rel=0.01, hold_s=0.005, lorentz_hz_per_mv2=0.0,
                     loaded_q_range=(1.25e6, 2e7), loaded_q_points=5)
    det = _record(60.0)
    loop = make_loop(rfc, s, 5e6, 1000.0)
    fp.exact_response(det[:10], loop)  # compiled
    exact, fast = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        ex = fp.exact_response(det, loop)
        exact.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fa = fp.fast_response(det, loop)
        fast.append(time.perf_counter() - t0)
    p_ex = ex.summary(1.0, 0.01, 0.005)["forward_power_p999_w"]
    p_fa = fa.summary(1.0, 0.01, 0.005)["forward_power_p999_w"]
    # the open cavity (no feedback, u = 1) over 2 s: the kernel against solve_ivp on the same interpolated detuning
    short = det[:2000]
    open_loop = make_loop(rfc, LoopSettings(**{**s.__dict__, "kp": 0.0, "ki": 0.0, "loop_delay_s": 0.0}), 5e6, 1000.0)
    t_det = np.arange(short.size) / 1000.0

    def rhs(t, y):
        dw = 2 * math.pi * np.interp(t, t_det, short)
        v = y[0] + 1j * y[1]
        dv = -(open_loop.w_half - 1j * dw) * v + open_loop.w_half
        return [dv.real, dv.imag]

    kern, ivp = [], []
    for _ in range(repeat):
        out = np.zeros((short.size, kernel.N_OUT))
        t0 = time.perf_counter()
        kernel.run_loop(2 * math.pi * short, 0, short.size, open_loop.m, open_loop.dt, open_loop.w_half, 0.0, 0.0,
                        0, math.inf, 0.0, np.array([1.0 + 0j, 0j]), np.full(1, 1.0 + 0j), 0, out)
        kern.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sol = solve_ivp(rhs, (0.0, t_det[-1]), [1.0, 0.0], t_eval=t_det, rtol=1e-8, atol=1e-10, max_step=1e-3)
        ivp.append(time.perf_counter() - t0)
    v_k = (1 + out[:, kernel.AMPLITUDE]) * np.exp(1j * out[:, kernel.PHASE])
    v_i = sol.y[0] + 1j * sol.y[1]
    return {"exact_60s_s": statistics.median(exact), "fast_60s_s": statistics.median(fast),
            "fast_over_exact": statistics.median(fast) / statistics.median(exact),
            "p999_fast_vs_exact_rel": abs(p_fa - p_ex) / p_ex,
            "kernel_2s_s": statistics.median(kern), "solve_ivp_2s_s": statistics.median(ivp),
            "kernel_over_solve_ivp": statistics.median(kern) / statistics.median(ivp),
            "kernel_vs_solve_ivp_max_field_diff": float(np.max(np.abs(v_k - v_i)))}


def _synth(tmp, name, records, seed=5):
    cfg = tmp / f"{name}.yaml"
    subprocess.run([sys.executable, "-m", "benchfit.cli", "synth", "--out", str(tmp / f"{name}_data"), "--config",
                    str(cfg), "--online-records", str(records), "--seed", str(seed)], check=True, capture_output=True)
    return cfg


def _with_operation(cfg, name, operation, weights):
    """A copy of the synthetic campaign with its operation section replaced (and no rf section)."""
    text = cfg.read_text()
    head, sep, _ = text.partition("\noperation:")  # benchfit synth --online-records puts it last
    assert sep, "the synthetic campaign has an operation section"
    out = cfg.with_name(f"{name}.yaml")
    head = head.replace("candidates_g: [45, 60, 85, 120]", f"candidates_g: {list(weights)}")
    out.write_text(head + "\noperation:\n" + operation)
    return out


def _issue27(repeat, string40):
    import pandas as pd

    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = _synth(tmp, "two", 2)
        weights = [45, 60, 85, 120, 150]
        default = _with_operation(base, "two_default", "  seed: 1\n", weights)
        _stage_seconds(default, tmp)  # compiled, the fit cached
        figures["two_record_default_s"] = statistics.median(_stage_seconds(default, tmp) for _ in range(repeat))
        run = sorted((tmp / "runs" / "two_default").glob("run-*"))[-1]
        rows = pd.read_csv(run / "operation.csv")
        little = rows[(rows.slip_fraction > 0) & (rows.slip_fraction < 0.05)].variance_reduction
        figures["variance_reduction"] = float(little.median()) if little.size else None
        figures["variance_reduction_rows"] = int(little.size)
        share = _with_operation(base, "two_fixed", "  seed: 1\n  realisations: 20\n  find_scales: false\n"
                                "  weights_g: [60]\n", weights)
        t = statistics.median(_stage_seconds(share, tmp) for _ in range(repeat))
        # the share runs 60 g and the installed 120 g of the six weights (five candidates and the installed one)
        figures["fixed_count_s"] = t * len(set(weights) | {120}) / 2
        figures["default_over_fixed"] = figures["two_record_default_s"] / figures["fixed_count_s"]
        ex = tmp / "example_106mhz.yaml"
        shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp / "example_106mhz")
        ex.write_text((ROOT / "bench_configs" / "example_106mhz.yaml").read_text().replace("../runs", "runs"))
        _stage_seconds(ex, tmp)
        figures["example_operation_s"] = statistics.median(_stage_seconds(ex, tmp) for _ in range(repeat))
        # the warm rerun (issue 27): benchfit run --force on the unchanged example, every cache used (the what-if's
        # results read back), the whole command's wall time
        _stage_seconds(ex, tmp, memo=True)
        figures["example_rerun_s"] = statistics.median(_stage_seconds(ex, tmp, memo=True, wall=True)
                                                       for _ in range(repeat))
        if string40:
            s40 = _synth(tmp, "string40", 40)
            figures["string40_operation_s"] = _stage_seconds(s40, tmp)
    figures["twod_over_oned"] = _twod_over_oned(repeat)
    return figures


def _twod_over_oned(repeat):
    from benchfit.operation.montecarlo import RTOL_2D
    from benchfit.simulate.forced import simulate_forced
    from benchfit.simulate.forced2d import simulate_forced_2d

    eps, p, xi1, xi2 = 0.073, 0.34, 0.0013, 0.006
    fs, dt = 2000.0, 2 * math.pi * 73.0 / 2000.0
    f = np.random.default_rng(1).standard_normal((int(140 * fs), 2)) * 0.9  # slips about a fifth of the time in 2D
    simulate_forced(eps, p, xi1, xi2, f[:100, 0], dt)
    simulate_forced_2d(eps, p, xi1, xi2, f[:100], dt, rtol=RTOL_2D)
    one, two = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r1 = simulate_forced(eps, p, xi1, xi2, f[:, 0], dt)
        one.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        r2 = simulate_forced_2d(eps, p, xi1, xi2, f, dt, rtol=RTOL_2D)
        two.append(time.perf_counter() - t0)
    print(f"140 s at 2 kHz: 1D {statistics.median(one):.3f} s (slips {r1.slip_fraction:.1%}), 2D "
          f"{statistics.median(two):.3f} s (slips {r2.slip_fraction:.1%})")
    return statistics.median(two) / statistics.median(one)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="also print one JSON object with the figures, last")
    ap.add_argument("--skip-string40", action="store_true", help="leave the 40-record campaign out")
    ap.add_argument("--only-issue27", action="store_true", help="only issue 27's figures (not the RF loop's)")
    args = ap.parse_args()
    figures = {}
    if not args.only_issue27:
        figures.update(_loop_figures(args.repeat))
        figures.update(_campaign_ratio(args.repeat))
    figures.update(_issue27(args.repeat, not args.skip_string40))
    print(f"two records, five weights, the default precision: operation stage {figures['two_record_default_s']:.1f} s;"
          f" the previous defaults (20 realisations, margins from the grid) {figures['fixed_count_s']:.1f} s "
          f"(from a share of the jobs): ratio {figures['default_over_fixed']:.2f}")
    print(f"variance reduction of the mean square by the control variates, rows slipping a little: "
          f"{figures['variance_reduction']} (median of {figures['variance_reduction_rows']} rows)")
    print(f"example operation stage {figures['example_operation_s']:.1f} s"
          + (f"; 40 records {figures['string40_operation_s']:.0f} s" if "string40_operation_s" in figures else ""))
    print(f"the example's warm benchfit run --force, the what-if read back from its cache: "
          f"{figures['example_rerun_s']:.1f} s (the whole command)")
    print(f"2D over 1D, the same record: {figures['twod_over_oned']:.2f}")
    if args.only_issue27:
        if args.json:
            print(json.dumps(figures))
        return
    print(f"example operation stage: {figures['operation_without_loop_s']:.1f} s without the RF loop, "
          f"{figures['operation_with_loop_s']:.1f} s with it: the loop adds {figures['loop_over_mechanics']:.2f} x "
          "the mechanical Monte Carlo (medians)")
    print(f"60 s record, saturating at the peaks: fast path {figures['fast_60s_s']:.3f} s, exact stepping "
          f"{figures['exact_60s_s']:.3f} s (ratio {figures['fast_over_exact']:.3f}); 99.9 % forward power agrees "
          f"within {figures['p999_fast_vs_exact_rel']:.1e}")
    print(f"open cavity, 2 s: exact stepper {figures['kernel_2s_s']:.4f} s, solve_ivp RK45 "
          f"{figures['solve_ivp_2s_s']:.3f} s (ratio {figures['kernel_over_solve_ivp']:.3f}); largest field difference "
          f"{figures['kernel_vs_solve_ivp_max_field_diff']:.1e}")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
