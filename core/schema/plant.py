"""Plant parameter overrides (``plant = { m = 0.6 }``), checked against the FMU's own declaration.

The names, units and ranges come from :data:`quadcosim.fmu.variables.PARAMETERS`, the table that
also generates ``modelDescription.xml``: the schema and the plant can never disagree. A range's
lower bound is the FMU's own check (``> 0`` where the C code refuses a zero, e.g. the mass and
``dt_internal``), its upper bound a physical maximum (a mass <= 1000 kg …).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

from quadcosim.core.schema.common import is_number, range_text, type_name
from quadcosim.core.schema.errors import Loc, problem, problems
from quadcosim.core.vehicle import VehicleError, admits, is_vehicle_path, load_vehicle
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
    return range_text(v.minimum, v.maximum, v.minimum_exclusive, unit=v.unit)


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
        if not math.isfinite(x):
            found.append(((name,), f"{x!r} is not finite", parameter_range(name)))
            continue
        if not admits(var, x):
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
            p["exclusiveMinimum" if v.minimum_exclusive else "minimum"] = v.minimum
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


# --------------------------------------------------------------------------------------------
# The FMU's checks between parameters
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _packaged(vehicle: str) -> Mapping[str, float]:
    return load_vehicle(vehicle)


def plant_values(vehicle: str, overrides: tuple[tuple[str, float], ...] = ()) -> dict[str, float]:
    """The parameters a vehicle's plant gets: the FMU's start values, then vehicle definition
    ``vehicle``'s (a packaged name or a file path), then ``overrides``."""
    values = {n: float(v.start) for n, v in PARAMETERS.items() if v.start is not None}
    values.update(load_vehicle(vehicle) if is_vehicle_path(vehicle) else _packaged(vehicle))
    values.update(overrides)
    return values


def combination_problems(vehicle: str, overrides: tuple[tuple[str, float], ...]) -> list[tuple[Loc, str, str | None]]:
    """What ``quad_check_params`` (``quadrotor.c``) would refuse between the parameters of a
    vehicle's plant (each alone is within its range): principal inertias that break the triangle
    inequality of a rigid body, an RK4 sub-step longer than twice the motor lag. Located at
    ``plant`` when an override takes part, else at ``vehicle`` (the definition's own values)."""
    try:
        p = plant_values(vehicle, overrides)
    except VehicleError:
        return []  # the vehicle's own check says why
    given = {name for name, _ in overrides}

    def loc(*names: str) -> Loc:
        return ("plant",) if given & set(names) else ("vehicle",)

    found: list[tuple[Loc, str, str | None]] = []
    ixx, iyy, izz = p["Ixx"], p["Iyy"], p["Izz"]
    if not (ixx + iyy >= izz and iyy + izz >= ixx and izz + ixx >= iyy):
        found.append((loc("Ixx", "Iyy", "Izz"), f"Ixx = {ixx:g}, Iyy = {iyy:g}, Izz = {izz:g} kg.m2 break the triangle "
                      "inequality of a rigid body's principal inertias (the FMU refuses them)",
                      "each of Ixx, Iyy, Izz <= the sum of the other two"))
    tau, dt = p["tau_motor"], p["dt_internal"]
    if not (tau == 0.0 or dt <= 2.0 * tau):
        found.append((loc("tau_motor", "dt_internal"), f"dt_internal = {dt:g} s is longer than 2 * tau_motor = "
                      f"{2.0 * tau:g} s: RK4 would integrate the motor lag unstably (the FMU refuses it)",
                      "dt_internal <= 2 * tau_motor, or tau_motor = 0 (ideal rotors)"))
    return found
