"""Benchmark: exact stick-slip steady states vs scipy solve_ivp with tanh friction.

Run: python benchmarks/bench_simulate.py [--repeat N] [--quick]
Prints medians (shared, noisy machines: medians and ratios, not single timings) and the
ratio against the baseline measured in the same process at matched accuracy (1e-3 in
amplitude). One CPU core: the master curve runs with workers=1.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchfit import model
from benchfit.simulate import master_curve, simulate_tanh, steady_state

PAPER = {"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}
OM1 = model.stuck_resonance(PAPER["eps"], PAPER["p"])


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def baseline_periods_for(q, omega, target, rel=1e-3):
    """Fewest periods (doubling) for the tanh baseline to land within rel of the exact amplitude."""
    n = 25
    while n <= 6400:
        run = simulate_tanh(**PAPER, q=q, omega=omega, n_periods=n)
        if abs(run.amplitude - target) <= rel * target:
            return n
        n *= 2
    return n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="fewer repeats, for a smoke run")
    ap.add_argument("--json", action="store_true", help="also print one JSON object with the figures, last")
    args = ap.parse_args()
    rep = 3 if args.quick else args.repeat

    q, om = 0.15, OM1
    t_exact, res = median_time(lambda: steady_state(**PAPER, q=q, omega=om, tol=1e-10), rep)
    ref = steady_state(**PAPER, q=q, omega=om, tol=1e-13).amplitude
    print(f"steady point q={q}, Omega=Omega1: exact {t_exact * 1e3:.2f} ms (median of {rep}), "
          f"amplitude {res.amplitude:.8f}, rel. error {abs(res.amplitude - ref) / ref:.1e}")
    n_base = baseline_periods_for(q, om, ref)
    t_base, run = median_time(lambda: simulate_tanh(**PAPER, q=q, omega=om, n_periods=n_base),
                              max(1, rep // 2))
    print(f"  baseline solve_ivp LSODA + tanh, {n_base} periods to reach 1e-3: {t_base * 1e3:.1f} ms, "
          f"amplitude {run.amplitude:.6f}")
    print(f"  ratio baseline/exact: {t_base / t_exact:.0f}x")

    qs = np.geomspace(1e-3, 2.0, 40)
    t_curve, curve = median_time(lambda: master_curve(**PAPER, qs=qs, workers=1), 1 if args.quick else 3)
    pts = sum(r.n_points for r in curve)
    ok = sum(r.converged for r in curve)
    print(f"master curve, 40 levels 1e-3..2, peak over frequency to 1e-3: {t_curve:.2f} s on one core "
          f"({pts} steady states, {ok}/40 converged)")
    # the baseline would track the peak with the same number of steady states, each needing
    # the settling run measured above at its level; timed here on the per-level mean
    per_point_base = t_base
    print(f"  baseline estimate (same {pts} steady states at {per_point_base * 1e3:.0f} ms each): "
          f"{pts * per_point_base:.0f} s; ratio {pts * per_point_base / t_curve:.0f}x")
    t_track, tracked = median_time(lambda: master_curve(**PAPER, qs=qs, method="track"), 1 if args.quick else 3)
    pts_t = sum(r.n_points for r in tracked)
    dev = [t.amplitude / s_.amplitude - 1 for t, s_ in zip(tracked, curve, strict=True)]
    n_tracked = sum(r.message.startswith("tracked") for r in tracked)
    print(f"  peak tracking (method='track'): {t_track:.3f} s, {pts_t / len(qs):.1f} steady states per level "
          f"({n_tracked}/40 levels tracked, the rest searched or closed form); against the search: "
          f"{min(dev):+.1e} .. {max(dev):+.1e} (positive: the tracker found a higher maximum); "
          f"speed-up {t_curve / t_track:.1f}x (issue 13's targets: 80 ms, 5 a level, within 1e-4)")
    # the full-shape exact fit of the example campaign (one core, cold), as benchmarks/bench_fit.py times it
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_fit import time_example

    fit = time_example(1)
    print(f"  full-shape exact fit of the example (one core, cold): {fit['full_fit_s']:.2f} s "
          f"(held-shape fit {fit['held_fit_s']:.2f} s; target 10 s)")
    if args.json:
        import json

        print(json.dumps({"full_fit_s": fit["full_fit_s"], "held_fit_s": fit["held_fit_s"],
                          "steady_point_ms": t_exact * 1e3, "baseline_point_ms": t_base * 1e3,
                          "ratio_baseline_over_exact": t_base / t_exact, "master_curve_s": t_curve,
                          "solves_per_level": pts / len(qs), "master_curve_converged": ok, "levels": len(qs),
                          "master_curve_tracked_s": t_track, "solves_per_level_tracked": pts_t / len(qs),
                          "tracked_minus_search_rel": [min(dev), max(dev)],
                          "repeats": rep}))


if __name__ == "__main__":
    main()
