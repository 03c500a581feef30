"""Vehicle definitions: the plant FMU's parameters as data, with units and sources.

A vehicle file (TOML) has tables of parameters; every entry is ``name = { value = <number>,
unit = "<SI unit>", source = "<citation>" }`` (or a bare number). The table names
(``parameters``, ``initial``, ``numerics``) only group entries; ``vehicle`` holds metadata.
Names, units and values are checked against the FMU's declared parameters (the declaration from
which ``modelDescription.xml`` is generated: :data:`quadcosim.fmu.variables.PARAMETERS`), so a typo
or a unit slip is an error rather than a silently unused key or a plant the FMU refuses.

A scenario names a vehicle by a packaged name (``os4``) or by the path of its ``.toml`` file
(:func:`is_vehicle_path`; relative to the scenario file's folder, :func:`resolve_vehicle_path`).

Example
-------
>>> from quadcosim.core.vehicle import load_vehicle
>>> p = load_vehicle("os4")
>>> p["m"], p["b"]
(0.53, 3.13e-05)
"""

from __future__ import annotations

import math
import os
import tomllib
from importlib import resources
from pathlib import Path

from quadcosim.fmu.variables import PARAMETERS, Variable

#: tables holding metadata, not parameters
_META_TABLES = ("vehicle",)
_ENTRY_KEYS = {"value", "unit", "source", "description"}


class VehicleError(ValueError):
    """A vehicle definition is missing or malformed; the message names the entry and the fix."""


def packaged_vehicles() -> list[str]:
    """Names of the vehicle definitions shipped in ``quadcosim.scenarios/vehicles``."""
    folder = resources.files("quadcosim.scenarios") / "vehicles"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def is_vehicle_path(ref: str | Path) -> bool:
    """Whether a vehicle reference names a file (a ``.toml`` name or a path with a folder) rather
    than a packaged definition, as :func:`load_vehicle` reads it."""
    path = Path(ref)
    return isinstance(ref, Path) or path.suffix == ".toml" or len(path.parts) > 1


def resolve_vehicle_path(ref: str | Path, base: str | Path | None = None) -> Path:
    """The absolute path of vehicle file ``ref``: a relative one is taken from folder ``base``
    (a scenario file's folder; None: the working directory). The file need not exist."""
    path = Path(ref).expanduser()
    if not path.is_absolute():
        path = Path(base if base is not None else Path.cwd()) / path
    return Path(os.path.abspath(path))


def admits(var: Variable, value: float) -> bool:
    """Whether ``value`` is within parameter ``var``'s declared range (finite, ``minimum``
    exclusive where declared so, ``maximum``)."""
    if not math.isfinite(value):
        return False
    if var.minimum is not None and (value <= var.minimum if var.minimum_exclusive else value < var.minimum):
        return False
    return var.maximum is None or value <= var.maximum


def range_of(var: Variable) -> str:
    """Parameter ``var``'s declared range as text: ``(0, 1000] kg``, ``>= 0 m``, ``any``."""
    unit = f" {var.unit}" if var.unit else ""
    lo, hi = var.minimum, var.maximum
    if lo is None and hi is None:
        return "any finite number"
    if hi is None:
        return f"{'>' if var.minimum_exclusive else '>='} {lo:g}{unit}"
    if lo is None:
        return f"<= {hi:g}{unit}"
    return f"{'(' if var.minimum_exclusive else '['}{lo:g}, {hi:g}]{unit}"


def _resolve(ref: str | Path) -> tuple[str, str]:
    """(text, label) of a vehicle reference: a packaged name or a file path."""
    path = Path(ref)
    if is_vehicle_path(ref):
        if not path.is_file():
            raise VehicleError(f"vehicle file {path} does not exist")
        return path.read_text(encoding="utf-8"), str(path)
    resource = resources.files("quadcosim.scenarios") / "vehicles" / f"{ref}.toml"
    if not resource.is_file():
        raise VehicleError(
            f"unknown vehicle {ref!r}: use one of {', '.join(packaged_vehicles())} or a path to a .toml file"
        )
    return resource.read_text(encoding="utf-8"), f"vehicle {ref!r}"


def _number(label: str, name: str, raw: object) -> float:
    # bool is an int in Python; true/false is never a parameter value here
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise VehicleError(f"{label}: {name} = {raw!r} is not a number: give a number in SI units")
    value = float(raw)
    if not math.isfinite(value):
        raise VehicleError(f"{label}: {name} = {raw!r} is not finite: give a finite number")
    return value


def parse_vehicle(text: str, label: str = "vehicle") -> dict[str, float]:
    """Parameters of a vehicle definition's TOML text.

    Parameters
    ----------
    text : str
        TOML document.
    label : str
        name used in error messages.

    Returns
    -------
    dict[str, float]
        FMU parameter name -> value in the FMU's SI unit.

    Raises
    ------
    VehicleError
        on a TOML syntax error, an unknown parameter name, a non-numeric value, a unit that
        differs from the FMU's, an unknown entry key, a duplicate, a value outside the FMU's
        declared range, or a non-integer ``layout``.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleError(f"{label}: not valid TOML: {exc}") from exc
    out: dict[str, float] = {}
    for table, entries in doc.items():
        if table in _META_TABLES:
            continue
        if not isinstance(entries, dict):
            raise VehicleError(
                f"{label}: top-level key {table!r} must be a table of parameters "
                f"(e.g. [parameters]) or [vehicle] metadata"
            )
        for name, entry in entries.items():
            where = f"{table}.{name}"
            if name not in PARAMETERS:
                known = ", ".join(PARAMETERS)
                raise VehicleError(f"{label}: {where} is not a parameter of Quadrotor.fmu; known: {known}")
            if name in out:
                raise VehicleError(f"{label}: {name} is given twice: keep one entry")
            var = PARAMETERS[name]
            if isinstance(entry, dict):
                extra = set(entry) - _ENTRY_KEYS
                if extra:
                    raise VehicleError(
                        f"{label}: {where} has unknown key(s) {sorted(extra)}: use value, unit, source"
                    )
                if "value" not in entry:
                    raise VehicleError(f"{label}: {where} has no value: write {name} = {{ value = ... }}")
                unit = entry.get("unit", var.unit)
                if unit != var.unit:
                    raise VehicleError(
                        f"{label}: {where} is in {unit!r} but the FMU takes {var.unit!r}: "
                        f"convert the value to {var.unit!r}"
                    )
                raw = entry["value"]
            else:
                raw = entry
            value = _number(label, where, raw)
            if var.type == "Integer" and value != int(value):
                raise VehicleError(f"{label}: {where} = {raw!r} must be an integer")
            if not admits(var, value):
                raise VehicleError(f"{label}: {where} = {raw!r} is out of the FMU's range: give a value in "
                                   f"{range_of(var)}")
            out[name] = value
    return out


def load_vehicle(ref: str | Path) -> dict[str, float]:
    """Load a vehicle definition's parameters.

    Parameters
    ----------
    ref : str or pathlib.Path
        a packaged vehicle name (``"os4"``, ``"os4_icra2005"``) or the path of a TOML file.

    Returns
    -------
    dict[str, float]
        FMU parameter name -> value, SI units (``layout`` is an integer-valued float; it is an
        FMI Integer parameter, set it with ``setInteger``).

    Raises
    ------
    VehicleError
        when the file is missing or an entry is malformed (the message names it).
    """
    text, label = _resolve(ref)
    return parse_vehicle(text, label)
