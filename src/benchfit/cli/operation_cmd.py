"""``benchfit operate``: each candidate damper under the excitation an online record shows (1D and 2D Monte Carlo)."""

import sys
from pathlib import Path

from benchfit.cli.common import bounded_float, bounded_int, print_json
from benchfit.errors import ConfigError, InputError, ParameterError
from benchfit.ranges import SEED_RANGE, WEIGHT_RANGE_G


def register(sub):
    p = sub.add_parser("operate", help="what each candidate damper does under the excitation measured online "
                                       "(stick-slip Monte Carlo in 1D and 2D, from a finished run)")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("records", nargs="*", metavar="RECORD", help="record names of the run's config (default: all)")
    p.add_argument("--weights", type=bounded_float(*WEIGHT_RANGE_G), nargs="+", default=None,
                   help="candidate weights, grams (default: the run's candidates and the installed weight)")
    p.add_argument("--scales", type=bounded_float(0.0, 1000.0, low_inclusive=False), nargs="+",
                   default=[1.0, 3.0, 10.0, 30.0], help="excitation scales (default 1 3 10 30); the "
                   "configured safety factor and 1 are always added: the recommendation is taken at the former, "
                   "the closure on the installed damper at the latter")
    p.add_argument("--dim", type=int, choices=(1, 2), nargs="+", default=[1, 2],
                   help="1: the back-and-forth motion; 2: two independent orthogonal force components (default both)")
    p.add_argument("--realisations", type=bounded_int(2, 10000), default=None,
                   help="a fixed count per weight and scale (default: each row runs to the run's operation.precision)")
    p.add_argument("--max-realisations", type=bounded_int(8, 10000), default=None,
                   help="at a stated precision, the most realisations a row runs (default: the run's, or 200)")
    p.add_argument("--seed", type=bounded_int(*SEED_RANGE), default=1)
    p.add_argument("--out", help="also write the rows as this CSV file (not inside a run directory: a finished "
                                 "run is read-only)")
    p.add_argument("--loop", action="store_true", help="run the RF loop under each candidate at the safety factor "
                   "(the run's rf: section; without one, --amplifier-max-w and the schema's defaults)")
    p.add_argument("--amplifier-max-w", type=bounded_float(0.0, 1e9, low_inclusive=False), default=None,
                   help="with --loop: the amplifier's limit (W), instead of the run's rf.amplifier_max_w")
    p.add_argument("--loop-realisations", type=bounded_int(1, 10000), default=None,
                   help="with --loop: realisations the loop runs on (default: the run's rf.realisations, or 4)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=operate)


def _records(run, names):
    """The run's online records, read again from their files: the ones the run read (its settings and the files'
    hashes are checked against what it recorded; a changed input is refused, never mixed with the run's fit)."""
    import json

    from benchfit.ingest import read_table
    from benchfit.stages.online import analyses_of, record_series

    mic = run.cfg.settings.get("microphonics")
    if not mic:
        raise ConfigError(f"{run.path}: no microphonics records in the run's config (operate reads them)")
    known = [r["name"] for r in mic["records"]]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ParameterError(f"RECORD {', '.join(unknown)}: not in the run's config (expected one of "
                             f"{', '.join(known)})")
    wanted = [f"record_{r['name']}" for r in mic["records"] if not names or r["name"] in names]
    cfg = run.live_config(wanted)
    tables = {name: read_table(cfg.tables[name]) for name in wanted}
    mic_json = run.path / "microphonics.json"  # the run's own record analyses, not made again
    analysed = analyses_of(json.loads(mic_json.read_text(encoding="utf-8"))) if mic_json.is_file() else {}
    return record_series(cfg, tables, run.dfit, run.damper_off, names, analysed=analysed)


def operate(args):
    from benchfit.finished import load_finished_run
    from benchfit.operation.whatif import operate as compute
    from benchfit.progress import progress_callback
    from benchfit.stages import analysis

    run = load_finished_run(args.run_dir)
    out = _out_path(args.out) if args.out else None
    if not run.determined:
        raise ParameterError(f"{args.run_dir}: {run.caveat()}; no operation prediction from it")
    loop = _loop(run, args)
    recs = _records(run, args.records)
    weights = args.weights or run.cfg.settings["projection"]["candidates_g"]
    op = compute(run.cfg, run.dfit, analysis.constants(run.cfg, run.cal), run.damper_off, recs, weights,
                  args.scales, realisations=args.realisations, max_realisations=args.max_realisations,
                  seed=args.seed, dims=args.dim,
                  progress=progress_callback("operation", args.quiet), loop=loop)
    if out is not None:
        import os


        tmp = out.with_name(f".{out.name}.part-{os.getpid()}")
        try:
            op.rows.to_csv(tmp, index=False, float_format="%.6g")
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
    if args.json:
        print_json(op.to_dict())
    else:
        _print(op)
    bad = [e for e in op.excitation if not e["reliable"]]
    for e in bad:
        sys.stderr.write(f"benchfit operate: warning: {e['record']}: the excitation inference is unreliable: "
                         f"{'; '.join(e['unreliable_because'])}\n")
    return 1 if bad else 0


def _loop(run, args):
    """The RF loop --loop asks for: the run's rf section, --amplifier-max-w and --loop-realisations over it (or over
    the schema's defaults when it has none), checked against the run's cavity as the config loader checks it."""
    if not args.loop:
        if args.amplifier_max_w is not None or args.loop_realisations is not None:
            raise ParameterError("--amplifier-max-w and --loop-realisations go with --loop")
        return None
    from benchfit.config.schema import section_defaults
    from benchfit.rfloop.settings import problems
    from benchfit.stages.steps import loop_of

    rf = dict(run.cfg.settings.get("rf") or section_defaults("rf"))
    if args.amplifier_max_w is not None:
        rf["amplifier_max_w"] = args.amplifier_max_w
    if rf.get("amplifier_max_w") is None:
        raise ParameterError(f"--loop: {args.run_dir} has no rf section: give --amplifier-max-w W")
    if args.loop_realisations is not None:
        rf["realisations"] = args.loop_realisations
    try:
        loop = loop_of(run.cfg, rf)
    except InputError as exc:
        raise ParameterError(f"--loop: {exc}") from None
    for key, msg in problems(loop[0], loop[1]):
        raise ParameterError(f"--loop: rf.{key}: {msg}")
    return loop


def _out_path(text):
    """--out: a CSV file path outside every run directory (a finished run is read-only: the next run would copy a
    table that is not its own), in a folder that exists."""
    out = Path(text)
    if out.is_dir():
        raise ParameterError(f"--out {text}: is a directory (expected a CSV file path)")
    folder = out.resolve().parent
    if not folder.is_dir():
        raise ParameterError(f"--out {text}: the folder {folder} does not exist")
    for d in (folder, *folder.parents):
        if (d / "manifest.json").is_file() and (d / "settings.json").is_file():
            raise ParameterError(f"--out {text}: inside the finished run {d}, which is read-only: write the table "
                                 "elsewhere")
    return out


def _print(op):
    for e in op.excitation:
        m, f = e["mode"], e["force"]
        print(f"{e['record']}: mode {m['f_mode_hz']:.3f} +/- {m['f_mode_stderr_hz']:.2g} Hz, damping ratio "
              f"{m['zeta']:.3g} +/- {m['zeta_stderr']:.2g}; tip force {f['s0_n2_per_hz']:.3g} +/- "
              f"{f['s0_stderr']:.2g} N^2/Hz; measured rms {e['measured_rms_hz']:.3g} Hz")
    margins = sorted({k for r in op.row_records for k in r if k.startswith("over_bandwidth_fraction_m")})
    head = f"{'record':<10} {'g':>5} {'dim':>3} {'scale':>5} {'rms Hz':>8} {'95% interval':>15} {'99% Hz':>7} " \
           f"{'peak Hz':>8} {'slip %':>6} {'uncontr %':>9} " \
           + " ".join(f"{'>bw ' + m.split('_m')[1]:>8}" for m in margins)
    print(head)
    for r in op.row_records:
        print(f"{r['record']:<10} {r['weight_g']:>5g} {r['dim']:>3d} {r['scale']:>5g} {r['rms_hz']:>8.3f} "
              f"{r['rms_lo_hz']:>7.3f}..{r['rms_hi_hz']:<7.3f} {r['p99_hz']:>7.3f} {r['peak_hz']:>8.3f} "
              f"{100 * r['slip_fraction']:>6.2f} {100 * r['uncontrolled_fraction']:>9.2f} "
              + " ".join(f"{100 * r[m]:>7.2f}%" for m in margins))
    for c in op.closure:
        print(f"closure {c['record']} ({c['dim']}D): installed {c['weight_g']:g} g predicts "
              f"{c['predicted_rms_hz']:.3g} Hz rms "
              f"({c['predicted_lo_hz']:.3g}..{c['predicted_hi_hz']:.3g}), measured {c['measured_rms_hz']:.3g} Hz: "
              f"{'consistent' if c['within'] else 'OUTSIDE the range'}")
    from benchfit.report.operation_text import scale_text

    for name, per in op.margins.items():
        for w, v in per.items():
            ex = "".join(f", breaks the excursion limit (margin {m}) from scale "
                         f"{scale_text(v, 'excursion_limit_from_scale', m)}"
                         for m in (v.get("excursion_limit_from_scale") or {}))
            print(f"margin {name} {w} g: slips from scale {scale_text(v, 'slips_from_scale')}, loses control from "
                  f"scale {scale_text(v, 'uncontrolled_from_scale')}{ex}")
    for key, rec in op.decision_common.items():
        print(f"decision for every cavity, margin {key}: {rec['summary']}")
    for key, per in (op.decision_per_record or {}).items():
        for v in per["records"].values():
            print(f"decision per cavity, margin {key}: {v['summary']}")
    loop = op.loop
    if loop:
        st = loop["settings"]
        print(f"RF loop at {loop['safety_factor']:g} times the excitation (amplifier {st['amplifier_max_w']:g} W, "
              f"kp {st['kp']:g}, ki {st['ki']:g} 1/s): amplifier power needed to keep lock, per cavity, damper and "
              "margin")
        for name, per in loop["per_record"].items():
            for w, v in per.items():
                needs = ", ".join(f"margin {m}: " + ("none holds" if p is None else f"{p:.4g} W")
                                  for m, p in v["power_needed_by_margin"].items())
                best = ("no loaded Q holds lock" if v["best_loaded_q"] is None else
                        f"least {v['amplifier_power_needed_w']:.4g} W at Q_L {v['best_loaded_q']:.3g}")
                print(f"  {name} {w} g{'' if v['stuck'] else ' (slips)'}: {needs}; {best}")
        for line in loop["summary"]:
            print(f"RF loop decision: {line}")
    print(op.assumptions)
