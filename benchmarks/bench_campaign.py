"""Benchmark: the whole example campaign, cold start, in a fresh process per repeat.

Run: python benchmarks/bench_campaign.py [--repeat N]
Each repeat runs `benchfit run --force` on a copy of the example in a fresh interpreter
(imports included), one worker process, and reads the stage timings from the manifest.
Prints medians; the baseline for the ratio is the bare interpreter start plus imports of
numpy, scipy, pandas, lmfit and matplotlib in the same kind of fresh process.
"""

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    walls, stages = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp / "example_106mhz")
        cfg = tmp / "example.yaml"
        cfg.write_text((ROOT / "bench_configs" / "example_106mhz.yaml").read_text().replace("../runs", "runs"))
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "benchfit.cli", "run", str(cfg), "--force", "--quiet",
                            "--workers", "1"], check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
            run = sorted((tmp / "runs" / "example").glob("run-*"))[-1]
            for k, v in json.loads((run / "manifest.json").read_text())["stages"].items():
                stages.setdefault(k, []).append(v["wall_s"])
        base = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import numpy, scipy.optimize, pandas, lmfit, matplotlib.figure"],
                           check=True)
            base.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    print(f"example campaign, cold start, one worker: {wall:.2f} s wall (median of {args.repeat})")
    for k, v in stages.items():
        print(f"  stage {k:<9s} {statistics.median(v):.2f} s")
    b = statistics.median(base)
    print(f"  baseline (interpreter + imports only): {b:.2f} s; campaign / baseline = {wall / b:.1f}x")


if __name__ == "__main__":
    main()
