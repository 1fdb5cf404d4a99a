"""Benchmark: the excursion tail fit against a long run of benchfit's exact solver, below the reach of the records
it is given.

Run: python benchmarks/bench_excursions.py [--scale 1.3] [--batches 25] [--json]

The 60 g damper of ``tests/test_operation_mc.py``'s cavity under its white force at ``--scale`` (1.3: slipping
about 1.7 % of the time, 1D), ``--batches`` batches of 96 realisations of 60 s (seeds 1 .. batches; 25 batches
are 40 hours). At each level of a grid in Hz, the long run counts the envelope's passages
(``operation.excursions``): that is the truth where it counted at least 30. The tail fit
(``excursion_rate(..., gaussian=False)``) of groups of k realisations (2: a scale search's evaluation; 8: a row's
first batch; 48: the most a row pools) is compared with it: per level and k, how far below the group's reach the
truth lies, the median estimate over the truth, and how often the estimate's 95 % interval holds the truth.
Prints a table; ``--json`` adds one JSON object, last.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_operation_mc import _mu_n, cold_system  # noqa: E402

from benchfit.operation import excursions as ex  # noqa: E402
from benchfit.operation.montecarlo import mode_frequency_hz, predict_weight  # noqa: E402

FS, SECONDS, BATCH = 2000.0, 60.0, 96
GROUPS = (2, 8, 48)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.3)
    ap.add_argument("--batches", type=int, default=25)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cold = cold_system()
    f_mode = mode_frequency_hz(cold)
    band = (ex.BAND[0] * f_mode, ex.BAND[1] * f_mode)
    t0 = time.perf_counter()
    levels = None
    counts = None
    estimates = {k: None for k in GROUPS}  # k -> list per level of [(rate, lo, hi)]
    slips = []
    for b in range(args.batches):
        pr = predict_weight(cold, 60, _mu_n(60), 5.6e-7, FS, SECONDS, half_bandwidths_hz={0.1: 9.1},
                            scale=args.scale, realisations=BATCH, seed=1 + b, keep_detunings=BATCH)
        slips.append(pr.slip_fraction)
        env = [ex.envelope(x, FS, band) for x in pr.detunings]
        if levels is None:  # from the first batch: its 99.99 % quantile up to its largest passage
            pooled = np.concatenate(env)
            levels = np.linspace(float(np.quantile(pooled, 0.9999)), float(pooled.max()) * 1.05, 8)
            counts = np.zeros(levels.size, int)
            estimates = {k: [[] for _ in levels] for k in GROUPS}
        counts += [sum(ex.upcrossings(e, lv).size for e in env) for lv in levels]
        for k in GROUPS:
            for j in range(0, BATCH, k):
                got = ex.excursion_rates(pr.detunings[j:j + k], FS, dict(enumerate(levels)), f_mode, gaussian=False,
                                         seed=b * BATCH + j)
                for i in range(levels.size):
                    g = got[i]
                    estimates[k][i].append((g["rate"], g["lo"], g["hi"], g["method"]))
    hours = args.batches * BATCH * SECONDS / 3600.0
    print(f"scale {args.scale}: slips {statistics.mean(slips):.2%} of the time, {hours:.0f} h simulated in "
          f"{time.perf_counter() - t0:.0f} s")
    rows = []
    for i, lv in enumerate(levels):
        if counts[i] < 30:
            continue
        truth = counts[i] / hours
        line = {"level_hz": float(lv), "events": int(counts[i]), "truth_per_hour": truth}
        parts = []
        for k in GROUPS:
            est = [e for e in estimates[k][i] if e[3].startswith("tail")]
            reach = 3.689 / (k * SECONDS / 3600.0)  # Garwood's upper bound with nothing seen, per hour
            if not est:
                continue
            ratio = statistics.median(e[0] / truth for e in est)
            covered = sum(e[1] <= truth <= e[2] for e in est) / len(est)
            line[f"k{k}"] = {"below_reach": reach / truth, "median_over_truth": ratio, "covered": covered,
                             "estimates": len(est)}
            parts.append(f"k={k}: {reach / truth:5.0f}x below reach, median {ratio:5.2f}, covered {covered:4.0%}")
        rows.append(line)
        print(f"{lv:6.2f} Hz, {counts[i]:4d} events ({truth:.3g}/h) | " + " | ".join(parts))
    if args.json:
        print(json.dumps({"scale": args.scale, "hours": hours, "slip_fraction": statistics.mean(slips),
                          "levels": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
