"""A finished run directory read back: what later commands (``predict``, ``operate``, ``microphonics --run``) take
from it, each file checked (a missing, truncated or foreign one is one :class:`~benchfit.errors.ConfigError`), and
the run's config compared with the file it came from (a finished run is read-only)."""

import hashlib
import json
import reprlib
from dataclasses import dataclass
from pathlib import Path

from benchfit.artifacts import finite, json_default
from benchfit.calibration import DetectorCalibration
from benchfit.config import load_config
from benchfit.errors import ConfigError
from benchfit.fits.damper import DamperFit
from benchfit.fits.damper_off import DamperOffResult


def sha256_file(path):
    """SHA-256 of a file's bytes (the manifest's record of every input)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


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
    return json.loads(json.dumps(finite(cfg.settings), default=json_default))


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


def read_json(path: Path):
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
        doc = read_json(d / "settings.json")
        cfg = CampaignConfig(path=Path(doc["config"]), settings=doc["settings"], tables={},
                             weights_g=tuple(doc["weights_g"]))
        dfit = DamperFit.from_dict(read_json(d / "damper_fit.json"))
        cal = DetectorCalibration.from_dict(read_json(d / "calibration.json"))
        fitjson = read_json(d / "fit.json")
        if not isinstance(fitjson["converged"], bool):  # a fit.json without its verdict is not a benchfit run
            raise ConfigError(f"{d / 'fit.json'}: converged is {fitjson['converged']!r}, not true or false; the run "
                              "directory is damaged, rerun the campaign")
        manifest = read_json(d / "manifest.json")
        off = DamperOffResult.from_dict(read_json(d / "damper_off.json")) if (d / "damper_off.json").is_file() \
            else None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{d}: a run file lacks what benchfit wrote there ({type(exc).__name__}: {exc}); "
                          f"rerun the campaign") from None
    return FinishedRun(path=d, cfg=cfg, dfit=dfit, cal=cal, fitjson=fitjson, damper_off=off, manifest=manifest)
