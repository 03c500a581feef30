"""What every file of the project shares: the base of its models, the value types of its keys
(numbers, integers, vectors, names …, each with its error text), and the tables and keys more
than one file holds (home, wind, a disturbance event, the exchange step, the loop mode).

Every key is declared once: with :func:`key` or :func:`number` its description carries the unit
(``[m/s]``), its default and its range (``ge``/``gt``/``le``/``lt``), and the same declaration
drives validation, the error texts (:mod:`quadcosim.core.schema.messages`), the JSON Schema and
the tables of ``scenarios/README.md`` (:mod:`quadcosim.core.schema.docs`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types as at
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema, model_validator
from pydantic.fields import FieldInfo

from quadcosim.core import geo
from quadcosim.core.schema.errors import problem, problems

MODES = ("lockstep", "realtime")
DISTURBANCE_KINDS = ("impulse", "step")
#: names of vehicles, obstacles and scenarios (used in file names: a run's folder is
#: ``<name>_<YYYYmmdd-HHMMSS>``, a vehicle's files ``<sysid>_<name>.csv`` …); matched whole
#: (``fullmatch``: ``$`` alone would let a final newline through)
NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
#: longest name: the file names made of it stay far below the 255 bytes file systems allow
MAX_NAME_LENGTH = 100
NAME_ALLOWED = (f"1 to {MAX_NAME_LENGTH} letters, digits, '_', '.', '-' (no spaces or control characters, "
                "not starting with '.' or '-')")

# Physical ranges of the scenario's magnitudes: generous for any multirotor team (the plant
# admits vehicles up to 1000 kg, quadcosim.fmu.variables), small enough that a typo or a unit
# slip is refused before a run rather than flown to x = 1e90 m.
#: longest simulated time, and the latest time of any event [s] (a day)
MAX_TIME = 86400.0
#: farthest position from home, per NED component [m] (the flat-earth frame of quadcosim.core.geo
#: stays within metres of the WGS-84 ellipsoid out to ~100 km)
MAX_DISTANCE = 1e5
#: largest extent of a formation, an obstacle or an avoidance distance [m]
MAX_EXTENT = 1e4
#: largest external force, per component [N]: the weight of the heaviest vehicle the plant admits
#: (1000 kg × ~10 m/s²)
MAX_FORCE = 1e4
#: largest external torque, per component [N·m]: that force at a 1 m lever
MAX_TORQUE = 1e4
#: largest wind speed, per component [m/s] (hurricane force is ~33 m/s; no multirotor flies in 50)
MAX_WIND = 50.0


class SchemaModel(BaseModel):
    """Base of every model: frozen (assignment raises AttributeError, as a frozen dataclass),
    unknown keys are errors; :meth:`to_toml` gives the TOML-ready table, every default filled in."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen: cannot set {name!r} (use quadcosim.core.schema.replace)")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen: cannot delete {name!r}")

    def unused_keys(self) -> tuple[str, ...]:
        """Keys this instance does not use (left out of :meth:`to_toml`); none by default."""
        return ()

    def to_toml(self) -> dict[str, Any]:
        """The model as a TOML-ready table: keys in declaration order (file names: aliases), None
        left out (TOML has no null), tuples as arrays, paths as strings, ``plant`` as a table."""
        out: dict[str, Any] = {}
        unused = self.unused_keys()
        for name, info in type(self).model_fields.items():
            value = getattr(self, name)
            if value is None or name in unused:
                continue
            out[info.alias or name] = dict(value) if name == "plant" else toml_value(value)
        return out


def toml_value(value: object) -> object:
    """A value as TOML data (see :meth:`SchemaModel.to_toml`)."""
    if isinstance(value, SchemaModel):
        return value.to_toml()
    if isinstance(value, (tuple, list)):
        return [toml_value(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def replace(model: SchemaModel, **changes: object) -> Any:
    """A copy of ``model`` with fields changed, validated again (as ``dataclasses.replace``).

    The keys given when ``model`` was made (its ``model_fields_set``, which includes the
    defaults its validators filled in from other keys) are given again; the others take their
    defaults again."""
    data = {name: getattr(model, name) for name in model.model_fields_set}
    data.update(changes)
    return type(model).model_validate(data)


# --------------------------------------------------------------------------------------------
# Value types: each checks the TOML type itself, so the error says what was found
# --------------------------------------------------------------------------------------------


def type_name(v: object) -> str:
    """TOML's name of a value's type (``string``, ``table`` …)."""
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array", tuple: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def is_number(v: object) -> bool:
    """An int or float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(v: object) -> float:
    if not is_number(v):
        raise problem(f"must be a number, got {type_name(v)} {v!r}")
    return float(v)  # type: ignore[arg-type]


def _integer(v: object) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise problem(f"must be an integer, got {type_name(v)} {v!r}")
    return v


def _boolean(v: object) -> bool:
    if not isinstance(v, bool):
        raise problem(f"must be true or false, got {type_name(v)} {v!r}", "true or false")
    return v


def _string(v: object) -> str:
    if not isinstance(v, str):
        raise problem(f"must be a string, got {type_name(v)} {v!r}")
    return v


def _name(v: str) -> str:
    bad = next((c for c in v if not c.isprintable()), None)
    if bad is not None:
        raise problem(f"{v!r} holds a control character ({bad!r} at {v.index(bad)})", NAME_ALLOWED)
    if len(v) > MAX_NAME_LENGTH:
        raise problem(f"{v[:20]!r}… is {len(v)} characters long", NAME_ALLOWED)
    if not NAME_RE.fullmatch(v):
        raise problem(f"{v!r} is not a valid name", NAME_ALLOWED)
    return v


def _path(v: object) -> Path | None:
    if v is None or isinstance(v, Path):
        return v
    if not isinstance(v, str):
        raise problem(f"must be a string, got {type_name(v)} {v!r}", "a file path")
    return Path(v) if v else None


Number = Annotated[float, BeforeValidator(_number)]
Integer = Annotated[int, BeforeValidator(_integer)]
Bool = Annotated[bool, BeforeValidator(_boolean)]
Text = Annotated[str, BeforeValidator(_string)]
Name = Annotated[str, BeforeValidator(_string), AfterValidator(_name),
                 WithJsonSchema({"type": "string", "pattern": f"^{NAME_RE.pattern}$", "maxLength": MAX_NAME_LENGTH})]
FilePath = Annotated[Path | None, BeforeValidator(_path), WithJsonSchema({"type": "string"})]


def choice(values: tuple[str, ...]) -> Any:
    """The type of a key that takes one of ``values`` (strings)."""
    return Annotated[Literal[values], BeforeValidator(_string)]  # type: ignore[valid-type]


Mode = choice(MODES)
DisturbanceKind = choice(DISTURBANCE_KINDS)


def sizes_text(sizes: Sequence[int]) -> str:
    """``a list of 2 numbers or a list of 3 numbers``."""
    return " or ".join(f"a list of {n} numbers" for n in sizes)


def vector_check(sizes: Sequence[int], pad: float | None = None, bound: float | None = None,
                 unit: str = "") -> Callable[[object], tuple[float, ...]]:
    """The check of a vector key: a list of one of ``sizes`` finite numbers; a short one padded
    with ``pad`` to the longest size when given; every component within ±``bound`` when given."""
    allowed = sizes_text(sizes)

    def check(v: object) -> tuple[float, ...]:
        if not isinstance(v, (list, tuple)) or len(v) not in sizes or not all(is_number(e) for e in v):
            raise problem(f"must be {allowed}, got {v!r}", allowed)
        out = tuple(float(e) for e in v)
        if not all(math.isfinite(e) for e in out):
            raise problem(f"{list(v)!r} is not finite", "finite numbers")
        if bound is not None and any(abs(e) > bound for e in out):
            raise problem(f"{list(out)!r} exceeds {bound:g} {unit}".rstrip(),
                          f"components in [-{bound:g}, {bound:g}] {unit}".rstrip())
        if pad is not None and len(out) < max(sizes):
            out = out + (pad,) * (max(sizes) - len(out))
        return out

    return check


def vector_schema(sizes: Sequence[int], bound: float | None = None) -> dict[str, Any]:
    """JSON Schema of a vector key."""
    item: dict[str, Any] = {"type": "number"}
    if bound is not None:
        item.update(minimum=-bound, maximum=bound)
    return {"type": "array", "items": item, "minItems": min(sizes), "maxItems": max(sizes)}


def vector(n: int, *, bound: float | None = None, unit: str = "", sizes: Sequence[int] | None = None,
           pad: float | None = None) -> Any:
    """The type of a vector key of ``n`` components (in the file: a list of one of ``sizes``)."""
    sizes = tuple(sizes or (n,))
    inner = tuple[(float,) * n]  # type: ignore[misc]
    return Annotated[inner, BeforeValidator(vector_check(sizes, pad, bound, unit)), WithJsonSchema(vector_schema(sizes, bound))]


Vec2 = vector(2)
Vec3 = vector(3)
Force = vector(3, bound=MAX_FORCE, unit="N")
Torque = vector(3, bound=MAX_TORQUE, unit="N·m")
WindVelocity = vector(3, bound=MAX_WIND, unit="m/s")


# --------------------------------------------------------------------------------------------
# Declaring a key
# --------------------------------------------------------------------------------------------


def _extra(unit: str, allowed: str | None, default_doc: str | None, more: dict[str, Any] | None) -> dict[str, Any] | None:
    extra = {k: v for k, v in (("x-unit", unit), ("x-allowed", allowed), ("x-default", default_doc)) if v}
    extra.update(more or {})
    return extra or None


def key(default: Any = ..., doc: str = "", unit: str = "", *, allowed: str | None = None,
        default_doc: str | None = None, extra: dict[str, Any] | None = None, **kwargs: Any) -> Any:
    """Declare a key: its ``default`` (``...``: required), what it is (``doc``), its ``unit``
    (shown as ``[unit]`` in the description), what is ``allowed`` when that is not said by its
    type or range, ``default_doc`` when the default depends on other keys, and ``extra`` JSON
    Schema entries (``x-items``: the noun of a list's items in errors)."""
    desc = f"{doc} [{unit}]" if unit else doc
    return Field(default, description=desc, json_schema_extra=_extra(unit, allowed, default_doc, extra), **kwargs)


def number(default: Any = ..., doc: str = "", unit: str = "", *, ge: float | None = None, gt: float | None = None,
           le: float | None = None, lt: float | None = None, finite: bool = True, allowed: str | None = None,
           default_doc: str | None = None) -> Any:
    """Declare a number key (see :func:`key`) with its range; it must be finite unless ``finite=False``."""
    return key(default, doc, unit, allowed=allowed, default_doc=default_doc, ge=ge, gt=gt, le=le, lt=lt,
               allow_inf_nan=not finite)


def integer(default: Any = ..., doc: str = "", *, ge: int | None = None, le: int | None = None,
            allowed: str | None = None, default_doc: str | None = None) -> Any:
    """Declare an integer key (see :func:`key`) with its range."""
    return key(default, doc, allowed=allowed, default_doc=default_doc, ge=ge, le=le)


def bounds(info: FieldInfo) -> tuple[float | None, float | None, bool, bool]:
    """(lower, upper, lower open, upper open) of a key's declared range."""
    lo = hi = None
    lo_open = hi_open = False
    for m in info.metadata:
        if isinstance(m, at.Ge):
            lo = m.ge
        elif isinstance(m, at.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, at.Le):
            hi = m.le
        elif isinstance(m, at.Lt):
            hi, hi_open = m.lt, True
    return lo, hi, lo_open, hi_open  # type: ignore[return-value]


def range_text(lo: float | None, hi: float | None, lo_open: bool = False, hi_open: bool = False, unit: str = "",
               kind: str = "number") -> str:
    """``a number in (0, 86400] s``, ``a number >= 0 m``, ``an integer >= 1`` …"""
    u = f" {unit}" if unit else ""
    a = "an integer" if kind == "integer" else "a number"
    if lo is None and hi is None:
        return "an integer" if kind == "integer" else f"a finite number{u}"
    if hi is None:
        return f"{a} {'>' if lo_open else '>='} {lo:g}{u}"
    if lo is None:
        return f"{a} {'<' if hi_open else '<='} {hi:g}{u}"
    return f"{a} in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"


def extra_of(info: FieldInfo, name: str) -> Any:
    """One of the ``x-`` entries of a key's declaration (None when absent)."""
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    return extra.get(name)


# --------------------------------------------------------------------------------------------
# Keys and tables shared by more than one file
# --------------------------------------------------------------------------------------------


def dt_key() -> Any:
    """``dt``: the exchange step of the control and the plant (scenario and gateway)."""
    return number(0.004, "Exchange step: control period and plant communication step (250 Hz); in a scenario "
                         "≤ `duration`", "s", ge=1e-4, le=0.1)


def mode_key() -> Any:
    """``mode``: lockstep or real time (scenario and gateway)."""
    return key("lockstep", "Loop mode: `lockstep` (deterministic, as fast as possible) or `realtime` "
                           "(paced to the wall clock times `speed`)")


def speed_key() -> Any:
    """``speed``: the real-time speed factor (scenario and gateway)."""
    return number(1.0, "Real-time speed factor: simulated seconds per wall second (realtime mode)", gt=0.0, le=1000.0)


def seed_key(doc: str = "Seed of every random generator of the run") -> Any:
    """``seed``: the seed of a run's random generators (scenario and gateway)."""
    return integer(0, doc, ge=0)


class Home(SchemaModel):
    """Geodetic origin of the NED frame (flat-earth conversion about it, :mod:`quadcosim.core.geo`)."""

    lat: Number = number(geo.DEFAULT_LAT, "Latitude, WGS-84 (the flat earth is singular at the poles)", "deg",
                         ge=geo.LAT_RANGE[0], le=geo.LAT_RANGE[1])  # fmt: skip
    lon: Number = number(geo.DEFAULT_LON, "Longitude, WGS-84", "deg", ge=geo.LON_RANGE[0], le=geo.LON_RANGE[1])
    alt: Number = number(geo.DEFAULT_ALT, "Altitude above mean sea level", "m", ge=geo.ALT_RANGE[0], le=geo.ALT_RANGE[1])

    @property
    def metres_per_rad(self) -> tuple[float, float]:
        """(north, east) metres per radian of latitude / longitude at home (as :class:`quadcosim.core.geo.Home`)."""
        return self.geo().metres_per_rad

    def geo(self) -> geo.Home:
        """The same point as a :class:`quadcosim.core.geo.Home` (the geodesy functions' type)."""
        return geo.Home(self.lat, self.lon, self.alt)


class Wind(SchemaModel):
    """Wind: a constant NED velocity plus gusts, a first-order Gauss–Markov process per axis."""

    velocity: WindVelocity = key((0.0, 0.0, 0.0), "Mean wind velocity, NED", "m/s")
    gust_std: Number = number(0.0, "Standard deviation of each gust component (0 = no gusts)", "m/s", ge=0.0,
                              le=MAX_WIND)
    gust_tau: Number = number(2.0, "Correlation time of the gusts", "s", gt=0.0, le=3600.0)


_DURATION_ALLOWED = f"a number in (0, {MAX_TIME:g}] s, or inf with kind = 'step' (held to the end of the run)"


class DisturbanceEvent(SchemaModel):
    """An external force/torque event on one vehicle: ``force`` NED and ``torque`` body FRD,
    applied from ``time`` for ``duration`` (``impulse``: a short pulse; ``step``: held)."""

    kind: DisturbanceKind = key("impulse", "`impulse` (a short pulse of `duration`) or `step` (held from `time` "
                                           "for `duration`)")
    time: Number = number(..., "Start, simulation time", "s", ge=0.0, le=MAX_TIME)
    duration: Number = number(0.1, "Length of the event (an impulse lasts a finite time)", "s", gt=0.0, finite=False,
                              default_doc="`0.1` (impulse), `inf` (step: to the end of the run)",
                              allowed=_DURATION_ALLOWED)
    force: Force = key((0.0, 0.0, 0.0), "Force at the centre of mass, NED", "N", extra={"x-type": "[fx, fy, fz]"})
    torque: Torque = key((0.0, 0.0, 0.0), "Torque, body FRD axes", "N·m", extra={"x-type": "[tx, ty, tz]"})

    @model_validator(mode="before")
    @classmethod
    def _step_default(cls, data: Any) -> Any:
        if isinstance(data, dict) and "duration" not in data and data.get("kind") == "step":
            data = {**data, "duration": math.inf}
        return data

    @model_validator(mode="after")
    def _finite_impulse(self) -> DisturbanceEvent:
        if self.kind == "impulse" and math.isinf(self.duration):
            raise problems("DisturbanceEvent", [(("duration",), "an impulse lasts a finite time, got inf",
                                                 "a finite duration, or kind = 'step'")])
        if math.isfinite(self.duration) and self.duration > MAX_TIME:
            raise problems("DisturbanceEvent", [(("duration",), f"{self.duration!r} is out of range",
                                                 _DURATION_ALLOWED)])
        return self

    def event(self) -> DisturbanceEvent:
        """The event alone (without the scenario's ``vehicle``)."""
        return DisturbanceEvent(kind=self.kind, time=self.time, duration=self.duration, force=self.force, torque=self.torque)
