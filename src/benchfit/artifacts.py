"""The files of a run directory: how each stage's results are written (JSON with no NaN, CSV, the report), and
a computed :class:`~benchfit.results.CampaignResult` written whole into a new folder (:func:`write_result`) or its
report alone (:func:`write_report`). The runner (:mod:`benchfit.runner`) decides what runs and where; this module
only writes."""

import json
import logging
import os
import platform
import shutil
import sys
import time
from importlib import metadata
from pathlib import Path

import pandas as pd

from benchfit import __version__
from benchfit.errors import ConfigError
from benchfit.projection.campaign import cavity

DEPENDENCIES = ("numpy", "scipy", "pandas", "lmfit", "PyYAML", "matplotlib")


def write_json(path, obj):
    """``obj`` as JSON into ``path``, non-finite numbers null, written beside it and renamed into place."""
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(finite(obj), indent=2, allow_nan=False, default=json_default))
    os.replace(tmp, path)


def finite(obj):
    """The object with every non-finite float as null: JSON has no NaN, and a number that is not one is
    reported as missing (the determination gate says why), never as a crash after the work is done."""
    import numpy as np

    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite(obj.tolist())
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def json_default(o):
    """What ``json.dumps`` cannot write itself: numpy scalars and arrays, paths."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def library_versions():
    """benchfit's, Python's and each dependency's version, for the manifest."""
    out = {"benchfit": __version__, "python": platform.python_version()}
    for d in DEPENDENCIES:
        try:
            out[d] = metadata.version(d)
        except metadata.PackageNotFoundError:
            out[d] = None
    return out


def run_logger(log_path, quiet):
    """A run's log: into ``log_path``, and to stderr unless ``quiet``."""
    log = logging.getLogger(f"benchfit.run.{log_path}")
    log.setLevel(logging.INFO)
    log.handlers.clear()
    log.propagate = False
    fh = logging.FileHandler(log_path, encoding="utf-8")
    fh.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    log.addHandler(fh)
    if not quiet:
        sh = logging.StreamHandler(sys.stderr)
        sh.setFormatter(logging.Formatter("  %(message)s"))
        log.addHandler(sh)
    return log


def close_log(log):
    """Close and detach every handler of a run's log."""
    for h in list(log.handlers):
        h.close()
        log.removeHandler(h)


def check_base(base: Path):
    """A path in the way of the runs folder that is not a folder is a config error."""
    for parent in (base, *base.parents):
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"{parent}: exists and is not a directory (the runs folder goes there; set "
                              f"output.runs_dir or --out to a folder)")
        if parent.is_dir():
            break


def write_settings(d: Path, cfg):
    """The validated settings of the run, so that later commands (predict) need not re-read a config
    that may have changed since."""
    write_json(d / "settings.json", {"config": str(cfg.path), "settings": cfg.settings,
                                      "weights_g": list(cfg.weights_g)})


def write_analysis(d: Path, res):
    """ingest.json, calibration.json, data/*.csv, damper_off.json, damper_fit.json, fit.json."""
    ingest_doc = {name: {"file": str(t.path), "kind": t.kind, "points": len(t), "excluded": t.excluded}
                  for name, t in res.tables.items()}
    (d / "data").mkdir(exist_ok=True)
    for name, df in res.converted.items():
        write_csv(d / "data" / f"{name}.csv", df)
    write_json(d / "ingest.json", ingest_doc)
    write_json(d / "calibration.json", res.calibration.to_dict())
    write_json(d / "damper_off.json", res.damper_off.to_dict())
    write_json(d / "damper_fit.json", res.fit.to_dict())
    write_json(d / "fit.json", res.fit_json)


def write_csv(path, df):
    """A DataFrame as CSV (10 significant digits), written beside ``path`` and renamed into place."""
    tmp = path.with_name(path.name + ".part")
    df.to_csv(tmp, index=False, float_format="%.10g")
    os.replace(tmp, path)


def write_project(d: Path, res):
    """projection.csv and projection.json."""
    write_csv(d / "projection.csv", res.projection)
    write_json(d / "projection.json", {"rows": res.projection_rows, "cavity": cavity(res.config).__dict__})


def write_microphonics(d: Path, res):
    """microphonics.json (with the arrays the report plots) and microphonics.csv (one row per record)."""
    doc = res.microphonics
    write_json(d / "microphonics.json", doc)
    table = pd.DataFrame([{k: v for k, v in r.items() if not isinstance(v, (dict, list))} |  # scalars only
                          {"non_gaussian": bool((r.get("gaussianity") or {}).get("non_gaussian", False)),
                           "regime": r["placement"]["regime"],
                           "margin_to_slip_onset": r["placement"]["margin_to_slip_onset"],
                           "main_peak_hz": r["peaks"][0]["freq_hz"] if r["peaks"] else None}
                          for r in doc["records"]])
    write_csv(d / "microphonics.csv", table)


def write_operation(d: Path, res):
    """operation.json (excitation per record, every prediction, the closure, the margins) and operation.csv
    (one row per record, weight, dim and scale)."""
    doc = res.operation.to_dict()
    loop = doc.pop("loop", None)
    write_json(d / "operation.json", doc)
    write_csv(d / "operation.csv", pd.DataFrame(doc["rows"]))
    if loop is not None:  # the RF loop (rf: section): operation_loop.json and .csv, one row per record, weight, dim, Q
        from benchfit.operation.loop import LOOP_COLUMNS

        write_json(d / "operation_loop.json", loop)
        write_csv(d / "operation_loop.csv", pd.DataFrame(loop["rows"]).reindex(columns=list(LOOP_COLUMNS)))


def build_report_files(d: Path, res, log):
    """The report (report.html, report.md, figures/) of ``res`` into the folder ``d``."""
    from benchfit.report import build_report

    build_report(d, res, log)


def write_result(res, path: Path):
    """Every artifact of a run directory, from a computed :class:`CampaignResult`, into the new folder
    ``path`` (built beside it and renamed into place, as a run is)."""
    path = Path(path)
    if path.exists():
        raise ConfigError(f"{path}: exists already; to_dir writes a new folder and overwrites nothing")
    check_base(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.mkdir()
    log = run_logger(tmp / "run.log", True)
    try:
        if res.config.path.is_file():
            shutil.copyfile(res.config.path, tmp / "config.yaml")
        write_settings(tmp, res.config)
        write_analysis(tmp, res)
        write_project(tmp, res)
        if res.microphonics:
            write_microphonics(tmp, res)
        if res.operation:
            write_operation(tmp, res)
        build_report_files(tmp, res, log)
        write_json(tmp / "manifest.json", {
            "benchfit": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "run": path.name,
            "campaign": res.config.name, "config": {"path": str(res.config.path)}, "versions": library_versions(),
            "stages": {k: {"status": "computed in memory"} for k in ("analysis", "project", "report")},
            "converged": res.fit_json["converged"], "warnings": res.fit_json["warnings"]})
        close_log(log)
        os.rename(tmp, path)
    except BaseException:
        close_log(log)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def write_report(res, path: Path):
    """report.html, report.md and figures/ of a computed :class:`CampaignResult`, into the folder ``path``."""
    path = Path(path)
    check_base(path)
    path.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger("benchfit.report")
    log.addHandler(logging.NullHandler())
    build_report_files(path, res, log)
    return path
