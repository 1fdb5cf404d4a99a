"""The campaign runner: the only code that writes a run directory.

``runs_dir/<config stem>/run-NNN/`` is built in a hidden temporary directory and renamed into
place only when every stage has finished, so an interrupted run leaves nothing that looks
complete and never touches an earlier run. Stages whose inputs and settings did not change
are reused from the latest run (and the manifest says so); an unchanged campaign recomputes
nothing and points at the latest run.

Stages and their artifacts:

- analysis: ingest.json, calibration.json, data/*.csv, damper_off.json, damper_fit.json, fit.json
- project: projection.csv, projection.json
- report: figures/*.png|svg, report.html, report.md
"""

import errno
import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from benchfit import __version__
from benchfit.artifacts import (
    build_report_files,
    check_base,
    close_log,
    library_versions,
    run_logger,
    write_analysis,
    write_json,
    write_microphonics,
    write_operation,
    write_project,
    write_settings,
)
from benchfit.calibration import DetectorCalibration
from benchfit.config import load_config
from benchfit.errors import ConfigError
from benchfit.finished import read_json, sha256_file
from benchfit.fits.damper import DamperFit
from benchfit.fits.damper_off import DamperOffResult
from benchfit.ingest import read_table
from benchfit.microphonics.analysis import mode_tolerance
from benchfit.operation import RESULTS_REVISION as OPERATION_REVISION
from benchfit.operation.result import OperationResult
from benchfit.results import CampaignResult
from benchfit.stages import analysis, steps

ANALYSIS_FILES = ("ingest.json", "calibration.json", "damper_off.json", "damper_fit.json", "fit.json")
PROJECT_FILES = ("projection.csv", "projection.json")
MICROPHONICS_FILES = ("microphonics.json", "microphonics.csv")
OPERATION_FILES = ("operation.json", "operation.csv", "operation_loop.json", "operation_loop.csv")
REPORT_FILES = ("report.html", "report.md")


@dataclass
class RunResult:
    """What ``benchfit run`` did for one campaign; ``result`` holds its results (computed, or read back
    from the run it reused)."""

    config: Path
    run_dir: Path | None
    status: str  # "computed", "up to date", "failed"
    stages: dict = field(default_factory=dict)
    message: str = ""
    result: object = None


def _key(*parts):
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def stage_keys(cfg, input_hashes):
    """A key per stage from the settings and input hashes it depends on: equal keys, the stage is reused."""
    s = cfg.settings
    analysis_settings = {k: v for k, v in s.items() if k not in ("projection", "report", "output", "campaign",
                                                                  "truth", "microphonics")}
    bench_inputs = {k: v for k, v in input_hashes.items() if not k.startswith("record_") and k != "truth"}
    records = {k: v for k, v in input_hashes.items() if k.startswith("record_")}
    k_analysis = _key("analysis", __version__, analysis_settings, bench_inputs)
    k_project = _key("project", k_analysis, s["projection"], s["cavity"])
    keys = {"analysis": k_analysis, "project": k_project}
    if s.get("microphonics"):
        keys["microphonics"] = _key("microphonics", k_project, s["microphonics"], records)
        if s.get("operation"):
            keys["operation"] = _key("operation", OPERATION_REVISION, keys["microphonics"], s["operation"],
                                     s.get("rf"))
    last = keys.get("operation", keys.get("microphonics", k_project))
    keys["report"] = _key("report", last, s["report"], s["campaign"], input_hashes.get("truth"))
    return keys


def _latest_run(base: Path):
    runs = sorted(p for p in base.glob("run-[0-9][0-9][0-9]") if (p / "manifest.json").is_file())
    return runs[-1] if runs else None


def _next_run_name(base: Path):
    nums = [int(p.name[4:]) for p in base.glob("run-[0-9][0-9][0-9]*") if p.name[4:].isdigit()]
    return f"run-{(max(nums) + 1 if nums else 1):03d}"


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return False
    return True


def sweep_debris(base: Path):
    """Remove temporary run directories whose process is gone (a run killed by SIGKILL or a power cut).

    A temporary directory is ``.run-NNN.tmp-PID``; one whose PID is alive belongs to a run in progress
    and is left alone. Returns the directories removed.
    """
    removed = []
    for p in base.glob(".run-*.tmp-*"):
        pid = p.name.rsplit("-", 1)[-1]
        if not pid.isdigit() or int(pid) == os.getpid() or _pid_alive(int(pid)):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def _claim_run_name(tmp: Path, base: Path, name: str, manifest: dict):
    """Rename the finished temporary directory to the next free ``run-NNN``, atomically.

    Two runs of one campaign may finish together: ``rename`` onto an existing (non-empty) run directory
    fails, and the later run takes the next number (its manifest is rewritten to say so).
    """
    for _ in range(1000):
        final = base / name
        if not final.exists():
            try:
                os.rename(tmp, final)
                return name, final
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
        name = _next_run_name(base)
        manifest["run"] = name
        write_json(tmp / "manifest.json", manifest)
    raise OSError(f"{base}: could not claim a free run directory name")


def run_campaign(config_path, out_dir=None, force=False, quiet=False, workers=None):
    """Run one campaign end to end; return a :class:`RunResult` (errors propagate as exceptions).

    This is ``benchfit run``: :func:`benchfit.load_campaign` and :meth:`benchfit.Campaign.run` with a
    run directory.
    """
    from types import SimpleNamespace

    cfg = load_config(config_path)
    check_base(_runs_base(cfg, out_dir))  # a runs folder that cannot exist is said before any data is read
    loaded = SimpleNamespace(config=cfg, tables=analysis.ingest(cfg))  # every file checked before computing
    return run_loaded(loaded, out_dir=out_dir, force=force, quiet=quiet, workers=workers)


def _runs_base(cfg, out_dir):
    return (Path(out_dir) if out_dir else cfg.runs_dir) / cfg.path.stem


def run_loaded(campaign, out_dir=None, force=False, quiet=False, workers=None):
    """Run a loaded campaign (its ``config`` and checked ``tables``) into a run directory."""
    cfg, tables = campaign.config, campaign.tables
    base = _runs_base(cfg, out_dir)
    input_hashes = {name: sha256_file(spec.path) for name, spec in cfg.tables.items()}
    if cfg.settings.get("truth"):
        input_hashes["truth"] = sha256_file(cfg.settings["truth"])
    keys = stage_keys(cfg, input_hashes)
    _make_base(base)
    sweep_debris(base)
    prev = _latest_run(base)
    try:
        prev_manifest = json.loads((prev / "manifest.json").read_text()) if prev else None
    except (OSError, ValueError):
        prev, prev_manifest = None, None  # a damaged earlier run is not reused (and not touched)
    prev_keys = {k: v["key"] for k, v in prev_manifest["stages"].items()} if prev_manifest else {}
    if prev is not None and not force and prev_keys == keys:
        res = CampaignResult(config=cfg, tables=tables, workers=workers, run_dir=prev,
                             stages={k: "reused" for k in keys})
        try:
            for stage in ("analysis", "project", "microphonics", "operation"):
                if stage in keys:
                    _load_stage(prev, stage, res)
        except (OSError, ValueError, KeyError, TypeError):
            prev = None  # damaged: recompute into a new run, leave it as it is
        else:
            if not quiet:
                print(f"{cfg.path.name}: up to date, nothing recomputed: {prev}", file=sys.stderr)
            return RunResult(cfg.path, prev, _status(res, "up to date"), res.stages, result=res)

    name = _next_run_name(base)
    tmp = base / f".{name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    stages = {}
    log = None
    try:  # from the folder's creation on: a signal arriving at any point leaves nothing behind
        tmp.mkdir()
        log = run_logger(tmp / "run.log", quiet)
        log.info(f"benchfit {__version__}: campaign {cfg.name!r} from {cfg.path}")
        shutil.copyfile(cfg.path, tmp / "config.yaml")
        write_settings(tmp, cfg)
        res = CampaignResult(config=cfg, tables=tables, workers=workers, quiet=quiet)

        def reuse(st):
            return prev is not None and not force and prev_keys.get(st) == keys[st]

        plan = [("analysis", _stage_analysis), ("project", _stage_project)]
        if "microphonics" in keys:
            plan.append(("microphonics", _stage_microphonics))
        if "operation" in keys:
            plan.append(("operation", _stage_operation))
        plan.append(("report", _stage_report))
        for stage, fn in plan:
            t0 = time.perf_counter()
            reused = False
            if reuse(stage):
                try:
                    _load_stage(prev, stage, res)
                    _copy_stage(prev, tmp, stage)
                    reused = True
                except (OSError, ValueError, KeyError, TypeError) as exc:
                    log.info(f"{stage}: {prev.name} is damaged ({type(exc).__name__}), recomputing")
                    prev = None
            if reused:
                stages[stage] = {"key": keys[stage], "status": f"reused from {prev.name}", "wall_s": 0.0}
                log.info(f"{stage}: inputs and settings unchanged, reused from {prev.name}")
            else:
                fn(tmp, res, log)
                wall = time.perf_counter() - t0
                stages[stage] = {"key": keys[stage], "status": "computed", "wall_s": round(wall, 3)}
                log.info(f"{stage}: computed in {wall:.2f} s")
        manifest = {
            "benchfit": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "run": name,
            "campaign": cfg.name, "config": {"path": str(cfg.path), "sha256": sha256_file(cfg.path)},
            "inputs": {n: {"path": str(cfg.tables[n].path) if n in cfg.tables else cfg.settings["truth"],
                           "sha256": h} for n, h in input_hashes.items()},
            "versions": library_versions(), "stages": stages,
            "converged": res.fit_json["converged"], "warnings": res.fit_json["warnings"],
        }
        write_json(tmp / "manifest.json", manifest)
        for h in list(log.handlers):
            h.close()
            log.removeHandler(h)
        name, final = _claim_run_name(tmp, base, name, manifest)
    except BaseException:
        for h in list(log.handlers) if log is not None else []:
            h.close()
            log.removeHandler(h)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    status = _status(res, "computed")
    res.run_dir = final
    res.stages = {k: v["status"] for k, v in stages.items()}
    return RunResult(cfg.path, final, status, res.stages, result=res)


def _status(res, done):
    """What a run says of itself: ``done`` ("computed", "up to date"), and what its data do not determine (the
    CLI exits 1 on "not determined")."""
    if not res.fit_json["converged"]:
        return f"{done}, fit not determined (see the report)"
    excitation = res.operation.excitation if res.operation is not None else []
    refused = [e["record"] for e in excitation if not e.get("mode_accepted", True)]
    if refused:
        return f"{done}, excitation not determined for {', '.join(refused)}: no mode in the spectrum (see the report)"
    return done


def _make_base(base: Path):
    """Create the campaign's runs folder."""
    check_base(base)
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{base}: cannot create the runs folder ({exc.strerror})") from None


def _stage_analysis(d: Path, res, log):
    steps.compute_analysis(res, log)
    write_analysis(d, res)


def _stage_project(d: Path, res, log):
    steps.compute_projection(res, log)
    write_project(d, res)


def _stage_microphonics(d: Path, res, log):
    steps.compute_microphonics(res, log)
    write_microphonics(d, res)


def _stage_report(d: Path, res, log):
    build_report_files(d, res, log)


def _stage_operation(d: Path, res, log):
    steps.compute_operation(res, log)
    write_operation(d, res)


def _parts_fingerprint(d: Path, cfg):
    """What a per-record operation part was computed from: the settings and the fit (a part from other ones is
    stale)."""
    import hashlib

    h = hashlib.sha256(json.dumps(cfg.settings, sort_keys=True, default=str).encode())
    h.update((d / "damper_fit.json").read_bytes())
    return h.hexdigest()


def _stage_operation_record(d: Path, res, name):
    """One record's operation what-if into ``d/operation_records/<name>.json`` (a workflow engine runs one job per
    record, and the operation stage gathers them)."""
    if not res.config.settings.get("operation"):
        raise ConfigError(f"{res.config.path}: no operation section: there is no what-if to run per record")
    part = steps.operation_part(res, steps.operation_plan(res), [name])
    (d / "operation_records").mkdir(parents=True, exist_ok=True)
    write_json(d / "operation_records" / f"{name}.json",
                {"fingerprint": _parts_fingerprint(d, res.config), "record": name, "part": part})


def _operation_parts(d: Path, res):
    """The per-record operation parts, in the config's order; each must exist and be made from these settings and
    this fit."""
    cfg = res.config
    want = _parts_fingerprint(d, cfg)
    parts = []
    for rec in (cfg.settings.get("microphonics") or {}).get("records", []):
        p = d / "operation_records" / f"{rec['name']}.json"
        if not p.is_file():
            raise ConfigError(f"{d}: no operation part for record {rec['name']!r} (run stage operation-record "
                              f"--record {rec['name']} first)")
        doc = read_json(p)
        if doc.get("fingerprint") != want or doc.get("record") != rec["name"]:
            raise ConfigError(f"{p}: made from other settings or another fit; rerun stage operation-record "
                              f"--record {rec['name']}")
        parts.append(doc["part"])
    return parts


def _copy_stage(prev: Path, new: Path, stage):
    names = {"analysis": ANALYSIS_FILES + ("data",), "project": PROJECT_FILES, "microphonics": MICROPHONICS_FILES,
             "operation": OPERATION_FILES, "report": REPORT_FILES + ("figures",)}[stage]
    for n in names:
        src = prev / n
        if src.is_dir():
            shutil.copytree(src, new / n)
        elif src.is_file():
            shutil.copy2(src, new / n)


def _load_stage(prev: Path, stage, res):
    """Fill ``res`` with a stage's results read back from a run directory (stage reuse)."""
    if stage == "analysis":
        cal = DetectorCalibration.from_dict(json.loads((prev / "calibration.json").read_text()))
        res.calibration = cal
        res.converted = {p.stem: pd.read_csv(p) for p in sorted((prev / "data").glob("*.csv"))}
        res.damper_off = DamperOffResult.from_dict(json.loads((prev / "damper_off.json").read_text()))
        res.fit = DamperFit.from_dict(json.loads((prev / "damper_fit.json").read_text()))
        res.constants = analysis.constants(res.config, cal)
        res.fit_json = json.loads((prev / "fit.json").read_text())
    elif stage == "project":
        res.projection_rows = json.loads((prev / "projection.json").read_text())["rows"]
    elif stage == "microphonics":
        res.microphonics = json.loads((prev / "microphonics.json").read_text())
    elif stage == "operation":
        loop_json = prev / "operation_loop.json"
        res.operation = OperationResult.from_dict(json.loads((prev / "operation.json").read_text()),
                                                  json.loads(loop_json.read_text()) if loop_json.is_file() else None)


STAGES = ("analysis", "project", "microphonics", "operation", "report")


def run_stage(stage, config_path, directory, workers=None, quiet=True, record=None, gather=False):
    """Run one stage into ``directory`` (a workflow engine owns it), reading earlier stages from it.

    This is the entry point of the Snakemake workflow in ``pipeline/``: one rule per stage, and the
    ``record`` stage once per online record (``records/<name>.json``, gathered by the microphonics
    stage), so that a survey of many cavities spreads over a cluster.
    The microphonics and operation stages write ``{"configured": false}`` for a campaign without them.
    The ``operation-record`` stage is the operation what-if of one record (``operation_records/<name>.json``);
    the operation stage with ``gather`` makes the decision from those of every record instead of computing them.
    """
    extra = ("record", "operation-record")
    if stage not in STAGES + extra:
        raise ConfigError(f"unknown stage {stage!r}; expected one of {', '.join(STAGES + extra)}")
    if stage == "record":
        return _run_record_stage(config_path, Path(directory), record)
    if gather and stage != "operation":
        raise ConfigError("gather goes with the operation stage only")
    cfg = load_config(config_path)
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{d}: exists and is not a directory (--dir is the campaign's working folder)")
    if (d / "manifest.json").is_file():
        raise ConfigError(f"{d}: a finished run directory (it has a manifest.json); stages write into a working "
                          f"folder of their own, never into a run")
    # read only the tables the stage uses (the online records are large and only one stage needs them)
    wanted = {"analysis": lambda n: not n.startswith("record_"), "project": lambda n: False,
              "microphonics": lambda n: n.startswith("record_"), "operation": lambda n: n.startswith("record_"),
              "operation-record": lambda n: n == f"record_{record}", "report": lambda n: n == "calibration"}[stage]
    if stage == "operation" and gather:
        wanted = lambda n: False  # noqa: E731  (the parts are read instead of the records)
    if stage == "operation-record":
        names = [r["name"] for r in (cfg.settings.get("microphonics") or {}).get("records", [])]
        if record not in names:
            raise ConfigError(f"{cfg.path}: no online record named {record!r}; the records are "
                              f"{', '.join(map(repr, names)) or 'none'}")
    position = STAGES.index("operation" if stage == "operation-record" else stage)
    for before in STAGES[:position]:  # what must have run here, said before anything is written
        if before not in ("microphonics", "operation"):
            _require(d, before)
    analysed = _record_results(d, cfg) if stage == "microphonics" else {}
    tables = {n: read_table(spec) for n, spec in cfg.tables.items() if wanted(n) and n[len("record_"):] not in analysed}
    d.mkdir(parents=True, exist_ok=True)
    log = run_logger(d / (f"{stage}-{record}.log" if stage == "operation-record" else f"{stage}.log"), quiet)
    res = CampaignResult(config=cfg, tables=tables, workers=workers, analysed_records=analysed)
    try:
        for before in STAGES[:position]:
            if before in ("microphonics", "operation"):
                path = d / f"{before}.json"
                doc = json.loads(path.read_text()) if path.is_file() else {}
                if doc.get("configured", True) and doc:
                    if before == "operation":  # with its RF loop, as a run's stage reuse reads it
                        _load_stage(d, "operation", res)
                    else:
                        res.microphonics = doc
                continue
            _load_stage(d, before, res)
        if stage == "operation-record":
            _stage_operation_record(d, res, record)
        elif stage in ("microphonics", "operation") and not cfg.settings.get(stage):
            write_json(d / f"{stage}.json", {"configured": False})
        elif stage == "operation" and gather:
            steps.compute_operation(res, log, parts=_operation_parts(d, res))
            write_operation(d, res)
        else:
            if stage == "analysis":
                if (d / "data").exists():
                    shutil.rmtree(d / "data")
                write_settings(d, cfg)
            {"analysis": _stage_analysis, "project": _stage_project, "microphonics": _stage_microphonics,
             "operation": _stage_operation, "report": _stage_report}[stage](d, res, log)
    finally:
        close_log(log)


def _run_record_stage(config_path, d: Path, name):
    """One online record on its own into ``d/records/<name>.json`` (needs the analysis stage's results)."""
    from benchfit.stages import online

    cfg = load_config(config_path)
    recs = {r["name"]: r for r in (cfg.settings.get("microphonics") or {}).get("records", [])}
    if name not in recs:
        raise ConfigError(f"{cfg.path}: no online record named {name!r}; the records are "
                          f"{', '.join(map(repr, recs)) or 'none'}")
    _require(d, "analysis")
    res = CampaignResult(config=cfg, tables={})
    _load_stage(d, "analysis", res)
    table = read_table(cfg.tables[f"record_{name}"])
    f_cold = online.cold_common_mode_hz(cfg, res.fit, res.damper_off)[2]
    ra = online.analyse_one(recs[name], table, online.online_detector(cfg), f_cold, mode_tolerance(cfg))
    (d / "records").mkdir(parents=True, exist_ok=True)
    write_json(d / "records" / f"{name}.json", ra.to_dict(with_arrays=True))


def _record_results(d: Path, cfg):
    """The per-record results a batch workflow left in ``d/records/``, by name (those that exist)."""
    from benchfit.microphonics import RecordAnalysis

    out = {}
    for rec in (cfg.settings.get("microphonics") or {}).get("records", []):
        p = d / "records" / f"{rec['name']}.json"
        if p.is_file():
            out[rec["name"]] = RecordAnalysis.from_dict(read_json(p))
    return out


def _require(d, stage):
    need = {"analysis": "damper_fit.json", "project": "projection.json"}[stage]
    if not (d / need).is_file():
        raise ConfigError(f"{d}: stage {stage!r} has not run here (no {need})")
