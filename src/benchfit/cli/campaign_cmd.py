"""``benchfit run``, ``validate``, ``schema``, ``synth`` and ``predict``: the campaign commands."""

import json
import math
import sys
from pathlib import Path

from benchfit.cli.common import bounded_float, bounded_int, print_json
from benchfit.errors import BenchfitError, ParameterError
from benchfit.ranges import KAPPA_CONTACT_RANGE, SEED_RANGE, WEIGHT_RANGE_G

#: the damper weights a projection can mean something for (the config's range)
MIN_WEIGHT_G, MAX_WEIGHT_G = WEIGHT_RANGE_G


def register(sub):
    p = sub.add_parser("run", help="run campaigns: ingest, calibrate, fit, project, report")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="campaign YAML files")
    p.add_argument("--out", help="directory for run directories (default: each config's output.runs_dir)")
    p.add_argument("--force", action="store_true", help="recompute every stage into a new run directory")
    p.add_argument("--quiet", action="store_true", help="print only the run directories and errors")
    p.add_argument("--workers", type=bounded_int(1, 256), default=None,
                   help="processes for simulations (default: all CPUs)")
    p.set_defaults(handler=run)

    p = sub.add_parser("stage", help="run one stage into a directory a workflow engine owns (pipeline/)")
    p.add_argument("stage", choices=("analysis", "project", "record", "microphonics", "operation-record", "operation",
                                      "report"))
    p.add_argument("config", metavar="CONFIG")
    p.add_argument("--dir", required=True, help="the campaign's working directory")
    p.add_argument("--record", help="with stage record or operation-record: the online record's name")
    p.add_argument("--gather", action="store_true", help="with stage operation: gather the operation-record "
                   "stage's parts (one per record) instead of computing them")
    p.add_argument("--workers", type=bounded_int(1, 256), default=None)
    p.set_defaults(handler=stage)

    p = sub.add_parser("validate", help="check a campaign's config and every data file, without running")
    p.add_argument("configs", nargs="+", metavar="CONFIG")
    p.set_defaults(handler=validate)

    p = sub.add_parser("schema", help="print the campaign JSON Schema (or the key reference with --markdown)")
    p.add_argument("--markdown", action="store_true")
    p.set_defaults(handler=schema)

    p = sub.add_parser("synth", help="write a synthetic bench campaign (data, config, truth) from true parameters")
    p.add_argument("--out", required=True, help="directory for the data files")
    p.add_argument("--config", help="also write a campaign YAML here (data paths relative to it)")
    p.add_argument("--seed", type=bounded_int(*SEED_RANGE), default=1)
    p.add_argument("--workers", type=bounded_int(1, 256), default=None)
    for name, default, hi in (("eps", 0.073, 1e3), ("p", 0.34, 1e4), ("xi1", 0.0013, 1.0), ("xi2", 0.006, 1.0),
                              ("mu", 0.35, 10.0)):
        p.add_argument(f"--{name}", type=bounded_float(0.0, hi, low_inclusive=False), default=default,
                       help=f"true {name} (default {default})")
    p.add_argument("--weights", type=bounded_float(MIN_WEIGHT_G, MAX_WEIGHT_G), nargs="+",
                   default=[120.0, 85.0, 60.0], help="grams")
    p.add_argument("--glitches", type=bounded_int(0, 100), default=0, metavar="N",
                   help="N damper-on readings off by x3 or x0.3 (range changes, missed peaks), listed in truth.json")
    p.add_argument("--repeats", type=bounded_int(0, 20), default=0, metavar="N",
                   help="N repeated drive sweeps (heaviest weight first), each with a chain gain drift within "
                        "+/- 4 %%, listed in truth.json")
    p.add_argument("--fixed-frequency", type=bounded_float(MIN_WEIGHT_G, MAX_WEIGHT_G), nargs="+", default=[],
                   metavar="GRAMS", help="weights whose drive sweep is held at the stuck common-mode frequency "
                                         "instead of tracking the peak")
    p.add_argument("--frequency-sweeps", type=bounded_int(0, 20), default=0, metavar="N",
                   help="N damper-on frequency sweeps at one drive in the damping-effective range")
    p.add_argument("--contact", choices=("rigid", "elastic"), default="rigid",
                   help="the damper's contact: the paper's rigid slider, or elastic (a tangential spring "
                        "kappa_contact = kt / k1 in series with it)")
    p.add_argument("--kappa-contact", dest="kappa_contact", type=bounded_float(*KAPPA_CONTACT_RANGE), default=None,
                   metavar="K", help="kt / k1 of the elastic contact (needs --contact elastic; up to "
                                     f"{KAPPA_CONTACT_RANGE[1]:g}: stiffer is --contact rigid)")
    p.add_argument("--online-records", dest="online_records", type=bounded_int(2, 1000), default=None, metavar="N",
                   help="online records of the campaign (default 4): cav1 .. cav{N-1} about 1 Hz rms each, the last "
                        "strongly excited (the installed damper slips in it); 40 make a cryomodule string. With it "
                        "the config also has an operation section (the what-if per record)")
    p.add_argument("--survey", type=bounded_int(1, 1000), metavar="N",
                   help="instead of a bench campaign: a microphonics survey of N online records (some with a "
                        "narrow line, some non-Gaussian, the last slipping) and its survey_truth.json")
    p.set_defaults(handler=synth)

    p = sub.add_parser("predict", help="projections from a finished run, without refitting")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--weights", type=bounded_float(MIN_WEIGHT_G, MAX_WEIGHT_G), nargs="+", required=True,
                   help="candidate weights, grams")
    p.add_argument("--margin", type=bounded_float(0.0, 10.0), nargs="+", default=None,
                   help="bandwidth margins (default: the run's)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=predict)


def run(args):
    from benchfit.runner import run_campaign

    worst = 0
    for cfg in args.configs:
        try:
            res = run_campaign(cfg, out_dir=args.out, force=args.force, quiet=args.quiet, workers=args.workers)
        except BenchfitError as exc:
            sys.stderr.write(f"benchfit run: error: {exc}\n")
            worst = max(worst, 2)
            continue
        except Exception as exc:  # a computation that failed: report it, run the other campaigns
            sys.stderr.write(f"benchfit run: {cfg}: failed: {type(exc).__name__}: {exc}\n")
            worst = max(worst, 1)
            continue
        print(f"{res.run_dir}  ({res.status})")
        if "not determined" in res.status:
            worst = max(worst, 1)
    return worst


def stage(args):
    from benchfit.runner import run_stage

    if (args.stage in ("record", "operation-record")) != (args.record is not None):
        raise ParameterError("--record NAME goes with stage record or operation-record, and only with them")
    if args.gather and args.stage != "operation":
        raise ParameterError("--gather goes with stage operation")
    run_stage(args.stage, args.config, args.dir, workers=args.workers, record=args.record, gather=args.gather)
    print(f"{args.dir}: stage {args.stage}{' ' + args.record if args.record else ''} done")
    return 0


def validate(args):
    from benchfit.config import load_config
    from benchfit.stages.analysis import ingest

    worst = 0
    for cfg in args.configs:
        try:
            c = load_config(cfg)
            tables = ingest(c)
        except BenchfitError as exc:
            sys.stderr.write(f"benchfit validate: error: {exc}\n")
            worst = 2
            continue
        n = sum(len(t) for t in tables.values())
        excl = sum(len(t.excluded) for t in tables.values())
        print(f"{cfg}: valid ({len(tables)} files, {n} points, {excl} excluded by declared rules)")
    return worst


def schema(args):
    from benchfit.config import json_schema, markdown_reference

    if args.markdown:
        print(markdown_reference())
    else:
        print_json(json_schema())
    return 0


def synth(args):
    from benchfit.model.validation import check_params
    from benchfit.synth import TrueParameters
    from benchfit.synth.campaign import make_campaign
    from benchfit.synth.config_template import example_config_text

    check_params(args.eps, args.p, args.xi1, args.xi2)
    if args.mu <= 0 or any(w <= 0 for w in args.weights):
        raise ParameterError("mu and the weights must be > 0")
    if args.contact == "elastic" and args.kappa_contact is None:
        raise ParameterError("--contact elastic needs --kappa-contact K (kt / k1, e.g. 3)")
    if args.contact == "rigid" and args.kappa_contact is not None:
        raise ParameterError("--kappa-contact is the elastic contact's stiffness: add --contact elastic")
    truth = TrueParameters(eps=args.eps, p=args.p, xi1=args.xi1, xi2=args.xi2, mu=args.mu,
                           weights_g=tuple(args.weights),
                           kappa_contact=args.kappa_contact if args.contact == "elastic" else math.inf)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {out}: exists and is not a directory (the data files go in a folder)")
    if args.survey:
        from benchfit.synth.online import make_survey

        files, doc = make_survey(out, args.survey, seed=args.seed)
        print(f"wrote {len(files)} records and survey_truth.json to {out}; analyse them with:\n"
              f"  benchfit microphonics {out}/cav* --sample-rate {doc['sample_rate_hz']:g} --k-v-per-rad "
              f"{doc['k_v_per_rad']:g} --loaded-q {doc['loaded_q']:g} --f-r {doc['f_r_hz']:g} "
              f"--mode-hz {doc['mode_hz']:g} --grid --out {out}/survey")
        return 0
    cfg = Path(args.config) if args.config else None
    if cfg is not None and (cfg.is_dir() or (cfg.parent.exists() and not cfg.parent.is_dir())):
        raise ParameterError(f"--config {cfg}: expected a YAML file path")
    missing = [w for w in args.fixed_frequency if w not in truth.weights_g]
    if missing:
        raise ParameterError(f"--fixed-frequency {' '.join(f'{w:g}' for w in missing)}: not among --weights "
                             f"{' '.join(f'{w:g}' for w in truth.weights_g)}")
    files = make_campaign(out, truth, seed=args.seed, workers=args.workers, glitches=args.glitches,
                          repeats=args.repeats, fixed_frequency=tuple(args.fixed_frequency),
                          frequency_sweeps=args.frequency_sweeps, online_records=args.online_records or 4)
    print(f"wrote {len(files)} files to {out}")
    if cfg is not None:
        rel = out.resolve().relative_to(cfg.resolve().parent) if _inside(out, cfg) else out.resolve()
        cfg.parent.mkdir(parents=True, exist_ok=True)
        truth_doc = json.loads(files["truth"].read_text(encoding="utf-8"))
        names = [f"cav{k + 1}" for k in range(args.online_records or 4)]
        cfg.write_text(example_config_text(str(rel), truth.weights_g, args.seed, record_names=names,
                                           truth_doc=truth_doc, operation=args.online_records is not None))
        print(f"wrote {cfg} (runs go to {cfg.parent / 'runs'}; run it with: benchfit run {cfg})")
    else:
        print("no campaign config written (give --config FILE.yaml for one that benchfit run can use)")
    return 0


def _inside(out, cfg):
    try:
        Path(out).resolve().relative_to(Path(cfg).resolve().parent)
        return True
    except ValueError:
        return False


def predict(args):
    from benchfit.finished import load_finished_run
    from benchfit.projection.campaign import cavity, project_campaign
    from benchfit.stages import analysis

    if any(not (MIN_WEIGHT_G <= w <= MAX_WEIGHT_G) for w in args.weights):
        raise ParameterError(f"--weights: expected damper weights from {MIN_WEIGHT_G:g} to {MAX_WEIGHT_G:g} g, "
                             f"got {', '.join(f'{w:g}' for w in args.weights)}")
    if args.margin is not None and any(not (0 <= m <= 10) for m in args.margin):
        raise ParameterError(f"--margin: expected margins from 0 to 10, got {args.margin}")
    run = load_finished_run(args.run_dir)  # the run's own settings, even if the config file changed since
    rows = project_campaign(run.cfg, run.dfit, analysis.constants(run.cfg, run.cal), cavity(run.cfg),
                                  candidates=list(args.weights), margins=args.margin)
    caveat = run.caveat()
    if args.json:
        print_json(rows)
    else:
        print(f"projection from {run.path} ({run.dfit.free.name})")
        print(f"  {'weight g':>8} {'margin':>6} {'max det Hz':>10} {'95% interval':>17} {'bandwidth Hz':>12} "
              f"{'Q_L':>10} {'P_fwd W':>8}")
        for r in rows:
            print(f"  {r['weight_g']:>8g} {r['margin']:>6g} {r['max_detuning_hz']:>10.3f} "
                  f"{r['max_detuning_hz_lo']:>8.3f}..{r['max_detuning_hz_hi']:<8.3f} "
                  f"{r['loaded_bandwidth_hz']:>12.3f} {r['loaded_q']:>10.4g} {r['forward_power_w']:>8.1f}")
    if caveat:
        sys.stderr.write(f"benchfit predict: warning: {caveat}\n")
        return 1
    return 0
