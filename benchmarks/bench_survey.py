"""Benchmark: a 40-cavity microphonics survey (140 s records at 1 kHz would be the paper's; this uses
the synthetic survey's 40 s records) analysed and drawn, in one process on one core.

Run: python benchmarks/bench_survey.py [--repeat N] [--records 40]
Prints the median wall time of `benchfit microphonics ... --grid` (analysis, survey table, grid pages and
a spectrogram page per cavity) against the issue's budget of 30 s, and the analysis alone (no figures);
the baseline measured in the same process is scipy.signal.welch over the same records, the cheapest
thing any microphonics tool does with them.
"""

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import signal

BUDGET_S = 30.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--records", type=int, default=40)
    args = ap.parse_args()
    from benchfit.cli import main as cli
    from benchfit.synth.online import make_survey

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        files, doc = make_survey(tmp / "survey", args.records, seed=11)
        paths = [str(p) for p in sorted(files.values())]
        common = ["--sample-rate", "1000", "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6",
                  "--mode-hz", str(doc["mode_hz"]), "--quiet"]
        full, analysis, base = [], [], []
        for k in range(args.repeat):
            with contextlib.redirect_stdout(io.StringIO()):  # the survey table and JSON are not the benchmark's
                t0 = time.perf_counter()
                assert cli(["microphonics", *paths, *common, "--grid", "--out", str(tmp / f"out{k}")]) == 0
                full.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                assert cli(["microphonics", *paths, *common, "--json"]) == 0
                analysis.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for p in files.values():
                x = np.load(p) if p.suffix == ".npy" else None
                if x is not None:
                    signal.welch(x, fs=1000.0, nperseg=8192)
            base.append(time.perf_counter() - t0)
    f, a, b = statistics.median(full), statistics.median(analysis), statistics.median(base)
    print(f"survey of {args.records} records, 40 s at 1 kHz each (median of {args.repeat}):", file=sys.stderr)
    print(f"  with grid, spectrogram pages and survey.html: {f:.2f} s  (budget {BUDGET_S:g} s: "
          f"{'met' if f <= BUDGET_S else 'NOT met'}, {f / BUDGET_S:.2f} of it)", file=sys.stderr)
    print(f"  analysis only (Eq. 24, Gaussian fit, spectrum, gaussianity): {a:.2f} s", file=sys.stderr)
    print(f"  baseline, scipy.signal.welch alone over the .npy records: {b:.3f} s; analysis/baseline "
          f"{a / b:.0f}x", file=sys.stderr)


if __name__ == "__main__":
    main()
