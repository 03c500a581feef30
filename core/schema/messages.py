"""pydantic's ``ValidationError`` as the project's error lines, ``field.path: what is wrong; allowed: ...``.

The path is dotted with ``[i]`` for list items (``team[1].initial.euler``); what is allowed comes
from the key's declaration (its range and unit, its choices, its ``x-allowed`` text), so an error
says the same as the documentation.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from quadcosim.core.schema.common import bounds, extra_of, range_text, type_name
from quadcosim.core.schema.errors import PROBLEM, Loc, dotted

_TABLE_TYPES = {"model_type", "model_attributes_type", "dict_type", "dataclass_type", "mapping_type"}
_LIST_TYPES = {"tuple_type", "list_type", "iterable_type"}
_RANGE_TYPES = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def unwrap(ann: Any) -> Any:
    """The type under ``Annotated[...]`` and ``X | None``."""
    while True:
        origin = get_origin(ann)
        if origin is Annotated:
            ann = get_args(ann)[0]
        elif origin in (Union, types.UnionType):
            args = [a for a in get_args(ann) if a is not type(None)]
            if len(args) != 1:
                return ann
            ann = args[0]
        else:
            return ann


def is_model(ann: Any) -> bool:
    return isinstance(ann, type) and issubclass(ann, BaseModel)


def items_of(ann: Any) -> Any:
    """The item type of ``tuple[X, ...]`` / ``list[X]`` (None for other types)."""
    origin, args = get_origin(ann), get_args(ann)
    if origin is list or (origin is tuple and len(args) == 2 and args[1] is Ellipsis):
        return args[0]
    return None


def field_by_key(model: type[BaseModel], key: object) -> tuple[str, FieldInfo] | None:
    """The field a file key (name or alias) names."""
    for name, info in model.model_fields.items():
        if key in (name, info.alias):
            return name, info
    return None


def file_keys(model: type[BaseModel]) -> list[str]:
    """The keys a table of ``model`` takes, in declaration order (aliases where declared)."""
    return [info.alias or name for name, info in model.model_fields.items()]


@dataclass
class Where:
    """What a location names: the innermost table (``model``), its key's declaration (``info``,
    None for an unknown key) and the type found at the location (``ann``)."""

    model: type[BaseModel]
    info: FieldInfo | None
    ann: Any


def locate(root: type[BaseModel], loc: Loc) -> Where:
    """Walk ``loc`` down from ``root`` through tables, arrays of tables and keyed tables."""
    where = Where(root, None, root)
    for part in loc:
        ann = unwrap(where.ann)
        if is_model(ann):
            found = field_by_key(ann, part)
            if found is None:
                return Where(ann, None, None)
            where = Where(ann, found[1], found[1].annotation)
        elif items_of(ann) is not None:
            where = Where(where.model, where.info, items_of(ann))
        elif get_origin(ann) is dict:
            where = Where(where.model, where.info, get_args(ann)[1])
        else:
            break
    return where


def allowed_of(info: FieldInfo | None, loc: Loc = ()) -> str:
    """What a key allows, from its declaration."""
    if info is None:
        return ""
    text = extra_of(info, "x-allowed")
    if text:
        return str(text)
    ann = unwrap(info.annotation)
    unit = extra_of(info, "x-unit") or ""
    if get_origin(ann) is Literal:
        return ", ".join(str(a) for a in get_args(ann))
    if ann is float:
        return range_text(*bounds(info), unit=unit)
    if ann is int:
        return range_text(*bounds(info), kind="integer")
    if ann is bool:
        return "true or false"
    if ann is str:
        return "a string"
    if is_model(ann):
        return "a TOML table [..]"
    if is_model(unwrap(items_of(ann))):
        return f"[[{dotted(loc)}]] tables"
    return ""


def explain(err: Any, root: type[BaseModel], keys: Callable[[type[BaseModel]], list[str] | None] | None = None
            ) -> tuple[Loc, str, str]:
    """(location, what is wrong, what is allowed) of one of pydantic's errors (an item of
    ``ValidationError.errors()``) raised validating ``root``; ``keys`` may name the keys a
    table takes in the file when they are not its model's (None: the model's)."""
    loc: Loc = tuple(err["loc"])
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    where = locate(root, loc)
    allowed = allowed_of(where.info, loc)
    ann = unwrap(where.ann)
    if kind == PROBLEM:
        what = ctx["what"]
        allowed = ctx.get("allowed") or allowed
    elif kind == "missing":
        what = "is required but missing"
    elif kind == "extra_forbidden":
        what, allowed = "unknown key", ", ".join((keys(where.model) if keys else None) or file_keys(where.model))
    elif kind in _TABLE_TYPES:
        what, allowed = f"must be a table, got {type_name(value)}", "a TOML table [..]"
    elif kind in _LIST_TYPES and is_model(unwrap(items_of(ann))):
        what = f"must be an array of tables [[{loc[-1]}]], got {type_name(value)}"
        allowed = f"[[{dotted(loc)}]] tables"
    elif kind in _LIST_TYPES:
        what = f"must be a list, got {type_name(value)} {value!r}"
    elif kind == "literal_error":
        what = f"{value!r} is not allowed"
    elif kind in _RANGE_TYPES:
        what = f"{value!r} is out of range"
    elif kind == "finite_number":
        what = f"{value!r} is not finite"
    elif kind == "too_short":
        noun = (extra_of(where.info, "x-items") if where.info else None) or "item(s)"
        what = f"has {ctx.get('actual_length', len(value) if hasattr(value, '__len__') else '?')} {noun}"
    else:
        what = str(err.get("msg", kind))
    return loc, what, allowed or "see the schema (quadcosim schema)"


def messages(exc: ValidationError, root: type[BaseModel], rename: Callable[[Loc], Loc] | None = None,
             keys: Callable[[type[BaseModel]], list[str] | None] | None = None) -> list[str]:
    """Every error of ``exc`` (raised validating ``root``) as ``field.path: what; allowed: ...``,
    each once, in pydantic's order; ``rename`` maps a model location to the file's, ``keys``
    as for :func:`explain`."""
    out: list[str] = []
    for err in exc.errors(include_url=False):
        loc, what, allowed = explain(err, root, keys)
        line = f"{dotted(rename(loc) if rename is not None else loc)}: {what}; allowed: {allowed}"
        if line not in out:
            out.append(line)
    return out
