"""Benchmark: stick-slip under a sampled random force, 1D (exact) and 2D (vector Coulomb), vs scipy solve_ivp.

Run: python benchmarks/bench_forced.py [--repeat N] [--json]
The record of the operation issue: 140 s at 2 kHz (280 000 samples), the mode at 82 Hz, a force
that makes the damper slip now and then. The exact solver (simulate/forced.py, compiled) runs the
whole record; the baseline (solve_ivp LSODA with tanh friction, v_reg 1e-3, the same piecewise-
linear force) runs its first 2 s and is scaled to the record's length (it costs in proportion to
the record). One core; medians; the ratio is measured in this process. The two are compared on
the first 2 s (rms difference of u relative to its rms: the regularisation's error).

2D (simulate/forced2d.py): two independent force components of the same level, the same record; the
baseline is solve_ivp LSODA with the regularised vector friction w/sqrt(|w|^2 + v_reg^2) on its first 2 s.
Targets of the operation issue: 1D <= 0.1 s, 2D <= 1 s.
"""

import argparse
import json
import math
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from benchfit.simulate.forced import simulate_forced
from benchfit.simulate.forced2d import simulate_forced_2d

PAPER = {"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}
SAMPLES, RATE, MODE_HZ = 280_000, 2000.0, 82.0


def baseline(force, dt, v_reg=1e-3):
    eps, p, xi1, xi2 = PAPER.values()
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    t_s = dt * np.arange(force.size)

    def rhs(t, z):
        u, v, y, w = z
        fx = np.interp(t, t_s, force)
        f = math.tanh((v - w) / v_reg)
        return (v, fx - 2 * xi1 * v - u - f, w, (f - c2 * w - p * y) / eps)

    sol = solve_ivp(rhs, (0.0, t_s[-1]), [0.0, 0.0, 0.0, 0.0], method="LSODA", rtol=1e-8, atol=1e-10, t_eval=t_s,
                    max_step=dt)
    return sol.y[0]


def baseline_2d(force, dt, v_reg=1e-3):
    eps, p, xi1, xi2 = PAPER.values()
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    t_s = dt * np.arange(force.shape[0])

    def rhs(t, z):
        r1, r2, w1, w2 = z[0:2], z[2:4], z[4:6], z[6:8]
        fx = np.array([np.interp(t, t_s, force[:, 0]), np.interp(t, t_s, force[:, 1])])
        rel = w1 - w2
        f = rel / math.sqrt(rel @ rel + v_reg**2)
        return np.concatenate([w1, w2, fx - 2 * xi1 * w1 - r1 - f, (f - c2 * w2 - p * r2) / eps])

    sol = solve_ivp(rhs, (0.0, t_s[-1]), np.zeros(8), method="LSODA", rtol=1e-8, atol=1e-10, t_eval=t_s,
                    max_step=dt)
    return sol.y[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    dt = 2 * math.pi * MODE_HZ / RATE  # nondimensional time step (1/omega_1)
    force = 0.6 * rng.standard_normal(SAMPLES)
    simulate_forced(*PAPER.values(), force[:100], dt)  # compile (or load the cached kernel)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        r = simulate_forced(*PAPER.values(), force, dt)
        times.append(time.perf_counter() - t0)
    t_exact = statistics.median(times)
    n_base = int(2.0 * RATE)
    t0 = time.perf_counter()
    u_base = baseline(force[:n_base], dt)
    t_base = (time.perf_counter() - t0) * SAMPLES / n_base
    diff = float(np.sqrt(np.mean((u_base - r.u[:n_base]) ** 2)) / np.sqrt(np.mean(r.u[:n_base] ** 2)))
    print(f"sampled random force, 1D: {SAMPLES} samples ({SAMPLES / RATE:.0f} s at {RATE:g} Hz), exact "
          f"{t_exact:.3f} s (median of {args.repeat}); {r.n_events} stick-slip events, slipping "
          f"{100 * r.slip_fraction:.1f} % of the time")
    print(f"  baseline solve_ivp LSODA + tanh (2 s run, scaled to the record): {t_base:.1f} s; "
          f"ratio {t_base / t_exact:.0f}x; their difference on those 2 s: {100 * diff:.2g} % of the rms")
    force2 = 0.6 * rng.standard_normal((SAMPLES, 2))
    simulate_forced_2d(*PAPER.values(), force2[:100], dt)
    times2 = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        r2 = simulate_forced_2d(*PAPER.values(), force2, dt)
        times2.append(time.perf_counter() - t0)
    t_2d = statistics.median(times2)
    t0 = time.perf_counter()
    u_base2 = baseline_2d(force2[:n_base], dt)
    t_base2 = (time.perf_counter() - t0) * SAMPLES / n_base
    diff2 = float(np.sqrt(np.mean((u_base2 - r2.u[:n_base]) ** 2)) / np.sqrt(np.mean(r2.u[:n_base] ** 2)))
    print(f"sampled random force, 2D: {t_2d:.3f} s (median of {args.repeat}; target 1 s); {r2.n_events} events, "
          f"slipping {100 * r2.slip_fraction:.1f} % of the time, {r2.n_steps} Runge-Kutta steps in slip "
          f"({r2.n_slaved} on the slow manifold, {r2.n_rejected} refused)")
    print(f"  baseline solve_ivp LSODA + regularised vector friction (2 s, scaled): {t_base2:.1f} s; ratio "
          f"{t_base2 / t_2d:.0f}x; their difference on those 2 s: {100 * diff2:.2g} % of the rms")
    if args.json:
        print(json.dumps({"forced_1d_s": t_exact, "baseline_forced_1d_s": t_base, "ratio": t_base / t_exact,
                          "samples": SAMPLES, "events": r.n_events, "slip_fraction": r.slip_fraction,
                          "baseline_rel_rms_difference": diff, "forced_2d_s": t_2d,
                          "baseline_forced_2d_s": t_base2, "ratio_2d": t_base2 / t_2d, "events_2d": r2.n_events,
                          "slip_fraction_2d": r2.slip_fraction, "baseline_2d_rel_rms_difference": diff2}))


if __name__ == "__main__":
    main()
