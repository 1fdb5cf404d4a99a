"""Benchmark: the exact fit's tabulated frequency sweeps, refined in drive against 17 fixed levels (issue 32).

Run: python benchmarks/bench_sweeps.py [--repeat N] [--json]
For the light tube of issue 32 at a partial-slip drive and at 0.9 and 0.94 q3: the time to tabulate a sweep of 30
frequencies from a start drive 7 % off the truth, and the largest error of the table read at the true drive
against the simulator solved there directly, for the refined table (the fit's) and for the 17 fixed levels
(the baseline, the same code with refinement off), both in this process. Medians over --repeat runs; the disk
cache is off.
"""

import argparse
import json
import os
import statistics
import sys
import time

os.environ["BENCHFIT_NO_CACHE"] = "1"

import numpy as np  # noqa: E402

from benchfit.fits import exact_sweeps  # noqa: E402
from benchfit.model import instability_drive  # noqa: E402
from benchfit.simulate import frequency_sweep, peak_over_frequency  # noqa: E402

SHAPE = (0.068, 0.37, 0.0012195, 0.0065)


def _case(q_of_q3):
    q = q_of_q3 * instability_drive(*SHAPE)
    pk = peak_over_frequency(*SHAPE, q)
    oms = np.linspace(pk.omega * 0.95, pk.omega * 1.04, 30)
    direct = np.array([r.amplitude for r in frequency_sweep(*SHAPE, q, oms, direction="up")])
    return q, oms, direct


def _table(q, oms, refined):
    passes = exact_sweeps.MAX_PASSES
    exact_sweeps.MAX_PASSES = passes if refined else 0
    try:
        return exact_sweeps.frequency_sweep_table(SHAPE, q * 1.07, oms, "up", "bench")
    finally:
        exact_sweeps.MAX_PASSES = passes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = {}
    for f in (0.119, 0.9, 0.94):
        q, oms, direct = _case(f)
        row = {}
        for refined in (False, True):
            times, tab = [], None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                tab = _table(q, oms, refined)
                times.append(time.perf_counter() - t0)
            err = float(np.max(np.abs(tab(np.array([q])) / direct - 1)))
            row["refined" if refined else "fixed17"] = {"seconds": statistics.median(times),
                                                        "levels": int(tab.log_q.size), "max_error": err}
        row["time_ratio"] = row["refined"]["seconds"] / row["fixed17"]["seconds"]
        out[f"q_{f:g}_q3"] = row
        if not args.json:
            fx, rf = row["fixed17"], row["refined"]
            print(f"q = {f:g} q3: 17 fixed levels {fx['seconds']:.3f} s, max error {fx['max_error']:.3%}; refined "
                  f"({rf['levels']} levels) {rf['seconds']:.3f} s, max error {rf['max_error']:.3%}; "
                  f"time ratio {row['time_ratio']:.1f}")
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
