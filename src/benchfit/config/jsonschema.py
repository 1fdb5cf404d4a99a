"""JSON Schema (for editor completion) and the Markdown key reference, from the one schema table."""

from benchfit.config.schema import CAMPAIGN, SCHEMA_VERSION, Field, Section

_TYPES = {"number": "number", "integer": "integer", "string": "string", "boolean": "boolean", "path": "string"}


def _field_schema(f: Field):
    if f.type == "choice":
        out = {"enum": list(f.choices)}
    elif f.type == "list[number]":
        items = {"type": "number"}
        for k, attr in (("minimum", "minimum"), ("exclusiveMinimum", "exclusive_minimum"), ("maximum", "maximum")):
            if getattr(f, attr) is not None:
                items[k] = getattr(f, attr)
        out = {"type": "array", "items": items, "minItems": 1}
        desc = f.doc + (f" [{f.unit}]" if f.unit else "")
        out["description"] = desc
        if f.default is not None:
            out["default"] = f.default
        return out
    elif f.type == "list[choice]":
        out = {"type": "array", "items": {"enum": list(f.choices)}, "minItems": 1, "uniqueItems": True}
    elif f.type == "column":
        out = {"type": ["string", "integer"]}
    else:
        out = {"type": _TYPES[f.type]}
    desc = f.doc + (f" [{f.unit}]" if f.unit else "")
    out["description"] = desc
    if f.default is not None:
        out["default"] = f.default
    if f.minimum is not None:
        out["minimum"] = f.minimum
    if f.exclusive_minimum is not None:
        out["exclusiveMinimum"] = f.exclusive_minimum
    if f.maximum is not None:
        out["maximum"] = f.maximum
    return out


def _section_schema(sec: Section):
    if sec.free_keys is not None:
        obj = {"type": "object", "description": sec.doc,
               "additionalProperties": _field_schema(sec.free_keys)}
        if sec.allowed_free_keys:
            obj["propertyNames"] = {"enum": list(sec.allowed_free_keys)}
        return obj
    props, required = {}, []
    for k, v in sec.fields.items():
        props[k] = _section_schema(v) if isinstance(v, Section) else _field_schema(v)
        if getattr(v, "required", False):
            required.append(k)
    obj = {"type": "object", "description": sec.doc, "properties": props, "additionalProperties": False}
    if required:
        obj["required"] = required
    if sec.list_of:
        return {"type": "array", "items": obj, "description": sec.doc}
    return obj


def json_schema():
    out = _section_schema(CAMPAIGN)
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    out["title"] = f"benchfit campaign configuration, schema_version {SCHEMA_VERSION}"
    return out


def _range(f: Field):
    if f.type == "integer" or (f.minimum is not None and f.minimum == f.maximum):
        return ""
    text = f.range_text()
    return f" ({text})" if text else ""


def markdown_reference():
    """Every key with its type, unit, default and meaning."""
    lines = [f"# Campaign configuration reference (schema_version {SCHEMA_VERSION})", "",
             "Generated from `benchfit.config.schema` (`benchfit schema --markdown`). Paths are relative to the "
             "config file. Units in brackets; canonical data units are V (peak), Hz and s. In code the validated "
             "settings read as typed objects generated from the same schema, `cfg.<section>.<key>` "
             "(`benchfit.config.typed`): a key the settings lack reads as the default below, which is the only place "
             "a default is written.", "",
             "| key | type | required | default | unit | meaning |", "|---|---|---|---|---|---|"]

    def walk(sec, prefix):
        for k, v in sec.fields.items():
            key = f"{prefix}{k}"
            if isinstance(v, Section):
                kind = "list of sections" if v.list_of else "section"
                if v.free_keys is not None:
                    kind = "mapping " + (f"({', '.join(v.allowed_free_keys)})" if v.allowed_free_keys else "")
                extra = f"; exactly one of {' / '.join('+'.join(g) for g in v.one_of)}" if v.one_of else ""
                lines.append(f"| `{key}` | {kind} | {'yes' if v.required else 'no'} | | | {v.doc}{extra} |")
                walk(v, key + ("[]." if v.list_of else "."))
            else:
                t = v.type if v.type != "choice" else "one of " + ", ".join(f"`{c}`" for c in v.choices)
                if v.type == "list[choice]":
                    t = "list of " + ", ".join(f"`{c}`" for c in v.choices)
                default = "" if v.default is None else f"`{v.default}`"
                lines.append(f"| `{key}` | {t} | {'yes' if v.required else 'no'} | {default} | {v.unit} | "
                             f"{v.doc}{_range(v)} |")

    walk(CAMPAIGN, "")
    lines += ["", "Units of data columns: amplitude `V`/`Vpk`, `mV`/`mVpk`, `Vrms`, `mVrms`, `dBV` (= `dBVrms`, "
              "dB re 1 V rms), `dBVpk`; instantaneous voltage `V`, `mV`; frequency `Hz`, `mHz`, `kHz`; time `s`, `ms`, "
              "`us`.", ""]
    return "\n".join(lines)
