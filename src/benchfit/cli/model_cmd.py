"""``benchfit model``: the analytic model's thresholds and maximum response (Eqs. 1-23)."""

from benchfit import model
from benchfit.cli.common import DRIVE_Q, add_damper_arguments, bounded_float, print_json
from benchfit.errors import ParameterError


def register(sub):
    p = sub.add_parser("model", help="thresholds and maximum response of the analytic model")
    add_damper_arguments(p)
    p.add_argument("--q", type=DRIVE_Q, nargs="+", metavar="Q", help="drives to evaluate (0 to 1e6)")
    phys = p.add_argument_group("physical units (all three needed)")
    phys.add_argument("--k1", type=bounded_float(0.0, 1.0e12, low_inclusive=False),
                      help="inner-conductor stiffness, N/m")
    phys.add_argument("--phi-d", dest="phi_d", type=bounded_float(0.0, 100.0, low_inclusive=False),
                      help="mode-vector modulus at the damper")
    phys.add_argument("--mu-n", dest="mu_n", type=bounded_float(0.0, 1.0e6, low_inclusive=False),
                      help="friction force mu N, newtons")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(handler=run)


def compute(args):
    """The library call behind the command, returned as plain data."""
    out = model.thresholds(args.eps, args.p, args.xi1, args.xi2, dim=args.dim)
    out = {"dim": args.dim, **out}
    phys = [args.k1, args.phi_d, args.mu_n]
    if any(v is not None for v in phys) and not all(v is not None for v in phys):
        raise ParameterError("physical units need all of --k1, --phi-d and --mu-n")
    physical = all(v is not None for v in phys)
    if physical:
        bound_q = model.FOUR_OVER_PI if args.dim == 1 else 1.0
        out["stability_boundary_force_n"] = model.force_n(bound_q, args.phi_d, args.mu_n)
        out["slip_onset_force_n"] = model.force_n(out["q1"], args.phi_d, args.mu_n)
        out["A1_m"] = model.displacement_m(out["A1"], args.k1, args.phi_d, args.mu_n)
    if args.q:
        amps = model.response(args.q, args.eps, args.p, args.xi1, args.xi2, dim=args.dim)
        points = []
        for q, a in zip(args.q, amps, strict=True):
            pt = {"q": q, "A": float(a)}
            if physical:
                pt["U_m"] = model.displacement_m(a, args.k1, args.phi_d, args.mu_n)
                pt["F_n"] = model.force_n(q, args.phi_d, args.mu_n)
            points.append(pt)
        out["response"] = points
    return out


def _text(out):
    lines = [f"analytic damper model, {out['dim']}D"]
    labels = {
        "omega1": "Omega1 (stuck resonance / omega1, Eq. 3)",
        "zeta": "zeta (stuck damping, Eq. 3)",
        "delta": "delta (friction phase, Eq. 13), rad",
        "A1": "A1 (slip-onset amplitude, Eq. 5)",
        "q1": "q1 (slip-onset drive)",
        "q2": "q2 (full-slip drive)",
        "q3": "q3 (stability boundary)",
        "A1_m": "A1 in metres",
        "slip_onset_force_n": "slip-onset force, N",
        "stability_boundary_force_n": "stability-boundary force, N",
    }
    for key, label in labels.items():
        if key in out:
            lines.append(f"  {label:<44s} {out[key]:.6g}")
    if "response" in out:
        lines.append("  maximum response:")
        for pt in out["response"]:
            extra = f"  U = {pt['U_m']:.4g} m  F = {pt['F_n']:.4g} N" if "U_m" in pt else ""
            lines.append(f"    q = {pt['q']:<10.6g} A = {pt['A']:.6g}{extra}")
    return "\n".join(lines)


def run(args):
    out = compute(args)
    if args.json:
        print_json(out)
    else:
        print(_text(out))
    return 0
