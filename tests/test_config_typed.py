"""The typed config (issue 31, item 2): ``cfg.microphonics.safety_factor`` reads the validated settings, a key they
lack reads as the schema's default, and no module outside ``config/`` restates a default of the schema."""

import ast
import copy
import dataclasses
from pathlib import Path

import pytest

from benchfit.config import load_config
from benchfit.config.schema import CAMPAIGN, Section, default_of
from benchfit.config.typed import section_or_defaults, typed

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "benchfit"
EXAMPLE = ROOT / "bench_configs" / "example_106mhz.yaml"


def test_the_typed_view_reads_the_settings():
    cfg = load_config(EXAMPLE)
    s = cfg.settings
    assert cfg.microphonics.youngs_modulus_rise == s["microphonics"]["youngs_modulus_rise"]
    assert cfg.operation.scales == tuple(s["operation"]["scales"]) and cfg.operation.seed == s["operation"]["seed"]
    assert cfg.constants.eps.value == s["constants"]["eps"]["value"]
    assert [r.name for r in cfg.microphonics.records] == [r["name"] for r in s["microphonics"]["records"]]
    assert cfg.microphonics.records[0].columns["phase_v"] == s["microphonics"]["records"][0]["columns"]["phase_v"]
    with pytest.raises(AttributeError):
        assert cfg.microphonic is None  # noqa: B018 - never reached: a misspelt section is an error, not None
    with pytest.raises(dataclasses.FrozenInstanceError):  # the settings are read, never written through the view
        cfg.operation.seed = 3


def test_a_missing_key_reads_the_schema_default_and_a_missing_section_none():
    s = copy.deepcopy(load_config(EXAMPLE).settings)
    # settings recorded by an older benchfit, before these keys existed
    del s["microphonics"]["mode_tolerance"], s["operation"]["max_excursions_per_hour"]
    del s["microphonics"]["records"][0]["decimate"]
    t = typed(s)
    assert t.microphonics.mode_tolerance == default_of("microphonics", "mode_tolerance") == 0.1
    assert t.operation.max_excursions_per_hour == default_of("operation", "max_excursions_per_hour")
    assert t.microphonics.records[0].decimate == 1
    del s["rf"]
    assert typed(s).rf is None
    assert section_or_defaults(s, "rf").realisations == default_of("rf", "realisations")


def _defaults():
    """Every key of the schema with the defaults it has in any section."""
    out = {}

    def walk(sec):
        for k, spec in sec.fields.items():
            if isinstance(spec, Section):
                walk(spec)
            elif spec.default is not None and not isinstance(spec.default, (list, dict)):  # a literal's value
                out.setdefault(k, set()).add(spec.default)

    walk(CAMPAIGN)
    return out


def _restated(tree, defaults):
    """(line, key, literal) of every ``x.get("key", literal)`` or ``x.get("key") or literal`` whose literal is the
    schema's default of that key."""
    found = []

    def key_of(call):
        if (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and call.func.attr == "get"
                and call.args and isinstance(call.args[0], ast.Constant) and call.args[0].value in defaults):
            return call.args[0].value
        return None

    for node in ast.walk(tree):
        k = key_of(node)
        if k is not None and len(node.args) > 1 and isinstance(node.args[1], ast.Constant):
            if node.args[1].value in defaults[k]:
                found.append((node.lineno, k, node.args[1].value))
        if isinstance(node, ast.BoolOp) and isinstance(node.op, ast.Or):
            k = key_of(node.values[0])
            last = node.values[-1]
            if k is not None and isinstance(last, ast.Constant) and last.value in defaults[k]:
                found.append((node.lineno, k, last.value))
    return found


def test_the_scan_finds_a_restated_default():
    defaults = _defaults()
    tree = ast.parse('k = rec.get("decimate") or 1\nrise = mic.get("youngs_modulus_rise", 0.155)\n'
                     'other = fit.get("loss", "linear")\n')
    assert [(k, v) for _, k, v in _restated(tree, defaults)] == [("decimate", 1), ("youngs_modulus_rise", 0.155)]


def test_no_module_restates_a_default_of_the_schema():
    defaults = _defaults()
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        if "config" in path.relative_to(SRC).parts:
            continue
        bad += [f"{path.relative_to(ROOT)}:{line}: {key!r} with the literal {value!r} (the schema's default: read it "
                "from the typed config, cfg.<section>.<key>)" for line, key, value in _restated(ast.parse(
                    path.read_text()), defaults)]
    assert not bad, "\n".join(bad)
