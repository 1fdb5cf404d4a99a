"""Study and benchmark: the peak search against the peak tracker on random shapes, where neither is the other's copy.

Run: python benchmarks/bench_peaks.py [--seeds 11 12] [--shapes 14] [--levels 40] [--json]

For each seed, ``--shapes`` shapes are drawn across the range benchfit meets (eps 0.02-0.2, p 0.1-1 and above
1.05 eps, xi1 3e-4 to 5e-3, xi2 1e-3 to 3e-2, log-uniform but eps); each gets a master curve of ``--levels``
levels from half the slip onset to 2.5 times the stability boundary, searched (``method="search"``, the
reference: a scan upwards in frequency and Brent's refinement) and tracked (``method="track"``: followed from
level to level), on one core. Printed: the steady states and the time of each (the search is the baseline for
the ratio), how many levels the two put more than 1e-5 apart, and the worst of those with what each said of
them. Neither method sees the other, so a level where they differ is a miss of one of them: the higher is the
better answer (both return steady states that converged). The defaults take about 10 s.
"""

import argparse
import json
import time

import numpy as np

from benchfit.errors import ParameterError
from benchfit.model import instability_drive, slip_onset_drive
from benchfit.simulate import master_curve

APART = 1e-5


def shapes(seed, n):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        shape = (rng.uniform(0.02, 0.2), float(np.exp(rng.uniform(np.log(0.1), 0.0))),
                 float(np.exp(rng.uniform(np.log(3e-4), np.log(5e-3)))),
                 float(np.exp(rng.uniform(np.log(1e-3), np.log(3e-2)))))
        if shape[1] > 1.05 * shape[0]:  # p must exceed eps for a physical slip onset
            out.append(shape)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12])
    ap.add_argument("--shapes", type=int, default=14, help="shapes drawn per seed (those with p <= 1.05 eps skipped)")
    ap.add_argument("--levels", type=int, default=40)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows, n_search, n_track, t_search, t_track = [], 0, 0, 0.0, 0.0
    for seed in args.seeds:
        for shape in shapes(seed, args.shapes):
            try:
                qs = np.geomspace(0.5 * slip_onset_drive(*shape), 2.5 * instability_drive(*shape), args.levels)
            except ParameterError:
                continue
            t0 = time.perf_counter()
            search = master_curve(*shape, qs, workers=1)
            t1 = time.perf_counter()
            track = master_curve(*shape, qs, method="track")
            t2 = time.perf_counter()
            t_search, t_track = t_search + t1 - t0, t_track + t2 - t1
            n_search += sum(r.n_points for r in search)
            n_track += sum(r.n_points for r in track)
            for k, (s, t) in enumerate(zip(search, track, strict=True)):
                rows.append({"shape": [round(x, 5) for x in shape], "level": k, "q": float(qs[k]),
                             "tracked_over_search": t.amplitude / s.amplitude - 1,
                             "search_said": s.message, "tracker_said": t.message})
    apart = sorted((r for r in rows if abs(r["tracked_over_search"]) > APART),
                   key=lambda r: -abs(r["tracked_over_search"]))
    rel = [r["tracked_over_search"] for r in rows]
    print(f"{len(rows)} levels of {len(rows) // args.levels} shapes, one core")
    print(f"  search: {n_search} steady states, {t_search:.2f} s (the baseline)")
    print(f"  track:  {n_track} steady states, {t_track:.2f} s; {t_search / max(t_track, 1e-9):.1f}x faster, "
          f"{n_search / max(n_track, 1):.1f}x fewer steady states")
    print(f"  tracked / search - 1: {min(rel):.2e} .. {max(rel):.2e}; more than {APART:g} apart at {len(apart)} "
          "levels (positive: the tracker found the higher maximum, a miss of the search)")
    for r in apart[:8]:
        print(f"    {r['tracked_over_search']:+.2e}  shape {r['shape']} level {r['level']}: search "
              f"'{r['search_said'] or 'interior maximum'}', tracker '{r['tracker_said']}'")
    if args.json:
        print(json.dumps({"levels": len(rows), "search_steady_states": n_search, "track_steady_states": n_track,
                          "search_s": t_search, "track_s": t_track, "apart": len(apart),
                          "min": min(rel), "max": max(rel), "worst": apart[:8]}, indent=1))


if __name__ == "__main__":
    main()
