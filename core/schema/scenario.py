"""The scenario schema: what a run flies, as frozen pydantic models, with its TOML loader and dumper.

A scenario file is TOML. :func:`load_scenario` reads it and validates *everything* before
returning: every problem found is collected and one :class:`ScenarioError` lists them all, each
as ``field.path: what is wrong; allowed: ...`` (rules between sections — one leader, unique
names, formation geometry … — are checked once every section is valid on its own).
:func:`dump_scenario` writes the scenario back with every default filled in (the results folder
stores it as ``scenario.toml``); loading the dump gives an equal :class:`Scenario`.

Frames and units: world NED (x north, y east, z down) [m]; the team flies at
``formation.altitude`` metres above home (z = −altitude); times [s]; speeds [m/s]; forces [N]
in NED; torques [N·m] in body FRD axes. Every key is declared once below with its unit, default
and range; ``scenarios/README.md``'s tables are generated from these declarations
(:func:`quadcosim.core.schema.docs.markdown_tables`).
"""

from __future__ import annotations

import datetime as _dt
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import tomli_w
from pydantic import AfterValidator, BeforeValidator, ValidationError, ValidationInfo, WithJsonSchema, model_validator

from quadcosim.core.schema import estimate
from quadcosim.core.schema.common import (
    MAX_DISTANCE,
    MAX_EXTENT,
    MAX_TIME,
    NAME_ALLOWED,
    DisturbanceEvent,
    Home,
    Integer,
    Mode,
    Name,
    Number,
    SchemaModel,
    Text,
    Wind,
    Bool,
    choice,
    dt_key,
    integer,
    is_number,
    key,
    mode_key,
    number,
    seed_key,
    speed_key,
    type_name,
    vector,
    vector_check,
    vector_schema,
)
from quadcosim.core.schema.errors import Loc, ScenarioError, problem, problems
from quadcosim.core.schema.messages import messages
from quadcosim.core.schema.plant import PlantOverrides, combination_problems, plant_parameters
from quadcosim.core.vehicle import (
    VehicleError,
    is_vehicle_path,
    load_vehicle,
    packaged_vehicles,
    range_of,
    resolve_vehicle_path,
)
from quadcosim.fmu.variables import PARAMETERS

Vec3 = tuple[float, float, float]

#: the inner loops (attitude controllers); quadcosim.controller.laws.inner_loops.INNER_LOOPS has one each
CONTROLLERS = ("anfis", "backstepping")
#: where the autopilot's state comes from: HIL_STATE_QUATERNION (the paper's full state), or
#: its own estimate from HIL_SENSOR and HIL_GPS (quadcosim.controller.estimation.estimator)
STATE_SOURCES = ("ground_truth", "hil_state", "estimator")
STARTS = ("hover", "ground")
ROLES = ("leader", "follower")
SHAPES = ("triangle", "line", "custom")
FRAMES = ("world", "leader_heading")
PATH_KINDS = ("waypoints", "straight")
SIDE_RULES = ("away", "left", "right")
TIE_SIDES = ("left", "right")

DEFAULT_EPOCH = _dt.datetime(2024, 1, 1, tzinfo=_dt.timezone.utc)
_UNIX_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
DEFAULT_ALTITUDE = 10.0

#: bounds of a team vehicle's start state (a flyable recovery, not a numerical stunt)
MAX_START_TILT = 1.2  # rad, |φ|, |θ| (beyond ~70° the thrust can no longer hold altitude)
MAX_START_RATE = 20.0  # rad/s, |p|, |q|, |r|
MAX_START_SPEED = 20.0  # m/s, each velocity component
MAX_START_OFFSET = 100.0  # m, each offset component
#: most vehicles one MAVLink network tells apart: ids 1..254, 255 is the ground stations'
#: (QGroundControl, MAVProxy); the moving obstacles' broadcasts share one network, so at most
#: this many of them (quadcosim.core.link.numbering)
MAX_VEHICLES = 254
#: most vehicles of a scenario, team and moving obstacles together: the HIL links are point to
#: point, so their system ids repeat (vehicle i is i mod 254 + 1, quadcosim.core.link.numbering);
#: the bound keeps a run's ports (HIL 4560 + i, ground-station 18570 + i …) below 65536
MAX_FLEET = 4000


def known_vehicle_definitions() -> tuple[str, ...]:
    """Names a scenario may use as ``vehicle``: the definitions in ``scenarios/vehicles/*.toml``."""
    return tuple(packaged_vehicles())


def default_triangle_offsets(n_followers: int, spacing: float) -> tuple[Vec3, ...]:
    """The V of followers behind the leader: k-th at (−a, ±a, 0), a = spacing·(k//2 + 1).

    Even k go to the +y side (east, the paper's follower 1 at (−5, +5)), odd k to −y.
    """
    out = []
    for k in range(n_followers):
        a = spacing * (k // 2 + 1)
        out.append((-a, a if k % 2 == 0 else -a, 0.0))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# Value types of the scenario's keys
# --------------------------------------------------------------------------------------------

_KNOWN_VEHICLES = known_vehicle_definitions()


_VEHICLE_ALLOWED = (", ".join(_KNOWN_VEHICLES) + ", or the path of a vehicle file (.toml; relative to the "
                    "scenario file's folder), e.g. a copy of scenarios/vehicles/os4.toml")


def _known_vehicle(v: str, info: ValidationInfo) -> str:
    """A packaged vehicle name, or the path of a vehicle file: made absolute (a relative one from
    the scenario file's folder, the context's ``base``) and read, so a run's processes (which
    read it by that path) and its dumped ``scenario.toml`` find the same file."""
    if v in _KNOWN_VEHICLES:
        return v
    if not is_vehicle_path(v):
        raise problem(f"unknown vehicle definition {v!r}", _VEHICLE_ALLOWED)
    if not v.endswith(".toml"):
        raise problem(f"vehicle file {v!r} is not a .toml file", _VEHICLE_ALLOWED)
    base = (info.context or {}).get("base") if isinstance(info.context, dict) else None
    path = resolve_vehicle_path(v, base)
    if not path.is_file():
        given = "" if Path(v).expanduser().is_absolute() else f" ({v!r} from the folder {base or Path.cwd()})"
        raise problem(f"vehicle file {path} does not exist{given}",
                      "the path of an existing .toml vehicle file (copy scenarios/vehicles/os4.toml and edit it; "
                      "relative to the scenario file's folder), or " + ", ".join(_KNOWN_VEHICLES))
    try:
        load_vehicle(path)
    except (VehicleError, OSError, UnicodeDecodeError) as exc:
        raise problem(f"vehicle file {path} is not a valid vehicle definition: {exc}",
                      "a vehicle file as scenarios/vehicles/os4.toml: FMU parameter names, SI units, values in the "
                      "FMU's ranges") from None
    return str(path)


def _epoch(v: object) -> _dt.datetime:
    allowed = "a TOML date-time or ISO 8601 string with a UTC offset, e.g. 2024-01-01T00:00:00Z"
    if isinstance(v, str):
        try:
            v = _dt.datetime.fromisoformat(v.replace("Z", "+00:00"))
        except ValueError:
            raise problem(f"{v!r} is not a date-time", allowed) from None
    if not isinstance(v, _dt.datetime):
        raise problem(f"must be a date-time, got {type_name(v)} {v!r}", allowed)
    if v.tzinfo is None:
        raise problem(f"{v.isoformat()} has no UTC offset", allowed)
    v = v.astimezone(_dt.timezone.utc)
    if v < _UNIX_EPOCH:
        # tlog records are stamped in microseconds since 1970 (unsigned)
        raise problem(f"{v.isoformat()} is before 1970-01-01T00:00:00Z (tlog stamps count from there)",
                      "a date-time from 1970-01-01T00:00:00Z on")
    return v


_check_euler_shape = vector_check((2, 3))


def _euler(v: object) -> tuple[float, ...]:
    e = _check_euler_shape(v)
    found: list[tuple[Loc, str, str | None]] = []
    if any(abs(a) > MAX_START_TILT for a in e[:2]):
        found.append(((), f"{list(e[:2])!r} exceeds {MAX_START_TILT:g} rad (roll and pitch)",
                      f"components in [-{MAX_START_TILT:g}, {MAX_START_TILT:g}] rad (roll and pitch)"))
    if len(e) == 3 and abs(e[2]) > math.pi:
        found.append(((), f"start yaw {e[2]!r} rad is outside [-pi, pi]", "a yaw in [-pi, pi] rad"))
    if found:
        raise problems("euler", found, v)
    return e


Role = choice(ROLES)
Shape = choice(SHAPES)
Frame = choice(FRAMES)
PathKind = choice(PATH_KINDS)
SideRule = choice(SIDE_RULES)
TieSide = choice(TIE_SIDES)
Controller = choice(CONTROLLERS)
StateSource = choice(STATE_SOURCES)
Start = choice(STARTS)
VehicleRef = Annotated[Text, AfterValidator(_known_vehicle),
                       WithJsonSchema({"anyOf": [{"type": "string", "enum": list(_KNOWN_VEHICLES)},
                                                 {"type": "string", "pattern": r"\.toml$"}]})]
Epoch = Annotated[_dt.datetime, BeforeValidator(_epoch), WithJsonSchema({"type": "string", "format": "date-time"})]
#: a team vehicle's position: [x, y] or [x, y, z] in the file (z filled in by the scenario)
Position = vector(3, sizes=(2, 3), bound=MAX_DISTANCE, unit="m")
#: a follower's offset: [x, y] (z = 0) or [x, y, z]
Offset = vector(3, sizes=(2, 3), pad=0.0, bound=MAX_EXTENT, unit="m")
#: a point of a path, NED [x, y]
Point = vector(2, bound=MAX_DISTANCE, unit="m")
StartOffset = vector(3, bound=MAX_START_OFFSET, unit="m")
StartVelocity = vector(3, bound=MAX_START_SPEED, unit="m/s")
StartRates = vector(3, bound=MAX_START_RATE, unit="rad/s")
Euler = Annotated[Vec3, BeforeValidator(_euler), WithJsonSchema(vector_schema((2, 3)))]
Waypoints = tuple[Point, ...]


_VEHICLE_DOC = ("Vehicle definition: a name in `scenarios/vehicles/`, or the path of a vehicle file (`.toml`, relative "
                "to the scenario file's folder; stored absolute): the plant's true and the autopilot's nominal parameters")
_PLANT_DOC = ("Overrides of the *plant's* parameters only (robustness studies), FMU names and SI units, e.g. "
              "`m = 0.6`; the autopilot keeps the nominal values of `vehicle`; not the initial state; with the "
              "vehicle's other values they pass the FMU's checks between parameters (principal inertias each ≤ the "
              "sum of the other two, `dt_internal` ≤ 2·`tau_motor`)")
_WAYPOINTS_ALLOWED = "a list of at least {} [x, y] pairs (NED m, each component in [-%g, %g])" % (MAX_DISTANCE,
                                                                                                  MAX_DISTANCE)
_PLANT_ALLOWED = ("FMU parameters in the FMU's declared ranges (quadcosim.fmu.variables): "
                  + ", ".join(f"{n} {range_of(PARAMETERS[n])}" for n in plant_parameters()))


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


class StartState(SchemaModel):
    """The plant's start state where it differs from what the vehicle is told to fly (hover start).

    The references stay those of ``position`` and ``yaw``, so a start state flies a recovery or a
    step: a tilted or spinning start, a position error of ``offset``, a heading error.
    """

    offset: StartOffset = key((0.0, 0.0, 0.0), "The plant starts at `position + offset` (a position step of "
                                               "−offset), NED; the start must stay above the ground (z < 0)", "m")
    euler: Euler = key((0.0, 0.0, 0.0), "Start attitude (φ, θ, ψ), ZYX; in the file [φ, θ] or [φ, θ, ψ], ψ "
                                        "defaulting to the vehicle's `yaw`; |φ|, |θ| ≤ 1.2, ψ in [−π, π]", "rad",
                       default_doc="`[0, 0, yaw]`", extra={"x-type": "[φ, θ] or [φ, θ, ψ]"})
    velocity: StartVelocity = key((0.0, 0.0, 0.0), "Start velocity, NED", "m/s")
    rates: StartRates = key((0.0, 0.0, 0.0), "Start body rates (p, q, r), FRD", "rad/s", extra={"x-type": "[p, q, r]"})


class TeamVehicle(SchemaModel):
    """One member of the formation team (system id = its place in the team + 1)."""

    name: Name = key(..., "Unique name among all vehicles and obstacles (used in result file names)",
                     allowed=NAME_ALLOWED)
    role: Role = key(..., "`leader` (exactly one) or `follower`; followers take `formation.offsets` in file order")
    position: Position = key(..., "Start position, NED; in the file [x, y] or [x, y, z]: z defaults to "
                                  "−formation.altitude (`start = \"hover\"`) or 0 (`\"ground\"`, where z must be 0); "
                                  "z ≤ 0", "m")
    yaw: Number = number(0.0, "Start heading ψ, also the yaw reference", "rad", ge=-math.pi, le=math.pi)
    vehicle: VehicleRef = key("os4", _VEHICLE_DOC, allowed=_VEHICLE_ALLOWED)
    plant: PlantOverrides = key((), _PLANT_DOC, "SI", allowed=_PLANT_ALLOWED, default_doc="`{}`", extra={"default": {}})
    initial: StartState | None = key(None, "The plant's start state where it differs from `position`/`yaw` and "
                                           "rest (`start = \"hover\"` only); absent: at rest at `position`, level, "
                                           "heading `yaw`", default_doc="none")

    @model_validator(mode="before")
    @classmethod
    def _yaw_into_euler(cls, data: Any) -> Any:
        """ψ of a start state defaults to the vehicle's yaw."""
        if not isinstance(data, dict) or not isinstance(data.get("initial"), dict):
            return data
        yaw = data.get("yaw", 0.0)
        yaw = float(yaw) if is_number(yaw) and math.isfinite(yaw) else 0.0
        initial = dict(data["initial"])
        euler = initial.get("euler")
        if euler is None:
            initial["euler"] = [0.0, 0.0, yaw]
        elif isinstance(euler, (list, tuple)) and len(euler) == 2 and all(is_number(e) for e in euler):
            initial["euler"] = [*euler, yaw]
        return {**data, "initial": initial}

    @model_validator(mode="after")
    def _above_ground_and_a_plant_the_fmu_takes(self) -> TeamVehicle:
        z = self.position[2]
        found = combination_problems(self.vehicle, self.plant)
        if z > 0.0:
            found.insert(0, (("position",), f"z = {z!r} m is below the ground (NED, z down)", "z <= 0"))
        if found:
            raise problems("TeamVehicle", found)
        return self


class Formation(SchemaModel):
    """The team's formation."""

    shape: Shape = key("triangle", "Cruise shape: `triangle` (followers alternately right and left behind the "
                                   "leader), `line` (single file along the path) or `custom` (needs `offsets`)")
    offsets: tuple[Offset, ...] = key((), "Offset of each follower from the leader, in team order of the followers, "
                                          "in `frame`; not allowed with `line`", "m",
                                      allowed=f"one [x, y] or [x, y, z] per follower (m, each component in "
                                              f"[-{MAX_EXTENT:g}, {MAX_EXTENT:g}])",
                                      default_doc="triangle from `spacing`")
    spacing: Number = number(5.0, "Triangle leg along x and y: follower k (0-based) at (−a, ±a), "
                                  "a = spacing·(k//2 + 1), even k to +y (paper: 5 m)", "m", gt=0.0, le=MAX_EXTENT)
    frame: Frame = key("world", "`world` (offsets in NED, the paper's choice) or `leader_heading` (x along the "
                                "leader's path heading, y to its right)")
    altitude: Number = number(DEFAULT_ALTITUDE, "Formation altitude above home (z = −altitude)", "m", gt=0.0, le=1000.0)
    line_spacing: Number = number(10.0, "Distance along the path between successive vehicles in the line formation",
                                  "m", gt=0.0, le=MAX_EXTENT)
    transition_time: Number = number(8.0, "Shortest shape transition; lengthened until every velocity component "
                                          "stays within the limit", "s", gt=0.0, le=MAX_TIME)
    join_time: Number = number(15.0, "Shortest time for followers to move from their start positions into their "
                                     "slots", "s", gt=0.0, le=MAX_TIME)

    def unused_keys(self) -> tuple[str, ...]:
        return ("offsets",) if self.shape == "line" else ()

    @model_validator(mode="after")
    def _offsets_fit_the_shape(self) -> Formation:
        if self.shape == "line" and self.offsets:
            raise problems("Formation", [(("offsets",), "is not used by shape 'line' (followers keep line_spacing "
                                                        "along the path)", "leave it out, or use shape 'triangle' or 'custom'")])
        if self.shape == "custom" and "offsets" not in self.model_fields_set:
            raise problems("Formation", [(("offsets",), "is required but missing",
                                          "one [x, y] or [x, y, z] per follower (m) for shape 'custom'")])
        return self


class LeaderPath(SchemaModel):
    """The leader's path, in the horizontal plane at the formation altitude, from the leader's start."""

    kind: PathKind = key("waypoints", "`waypoints` (polyline through `waypoints`) or `straight` (`length` metres "
                                      "along `heading` from the leader's start)")
    waypoints: Waypoints = key((), "Polyline after the leader's start (a first point equal to it is merged), NED",
                               "m", allowed=_WAYPOINTS_ALLOWED.format(1), default_doc="required for `waypoints`")
    heading: Number = number(0.0, "`straight` only: direction of travel, clockwise from north (x)", "deg",
                             ge=-360.0, le=360.0)
    length: Number = number(0.0, "`straight` only: path length", "m", gt=0.0, le=MAX_DISTANCE,
                            default_doc="required for `straight`")
    speed: Number = number(1.5, "Cruise speed along the path, ≤ `velocity_limit`", "m/s", gt=0.0, le=20.0)
    velocity_limit: Number = number(2.0, "Limit of each velocity component of every reference (paper: 2 m/s)", "m/s",
                                    gt=0.0, le=20.0)
    acceleration: Number = number(0.3, "Peak tangential acceleration of the speed profile", "m/s²", gt=0.0, le=10.0)
    corner_radius: Number = number(5.0, "Radius of the arcs that round the polyline's corners and join a bypass "
                                        "to the path", "m", gt=0.0, le=MAX_EXTENT)
    start_time: Number = number(0.0, "The leader holds its start position until this time", "s", ge=0.0, le=MAX_TIME)

    def unused_keys(self) -> tuple[str, ...]:
        return ("waypoints",) if self.kind == "straight" else ("heading", "length")

    @model_validator(mode="after")
    def _kind_keys(self) -> LeaderPath:
        found: list[tuple[Loc, str, str | None]] = []
        given = self.model_fields_set
        if self.kind == "straight":
            if "length" not in given:
                found.append((("length",), "is required but missing", "a number > 0 m"))
            if self.waypoints:
                found.append((("waypoints",), "is not used by kind 'straight'", "leave it out, or use kind 'waypoints'"))
        else:
            if "waypoints" not in given:
                found.append((("waypoints",), "is required but missing", _WAYPOINTS_ALLOWED.format(1)))
            elif not self.waypoints:
                found.append((("waypoints",), "has 0 point(s)", _WAYPOINTS_ALLOWED.format(1)))
            for k in ("heading", "length"):
                if k in given:
                    found.append(((k,), "is only used by kind 'straight'", "leave it out, or use kind 'straight'"))
        if self.speed > self.velocity_limit:
            found.append((("speed",), f"{self.speed!r} m/s exceeds velocity_limit {self.velocity_limit!r} m/s",
                          f"a speed <= path.velocity_limit ({self.velocity_limit:g} m/s)"))
        if found:
            raise problems("LeaderPath", found)
        return self


class StationaryObstacle(SchemaModel):
    """A rectangle in the horizontal plane, x_min..x_max × y_min..y_max NED, from the ground up to ``height``."""

    name: Name = key(..., "Unique name among all vehicles and obstacles", allowed=NAME_ALLOWED)
    x_min: Number = number(..., "South edge, NED x", "m", ge=-MAX_DISTANCE, le=MAX_DISTANCE)
    x_max: Number = number(..., "North edge, NED x (> x_min)", "m", ge=-MAX_DISTANCE, le=MAX_DISTANCE)
    y_min: Number = number(..., "West edge, NED y", "m", ge=-MAX_DISTANCE, le=MAX_DISTANCE)
    y_max: Number = number(..., "East edge, NED y (> y_min)", "m", ge=-MAX_DISTANCE, le=MAX_DISTANCE)
    height: Number | None = number(None, "Top above home; absent: taller than any flight (the team ignores an "
                                         "obstacle it flies over by more than δ_d)", "m", gt=0.0, le=MAX_EXTENT,
                                   default_doc="none (taller than any flight)")

    @model_validator(mode="after")
    def _edges(self) -> StationaryObstacle:
        found: list[tuple[Loc, str, str | None]] = []
        for lo, hi, axis in ((self.x_min, self.x_max, "x"), (self.y_min, self.y_max, "y")):
            if not lo < hi:
                found.append(((f"{axis}_max",), f"{hi!r} is not greater than {axis}_min {lo!r}", f"{axis}_max > {axis}_min"))
        if found:
            raise problems("StationaryObstacle", found)
        return self


class MovingObstacle(SchemaModel):
    """A UAV flown along a scripted path by its own small autopilot; the team sees only its broadcasts."""

    name: Name = key(..., "Unique name among all vehicles (system ids follow the team's)", allowed=NAME_ALLOWED)
    waypoints: Waypoints = key(..., "Its path, NED; it starts hovering at the first point", "m", min_length=2,
                               allowed=_WAYPOINTS_ALLOWED.format(2), extra={"x-items": "point(s)"})
    speed: Number = number(..., "Cruise speed along its path", "m/s", gt=0.0, le=20.0)
    altitude: Number = number(DEFAULT_ALTITUDE, "Flight altitude above home", "m", gt=0.0, le=1000.0,
                              default_doc="`formation.altitude`")
    vehicle: VehicleRef = key("os4", "Vehicle definition, as for the team", allowed=_VEHICLE_ALLOWED)
    start_time: Number = number(0.0, "It hovers at its first waypoint until this time", "s", ge=0.0, le=MAX_TIME)
    broadcast_rate: Number = number(10.0, "Rate of its `GLOBAL_POSITION_INT` broadcasts, the only thing the team "
                                          "knows of it", "Hz", ge=10.0, le=1000.0)
    plant: PlantOverrides = key((), "Plant parameter overrides, as for the team", "SI", allowed=_PLANT_ALLOWED,
                                default_doc="`{}`", extra={"default": {}})

    @model_validator(mode="after")
    def _plant_fits_the_fmu(self) -> MovingObstacle:
        found = combination_problems(self.vehicle, self.plant)
        if found:
            raise problems("MovingObstacle", found)
        return self


class Avoidance(SchemaModel):
    """Obstacle avoidance settings."""

    safety_radius: Number = number(20.0, "Radius of the leader's safety zone: a stationary obstacle inside it is "
                                         "detected", "m", gt=0.0, le=MAX_EXTENT)
    protected_distance: Number = number(10.0, "Distance every team member keeps from moving obstacles", "m", gt=0.0,
                                        le=MAX_EXTENT)
    safety_distance: Number = number(5.0, "δ_d: margin added to the obstacle's circumscribed radius R_c for the "
                                          "bypass arc", "m", ge=0.0, le=MAX_EXTENT)
    side_rule: SideRule = key("away", "`away`: bypass on the side of the path away from the obstacle's centre "
                                      "(fewest metres of detour); `left` / `right`: always that side")
    tie_side: TieSide = key("right", "With `away`, the side taken when the path runs through the centre")
    member_distance: Number = number(5.0, "Smallest distance between team members the formation slots must keep",
                                     "m", gt=0.0, le=MAX_EXTENT)
    horizon: Number = number(40.0, "Look-ahead of the moving-obstacle conflict prediction", "s", gt=0.0, le=MAX_TIME)
    margin: Number = number(1.5, "Kept on top of `protected_distance` by the evasion plan (estimation lag, "
                                 "tracking error)", "m", ge=0.0, le=MAX_EXTENT)
    max_offset: Number = number(30.0, "Largest lateral evasion offset of the team", "m", gt=0.0, le=MAX_EXTENT)
    offset_rate: Number = number(1.0, "Largest rate of the lateral evasion offset, ≤ `path.velocity_limit`", "m/s",
                                 gt=0.0, le=20.0)


class _Target(SchemaModel):
    vehicle: Text = key(..., "Name of a team vehicle or moving obstacle",
                        allowed="the name of a team vehicle or moving obstacle")


class Disturbance(DisturbanceEvent, _Target):
    """An external force/torque event on one vehicle (:class:`DisturbanceEvent` plus the ``vehicle``
    it acts on; ``vehicle`` comes first in the file)."""


class Sensors(SchemaModel):
    """Sensor models: noise on or off, and the seed of their generator."""

    noise: Bool = key(False, "Sensor noise on/off (off keeps the paper's scenarios comparable)")
    seed: Integer = integer(0, "Seed of the sensor noise", ge=0, default_doc="the scenario's `seed`")


class Results(SchemaModel):
    """Results folder settings."""

    decimation: Integer = integer(1, "Telemetry written every n-th control step", ge=1)
    hil_tlog: Bool = key(True, "Write each vehicle's HIL link as mavlink/<sysid>_<name>.tlog (every message between "
                               "gateway and autopilot: about 8 MB per vehicle and simulated minute with ground "
                               "truth); false: none (the ground-station tlog, the ULog and the telemetry stay)")


class Scenario(SchemaModel):
    """A whole run: its team, formation, path, obstacles, disturbances, wind, sensors and results."""

    name: Name = key(..., "Name of the run (used in folder names)", allowed=NAME_ALLOWED)
    duration: Number = number(..., "Simulated time", "s", gt=0.0, le=MAX_TIME)
    team: tuple[TeamVehicle, ...] = key(..., "The team, one table per vehicle (system id = place + 1)")
    description: Text = key("", "Free text")
    dt: Number = dt_key()
    mode: Mode = mode_key()
    speed: Number = speed_key()
    controller: Controller = key("anfis", "Inner loop: `anfis` (hybrid backstepping–ANFIS) or `backstepping`")
    state_source: StateSource = key("ground_truth", "What the autopilots fly on: `ground_truth` (the plant's exact "
                                                    "state, the paper's full state: `ODOMETRY` in float32), `hil_state` "
                                                    "(`HIL_STATE_QUATERNION`, what a PX4 in HIL gets: position "
                                                    "quantised to 1e-7 deg, about 1.1 cm, velocity to 1 cm/s) or "
                                                    "`estimator` (each vehicle's own attitude filter and Kalman filter "
                                                    "on `HIL_SENSOR` and `HIL_GPS`; `HIL_STATE_QUATERNION` only until "
                                                    "the estimator has its first GPS fix, 0.1 s); pair it with "
                                                    "`[sensors] noise = true`")
    seed: Integer = seed_key()
    epoch: Epoch = key(DEFAULT_EPOCH, "Wall-clock date of simulation time 0, for tlog stamps",
                       default_doc="`2024-01-01T00:00:00Z`",
                       allowed="a TOML date-time or ISO 8601 string with a UTC offset, e.g. 2024-01-01T00:00:00Z")
    start: Start = key("hover", "`hover`: in flight at the formation altitude; `ground`: on the ground, armed and "
                                "taken off by the run")
    home: Home = key(Home(), "Geodetic origin of NED")
    formation: Formation = key(Formation(), "The formation")
    path: LeaderPath = key(..., "The leader's path (`waypoints`, or `length` of a `straight` one, is required)")
    obstacles: tuple[StationaryObstacle, ...] = key((), "Stationary rectangles")
    moving_obstacles: tuple[MovingObstacle, ...] = key((), "UAVs with their own plant and scripted pilot")
    avoidance: Avoidance = key(Avoidance(), "Obstacle avoidance settings")
    disturbances: tuple[Disturbance, ...] = key((), "Force/torque events")
    wind: Wind = key(Wind(), "Wind")
    sensors: Sensors = key(Sensors(), "Sensor models")
    results: Results = key(Results(), "Results folder settings")

    # ---- defaults that depend on other sections, filled in before validation ----
    @model_validator(mode="before")
    @classmethod
    def _context_defaults(cls, data: Any) -> Any:
        """Team heights from the formation altitude (or the ground), the default triangle from the
        followers, obstacle altitudes from the formation's, the sensors' seed from the run's."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        form = data.get("formation", {})
        form = form if isinstance(form, dict) else None
        alt = (form or {}).get("altitude", DEFAULT_ALTITUDE)
        altitude = float(alt) if is_number(alt) and 0.0 < alt <= 1000.0 else DEFAULT_ALTITUDE
        ground = data.get("start", "hover") == "ground"
        team = data.get("team")
        followers = 0
        if isinstance(team, list):
            filled = []
            for t in team:
                pos = t.get("position") if isinstance(t, dict) else None
                if isinstance(pos, (list, tuple)) and len(pos) == 2 and all(is_number(p) for p in pos):
                    t = {**t, "position": [*pos, 0.0 if ground else -altitude]}
                followers += int(isinstance(t, dict) and t.get("role") == "follower")
                filled.append(t)
            data["team"] = filled
        if form is not None and form.get("shape", "triangle") == "triangle" and "offsets" not in form:
            spacing = form.get("spacing", 5.0)
            if is_number(spacing) and math.isfinite(spacing) and spacing > 0:
                data["formation"] = {**form, "offsets": [list(o) for o in default_triangle_offsets(followers, float(spacing))]}
        moving = data.get("moving_obstacles")
        if isinstance(moving, list):
            data["moving_obstacles"] = [{**m, "altitude": altitude} if isinstance(m, dict) and "altitude" not in m else m
                                        for m in moving]
        sensors = data.get("sensors", {})
        seed = data.get("seed", 0)
        if isinstance(sensors, dict) and "seed" not in sensors and isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0:
            data["sensors"] = {**sensors, "seed": seed}
        return data

    # ---- rules between sections, checked once every section is valid ----
    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        found: list[tuple[Loc, str, str | None]] = []
        if self.dt > self.duration:
            found.append((("dt",), f"{self.dt!r} s is longer than duration {self.duration!r} s", "dt <= duration"))
        names: dict[str, str] = {}

        def register(loc: Loc, name: str) -> None:
            if name in names:
                found.append(((*loc, "name"), f"duplicate name {name!r} (also {names[name]})", "a name used once"))
            else:
                names[name] = f"{loc[0]}[{loc[1]}]"

        ground = self.start == "ground"
        for i, v in enumerate(self.team):
            z = v.position[2]
            if ground and z != 0.0:
                found.append((("team", i, "position"), f"z = {z!r} m but start is 'ground'",
                              "z = 0 (or [x, y]) when start = 'ground'"))
            if v.initial is not None and ground:
                found.append((("team", i, "initial"), "a start state needs an airborne start, but start is 'ground'",
                              "leave [team.initial] out, or use start = 'hover'"))
            elif v.initial is not None and z + v.initial.offset[2] >= 0.0:
                found.append((("team", i, "initial", "offset"), f"puts the start at z = {z + v.initial.offset[2]:g} m, "
                              "on or below the ground (NED, z down)", "an offset that keeps position z + offset z < 0"))
            register(("team", i), v.name)
        if not self.team:
            found.append((("team",), "no vehicles", "at least one [[team]] table with role = 'leader'"))
        n_vehicles = len(self.team) + len(self.moving_obstacles)
        if len(self.moving_obstacles) > MAX_VEHICLES:
            found.append((("moving_obstacles",), f"{len(self.moving_obstacles)} moving obstacles, but their broadcasts "
                          f"share one network, where MAVLink tells {MAX_VEHICLES} systems apart",
                          f"at most {MAX_VEHICLES} moving obstacles"))
        if n_vehicles > MAX_FLEET:
            found.append((("team",), f"{n_vehicles} vehicles ({len(self.team)} in the team, {len(self.moving_obstacles)} "
                          f"moving obstacles) need more ports than a run has (HIL 4560 + i, ground-station 18570 + i …)",
                          f"at most {MAX_FLEET} vehicles, team and moving_obstacles together"))
        leaders = [v.name for v in self.team if v.role == "leader"]
        if self.team and len(leaders) != 1:
            found.append((("team",), f"{len(leaders)} leaders ({', '.join(leaders) or 'none'})",
                          "exactly one vehicle with role = 'leader'"))
        n = len(self.follower_indices)
        if self.formation.shape != "line" and len(self.formation.offsets) != n:
            found.append((("formation", "offsets"), f"{len(self.formation.offsets)} offsets for {n} follower(s)",
                          "exactly one offset per follower, in team order"))
        for i, o in enumerate(self.obstacles):
            register(("obstacles", i), o.name)
        for i, m in enumerate(self.moving_obstacles):
            register(("moving_obstacles", i), m.name)
        rate, vlimit = self.avoidance.offset_rate, self.path.velocity_limit
        if rate > vlimit:
            found.append((("avoidance", "offset_rate"), f"{rate!r} m/s exceeds path.velocity_limit {vlimit!r}",
                          f"a rate <= {vlimit:g} m/s"))
        vehicles = [v.name for v in self.vehicles]
        for k, d in enumerate(self.disturbances):
            if d.vehicle not in vehicles:
                found.append((("disturbances", k, "vehicle"), f"unknown vehicle {d.vehicle!r}",
                              ", ".join(vehicles) or "(no vehicles)"))
            if d.time >= self.duration:
                found.append((("disturbances", k, "time"), f"{d.time!r} s is not before the end of the run "
                              f"({self.duration!r} s)", f"a time in [0, {self.duration:g}) s"))
        if not found:
            found = self._geometry()
        if found:
            raise problems("Scenario", found)
        return self

    def _geometry(self) -> list[tuple[Loc, str, str | None]]:
        """Formation slots must keep member_distance from each other and from the leader."""
        found: list[tuple[Loc, str, str | None]] = []
        form, least = self.formation, self.avoidance.member_distance
        if form.shape != "line":
            slots = [(0.0, 0.0, 0.0), *form.offsets]
            labels = ["the leader", *[f"formation.offsets[{i}]" for i in range(len(form.offsets))]]
            for i in range(len(slots)):
                for j in range(i + 1, len(slots)):
                    dist = math.dist(slots[i], slots[j])
                    if dist < least:
                        found.append((("formation", "offsets", j - 1), f"{dist:.3g} m from {labels[i]}",
                                      f"slots at least avoidance.member_distance = {least:g} m apart"))
        if form.line_spacing < least:
            found.append((("formation", "line_spacing"), f"{form.line_spacing:g} m is below avoidance.member_distance "
                          f"{least:g} m", f"a spacing >= {least:g} m"))
        return found

    # ---- conveniences for the runner and planner ----
    @property
    def leader_index(self) -> int:
        """Index of the leader in ``team``."""
        return next(i for i, v in enumerate(self.team) if v.role == "leader")

    @property
    def follower_indices(self) -> tuple[int, ...]:
        """Indices of the followers in ``team``, in file order (the order of ``formation.offsets``)."""
        return tuple(i for i, v in enumerate(self.team) if v.role == "follower")

    @property
    def vehicles(self) -> tuple[TeamVehicle | MovingObstacle, ...]:
        """Every simulated vehicle, team first then moving obstacles; vehicle i has system id i + 1."""
        return tuple(self.team) + tuple(self.moving_obstacles)

    @property
    def epoch_unix(self) -> float:
        """``epoch`` as seconds since 1970-01-01 UTC."""
        return self.epoch.timestamp()

    @property
    def steps(self) -> int:
        """Number of exchange steps in the run."""
        return int(round(self.duration / self.dt))

    def estimated_disk_bytes(self) -> int:
        """Bytes the results folder of one run will take (:mod:`quadcosim.core.schema.estimate`)."""
        return estimate.estimated_disk_bytes(self)

    def estimated_wall_s(self, mode: str | None = None, speed: float | None = None) -> float:
        """Wall-clock seconds one run will take (``mode``, ``speed``: the run's when they override
        the scenario's; :mod:`quadcosim.core.schema.estimate`)."""
        return estimate.estimated_wall_s(self, mode, speed)

    def resource_warnings(self, runs: int = 1, mode: str | None = None, speed: float | None = None) -> list[str]:
        """Warnings before ``runs`` runs: results above 5 GB, a wall time above 1 h
        (:func:`quadcosim.core.schema.estimate.warnings`); empty when neither."""
        return estimate.warnings(self, runs, mode, speed)

    def summary(self) -> str:
        """One line: name, duration, vehicles, obstacles."""
        return (
            f"{self.name}: {self.duration:g} s at dt {self.dt * 1e3:g} ms, {self.mode}, "
            f"{self.controller} inner loop, team of {len(self.team)} ({self.formation.shape}, "
            f"{self.formation.frame} frame), {len(self.obstacles)} stationary and "
            f"{len(self.moving_obstacles)} moving obstacle(s), {len(self.disturbances)} disturbance(s), "
            f"start {self.start}"
        )


#: the tables of a scenario file, in the order ``scenarios/README.md`` documents them
SECTIONS: tuple[tuple[str, type[SchemaModel]], ...] = (
    ("", Scenario), ("home", Home), ("team", TeamVehicle), ("team.initial", StartState), ("formation", Formation),
    ("path", LeaderPath), ("obstacles", StationaryObstacle), ("moving_obstacles", MovingObstacle),
    ("avoidance", Avoidance), ("disturbances", Disturbance), ("wind", Wind), ("sensors", Sensors),
    ("results", Results),
)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def parse_scenario(data: Mapping[str, Any], source: str = "scenario", *, base: str | Path | None = None) -> Scenario:
    """Validate a decoded TOML document and return the Scenario.

    ``base`` is the folder relative vehicle file paths are taken from (:func:`load_scenario`:
    the scenario file's; None: the working directory); the model holds them absolute.

    Raises
    ------
    ScenarioError
        Listing every problem found, each as ``field.path: problem; allowed: ...``.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError([f"(file): must be a table, got {type_name(data)}; allowed: a TOML document"], source)
    try:
        return Scenario.model_validate(dict(data), context={"base": None if base is None else str(base)})
    except ValidationError as exc:
        raise ScenarioError(messages(exc, Scenario), source) from None


def loads_scenario(text: str, source: str = "scenario", *, base: str | Path | None = None) -> Scenario:
    """Parse and validate scenario TOML text (see :func:`parse_scenario`; ``base``: the folder
    relative vehicle file paths are taken from, None: the working directory)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"(file): not valid TOML: {exc}; allowed: TOML 1.0 syntax"], source) from exc
    return parse_scenario(data, source, base=base)


def load_scenario(path: str | Path) -> Scenario:
    """Read, parse and validate a scenario file.

    Raises
    ------
    ScenarioError
        Listing every problem (also for a missing or unreadable file).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError([f"(file): cannot read {path}: {exc.strerror}; allowed: a readable TOML file"], str(path)) from exc
    try:
        # a byte-order mark (some Windows editors write one) is not part of the TOML text
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError([f"(file): {path} is not UTF-8 text (byte {exc.start}: {raw[exc.start:exc.start + 1]!r}); "
                             "allowed: a TOML file in UTF-8"], str(path)) from None  # fmt: skip
    if "\x00" in text:
        raise ScenarioError([f"(file): {path} holds NUL bytes (a binary file?); allowed: a TOML file in UTF-8"], str(path))
    return loads_scenario(text, str(path), base=path.absolute().parent)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as plain TOML-ready data, every default filled in (keys a section does not
    use, e.g. a straight path's ``waypoints``, left out)."""
    return scenario.to_toml()


def dump_scenario(scenario: Scenario) -> str:
    """TOML text of the scenario with every default filled in; ``loads_scenario`` of it is equal."""
    return tomli_w.dumps(scenario_to_dict(scenario))


def replace_in(scenario: Scenario, **changes: object) -> Scenario:
    """A copy of ``scenario`` with top-level fields changed, re-validated (e.g. ``controller='backstepping'``)."""
    data = scenario_to_dict(scenario)
    data.update(changes)
    return parse_scenario(data, scenario.name)


__all__ = [
    "Avoidance", "CONTROLLERS", "Disturbance", "Formation", "Home", "LeaderPath", "MovingObstacle", "Results",
    "Scenario", "ScenarioError", "Sensors", "StartState", "StationaryObstacle", "TeamVehicle", "Wind",
    "default_triangle_offsets", "dump_scenario", "known_vehicle_definitions", "load_scenario", "plant_parameters",
    "loads_scenario", "parse_scenario", "replace_in", "scenario_to_dict",
]
