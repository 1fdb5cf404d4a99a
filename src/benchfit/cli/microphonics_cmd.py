"""``benchfit microphonics``: analyse online phase-error records (one per cavity)."""

import argparse
import sys
from pathlib import Path

from benchfit.cli.campaign_cmd import MAX_WEIGHT_G, MIN_WEIGHT_G
from benchfit.cli.common import bounded_float, bounded_int, print_json
from benchfit.errors import InputError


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
    p.add_argument("--dataset", help="the array in an .npz or HDF5 record (default: the only one)")
    p.add_argument("--decimate", type=bounded_int(1, 1000), default=1,
                   help="decimate each record by this factor (anti-aliased) first")
    p.add_argument("--mode-hz", type=bounded_float(0.0, 1.0e4, low_inclusive=False),
                   help="the cold mode frequency to mark (default: from --run)")
    p.add_argument("--grid", action="store_true",
                   help="also write the survey: table, grid of cavities, spectrogram pages, survey.html")
    p.add_argument("--out", help="folder for the survey (default with --grid: ./microphonics_survey)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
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
    from benchfit.config.schema import default_of
    from benchfit.ingest import TableSpec, read_table
    from benchfit.ingest.records import sample_rate
    from benchfit.microphonics import analyse_record, place_on_bench_curve
    from benchfit.microphonics.analysis import check_mode_in_band
    from benchfit.microphonics.survey import survey_table
    from benchfit.progress import progress

    det = DetectorCalibration.from_coefficient(loaded_q=args.loaded_q, f_r_hz=args.f_r,
                                               k_v_per_rad=args.k_v_per_rad, offset_v=args.offset_v)
    placement, caveat, f_cold, tolerance = _bench(args) if args.run else (None, None, None, None)
    f_cold = args.mode_hz or f_cold
    out_dir = Path(args.out) if args.out else (Path("microphonics_survey") if args.grid else None)
    if out_dir is not None:
        from benchfit.report.survey import check_survey_folder

        check_survey_folder(out_dir)  # before any record is read
    names = _names([Path(p) for p in args.records])
    out = []
    for path, name in progress(list(zip(args.records, names, strict=True)), "records", args.quiet):
        cols = {"phase_v": _col(args.column)}
        if args.time_column is not None:
            cols["time_s"] = _col(args.time_column)
        t = read_table(TableSpec(path=Path(path), kind="phase_record", columns=cols, units={"phase_v": args.unit},
                                 dataset=args.dataset))
        fs = sample_rate(t, {"sample_rate_hz": args.sample_rate})
        try:
            if f_cold:  # where the mode is known (the run's bench, or --mode-hz), a record that cannot show it
                check_mode_in_band(name, f_cold, tolerance or default_of("microphonics", "mode_tolerance"),
                                   fs / args.decimate, args.decimate)
            ra = analyse_record(name, t.column("phase_v"), fs, det, decimation=args.decimate,
                                spectrogram_f_max_hz=3 * f_cold if f_cold else None)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from None
        if placement:
            place_on_bench_curve(ra, *placement)
        out.append(ra)
    table = survey_table(out)
    order = {n: k for k, n in enumerate(table["cavity"])}
    out.sort(key=lambda r: order[r.name])
    if out_dir is not None:
        from benchfit.report.survey import write_survey

        write_survey(out_dir, out, f_cold, title=f"benchfit microphonics survey: {len(out)} records")
    if args.json:
        print_json([r.to_dict() for r in out])
        return _warn(caveat)
    print(f"{'record':<16} {'rms Hz':>7} {'sigma Hz':>8} {'99% Hz':>7} {'peak Hz':>7} {'margin':>6}  "
          f"{'Gaussian':<8} {'regime':<8} dominant peaks")
    for r in table.itertuples():
        margin = f"{r.margin_to_slip_onset:.3g}" if r.margin_to_slip_onset is not None else "-"
        print(f"{r.cavity:<16} {r.rms_hz:>7.3f} {r.sigma_hz:>8.3f} {r.p99_hz:>7.3f} {r.peak_hz:>7.3f} {margin:>6}  "
              f"{'NO' if r.non_gaussian else 'yes':<8} {(r.regime or '-').split(' ')[0]:<8} {r.dominant_peaks}")
    mean = sum(r.rms_hz for r in out) / len(out)
    flagged = table.loc[table.non_gaussian, "cavity"].tolist()
    print(f"mean rms over {len(out)} records: {mean:.3f} Hz (Eq. 24 inverted exactly at Q_L = {args.loaded_q:g}); "
          f"non-Gaussian: {', '.join(flagged) if flagged else 'none'}")
    if out_dir is not None:
        print(f"survey written to {out_dir}/ (survey.html, survey.csv, survey.json, figures/)")
    return _warn(caveat)


def _names(paths):
    """A record's name is its file stem; stems that repeat get their folder in front."""
    stems = [p.stem for p in paths]
    return [f"{p.parent.name}/{p.stem}" if stems.count(p.stem) > 1 else p.stem for p in paths]


def _warn(caveat):
    if caveat:
        sys.stderr.write(f"benchfit microphonics: warning: {caveat}\n")
        return 1
    return 0


def _bench(args):
    """(slip-onset detuning, stick slope, force per hertz) of the installed damper from a finished run,
    and the run's caveat (None when its fit is determined)."""
    from benchfit.finished import load_finished_run
    from benchfit.microphonics.analysis import mode_tolerance
    from benchfit.projection.campaign import cavity, project_campaign
    from benchfit.stages import analysis
    from benchfit.stages.online import cold_common_mode_hz

    run = load_finished_run(args.run)
    cfg = run.cfg
    const = analysis.constants(cfg, run.cal)
    w = args.installed_weight
    if w is None:
        w = cfg.settings["projection"]["reference_weight_g"] or max(cfg.weights_g)
    row = project_campaign(cfg, run.dfit, const, cavity(cfg), [w], [0.0])[0]
    f = run.dfit.free
    zo = (f.value("xi1") + f.value("c")) * f.value("omega1")
    bench = (row["max_detuning_hz"], f.value("g") / (2 * zo), const.k1_n_per_m.value * 2 * zo / const.s_hz_per_m.value)
    f_cold = None
    if run.damper_off is not None and cfg.settings.get("microphonics"):
        f_cold = cold_common_mode_hz(cfg, run.dfit, run.damper_off)[2]
    return bench, run.caveat(), f_cold, mode_tolerance(cfg)
