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


def _write_json(path, obj):
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(_finite(obj), indent=2, allow_nan=False, default=_json_default))
    os.replace(tmp, path)


def _finite(obj):
    """The object with every non-finite float as null: JSON has no NaN, and a number that is not one is
    reported as missing (the determination gate says why), never as a crash after the work is done."""
    import numpy as np

    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def _json_default(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _versions():
    out = {"benchfit": __version__, "python": platform.python_version()}
    for d in DEPENDENCIES:
        try:
            out[d] = metadata.version(d)
        except metadata.PackageNotFoundError:
            out[d] = None
    return out


def _logger(log_path, quiet):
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


def _close(log):
    for h in list(log.handlers):
        h.close()
        log.removeHandler(h)


def _check_base(base: Path):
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
    _write_json(d / "settings.json", {"config": str(cfg.path), "settings": cfg.settings,
                                      "weights_g": list(cfg.weights_g)})


def _write_analysis(d: Path, res):
    """ingest.json, calibration.json, data/*.csv, damper_off.json, damper_fit.json, fit.json."""
    ingest_doc = {name: {"file": str(t.path), "kind": t.kind, "points": len(t), "excluded": t.excluded}
                  for name, t in res.tables.items()}
    (d / "data").mkdir(exist_ok=True)
    for name, df in res.converted.items():
        _write_csv(d / "data" / f"{name}.csv", df)
    _write_json(d / "ingest.json", ingest_doc)
    _write_json(d / "calibration.json", res.calibration.to_dict())
    _write_json(d / "damper_off.json", res.damper_off.to_dict())
    _write_json(d / "damper_fit.json", res.fit.to_dict())
    _write_json(d / "fit.json", res.fit_json)


def _write_csv(path, df):
    tmp = path.with_name(path.name + ".part")
    df.to_csv(tmp, index=False, float_format="%.10g")
    os.replace(tmp, path)


def _write_project(d: Path, res):
    """projection.csv and projection.json."""
    _write_csv(d / "projection.csv", res.projection)
    _write_json(d / "projection.json", {"rows": res.projection_rows, "cavity": cavity(res.config).__dict__})


def _write_microphonics(d: Path, res):
    """microphonics.json (with the arrays the report plots) and microphonics.csv (one row per record)."""
    doc = res.microphonics
    _write_json(d / "microphonics.json", doc)
    table = pd.DataFrame([{k: v for k, v in r.items() if not isinstance(v, (dict, list))} |  # scalars only
                          {"non_gaussian": bool((r.get("gaussianity") or {}).get("non_gaussian", False)),
                           "regime": r["placement"]["regime"],
                           "margin_to_slip_onset": r["placement"]["margin_to_slip_onset"],
                           "main_peak_hz": r["peaks"][0]["freq_hz"] if r["peaks"] else None}
                          for r in doc["records"]])
    _write_csv(d / "microphonics.csv", table)


def _write_operation(d: Path, res):
    """operation.json (excitation per record, every prediction, the closure, the margins) and operation.csv
    (one row per record, weight, dim and scale)."""
    doc = res.operation.to_dict()
    loop = doc.pop("loop", None)
    _write_json(d / "operation.json", doc)
    _write_csv(d / "operation.csv", pd.DataFrame(doc["rows"]))
    if loop is not None:  # the RF loop (rf: section): operation_loop.json and .csv, one row per record, weight, dim, Q
        from benchfit.operation.loop import LOOP_COLUMNS

        _write_json(d / "operation_loop.json", loop)
        _write_csv(d / "operation_loop.csv", pd.DataFrame(loop["rows"]).reindex(columns=list(LOOP_COLUMNS)))


def _stage_report(d: Path, res, log):
    from benchfit.report import build_report

    build_report(d, res, log)


def write_result(res, path: Path):
    """Every artifact of a run directory, from a computed :class:`CampaignResult`, into the new folder
    ``path`` (built beside it and renamed into place, as a run is)."""
    path = Path(path)
    if path.exists():
        raise ConfigError(f"{path}: exists already; to_dir writes a new folder and overwrites nothing")
    _check_base(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.mkdir()
    log = _logger(tmp / "run.log", True)
    try:
        if res.config.path.is_file():
            shutil.copyfile(res.config.path, tmp / "config.yaml")
        write_settings(tmp, res.config)
        _write_analysis(tmp, res)
        _write_project(tmp, res)
        if res.microphonics:
            _write_microphonics(tmp, res)
        if res.operation:
            _write_operation(tmp, res)
        _stage_report(tmp, res, log)
        _write_json(tmp / "manifest.json", {
            "benchfit": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "run": path.name,
            "campaign": res.config.name, "config": {"path": str(res.config.path)}, "versions": _versions(),
            "stages": {k: {"status": "computed in memory"} for k in ("analysis", "project", "report")},
            "converged": res.fit_json["converged"], "warnings": res.fit_json["warnings"]})
        _close(log)
        os.rename(tmp, path)
    except BaseException:
        _close(log)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def write_report(res, path: Path):
    """report.html, report.md and figures/ of a computed :class:`CampaignResult`, into the folder ``path``."""
    path = Path(path)
    _check_base(path)
    path.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger("benchfit.report")
    log.addHandler(logging.NullHandler())
    _stage_report(path, res, log)
    return path
