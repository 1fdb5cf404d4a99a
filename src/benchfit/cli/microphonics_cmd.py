"""``benchfit microphonics``: analyse online phase-error records (one per cavity)."""

import argparse
import sys
from pathlib import Path

from benchfit.cli.campaign_cmd import MAX_WEIGHT_G, MIN_WEIGHT_G
from benchfit.cli.common import bounded_float, print_json
from benchfit.errors import ParameterError


def register(sub):
    p = sub.add_parser("microphonics", help="online phase-error records -> detuning histogram, spectrum, regime")
    p.add_argument("records", nargs="+", metavar="RECORD", help="record files (one column of detector volts, "
                   "or --time-column too)")
    p.add_argument("--column", default="0", help="phase column: header name or 0-based index (default 0)")
    p.add_argument("--time-column", default=None, help="time column (name or index), instead of --sample-rate")
    p.add_argument("--unit", default="V", choices=("V", "mV"), help="unit of the phase column")
    p.add_argument("--sample-rate", type=bounded_float(0.0, 1.0e9, low_inclusive=False),
                   help="samples per second (no time column)")
    p.add_argument("--k-v-per-rad", type=_slope, required=True, help="LLRF phase-detector slope (nonzero)")
    p.add_argument("--offset-v", type=bounded_float(-1.0e3, 1.0e3), default=0.0)
    p.add_argument("--loaded-q", type=bounded_float(1.0, 1.0e12), required=True, help="operating loaded Q (Eq. 24)")
    p.add_argument("--f-r", type=bounded_float(1.0e5, 1.0e11), required=True, help="RF frequency, Hz")
    p.add_argument("--run", help="a finished run directory: place the records on its fitted bench curve")
    p.add_argument("--installed-weight", type=bounded_float(MIN_WEIGHT_G, MAX_WEIGHT_G),
                   help="damper installed online, g (default: the "
                   "run's reference weight)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=run)


def _slope(text):
    value = bounded_float(-1.0e6, 1.0e6)(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a nonzero detector slope (V/rad), got 0")
    return value


def _col(text):
    return int(text) if text.isdigit() else text


def run(args):
    from benchfit.calibration import DetectorCalibration
    from benchfit.ingest import TableSpec, read_table
    from benchfit.microphonics import analyse_record, place_on_bench_curve
    from benchfit.stages.online import sample_rate

    if args.time_column is None and args.sample_rate is None:
        raise ParameterError("give --sample-rate or --time-column")
    det = DetectorCalibration.from_coefficient(loaded_q=args.loaded_q, f_r_hz=args.f_r,
                                               k_v_per_rad=args.k_v_per_rad, offset_v=args.offset_v)
    if args.installed_weight is not None and not (MIN_WEIGHT_G <= args.installed_weight <= MAX_WEIGHT_G):
        raise ParameterError(f"--installed-weight: expected {MIN_WEIGHT_G:g} to {MAX_WEIGHT_G:g} g, "
                             f"got {args.installed_weight:g}")
    placement, caveat = _bench(args) if args.run else (None, None)
    out = []
    for path in args.records:
        cols = {"phase_v": _col(args.column)}
        if args.time_column is not None:
            cols["time_s"] = _col(args.time_column)
        t = read_table(TableSpec(path=Path(path), kind="phase_record", columns=cols, units={"phase_v": args.unit}))
        fs = sample_rate(t, {"sample_rate_hz": args.sample_rate})
        ra = analyse_record(Path(path).stem, t.column("phase_v"), fs, det)
        if placement:
            place_on_bench_curve(ra, *placement)
        out.append(ra.to_dict())
    if args.json:
        print_json(out)
        return _warn(caveat)
    print(f"{'record':<16} {'rms Hz':>8} {'sigma Hz':>9} {'peak Hz':>8} {'99.9% Hz':>9} {'small-angle err':>15} "
          f"{'main peak Hz':>12}  regime")
    for r in out:
        pk = f"{r['peaks'][0]['freq_hz']:.2f}" if r["peaks"] else "-"
        regime = r["placement"].get("regime", "-") if r["placement"] else "-"
        print(f"{r['name']:<16} {r['rms_hz']:>8.3f} {r['sigma_hz']:>9.3f} {r['peak_hz']:>8.3f} {r['p999_hz']:>9.3f} "
              f"{r['small_angle_error_at_peak_pct']:>14.1f}% {pk:>12}  {regime}")
    mean = sum(r["rms_hz"] for r in out) / len(out)
    print(f"mean rms over {len(out)} records: {mean:.3f} Hz (Eq. 24 inverted exactly at Q_L = {args.loaded_q:g})")
    return _warn(caveat)


def _warn(caveat):
    if caveat:
        sys.stderr.write(f"benchfit microphonics: warning: {caveat}\n")
        return 1
    return 0


def _bench(args):
    """(slip-onset detuning, stick slope, force per hertz) of the installed damper from a finished run,
    and the run's caveat (None when its fit is determined)."""
    from benchfit.runner import load_finished_run
    from benchfit.stages import analysis

    run = load_finished_run(args.run)
    cfg = run.cfg
    const = analysis.constants(cfg, run.cal)
    w = args.installed_weight
    if w is None:
        w = cfg.settings["projection"]["reference_weight_g"] or max(cfg.weights_g)
    row = analysis.project_stage(cfg, run.dfit, const, analysis.cavity(cfg), [w], [0.0])[0]
    f = run.dfit.free
    zo = (f.value("xi1") + f.value("c")) * f.value("omega1")
    bench = (row["max_detuning_hz"], f.value("g") / (2 * zo), const.k1_n_per_m.value * 2 * zo / const.s_hz_per_m.value)
    return bench, run.caveat()
