"""Study and benchmark: the contact-model choice on synthetic campaigns the elastic simulator made.

Run: python benchmarks/bench_contact.py [--kappas 2 3 5 10] [--seeds 1 2 3 4] [--rigid-seeds 1 2 3 4 5] [--json]
       python benchmarks/bench_contact.py --example [--repeat 3]   (the example campaign's auto fit only)
       python benchmarks/bench_contact.py --independent [--kappas ...] [--seeds ...] [--rigid-seeds]
           (the elastic campaigns made by tests/jenkins_reference.py, an integrator sharing no code with benchfit's)

For every (kappa_contact, seed): a campaign (paper parameters, three weights, 2 % noise; tests/campaigns.py),
the rigid exact fit (the baseline, timed in the same process) and the contact comparison
(benchfit.fits.contact.fit_contact, timed). Printed: how often ``auto`` picks elastic, the largest D_w error
per campaign, whether kappa lies in its 95 % interval, the median times. On rigid campaigns: how often
``auto`` keeps rigid. Master curves are cached on disk (BENCHFIT_NO_CACHE=1 for cold timings).

``--example``: the auto fit (fit.contact: auto) of the example campaign on one core, cold (an empty cache
folder each repeat), against the rigid exact fit of the same data in the same process; medians.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.campaigns import TRUTH, campaign, elastic_campaign, independent_elastic_campaign  # noqa: E402

from benchfit.fits.contact import fit_contact  # noqa: E402
from benchfit.fits.damper import fit_damper  # noqa: E402


def one(data, workers):
    t0 = time.perf_counter()
    exact = fit_damper(data, model="exact", workers=workers)
    t1 = time.perf_counter()
    out = fit_contact(data, exact.free, workers=workers)
    t2 = time.perf_counter()
    return exact, out, t1 - t0, t2 - t1


def _plateau_errors(out, el, data, kappa):
    """The elastic fit's largest plateau error over the measured weights and the error of the maximum detuning
    projected for a candidate 40 % lighter than the lightest measured (D_w per kg times the exact plateau),
    both against the truth's elastic master curve at the plateau's drive."""
    import math

    import numpy as np

    from benchfit.fits.contact import _amplitude
    from benchfit.fits.damper_model import plateau_q
    from benchfit.model import elastic
    from benchfit.simulate import peak_over_frequency

    om_c = elastic.stuck_common_mode(TRUTH.eps, TRUTH.p, kappa)
    c = TRUTH.xi2 * math.sqrt(TRUTH.eps * TRUTH.p)
    theta = el.theta or {"omega1": om_c, "xi1": TRUTH.xi1, "c": c}
    q_mid = plateau_q(theta)
    a_fit = float(_amplitude(out["curves"], el.u, el.slopes, el.theta)(np.array([q_mid]))[0])
    a_true = peak_over_frequency(TRUTH.eps, TRUTH.p, TRUTH.xi1, TRUTH.xi2, q_mid, kappa_contact=kappa).amplitude
    plateau = max(abs(d * a_fit / (TRUTH.d_w_hz(w.weight_g) * a_true) - 1)
                  for w, d in zip(data.weights, el.d_w, strict=True))
    per_kg = float(np.median([d / (w.weight_g * 1e-3) for w, d in zip(data.weights, el.d_w, strict=True)]))
    light = 0.6 * min(w.weight_g for w in data.weights)
    candidate = per_kg * light * 1e-3 * a_fit / (TRUTH.d_w_hz(light) * a_true) - 1
    return plateau, candidate


def _covered(k, kappa):
    """kappa inside one of the reported 95 % intervals (the union over the profile's basins), or inside the one
    interval or above the lower bound."""
    spans = k.get("intervals") or [[k.get("lo95"), k.get("hi95")]]
    return any(lo and lo <= kappa <= (hi or float("inf")) for lo, hi in spans)


def example(repeat):
    import os
    import tempfile

    from benchfit.config import load_config
    from benchfit.stages import analysis

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "bench_configs" / "example_106mhz.yaml")
    tables = analysis.ingest(cfg)
    cal, conv = analysis.calibrate(cfg, tables)
    off = analysis.fit_damper_off(cfg, conv, tables)
    data = analysis.damper_data(cfg, conv, off, cal)
    t_auto, t_rigid = [], []
    for _ in range(repeat):
        for contact, times in (("rigid", t_rigid), ("auto", t_auto)):
            with tempfile.TemporaryDirectory() as cache:
                os.environ["BENCHFIT_CACHE_DIR"] = cache
                t0 = time.perf_counter()
                fit = fit_damper(data, model="exact", workers=1, contact=contact)
                times.append(time.perf_counter() - t0)
    out = {"example_auto_fit_s": statistics.median(t_auto), "example_rigid_exact_fit_s": statistics.median(t_rigid),
           "ratio": statistics.median(t_auto) / statistics.median(t_rigid), "contact": fit.contact["contact"],
           "target_s": 20.0}
    print(json.dumps(out, indent=1))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kappas", type=float, nargs="+", default=[2.0, 3.0, 5.0, 10.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--rigid-seeds", type=int, nargs="*", default=[1, 2, 3, 4, 5])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--example", action="store_true", help="time the example campaign's auto fit only")
    ap.add_argument("--independent", action="store_true",
                    help="elastic campaigns made by tests/jenkins_reference.py (an integrator sharing no code with "
                         "benchfit's) instead of benchfit's own solver")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    if args.example:
        return example(args.repeat)
    rows = []
    for kappa in args.kappas:
        for seed in args.seeds:
            data = (independent_elastic_campaign if args.independent else elastic_campaign)(kappa, seed)
            exact, out, t_rigid, t_contact = one(data, args.workers)
            el = out["fits"]["elastic"]
            k = out["kappa_contact_elastic"]
            errs = [d / TRUTH.d_w_hz(w.weight_g) - 1 for w, d in zip(data.weights, el.d_w, strict=True)]
            plateau, candidate = _plateau_errors(out, el, data, kappa)
            rig = [d / TRUTH.d_w_hz(w) - 1 for w, d in zip(exact.weights_g, exact.free.extra["d_w_hz"], strict=True)]
            rows.append({"truth": kappa, "seed": seed, "picked": out["contact"]["model"], "kappa": k["value"],
                         "lo95": k["lo95"], "hi95": k["hi95"],
                         "intervals": k.get("intervals"), "roughness": k.get("profile_roughness"),
                         "covered": _covered(k, kappa),
                         "max_d_w_error": max(abs(e) for e in errs),
                         "max_plateau_error": plateau, "candidate_error": candidate,
                         "rigid_exact_max_d_w_error": max(abs(e) for e in rig),
                         "t_rigid_s": t_rigid, "t_contact_s": t_contact})
            r = rows[-1]
            if not args.json:
                print(f"kappa {kappa:5g} seed {seed}: picked {r['picked']:7s} kappa {r['kappa'] or float('inf'):7.3f} "
                      f"[{r['lo95'] or 0:.3g}, {r['hi95'] or float('inf'):.3g}] covered {r['covered']!s:5s} "
                      f"max |D_w err| {100 * r['max_d_w_error']:.1f} % plateau {100 * r['max_plateau_error']:.1f} % "
                      f"candidate {100 * r['candidate_error']:+.1f} % "
                      f"(rigid exact {100 * r['rigid_exact_max_d_w_error']:.1f} %) "
                      f"fit {t_contact:.1f} s vs rigid exact {t_rigid:.1f} s", flush=True)
    rigid_rows = []
    for seed in args.rigid_seeds:
        exact, out, t_rigid, t_contact = one(campaign(seed), args.workers)
        rigid_rows.append({"seed": seed, "picked": out["contact"]["model"],
                           "lower_bound": out["kappa_contact_elastic"].get("lower_bound"), "t_contact_s": t_contact})
        if not args.json:
            print(f"rigid seed {seed}: picked {out['contact']['model']} ({out['contact']['reason']})", flush=True)
    summary = {
        "elastic_picked": sum(r["picked"] == "elastic" for r in rows), "elastic_cases": len(rows),
        "kappa_covered": sum(r["covered"] for r in rows),
        "max_d_w_error": max((r["max_d_w_error"] for r in rows), default=None),
        "max_plateau_error": max((r["max_plateau_error"] for r in rows), default=None),
        "max_candidate_error": max((abs(r["candidate_error"]) for r in rows), default=None),
        "rigid_kept": sum(r["picked"] == "rigid" for r in rigid_rows), "rigid_cases": len(rigid_rows),
        "median_contact_fit_s": statistics.median([r["t_contact_s"] for r in rows + rigid_rows]),
        "median_rigid_exact_fit_s": statistics.median([r["t_rigid_s"] for r in rows]) if rows else None,
    }
    if args.json:
        print(json.dumps({"summary": summary, "elastic": rows, "rigid": rigid_rows}))
    else:
        print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
