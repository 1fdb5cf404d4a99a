"""Benchmark: the whole example campaign, cold start, in a fresh process per repeat.

Run: python benchmarks/bench_campaign.py [--repeat N] [--json]
Each repeat runs `benchfit run --force` on a copy of the example in a fresh interpreter
(imports included), one worker process, and reads the stage timings from the manifest.
"Cold" runs bypass the exact-response cache (BENCHFIT_NO_CACHE=1); "warm" runs read it but compute the operation
what-if (BENCHFIT_NO_CACHE=operation); "rerun" runs read every cache, the what-if's results too, as a rerun of an
unchanged campaign does (one worker, and with every CPU). "First run" also compiles the simulator kernel into an
empty numba cache (NUMBA_CACHE_DIR), as the first run after installation does (one worker, and again with every
CPU, as the README's command runs, where the kernels after the first are compiled ahead in a second process). Prints
medians; the baseline for the ratio is the bare interpreter start plus imports of numpy, scipy, pandas, lmfit and
matplotlib in the same kind of fresh process. ``--json`` adds one JSON object.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cfg, tmp, env_extra, workers=1):
    env = {**os.environ, **env_extra}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "benchfit.cli", "run", str(cfg), "--force", "--quiet"]
                   + (["--workers", str(workers)] if workers else []), check=True, capture_output=True, env=env)
    wall = time.perf_counter() - t0
    run = sorted((tmp / "runs" / "example").glob("run-*"))[-1]
    return wall, {k: v["wall_s"] for k, v in json.loads((run / "manifest.json").read_text())["stages"].items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="also print one JSON object with the figures, last")
    args = ap.parse_args()
    walls, stages, warm = [], {}, []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp / "example_106mhz")
        cfg = tmp / "example.yaml"
        cfg.write_text((ROOT / "bench_configs" / "example_106mhz.yaml").read_text().replace("../runs", "runs"))
        cache = {"BENCHFIT_CACHE_DIR": str(tmp / "cache")}
        first, _ = _run(cfg, tmp, {**cache, "NUMBA_CACHE_DIR": str(tmp / "numba"), "BENCHFIT_NO_CACHE": "1"})
        # the README's command: every CPU, the kernels after the first compiled ahead in a second process
        first_all, _ = _run(cfg, tmp, {**cache, "NUMBA_CACHE_DIR": str(tmp / "numba-all"), "BENCHFIT_NO_CACHE": "1"},
                            workers=None)
        for _ in range(args.repeat):
            wall, st = _run(cfg, tmp, {**cache, "BENCHFIT_NO_CACHE": "1"})
            walls.append(wall)
            for k, v in st.items():
                stages.setdefault(k, []).append(v)
        warm_env = {**cache, "BENCHFIT_NO_CACHE": "operation"}
        _run(cfg, tmp, warm_env)  # fills the exact-response cache
        for _ in range(args.repeat):
            warm.append(_run(cfg, tmp, warm_env)[0])
        _run(cfg, tmp, cache)  # fills the what-if's
        rerun = [_run(cfg, tmp, cache)[0] for _ in range(args.repeat)]
        rerun_all = [_run(cfg, tmp, cache, workers=None)[0] for _ in range(args.repeat)]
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
    print(f"  rerun with the exact-response cache (the what-if computed): {statistics.median(warm):.2f} s wall")
    print(f"  rerun of the unchanged campaign, every cache (the what-if read back): {statistics.median(rerun):.2f} s "
          f"wall; with every CPU: {statistics.median(rerun_all):.2f} s")
    print(f"  first run after installation (kernels compiled, no caches): {first:.2f} s wall; with every CPU "
          f"({os.cpu_count()}, kernels compiled ahead in a second process): {first_all:.2f} s")
    b = statistics.median(base)
    print(f"  baseline (interpreter + imports only): {b:.2f} s; campaign / baseline = {wall / b:.1f}x")
    # the full-shape exact fit of the example alone (rigid contact, one core, cold): benchmarks/bench_fit.py
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_fit import time_example

    fit = time_example(args.repeat)
    print(f"  full-shape exact fit (rigid contact, one core, cold): {fit['full_fit_s']:.2f} s "
          f"(held-shape fit {fit['held_fit_s']:.2f} s)")
    if args.json:
        print(json.dumps({"campaign_cold_s": wall, "campaign_warm_s": statistics.median(warm),
                          "campaign_rerun_s": statistics.median(rerun),
                          "campaign_rerun_all_cpus_s": statistics.median(rerun_all),
                          "report_s": statistics.median(stages.get("report", [float("nan")])),
                          "analysis_s": statistics.median(stages.get("analysis", [float("nan")])),
                          "first_run_s": first, "first_run_all_cpus_s": first_all, "baseline_s": b,
                          "full_fit_s": fit["full_fit_s"], "held_fit_s": fit["held_fit_s"], "repeats": args.repeat}))


if __name__ == "__main__":
    main()
