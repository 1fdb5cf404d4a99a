"""``benchfit simulate``: exact stick-slip steady states, peak over frequency, transients."""

import csv
import math

from benchfit.cli.common import DRIVE_Q, add_damper_arguments, bounded_float, bounded_int, print_json
from benchfit.errors import ParameterError
from benchfit.model.validation import check_nonnegative, check_params, check_positive

#: a transient of this many periods is a few hundred MB of CSV; longer is a mistake, not a study
MAX_PERIODS = 20_000


def register(sub):
    p = sub.add_parser(
        "simulate",
        help="exact time-domain steady states (peak over frequency unless --omega is given)",
        description="Exit code 0 when every point converged, 1 when any did not (it is reported, "
                    "never given a number), 2 for bad arguments.",
    )
    add_damper_arguments(p)
    p.add_argument("--q", type=DRIVE_Q, nargs="+", required=True, metavar="Q", help="drive levels (0 to 1e6)")
    p.add_argument("--omega", type=bounded_float(0.0, 100.0, low_inclusive=False),
                   help="drive frequency / omega1 (default: peak over frequency)")
    p.add_argument("--workers", type=bounded_int(1, 256), default=None,
                   help="processes for several drives (default: all CPUs)")
    p.add_argument("--transient-csv", dest="transient_csv", metavar="FILE",
                   help="also write the 1D transient from rest (t, u, y, u-y, slipping) at the first q")
    p.add_argument("--periods", type=bounded_int(1, MAX_PERIODS), default=400,
                   help=f"periods of the transient (default 400, at most {MAX_PERIODS})")
    p.add_argument("--json", action="store_true", help="a JSON list on stdout")
    p.set_defaults(handler=run)


def compute(args):
    """One object per drive: q, omega, amplitude (first harmonic), peak, regime, convergence."""
    from benchfit.simulate import circular_peak, circular_steady_state, master_curve, steady_state

    check_params(args.eps, args.p, args.xi1, args.xi2)
    check_nonnegative("q", args.q)
    if args.omega is not None:
        check_positive("omega", args.omega)
    prm = (args.eps, args.p, args.xi1, args.xi2)
    out = []
    if args.dim == 2:
        for q in args.q:
            sol = (circular_steady_state(*prm, q, args.omega) if args.omega is not None
                   else circular_peak(*prm, q))
            if sol is None:
                out.append(_point(q, args.omega, None, None, "", False, "no steady circular orbit",
                                  "closed form in the co-rotating frame"))
            else:
                out.append(_point(q, sol.omega, sol.amplitude, sol.amplitude, sol.regime, True, "",
                                  sol.friction_law))
        return out
    if args.omega is not None:
        for q in args.q:
            r = steady_state(*prm, q, args.omega)
            out.append(_point(q, r.omega, r.amplitude, r.peak, r.regime, r.converged, r.message,
                              r.friction_law, path=r.path))
        return out
    for r in master_curve(*prm, args.q, workers=args.workers):
        out.append(_point(r.q, r.omega, r.amplitude, r.peak, r.regime, r.converged, r.message,
                          r.friction_law))
    return out


def _point(q, omega, amplitude, peak, regime, converged, message, law, path=None):
    """One point of the output; ``path``: how a steady state was found ("closed form", "newton", "march +
    newton"), for the steady states at a given frequency."""
    ok = converged and amplitude is not None and math.isfinite(amplitude)
    out = {
        "q": q, "omega": omega, "amplitude": amplitude if ok else None, "peak": peak if ok else None,
        "regime": regime, "converged": bool(ok), "message": message, "friction_law": law,
    }
    if path is not None:
        out["path"] = path
    return out


def _write_transient(args, path):
    from benchfit.model import stuck_resonance
    from benchfit.simulate import transient

    if args.periods < 1:
        raise ParameterError(f"--periods must be >= 1, got {args.periods}")
    omega = args.omega if args.omega is not None else stuck_resonance(args.eps, args.p)
    tr = transient(args.eps, args.p, args.xi1, args.xi2, args.q[0], omega, args.periods)
    try:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t", "u", "y", "u_minus_y", "slipping"])
            for row in zip(tr.t, tr.u, tr.y, tr.offset, tr.slipping.astype(int), strict=True):
                w.writerow([f"{v:.10g}" for v in row[:4]] + [row[4]])
    except OSError as exc:
        raise ParameterError(f"cannot write transient to {path}: {exc.strerror}") from None
    return tr


def run(args):
    if args.transient_csv and args.dim != 1:
        raise ParameterError("--transient-csv is for the 1D system (--dim 1)")
    out = compute(args)
    tr = _write_transient(args, args.transient_csv) if args.transient_csv else None
    if args.json:
        print_json(out)
    else:
        print(f"exact stick-slip steady states, {args.dim}D ({out[0]['friction_law']})")
        print(f"  {'q':>10} {'omega':>10} {'amplitude':>12} {'peak':>12}  regime")
        for pt in out:
            if pt["converged"]:
                via = " (time march, then Newton)" if pt.get("path") == "march + newton" else ""
                print(f"  {pt['q']:>10.5g} {pt['omega']:>10.6f} {pt['amplitude']:>12.6g} "
                      f"{pt['peak']:>12.6g}  {pt['regime']}{via}")
            else:
                print(f"  {pt['q']:>10.5g}  NOT CONVERGED: {pt['message']}")
        if tr is not None:
            flat = tr.envelope[len(tr.envelope) // 2:]
            print(f"  transient written to {args.transient_csv}: {len(tr.t)} samples, {tr.n_events} "
                  f"events, envelope over the second half {flat.min():.5g} .. {flat.max():.5g}")
    return 0 if all(pt["converged"] for pt in out) else 1
