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
import logging
import os
import platform
import reprlib
import shutil
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import pandas as pd

from benchfit import __version__
from benchfit.calibration import DetectorCalibration
from benchfit.config import load_config
from benchfit.errors import ConfigError
from benchfit.fits.damper import DamperFit
from benchfit.ingest import read_table
from benchfit.operation import RESULTS_REVISION as OPERATION_REVISION
from benchfit.results import CampaignResult, DamperOffResult
from benchfit.stages import analysis, steps

ANALYSIS_FILES = ("ingest.json", "calibration.json", "damper_off.json", "damper_fit.json", "fit.json")
PROJECT_FILES = ("projection.csv", "projection.json")
MICROPHONICS_FILES = ("microphonics.json", "microphonics.csv")
OPERATION_FILES = ("operation.json", "operation.csv", "operation_loop.json", "operation_loop.csv")
REPORT_FILES = ("report.html", "report.md")
DEPENDENCIES = ("numpy", "scipy", "pandas", "lmfit", "PyYAML", "matplotlib")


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


def sha256_file(path):
    """SHA-256 of a file's bytes (the manifest's record of every input)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _key(*parts):
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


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
        _write_json(tmp / "manifest.json", manifest)
    raise OSError(f"{base}: could not claim a free run directory name")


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


def run_campaign(config_path, out_dir=None, force=False, quiet=False, workers=None):
    """Run one campaign end to end; return a :class:`RunResult` (errors propagate as exceptions).

    This is ``benchfit run``: :func:`benchfit.load_campaign` and :meth:`benchfit.Campaign.run` with a
    run directory.
    """
    from types import SimpleNamespace

    cfg = load_config(config_path)
    _check_base(_runs_base(cfg, out_dir))  # a runs folder that cannot exist is said before any data is read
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
        log = _logger(tmp / "run.log", quiet)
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
            "versions": _versions(), "stages": stages,
            "converged": res.fit_json["converged"], "warnings": res.fit_json["warnings"],
        }
        _write_json(tmp / "manifest.json", manifest)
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
    refused = [e["record"] for e in (res.operation or {}).get("excitation", []) if not e.get("mode_accepted", True)]
    if refused:
        return f"{done}, excitation not determined for {', '.join(refused)}: no mode in the spectrum (see the report)"
    return done


def _check_base(base: Path):
    """A path in the way of the runs folder that is not a folder is a config error."""
    for parent in (base, *base.parents):
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"{parent}: exists and is not a directory (the runs folder goes there; set "
                              f"output.runs_dir or --out to a folder)")
        if parent.is_dir():
            break


def _make_base(base: Path):
    """Create the campaign's runs folder."""
    _check_base(base)
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{base}: cannot create the runs folder ({exc.strerror})") from None


def write_settings(d: Path, cfg):
    """The validated settings of the run, so that later commands (predict) need not re-read a config
    that may have changed since."""
    _write_json(d / "settings.json", {"config": str(cfg.path), "settings": cfg.settings,
                                      "weights_g": list(cfg.weights_g)})


@dataclass
class FinishedRun:
    """What later commands (predict, microphonics --run) read from a finished run directory."""

    path: Path
    cfg: object  # CampaignConfig from settings.json
    dfit: DamperFit
    cal: DetectorCalibration
    fitjson: dict
    damper_off: DamperOffResult | None = None
    manifest: dict | None = None

    @property
    def determined(self):
        return bool(self.fitjson.get("converged"))

    def caveat(self):
        """One line saying the run's fit is not determined, or None when it is."""
        if self.determined:
            return None
        why = (self.fitjson.get("determination") or {}).get("not_determined") or ["the fit did not converge"]
        return (f"the fit in {self.path} is not determined by its data ({why[0]}"
                + (f"; and {len(why) - 1} more" if len(why) > 1 else "") + "): these numbers are for diagnosis only")

    def live_config(self, table_names=()):
        """The run's config read again from its file, for the data files it names (operate reads the online
        records), refused unless its settings are the run's and each file in ``table_names`` is the one the run
        read (its SHA-256 in the manifest): a finished run is read-only, its numbers are never mixed with changed
        inputs."""
        path = self.cfg.path
        if not path.is_file():
            raise ConfigError(f"{self.path}: the run's config {path} is gone: rerun the campaign")
        live = load_config(path)
        changed = _first_difference(self.cfg.settings, normalised_settings(live))
        if changed:
            raise ConfigError(f"{self.path}: {path} changed since the run ({changed}); the run is read-only: "
                              "rerun the campaign (benchfit run) for the config as it is")
        inputs = (self.manifest or {}).get("inputs", {})
        for name in table_names:
            spec = live.tables[name]
            recorded = (inputs.get(name) or {}).get("sha256")
            if recorded is None:
                raise ConfigError(f"{self.path}: manifest.json has no hash of {spec.path}: rerun the campaign")
            if sha256_file(spec.path) != recorded:
                raise ConfigError(f"{self.path}: {spec.path} changed since the run (its SHA-256 is not the "
                                  "manifest's); the run is read-only: rerun the campaign for the data as they are")
        return live


def normalised_settings(cfg):
    """A config's validated settings as settings.json records them (JSON types, non-finite numbers null)."""
    return json.loads(json.dumps(_finite(cfg.settings), default=_json_default))


def _first_difference(old, new, path=""):
    """The first key path where two JSON documents differ, with both values ("a.b[2]: 1 then, 5 now"), or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            if k not in old or k not in new:
                return f"{path + '.' if path else ''}{k}: {'added' if k not in old else 'removed'}"
            d = _first_difference(old[k], new[k], f"{path + '.' if path else ''}{k}")
            if d:
                return d
        return None
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return f"{path}: {len(old)} entries then, {len(new)} now"
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            d = _first_difference(a, b, f"{path}[{i}]")
            if d:
                return d
        return None
    if old != new:
        return f"{path}: {reprlib.repr(old)} then, {reprlib.repr(new)} now"
    return None


def _reject_constant(name):
    raise ValueError(f"{name} is not a number benchfit writes")


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror if isinstance(exc, OSError) else exc})") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg}); the run directory is "
                          f"damaged, rerun the campaign") from None
    except ValueError as exc:  # NaN or Infinity: benchfit writes null for a number that is not one
        raise ConfigError(f"{path}: {exc}; the run directory is damaged, rerun the campaign") from None


def load_finished_run(d) -> FinishedRun:
    """Read a finished run directory; a missing, truncated or foreign file is one :class:`ConfigError`."""
    from benchfit.config.load import CampaignConfig
    d = Path(d)
    if not d.is_dir():
        raise ConfigError(f"{d}: not a directory (expected a finished benchfit run directory)")
    for n in ("damper_fit.json", "calibration.json", "settings.json", "manifest.json", "fit.json"):
        if not (d / n).is_file():
            raise ConfigError(f"{d}: not a finished benchfit run directory (no {n})")
    try:
        doc = _read_json(d / "settings.json")
        cfg = CampaignConfig(path=Path(doc["config"]), settings=doc["settings"], tables={},
                             weights_g=tuple(doc["weights_g"]))
        dfit = DamperFit.from_dict(_read_json(d / "damper_fit.json"))
        cal = DetectorCalibration.from_dict(_read_json(d / "calibration.json"))
        fitjson = _read_json(d / "fit.json")
        if not isinstance(fitjson["converged"], bool):  # a fit.json without its verdict is not a benchfit run
            raise ConfigError(f"{d / 'fit.json'}: converged is {fitjson['converged']!r}, not true or false; the run "
                              "directory is damaged, rerun the campaign")
        manifest = _read_json(d / "manifest.json")
        off = DamperOffResult.from_dict(_read_json(d / "damper_off.json")) if (d / "damper_off.json").is_file() \
            else None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{d}: a run file lacks what benchfit wrote there ({type(exc).__name__}: {exc}); "
                          f"rerun the campaign") from None
    return FinishedRun(path=d, cfg=cfg, dfit=dfit, cal=cal, fitjson=fitjson, damper_off=off, manifest=manifest)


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
    _write_json(d / "projection.json", {"rows": res.projection_rows, "cavity": analysis.cavity(res.config).__dict__})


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


def _stage_analysis(d: Path, res, log):
    steps.compute_analysis(res, log)
    _write_analysis(d, res)


def _stage_project(d: Path, res, log):
    steps.compute_projection(res, log)
    _write_project(d, res)


def _stage_microphonics(d: Path, res, log):
    steps.compute_microphonics(res, log)
    _write_microphonics(d, res)


def _write_operation(d: Path, res):
    """operation.json (excitation per record, every prediction, the closure, the margins) and operation.csv
    (one row per record, weight, dim and scale)."""
    doc = dict(res.operation)
    loop = doc.pop("loop", None)
    _write_json(d / "operation.json", doc)
    _write_csv(d / "operation.csv", pd.DataFrame(doc["rows"]))
    if loop is not None:  # the RF loop (rf: section): operation_loop.json and .csv, one row per record, weight, dim, Q
        from benchfit.operation.loop import LOOP_COLUMNS

        _write_json(d / "operation_loop.json", loop)
        _write_csv(d / "operation_loop.csv", pd.DataFrame(loop["rows"]).reindex(columns=list(LOOP_COLUMNS)))


def _stage_operation(d: Path, res, log):
    steps.compute_operation(res, log)
    _write_operation(d, res)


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
    _write_json(d / "operation_records" / f"{name}.json",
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
        doc = _read_json(p)
        if doc.get("fingerprint") != want or doc.get("record") != rec["name"]:
            raise ConfigError(f"{p}: made from other settings or another fit; rerun stage operation-record "
                              f"--record {rec['name']}")
        parts.append(doc["part"])
    return parts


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


def _close(log):
    for h in list(log.handlers):
        h.close()
        log.removeHandler(h)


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
        res.operation = json.loads((prev / "operation.json").read_text())
        if (prev / "operation_loop.json").is_file():
            res.operation["loop"] = json.loads((prev / "operation_loop.json").read_text())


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
    log = _logger(d / (f"{stage}-{record}.log" if stage == "operation-record" else f"{stage}.log"), quiet)
    res = CampaignResult(config=cfg, tables=tables, workers=workers, analysed_records=analysed)
    try:
        for before in STAGES[:position]:
            if before in ("microphonics", "operation"):
                path = d / f"{before}.json"
                doc = json.loads(path.read_text()) if path.is_file() else {}
                if doc.get("configured", True) and doc:
                    setattr(res, before, doc)
                continue
            _load_stage(d, before, res)
        if stage == "operation-record":
            _stage_operation_record(d, res, record)
        elif stage in ("microphonics", "operation") and not cfg.settings.get(stage):
            _write_json(d / f"{stage}.json", {"configured": False})
        elif stage == "operation" and gather:
            steps.compute_operation(res, log, parts=_operation_parts(d, res))
            _write_operation(d, res)
        else:
            if stage == "analysis":
                if (d / "data").exists():
                    shutil.rmtree(d / "data")
                write_settings(d, cfg)
            {"analysis": _stage_analysis, "project": _stage_project, "microphonics": _stage_microphonics,
             "operation": _stage_operation, "report": _stage_report}[stage](d, res, log)
    finally:
        _close(log)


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
    ra = online.analyse_one(recs[name], table, online.online_detector(cfg), f_cold, online.mode_tolerance(cfg))
    (d / "records").mkdir(parents=True, exist_ok=True)
    _write_json(d / "records" / f"{name}.json", ra.to_dict(with_arrays=True))


def _record_results(d: Path, cfg):
    """The per-record results a batch workflow left in ``d/records/``, by name (those that exist)."""
    from benchfit.microphonics import RecordAnalysis

    out = {}
    for rec in (cfg.settings.get("microphonics") or {}).get("records", []):
        p = d / "records" / f"{rec['name']}.json"
        if p.is_file():
            out[rec["name"]] = RecordAnalysis.from_dict(_read_json(p))
    return out


def _require(d, stage):
    need = {"analysis": "damper_fit.json", "project": "projection.json"}[stage]
    if not (d / need).is_file():
        raise ConfigError(f"{d}: stage {stage!r} has not run here (no {need})")
