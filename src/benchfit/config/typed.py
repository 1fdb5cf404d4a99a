"""The validated settings as typed objects generated from the schema: ``cfg.microphonics.youngs_modulus_rise``.

Every section of :data:`benchfit.config.schema.CAMPAIGN` becomes a frozen dataclass (its fields the section's keys,
nested sections nested, a list of sections a tuple); a key the settings lack (settings recorded by an older benchfit,
before the key existed) reads as the schema's default, so that every default lives in the schema alone. An optional
section the campaign does not have reads as None; a mapping of free keys (a table's columns) as a read-only dict.
"""

import keyword
from dataclasses import make_dataclass
from functools import cache
from types import MappingProxyType

from benchfit.config.schema import CAMPAIGN, Field, Section


@cache
def _class_of(path):
    """The frozen dataclass of the section at ``path`` (a tuple of keys from the top)."""
    sec = _section_at(path)
    name = "".join(p.title().replace("_", "") for p in path) or "Campaign"
    fields = [(k if not keyword.iskeyword(k) else f"{k}_", object) for k in sec.fields]
    cls = make_dataclass(f"{name}Settings", fields, frozen=True)
    cls.__doc__ = sec.doc
    cls.__module__ = __name__
    return cls


def _section_at(path):
    sec = CAMPAIGN
    for k in path:
        sec = sec.fields[k]
    return sec


def typed(settings, path=()):
    """The typed view of ``settings`` (a validated settings dict; ``path``: which section it is)."""
    sec = _section_at(path)
    values = {}
    for k, spec in sec.fields.items():
        v = settings.get(k) if settings is not None else None
        attr = k if not keyword.iskeyword(k) else f"{k}_"
        if isinstance(spec, Section):
            values[attr] = _section_value(v, spec, (*path, k))
        else:
            values[attr] = _field_value(settings, k, spec)
    return _class_of(path)(**values)


def typed_entry(settings, name):
    """One top-level entry of ``settings`` typed: a section's view (None when an optional section is absent) or a
    key's value (the schema's default when absent)."""
    spec = CAMPAIGN.fields[name]
    if isinstance(spec, Section):
        return _section_value(settings.get(name), spec, (name,))
    return _field_value(settings, name, spec)


def _field_value(settings, key, spec: Field):
    if settings is None or key not in settings:
        return spec.default
    v = settings[key]
    return tuple(v) if isinstance(v, list) else v


def _section_value(v, spec: Section, path):
    if spec.free_keys is not None and not spec.fields:
        return MappingProxyType(dict(v or {}))
    if v is None:
        return () if spec.list_of else None
    if spec.list_of:
        return tuple(typed(item, path) for item in v)
    return typed(v, path)


def section_or_defaults(settings, name):
    """The section ``name`` typed, or, where the settings have none (a finished run of a campaign without it), the
    schema's defaults of its keys (required ones None)."""
    return typed(settings.get(name) or {}, (name,))
