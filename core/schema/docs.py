"""The schema as documentation: JSON Schemas of the files (for editors to complete and check
them) and the key tables of ``scenarios/README.md``, generated from the declarations so the
documentation can never disagree with what is validated.

``quadcosim schema [--of scenario|gateway|run] [--out FILE]`` writes a JSON Schema;
``quadcosim schema --readme scenarios/README.md`` rewrites the README's generated tables (each
between ``<!-- schema: SECTION -->`` and ``<!-- /schema -->``).
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, WithJsonSchema
from pydantic.fields import FieldInfo

from quadcosim.core.schema.common import bounds, extra_of
from quadcosim.core.schema.gateway import FILE_TABLES, SETTINGS, GatewayConfig
from quadcosim.core.schema.messages import is_model, items_of, unwrap
from quadcosim.core.schema.run import RunConfig
from quadcosim.core.schema.scenario import SECTIONS, Scenario

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
FILES = ("scenario", "gateway", "run")
REGENERATE = "quadcosim schema --readme scenarios/README.md"
_BLOCK = re.compile(r"(<!-- schema: (?P<name>[\w.]+) -->\n)(?P<body>.*?)(<!-- /schema -->)", re.S)


def json_schema(of: str = "scenario") -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a ``scenario`` file, a ``gateway`` config or a controller
    ``run`` config, as pydantic's ``model_json_schema`` gives it (the gateway's settings moved
    into its [gateway] table, as in the file)."""
    if of == "scenario":
        schema = Scenario.model_json_schema()
        title = "quadcosim scenario file (TOML)"
    elif of == "gateway":
        flat = GatewayConfig.model_json_schema()
        props = flat["properties"]
        gateway = {"type": "object", "additionalProperties": False, "description": "Loop settings",
                   "properties": {k: props[k] for k in SETTINGS}}
        schema = {**flat, "properties": {"gateway": gateway, **{k: props[k] for k in FILE_TABLES}}}
        schema.pop("required", None)
        title = "quadcosim gateway config (TOML)"
    elif of == "run":
        schema = RunConfig.model_json_schema()
        title = "quadcosim controller run config (TOML)"
    else:
        raise ValueError(f"no schema of {of!r}; allowed: {', '.join(FILES)}")
    return {"$schema": JSON_SCHEMA_DIALECT, **schema, "title": title}


# --------------------------------------------------------------------------------------------
# The README's tables
# --------------------------------------------------------------------------------------------


def _vector_sizes(info_or_ann: Any) -> tuple[int, int] | None:
    metadata = info_or_ann.metadata if isinstance(info_or_ann, FieldInfo) else get_args(info_or_ann)[1:]
    for m in metadata:
        if isinstance(m, WithJsonSchema) and isinstance(m.json_schema, dict) and m.json_schema.get("type") == "array":
            return m.json_schema.get("minItems", 0), m.json_schema.get("maxItems", 0)
    return None


def _vector_text(sizes: tuple[int, int]) -> str:
    names = {2: "[x, y]", 3: "[x, y, z]"}
    lo, hi = sizes
    return names.get(lo, f"{lo} numbers") if lo == hi else f"{names.get(lo, lo)} or {names.get(hi, hi)}"


def _type_text(name: str, info: FieldInfo) -> str:
    text = extra_of(info, "x-type")
    ann = unwrap(info.annotation)
    if text:
        pass
    elif name == "plant":
        text = "table"
    elif get_origin(ann) is Literal or ann is str:
        text = "string"
    elif ann in (float, int, bool):
        text = {float: "number", int: "integer", bool: "boolean"}[ann]
    elif ann is _dt.datetime:
        text = "date-time"
    elif _vector_sizes(info):
        text = _vector_text(_vector_sizes(info))  # type: ignore[arg-type]
    elif items_of(ann) is not None and _vector_sizes(items_of(ann)):
        text = "list of " + _vector_text(_vector_sizes(items_of(ann)))  # type: ignore[arg-type]
    else:
        text = "value"
    unit = extra_of(info, "x-unit")
    return f"{text}, {unit}" if unit else text


def _value_text(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else _value_text(x) for x in v) + "]"
    if isinstance(v, _dt.datetime):
        return v.isoformat().replace("+00:00", "Z")
    return str(v)


def _default_text(info: FieldInfo) -> str:
    text = extra_of(info, "x-default")
    if text:
        return str(text)
    if info.is_required():
        return "required"
    if info.default is None:
        return "none"
    return f"`{_value_text(info.default)}`"


def _number_text(v: float) -> str:
    if math.isclose(abs(v), math.pi):
        return "−π" if v < 0 else "π"
    return f"{v:g}".replace("-", "−")


def _allowed_text(info: FieldInfo) -> str:
    text = extra_of(info, "x-allowed")
    if text:
        return str(text)
    ann = unwrap(info.annotation)
    if get_origin(ann) is Literal:
        doc = info.description or ""
        values = [str(a) for a in get_args(ann)]
        return "" if all(f"`{a}`" in doc for a in values) else ", ".join(f"`{a}`" for a in values)
    for m in info.metadata:
        item = m.json_schema.get("items", {}) if isinstance(m, WithJsonSchema) and isinstance(m.json_schema, dict) else {}
        if "minimum" in item and "maximum" in item:
            return f"each component in [{_number_text(item['minimum'])}, {_number_text(item['maximum'])}]"
    if ann in (float, int):
        lo, hi, lo_open, hi_open = bounds(info)
        if lo is not None and hi is not None:
            return f"{'(' if lo_open else '['}{_number_text(lo)}, {_number_text(hi)}{')' if hi_open else ']'}"
        if lo is not None:
            return f"{'>' if lo_open else '≥'} {_number_text(lo)}"
        if hi is not None:
            return f"{'<' if hi_open else '≤'} {_number_text(hi)}"
    return ""


def _meaning(info: FieldInfo) -> str:
    unit = extra_of(info, "x-unit")
    doc = info.description or ""
    if unit and doc.endswith(f" [{unit}]"):
        doc = doc[: -len(f" [{unit}]")]
    allowed = _allowed_text(info)
    return f"{allowed}: {doc}" if allowed and doc else (allowed or doc)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def section_table(section: str, model: type[BaseModel]) -> str:
    """The Markdown table of one table of the scenario file (``""``: the top level): a row per key
    that holds values (sub-tables have tables of their own)."""
    rows = ["| key | type, unit | default | allowed / meaning |", "|---|---|---|---|"]
    for name, info in model.model_fields.items():
        ann = unwrap(info.annotation)
        if is_model(ann) or is_model(unwrap(items_of(ann))):
            continue
        key = f"[{section}.{name}]" if name == "plant" else (info.alias or name)
        rows.append(f"| `{key}` | {_cell(_type_text(name, info))} | {_cell(_default_text(info))} | {_cell(_meaning(info))} |")
    return "\n".join(rows) + "\n"


def section_name(section: str) -> str:
    """The marker name of a section (``top`` for the top level)."""
    return section or "top"


def markdown_tables() -> dict[str, str]:
    """Marker name → Markdown table, for every table of the scenario file."""
    return {section_name(s): section_table(s, model) for s, model in SECTIONS}


def readme_differences(text: str) -> list[str]:
    """The sections whose generated table in a README ``text`` is missing or differs from the schema."""
    found = {m["name"]: m["body"] for m in _BLOCK.finditer(text)}
    return [name for name, table in markdown_tables().items() if found.get(name) != table]


def update_readme(text: str) -> str:
    """``text`` with every generated block replaced by the schema's table (blocks must exist)."""
    tables = markdown_tables()
    missing = [name for name in tables if f"<!-- schema: {name} -->" not in text]
    if missing:
        raise ValueError(f"the README has no block for section(s) {', '.join(missing)}: add "
                         f"'<!-- schema: NAME -->' and '<!-- /schema -->' lines where each table goes")
    return _BLOCK.sub(lambda m: m.group(1) + tables.get(m["name"], m["body"]) + m.group(4), text)
