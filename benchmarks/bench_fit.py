"""Benchmark and study: the full-shape exact fit (benchfit.fits.exact_fit) against the held-shape one.

Run: python benchmarks/bench_fit.py [--repeat 3] [--seeds 0 1 2 3 4 5 6 7] [--json]

1. Time: the exact fit of the example campaign (rigid contact, one core, an empty exact-response cache each
   repeat), full shape (xi1, c, Omega1 fitted with g, D_w and the gains) against the held shape (g, D_w and
   the gains at the analytic fit's shape, the exact fit before), in the same process; medians and the ratio.
2. Coverage: on rigid synthetic campaigns (tests/campaigns.py: paper parameters, three weights, 2 % noise),
   how often each fit's 95 % interval (+- 1.96 sigma) covers the truth, for g, every D_w and the exact
   plateau A1 (the held fit gives A1 no interval), and for xi1, c and Omega1 (full shape only).
"""

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.campaigns import TRUTH, campaign  # noqa: E402

from benchfit.fits.analytic_fit import _fit_analytic  # noqa: E402
from benchfit.fits.damper_data import _analytic_view, _validate  # noqa: E402
from benchfit.fits.damper_model import plateau_q  # noqa: E402
from benchfit.fits.exact_fit import refit_exact  # noqa: E402


def example_data():
    from benchfit.config import load_config
    from benchfit.stages import analysis

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "bench_configs" / "example_106mhz.yaml")
    tables = analysis.ingest(cfg)
    cal, conv = analysis.calibrate(cfg, tables)
    off = analysis.fit_damper_off(cfg, conv, tables)
    return analysis.damper_data(cfg, conv, off, cal)


def exact(data, shape):
    _validate(data)
    analytic = _fit_analytic(_analytic_view(data), True)
    return refit_exact(data, analytic, workers=1, shape=shape)


def time_example(repeat):
    """Median seconds of the full-shape and the held-shape exact fit of the example, each cold."""
    data = example_data()
    times = {"full": [], "held": []}
    for _ in range(repeat):
        for shape in ("held", "full"):
            with tempfile.TemporaryDirectory() as cache:
                os.environ["BENCHFIT_CACHE_DIR"] = cache
                t0 = time.perf_counter()
                fit = exact(data, shape)
                times[shape].append(time.perf_counter() - t0)
    return {"full_fit_s": statistics.median(times["full"]), "held_fit_s": statistics.median(times["held"]),
            "ratio": statistics.median(times["full"]) / statistics.median(times["held"]),
            "full_shape": fit.free.extra["full_shape"], "target_s": 10.0}


def _truth():
    from benchfit.simulate import peak_over_frequency

    c = TRUTH.xi2 * math.sqrt(TRUTH.eps * TRUTH.p)
    theta = {"xi1": TRUTH.xi1, "c": c, "omega1": math.sqrt((1 + TRUTH.p) / (1 + TRUTH.eps))}
    a1 = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, plateau_q(theta)).amplitude
    return {**theta, "g": TRUTH.gain_hz_per_v(), "a1": a1,
            **{f"d_w{k}": TRUTH.d_w_hz(w) for k, w in enumerate(TRUTH.weights_g)}}


def coverage(seeds):
    truth = _truth()
    counts = {"full": {}, "held": {}}
    for seed in seeds:
        data = campaign(seed)
        for shape in ("held", "full"):
            fit = exact(data, shape).free
            for name, value in truth.items():
                p = fit.params.get(name)
                if p is None or (shape == "held" and name in ("xi1", "c", "omega1")):
                    continue
                ok = p.stderr is not None and abs(p.value - value) <= 1.96 * p.stderr
                counts[shape].setdefault(name, 0)
                counts[shape][name] += int(ok)
        print(f"seed {seed}: done", file=sys.stderr, flush=True)
    return {"seeds": len(seeds), "covered": counts}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="*", default=list(range(8)))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    t = time_example(args.repeat)
    print(f"example exact fit, one core, cold: full shape {t['full_fit_s']:.2f} s, held shape {t['held_fit_s']:.2f} s "
          f"(ratio {t['ratio']:.2f}; target {t['target_s']:g} s), median of {args.repeat}; "
          f"{t['full_shape']['tables_solved']} response tables, {t['full_shape']['centres']} centre(s), "
          f"check {t['full_shape']['check_max_log_error']:.2g}")
    cov = coverage(args.seeds) if args.seeds else None
    if cov:
        for shape in ("held", "full"):
            print(f"95 % coverage of the truth, {shape} shape, {cov['seeds']} campaigns: "
                  + ", ".join(f"{k} {v}/{cov['seeds']}" for k, v in cov["covered"][shape].items()))
    if args.json:
        print(json.dumps({**t, "coverage": cov}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
