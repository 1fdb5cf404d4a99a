"""Load and validate a campaign YAML in full before anything is computed.

Every error is one :class:`ConfigError` line naming the file, the key path (and the YAML
line where known) and what was expected; an unknown key suggests the nearest valid one.
Paths are resolved relative to the config file and must exist.
"""

import difflib
import math
import reprlib
from dataclasses import dataclass
from pathlib import Path

import yaml

from benchfit.config.schema import CAMPAIGN, SCHEMA_VERSION, Field, Section
from benchfit.config.schema import PRECISION_FIRST_BATCH as FIRST_BATCH
from benchfit.config.typed import typed_entry
from benchfit.errors import ConfigError
from benchfit.ingest.readers import BINARY_RECORDS, KINDS, ExcludeRule, TableSpec
from benchfit.ingest.units import UNITS

_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlist = _REPR.maxdict = _REPR.maxtuple = 4
_REPR.maxlevel = 2


def _short(value):
    """A value for an error message: truncated (reprlib), never the whole of an expanded structure."""
    return _REPR.repr(value)


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that remembers the line of every mapping key."""


def _construct_mapping(loader, node, deep=False):
    mapping = yaml.SafeLoader.construct_mapping(loader, node, deep=True)
    lines = {}
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise ConfigError(f"line {key_node.start_mark.line + 1}: duplicated key {_short(key)}")
        seen.add(key)
        lines[key] = key_node.start_mark.line + 1
    loader.lines[id(mapping)] = lines
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


#: a campaign config is a few hundred YAML nodes, a few levels deep; far beyond is an accident or an attack
MAX_NODES = 100_000
MAX_DEPTH = 64


_OPEN = (yaml.FlowSequenceStartToken, yaml.FlowMappingStartToken, yaml.BlockSequenceStartToken,
         yaml.BlockMappingStartToken)
_CLOSE = (yaml.FlowSequenceEndToken, yaml.FlowMappingEndToken, yaml.BlockEndToken)


def _check_depth(path, text):
    """Reject YAML nested beyond MAX_DEPTH from its tokens (linear, no recursion), before composing it."""
    depth = 0
    try:
        for tok in yaml.scan(text, Loader=yaml.SafeLoader):
            if isinstance(tok, _OPEN):
                depth += 1
                if depth > MAX_DEPTH:
                    raise ConfigError(f"{path}: line {tok.start_mark.line + 1}: YAML nested more than {MAX_DEPTH} "
                                      f"levels deep (a campaign config is a few levels deep)")
            elif isinstance(tok, _CLOSE):
                depth -= 1
    except yaml.YAMLError:
        return  # the syntax error is reported, with its line, by the full load


def _check_node_graph(path, root):
    """Reject a YAML document whose expanded size or depth is beyond any campaign's, before building it.

    Aliases make the node graph a DAG whose expansion can be exponential (the "billion laughs"):
    the expanded size is counted with one visit per distinct node, so the check itself is cheap.
    """
    if root is None:
        return
    size = {}
    stack = [(root, 0, False)]
    while stack:
        node, depth, done = stack.pop()
        if depth > MAX_DEPTH:
            line = node.start_mark.line + 1
            raise ConfigError(f"line {line}: YAML nested more than {MAX_DEPTH} levels deep (a campaign config "
                              f"is a few levels deep)")
        if id(node) in size and not done:
            continue
        kids = []
        if isinstance(node, yaml.MappingNode):
            kids = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            kids = list(node.value)
        if not done:
            stack.append((node, depth, True))
            stack.extend((k, depth + 1, False) for k in kids if id(k) not in size)
            continue
        size[id(node)] = 1 + sum(size.get(id(k), 1) for k in kids)
        if size[id(node)] > MAX_NODES:
            line = node.start_mark.line + 1
            raise ConfigError(f"line {line}: YAML expands to more than {MAX_NODES} values (aliases nested in "
                              f"aliases?); a campaign config has a few hundred")


@dataclass(frozen=True)
class SweepSpec:
    """One damper-on sweep of the campaign: which table, which weight, what kind of sweep."""

    table: str  # its name in CampaignConfig.tables
    weight_g: float
    kind: str  # "peak" or "fixed" (drive sweeps), "frequency" (a frequency sweep at one drive)
    direction: str = "up"
    fixed_freq_hz: float | None = None
    drive_v: float | None = None
    repeat: int = 0  # 0: the weight's first drive sweep; 1, 2, ...: its repeats (each with a gain factor)
    key: str = ""  # where it is in the config, e.g. "dampers.sweeps[2]"


@dataclass(frozen=True)
class CampaignConfig:
    """A validated campaign: the normalised settings and the typed pieces built from them."""

    path: Path
    settings: dict  # normalised, defaults filled, paths resolved (as strings)
    tables: dict  # name -> TableSpec ("calibration", "resonance", "ringdown", "drive_sweep", "common_mode",
    #               "damper_<weight>g", a repeat "damper_<weight>g_r<n>", a frequency sweep "fsweep_<weight>g_<n>")
    weights_g: tuple  # the damper weights, each once, in the order of the config's drive sweeps
    sweeps: tuple = ()  # every damper-on sweep (SweepSpec), drive sweeps first

    def sweeps_of(self, weight_g):
        return [s for s in self.sweeps if s.weight_g == weight_g]

    @property
    def name(self):
        return self.settings["campaign"]["name"]

    @property
    def runs_dir(self):
        return Path(self.settings["output"]["runs_dir"])

    def __getattr__(self, name):
        """A section or key of the schema, typed (:mod:`benchfit.config.typed`): ``cfg.microphonics.safety_factor``;
        a key the settings lack (recorded by an older benchfit) reads as the schema's default, an absent optional
        section as None."""
        if name.startswith("_") or name not in CAMPAIGN.fields:
            raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r}")
        return typed_entry(self.settings, name)


class _Ctx:
    def __init__(self, path, lines):
        self.path = path
        self.lines = lines

    def fail(self, keypath, msg, obj=None, key=None):
        n = self.lines.get(id(obj), {}).get(key) if obj is not None and key is not None else None
        where = ".".join(keypath) if keypath else "(top level)"
        raise ConfigError(f"{self.path}: {where}{f' (line {n})' if n else ''}: {msg}", file=str(self.path),
                          key=".".join(keypath) if keypath else None, line=n)


def load_config(path) -> CampaignConfig:
    """Read, validate and normalise a campaign configuration file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the config file ({exc})") from None
    _check_depth(path, text)
    loader = None
    try:
        loader = _LineLoader(text)  # its reader already refuses non-printable characters
        loader.lines = {}
        node = loader.get_single_node()
        _check_node_graph(path, node)
        data = loader.construct_document(node) if node is not None else None
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: YAML nested too deeply (more than {MAX_DEPTH} levels expected at most)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: {where}YAML syntax error: {problem}") from None
    finally:
        if loader is not None:
            loader.dispose()
    ctx = _Ctx(path, loader.lines)
    if not isinstance(data, dict):
        ctx.fail([], "expected a mapping of settings (key: value) at the top level")
    if "schema_version" in data and data["schema_version"] != SCHEMA_VERSION:
        ctx.fail(["schema_version"], f"this benchfit reads schema_version {SCHEMA_VERSION}, got "
                 f"{_short(data['schema_version'])}", data, "schema_version")
    settings = _section(ctx, CAMPAIGN, data, [], path.parent)
    tables, weights, sweeps = _tables(ctx, settings)
    _cross_checks(ctx, settings, data)
    return CampaignConfig(path=path.resolve(), settings=settings, tables=tables, weights_g=weights, sweeps=sweeps)


def _suggest(key, valid):
    close = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(valid)}"


def _section(ctx, sec: Section, data, keypath, base):
    if not isinstance(data, dict):
        ctx.fail(keypath, f"expected a mapping, got {type(data).__name__}")
    out = {}
    if sec.free_keys is not None:
        for k, v in data.items():
            if sec.allowed_free_keys and k not in sec.allowed_free_keys:
                ctx.fail(keypath + [str(k)], f"unknown key {_short(k)}" + _suggest(k, sec.allowed_free_keys), data, k)
            out[k] = _field(ctx, sec.free_keys, v, keypath + [str(k)], base, data, k)
        return out
    for k in data:
        if k not in sec.fields:
            ctx.fail(keypath + [str(k)], f"unknown key {_short(k)}" + _suggest(k, sec.fields), data, k)
    if sec.one_of:
        present = [g for g in sec.one_of if any(k in data for k in g)]
        if len(present) != 1:
            names = " or ".join("/".join(g) for g in sec.one_of)
            ctx.fail(keypath, f"expected exactly one of {names}" + (f", got {len(present)}" if present else ""))
    for k, spec in sec.fields.items():
        kp = keypath + [k]
        if k not in data:
            if isinstance(spec, Section):
                if spec.required:
                    ctx.fail(kp, "missing required section")
                out[k] = None if not spec.list_of else []
                if spec.extra.get("only_when_given"):
                    continue  # a section whose presence switches something on (operation): absent means off
                if not spec.list_of and spec.fields and not spec.required and spec.free_keys is None:
                    # optional section with defaults: fill them if no field is required
                    if not any(getattr(f, "required", False) for f in spec.fields.values()):
                        out[k] = _section(ctx, spec, {}, kp, base)
                if spec.free_keys is not None:
                    out[k] = {}
                continue
            if spec.required:
                ctx.fail(kp, f"missing required key ({spec.doc})")
            out[k] = spec.default
            continue
        v = data[k]
        if isinstance(spec, Section):
            if spec.list_of:
                if not isinstance(v, list):
                    ctx.fail(kp, f"expected a list, got {type(v).__name__}", data, k)
                if spec.required and not v:
                    ctx.fail(kp, "expected at least one entry", data, k)
                out[k] = [_section(ctx, spec, item, kp[:-1] + [f"{k}[{i}]"], base) for i, item in enumerate(v)]
            else:
                out[k] = _section(ctx, spec, v, kp, base)
        else:
            out[k] = _field(ctx, spec, v, kp, base, data, k)
    return out


def _number(ctx, spec, v, kp, obj, key):
    if isinstance(v, str):
        # PyYAML (YAML 1.1) reads 1.0e6 without a sign as a string: accept what is plainly a number
        try:
            v = float(v.strip())
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        ctx.fail(kp, f"expected a number{_unit(spec)}, got {_short(v)}", obj, key)
    v = float(v)
    if not math.isfinite(v):
        ctx.fail(kp, f"expected a finite number, got {v}", obj, key)
    low = spec.minimum is not None and v < spec.minimum
    low_x = spec.exclusive_minimum is not None and v <= spec.exclusive_minimum
    high = spec.maximum is not None and v > spec.maximum
    if low or low_x or high:
        ctx.fail(kp, f"expected a number {spec.range_text()}{_unit(spec)}, got {v:g}", obj, key)
    return v


def _unit(spec):
    return f" (in {spec.unit})" if spec.unit else ""


def _field(ctx, spec: Field, v, kp, base, obj, key):
    t = spec.type
    if v is None and not spec.required:
        return spec.default
    if t == "number":
        return _number(ctx, spec, v, kp, obj, key)
    if t == "integer":
        if isinstance(v, bool) or not isinstance(v, int):
            ctx.fail(kp, f"expected an integer, got {_short(v)}", obj, key)
        return int(_number(ctx, spec, v, kp, obj, key))
    if t == "boolean":
        if not isinstance(v, bool):
            ctx.fail(kp, f"expected true or false, got {_short(v)}", obj, key)
        return v
    if t == "string":
        if not isinstance(v, str):
            ctx.fail(kp, f"expected a string, got {_short(v)}", obj, key)
        return v
    if t == "choice":
        if v not in spec.choices:
            ctx.fail(kp, f"expected one of {', '.join(map(str, spec.choices))}, got {_short(v)}", obj, key)
        return v
    if t == "column":
        if isinstance(v, bool) or not isinstance(v, (str, int)):
            ctx.fail(kp, f"expected a column name or a 0-based index, got {_short(v)}", obj, key)
        if isinstance(v, int) and v < 0:
            ctx.fail(kp, f"expected a 0-based index >= 0, got {v}", obj, key)
        return v
    if t == "list[number]":
        if not isinstance(v, list) or not v:
            ctx.fail(kp, f"expected a non-empty list of numbers, got {_short(v)}", obj, key)
        sub = Field("number", spec.doc, unit=spec.unit, minimum=spec.minimum if spec.minimum is not None else 0.0,
                    exclusive_minimum=spec.exclusive_minimum, maximum=spec.maximum)
        return [_number(ctx, sub, x, kp, obj, key) for x in v]
    if t == "list[choice]":
        if not isinstance(v, list) or not v or any(isinstance(x, bool) or x not in spec.choices for x in v):
            ctx.fail(kp, f"expected a non-empty list of {', '.join(map(str, spec.choices))}, got {_short(v)}", obj,
                     key)
        return list(dict.fromkeys(v))
    if t == "path":
        if not isinstance(v, str) or not v:
            ctx.fail(kp, f"expected a file path, got {_short(v)}", obj, key)
        try:
            return str((base / v).resolve())
        except (RuntimeError, OSError) as exc:  # a symlink loop (RuntimeError before Python 3.13)
            ctx.fail(kp, f"cannot resolve the path {_short(v)} ({exc})", obj, key)
    raise AssertionError(t)


def _table_spec(ctx, sec_settings, kind, keypath):
    path = Path(sec_settings["file"])
    if not path.is_file():
        ctx.fail(keypath + ["file"], f"file not found: {path}")
    roles, _ = KINDS[kind]
    for role, unit in (sec_settings.get("units") or {}).items():
        q = roles[role].quantity
        if unit not in UNITS[q]:
            ctx.fail(keypath + ["units", role], f"unknown unit {_short(unit)} for a {q} column; expected one of "
                     f"{', '.join(sorted(UNITS[q]))}")
    binary = kind == "phase_record" and path.suffix.lower() in BINARY_RECORDS
    for role, r in roles.items():
        if r.required and not binary and role not in (sec_settings.get("columns") or {}):
            ctx.fail(keypath + ["columns"], f"missing column role {role!r} (a {kind} table needs "
                     f"{', '.join(k for k, v in roles.items() if v.required)})")
    rules = []
    for i, rule in enumerate(sec_settings.get("exclude") or []):
        if rule["above"] is None and rule["below"] is None:
            ctx.fail(keypath + [f"exclude[{i}]"], "give 'above' or 'below'")
        rules.append(ExcludeRule(rule["column"], rule["above"], rule["below"], rule["reason"]))
    return TableSpec(path=path, kind=kind, columns=dict(sec_settings.get("columns") or {}),
                     units=dict(sec_settings["units"] or {}), delimiter=sec_settings["delimiter"],
                     comment=sec_settings["comment"], skip_rows=sec_settings["skip_rows"], exclude=tuple(rules),
                     dataset=sec_settings.get("dataset"))


def _check_truth(ctx, path: Path):
    """truth.json of a synthetic campaign: a JSON object with the keys the report reads."""
    import json

    if not path.is_file():
        ctx.fail(["truth"], f"file not found: {path}")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        ctx.fail(["truth"], f"{path}: expected a truth.json written by benchfit synth, not valid JSON "
                 f"({type(exc).__name__})")
    if not isinstance(doc, dict) or not {"parameters", "derived", "weights"} <= set(doc):
        ctx.fail(["truth"], f"{path}: expected a truth.json written by benchfit synth (an object with parameters, "
                 f"derived and weights)")


def _tables(ctx, s):
    tables = {}
    if s["calibration"].get("record"):
        tables["calibration"] = _table_spec(ctx, s["calibration"]["record"], "calibration", ["calibration", "record"])
    off = s["damper_off"]
    tables["resonance"] = _table_spec(ctx, off["resonance"], "resonance", ["damper_off", "resonance"])
    if off.get("ringdown"):
        tables["ringdown"] = _table_spec(ctx, off["ringdown"], "ringdown", ["damper_off", "ringdown"])
    tables["drive_sweep"] = _table_spec(ctx, off["drive_sweep"], "drive_sweep", ["damper_off", "drive_sweep"])
    if s.get("common_mode"):
        tables["common_mode"] = _table_spec(ctx, s["common_mode"], "resonance", ["common_mode"])
    weights, sweeps = _damper_sweeps(ctx, s, tables)
    mic = s.get("microphonics")
    if mic:
        names = []
        for i, rec in enumerate(mic["records"]):
            kp = ["microphonics", f"records[{i}]"]
            if rec["name"] in names:
                ctx.fail(kp + ["name"], f"record name {_short(rec['name'])} appears twice")
            names.append(rec["name"])
            hdf5 = Path(rec["file"]).suffix.lower() in (".h5", ".hdf5")  # its dataset may carry sample_rate_hz
            if "time_s" not in (rec["columns"] or {}) and rec["sample_rate_hz"] is None and not hdf5:
                ctx.fail(kp, "give a time_s column or sample_rate_hz")
            tables[f"record_{rec['name']}"] = _table_spec(ctx, rec, "phase_record", kp)
    return tables, tuple(weights), tuple(sweeps)


def _damper_sweeps(ctx, s, tables):
    """The damper-on drive sweeps (repeats allowed) and frequency sweeps, checked and named."""
    weights, sweeps = [], []
    exact_only = None
    for i, sw in enumerate(s["dampers"]["sweeps"]):
        kp = ["dampers", f"sweeps[{i}]"]
        w = sw["weight_g"]
        repeat = sum(1 for x in sweeps if x.weight_g == w)
        if repeat == 0:
            weights.append(w)
        name = f"damper_{w:g}g" if repeat == 0 else f"damper_{w:g}g_r{repeat + 1}"
        tables[name] = _table_spec(ctx, sw, "drive_sweep", kp)
        if sw["tracking"] == "fixed":
            if sw["fixed_freq_hz"] is None and "freq_hz" not in (sw.get("columns") or {}):
                ctx.fail(kp + ["fixed_freq_hz"], "tracking: fixed needs the drive frequency: give fixed_freq_hz "
                         "(Hz) or a freq_hz column")
            exact_only = exact_only or ".".join(kp + ["tracking"])
        elif sw["fixed_freq_hz"] is not None:
            ctx.fail(kp + ["fixed_freq_hz"], "only for tracking: fixed (this sweep tracks the peak)")
        sweeps.append(SweepSpec(name, w, "fixed" if sw["tracking"] == "fixed" else "peak", sw["direction"],
                                sw["fixed_freq_hz"], None, repeat, ".".join(kp)))
    for i, fs in enumerate(s["dampers"].get("frequency_sweeps") or []):
        kp = ["dampers", f"frequency_sweeps[{i}]"]
        w = fs["weight_g"]
        if w not in weights:
            ctx.fail(kp + ["weight_g"], f"{w:g} g has no drive sweep in dampers.sweeps: a frequency sweep at one "
                     f"drive cannot fix a weight's friction scale alone (expected one of "
                     f"{', '.join(f'{x:g}' for x in weights)} g)")
        n = sum(1 for x in sweeps if x.weight_g == w and x.kind == "frequency") + 1
        name = f"fsweep_{w:g}g_{n}"
        tables[name] = _table_spec(ctx, fs, "frequency_sweep", kp)
        sweeps.append(SweepSpec(name, w, "frequency", fs["direction"], None, fs["drive_v"], 0, ".".join(kp)))
        exact_only = exact_only or ".".join(kp)
    if exact_only and s["fit"]["model"] != "exact":
        ctx.fail(["fit", "model"], f"{exact_only} needs the exact model (fixed-frequency and frequency sweeps "
                 f"have no analytic form): set fit.model: exact")
    if s["fit"]["contact"] == "elastic" and s["fit"]["model"] != "exact":
        ctx.fail(["fit", "contact"], "an elastic contact has no analytic model (expected fit.model: exact, or "
                 "fit.contact: rigid or auto)")
    return weights, sweeps


def _cross_checks(ctx, s, data):
    if s.get("truth"):
        _check_truth(ctx, Path(s["truth"]))
    for kp in (["calibration", "k_v_per_rad"], ["microphonics", "k_v_per_rad"]):
        sec = s.get(kp[0]) or {}
        if sec.get(kp[1]) == 0:
            ctx.fail(kp, "expected a nonzero detector slope (V/rad)", data.get(kp[0]), kp[1])
    runs = Path(s["output"]["runs_dir"])
    for parent in (runs, *runs.parents):
        if parent.exists():
            if not parent.is_dir():
                ctx.fail(["output", "runs_dir"], f"{parent} exists and is not a directory (runs go in a folder)")
            break
    if s["common_mode"] is None and (s["constants"].get("p") is None):
        ctx.fail(["constants", "p"], "needed when no common_mode sweep is given (Omega1 then comes from eps and p)")
    if s["constants"].get("p") is not None and s["constants"]["p"]["value"] <= s["constants"]["eps"]["value"]:
        ctx.fail(["constants", "p", "value"], "expected p > eps (no physical slip-onset amplitude otherwise)")
    if s.get("operation") and not s.get("microphonics"):
        ctx.fail(["operation"], "needs microphonics.records: the what-if infers the excitation from the online records")
    if s.get("rf"):
        _check_rf(ctx, s, data)
    cav = s["cavity"]
    mic = s.get("microphonics")
    if mic and mic["loaded_q"] is None and cav["operating_loaded_q"] is None:
        ctx.fail(["microphonics", "loaded_q"], "needed for online records (or give cavity.operating_loaded_q)")
    if cav["operating_loaded_q"] is not None and cav["q0"] is not None and cav["operating_loaded_q"] >= cav["q0"]:
        ctx.fail(["cavity", "operating_loaded_q"], "expected a loaded Q below q0")


def _check_rf(ctx, s, data):
    """The RF loop's settings against the cavity they run on (rfloop.settings.problems), each on its key's line."""
    from benchfit.rfloop.settings import from_campaign, problems

    rf_data = data.get("rf") if isinstance(data.get("rf"), dict) else {}
    if not s.get("operation"):
        ctx.fail(["rf"], "needs an operation section: the loop runs on the what-if's detuning realisations")
    qr = s["rf"]["loaded_q_range"]
    if qr is not None and len(qr) != 2:
        ctx.fail(["rf", "loaded_q_range"], f"expected [low, high], got {len(qr)} numbers", rf_data, "loaded_q_range")
    cav = s["cavity"]
    q_op = (s.get("microphonics") or {}).get("loaded_q") or cav["operating_loaded_q"]
    if qr is None and q_op is None:
        ctx.fail(["rf", "loaded_q_range"], "needed when there is no cavity.operating_loaded_q to search around")
    for key, msg in problems(*from_campaign(s)):
        ctx.fail(["rf", key], msg, rf_data, key)
    n_mc = s["operation"]["realisations"]
    if s["rf"]["realisations"] > (n_mc or FIRST_BATCH):
        limit = f"operation.realisations ({n_mc})" if n_mc else f"the first batch at a stated precision ({FIRST_BATCH})"
        ctx.fail(["rf", "realisations"], f"expected at most {limit}, got {s['rf']['realisations']}", rf_data,
                 "realisations")
