"""Plant parameter overrides (``plant = { m = 0.6 }``), checked against the FMU's own declaration.

The names, units and ranges come from :data:`quadcosim.fmu.variables.PARAMETERS`, the table that
also generates ``modelDescription.xml``: the schema and the plant can never disagree.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

from quadcosim.core.schema.common import is_number, range_text, type_name
from quadcosim.core.schema.errors import Loc, problem, problems
from quadcosim.fmu.variables import PARAMETERS

#: Initial-state parameters of the FMU: set from a vehicle's start state, never overridden.
INITIAL_STATE = ("x0", "y0", "z0", "phi0", "theta0", "psi0", "vx0", "vy0", "vz0", "p0", "q0", "r0", "omega0")


def plant_parameters() -> tuple[str, ...]:
    """Plant parameters a scenario may override per vehicle: the FMU's declared real parameters
    except its initial state (SI units, FMU names)."""
    return tuple(n for n, v in PARAMETERS.items() if n not in INITIAL_STATE and v.type == "Real")


def parameter_range(name: str) -> str:
    """What an override of FMU parameter ``name`` allows (the FMU's declared range and unit)."""
    v = PARAMETERS[name]
    return range_text(v.minimum, v.maximum, unit=v.unit)


def _overrides(value: object) -> tuple[tuple[str, float], ...]:
    """A ``plant`` table (or the pairs the attribute holds) as sorted (name, value) pairs."""
    if isinstance(value, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in value):
        value = dict(value)
    if not isinstance(value, dict):
        raise problem(f"must be a table, got {type_name(value)}", "a TOML table of FMU parameter names")
    names = plant_parameters()
    found: list[tuple[Loc, str, str | None]] = []
    out = []
    for name, x in value.items():
        if name not in names:
            found.append(((name,), "unknown key", ", ".join(names)))
            continue
        var = PARAMETERS[name]
        if not is_number(x):
            found.append(((name,), f"must be a number, got {type_name(x)} {x!r}", parameter_range(name)))
            continue
        x = float(x)
        if not math.isfinite(x) or (var.minimum is not None and x < var.minimum) or (var.maximum is not None and x > var.maximum):
            found.append(((name,), f"{x!r} is out of range", parameter_range(name)))
            continue
        out.append((name, x))
    if found:
        raise problems("plant", found, value)
    return tuple(sorted(out))


def _schema() -> dict[str, Any]:
    props = {}
    for name in plant_parameters():
        v = PARAMETERS[name]
        p: dict[str, Any] = {"type": "number", "description": f"{v.description} [{v.unit or '-'}]"}
        if v.minimum is not None:
            p["minimum"] = v.minimum
        if v.maximum is not None:
            p["maximum"] = v.maximum
        props[name] = p
    return {"type": "object", "properties": props, "additionalProperties": False}


def _as_table(pairs: tuple[tuple[str, float], ...]) -> dict[str, float]:
    return dict(pairs)


#: The type of a ``plant`` key: in the file a table of FMU parameter overrides, in the model the
#: (name, value) pairs sorted by name.
PlantOverrides = Annotated[tuple[tuple[str, float], ...], BeforeValidator(_overrides), WithJsonSchema(_schema()),
                           PlainSerializer(_as_table, return_type=dict)]
