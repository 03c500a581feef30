"""The scenario schema: what a run flies, as frozen dataclasses, with its TOML loader and dumper.

A scenario file is TOML. :func:`load_scenario` reads it and validates *everything* before
returning: every problem found is collected and one :class:`ScenarioError` lists them all, each
as ``field.path: what is wrong; allowed: ...``. :func:`dump_scenario` writes the scenario back
with every default filled in (the results folder stores it as ``scenario.toml``); loading the
dump gives an equal :class:`Scenario`.

Frames and units: world NED (x north, y east, z down) [m]; the team flies at
``formation.altitude`` metres above home (z = −altitude); times [s]; speeds [m/s]; forces [N]
in NED; torques [N·m] in body FRD axes; angles in the file as noted per field. The schema, key by
key with defaults, is documented in ``scenarios/README.md``.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import tomli_w

from quadcosim.fmu.variables import PARAMETERS
from quadcosim.core.vehicle import packaged_vehicles

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

MODES = ("lockstep", "realtime")
CONTROLLERS = ("anfis", "backstepping")
#: where the autopilot's state comes from: HIL_STATE_QUATERNION (the paper's full state), or
#: its own estimate from HIL_SENSOR and HIL_GPS (quadcosim.controller.estimation.estimator)
STATE_SOURCES = ("ground_truth", "estimator")
STARTS = ("hover", "ground")
ROLES = ("leader", "follower")
SHAPES = ("triangle", "line", "custom")
FRAMES = ("world", "leader_heading")
PATH_KINDS = ("waypoints", "straight")
SIDE_RULES = ("away", "left", "right")
TIE_SIDES = ("left", "right")
DISTURBANCE_KINDS = ("impulse", "step")

#: Initial-state parameters of the FMU: set from the scenario's start state, never overridden.
_INITIAL_STATE = ("x0", "y0", "z0", "phi0", "theta0", "psi0", "vx0", "vy0", "vz0", "p0", "q0", "r0", "omega0")


def plant_parameters() -> tuple[str, ...]:
    """Plant parameters a scenario may override per vehicle: the FMU's declared parameters
    except its initial state (SI units, FMU names)."""
    return tuple(n for n in PARAMETERS if n not in _INITIAL_STATE)


DEFAULT_EPOCH = _dt.datetime(2024, 1, 1, tzinfo=_dt.timezone.utc)
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


class ScenarioError(ValueError):
    """A scenario is invalid. ``errors`` lists every problem as ``field.path: problem; allowed: ...``."""

    def __init__(self, errors: list[str], source: str = "scenario") -> None:
        self.errors = list(errors)
        self.source = source
        lines = "\n".join(f"  - {e}" for e in self.errors)
        super().__init__(f"{source}: {len(self.errors)} error(s)\n{lines}")


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the NED frame (flat-earth conversion about it).

    lat, lon : degrees (WGS-84); alt : metres above mean sea level.
    """

    lat: float = 47.397742
    lon: float = 8.545594
    alt: float = 488.0


@dataclass(frozen=True)
class StartState:
    """The plant's start state where it differs from what the vehicle is told to fly (hover start).

    The references stay those of ``position`` and ``yaw``, so a start state flies a recovery or a
    step: a tilted or spinning start, a position error of ``offset``, a heading error.

    Attributes
    ----------
    offset : (x, y, z)
        The plant starts at ``position + offset``, NED [m] (a position step of −offset).
    euler : (φ, θ, ψ)
        Start attitude, ZYX [rad]; in the file ψ defaults to the vehicle's ``yaw``.
    velocity : (vx, vy, vz)
        Start velocity, NED [m/s].
    rates : (p, q, r)
        Start body rates, FRD [rad/s].
    """

    offset: Vec3 = (0.0, 0.0, 0.0)
    euler: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    rates: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class TeamVehicle:
    """One member of the formation team.

    Attributes
    ----------
    name : str
        Unique name (letters, digits, ``_ . -``), used in result file names.
    role : str
        ``leader`` (exactly one) or ``follower``.
    position : (x, y, z)
        Start position, NED [m]. In the file ``[x, y]`` or ``[x, y, z]``; z defaults to
        −formation.altitude for ``start = "hover"`` and 0 (on the ground) for ``"ground"``.
    yaw : float
        Start heading ψ [rad].
    vehicle : str
        Vehicle definition (e.g. ``"os4"``): the plant's true and the autopilot's nominal parameters.
    plant : tuple of (name, value)
        Overrides of the plant's parameters only (robustness studies), SI units, e.g. ``m = 0.6``.
        The autopilot keeps the nominal values of ``vehicle``.
    initial : StartState or None
        The plant's start state where it differs from ``position``/``yaw`` and rest (``start =
        "hover"`` only); None: at rest at ``position``, level, heading ``yaw``.
    """

    name: str
    role: str
    position: Vec3
    yaw: float = 0.0
    vehicle: str = "os4"
    plant: tuple[tuple[str, float], ...] = ()
    initial: StartState | None = None


@dataclass(frozen=True)
class Formation:
    """The team's formation.

    Attributes
    ----------
    shape : str
        Cruise shape: ``triangle`` (followers alternately right and left behind the leader),
        ``line`` (single file along the path) or ``custom`` (``offsets`` required).
    offsets : tuple of (x, y, z)
        Offset of each follower from the leader [m], in team order of the followers, in
        ``frame``. Default for ``triangle``: follower k (0-based) at (−a, +a, 0) for even k and
        (−a, −a, 0) for odd k, a = spacing·(k//2 + 1): the paper's follower 1 at (−5, +5),
        follower 2 at (−5, −5). Not allowed for ``line``.
    spacing : float
        Triangle leg [m] along x and y (paper: 5 m).
    frame : str
        ``world`` (offsets in NED, the paper's choice) or ``leader_heading`` (x along the
        leader's path heading, y to its right).
    altitude : float
        Formation altitude above home [m] (z = −altitude).
    line_spacing : float
        Distance along the path between successive vehicles in the line formation [m].
    transition_time : float
        Shortest shape transition [s]; the planner lengthens it to respect the velocity limit.
    join_time : float
        Time for followers to move from their start positions into their slots [s].
    """

    shape: str = "triangle"
    offsets: tuple[Vec3, ...] = ()
    spacing: float = 5.0
    frame: str = "world"
    altitude: float = 10.0
    line_spacing: float = 10.0
    transition_time: float = 8.0
    join_time: float = 15.0


@dataclass(frozen=True)
class LeaderPath:
    """The leader's path, in the horizontal plane at the formation altitude.

    Attributes
    ----------
    kind : str
        ``waypoints`` (polyline through ``waypoints``) or ``straight`` (``length`` metres along
        ``heading`` from the leader's start).
    waypoints : tuple of (x, y)
        NED [m]. The path starts at the leader's start position; a first waypoint there may be
        given or left out.
    heading : float
        For ``straight``: direction of travel [deg], clockwise from north (x).
    length : float
        For ``straight``: path length [m].
    speed : float
        Cruise speed along the path [m/s] (≤ velocity_limit).
    velocity_limit : float
        Limit of each velocity component of every reference [m/s] (paper: 2 m/s).
    acceleration : float
        Peak tangential acceleration of the speed profile [m/s²].
    corner_radius : float
        Radius of the arcs that round the polyline's corners and join a bypass to the path [m].
    start_time : float
        The leader holds its start position until this time [s].
    """

    kind: str = "waypoints"
    waypoints: tuple[Vec2, ...] = ()
    heading: float = 0.0
    length: float = 0.0
    speed: float = 1.5
    velocity_limit: float = 2.0
    acceleration: float = 0.3
    corner_radius: float = 5.0
    start_time: float = 0.0


@dataclass(frozen=True)
class StationaryObstacle:
    """A rectangle in the horizontal plane: x_min..x_max, y_min..y_max NED [m].

    height : float or None
        Top of the obstacle above home [m]; None means taller than any flight.
    """

    name: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    height: float | None = None


@dataclass(frozen=True)
class MovingObstacle:
    """A UAV flown along a scripted path by its own small autopilot; the team sees only its broadcasts.

    Attributes
    ----------
    name : str
        Unique name among all vehicles.
    vehicle : str
        Vehicle definition.
    waypoints : tuple of (x, y)
        Its path, NED [m]; it starts hovering at the first one.
    speed : float
        Cruise speed along its path [m/s].
    altitude : float
        Flight altitude above home [m]; defaults to the formation altitude.
    start_time : float
        It hovers at its first waypoint until this time [s].
    broadcast_rate : float
        Rate of its GLOBAL_POSITION_INT broadcasts [Hz] (≥ 10).
    plant : tuple of (name, value)
        Plant parameter overrides, as for team vehicles.
    """

    name: str
    waypoints: tuple[Vec2, ...]
    speed: float
    altitude: float
    vehicle: str = "os4"
    start_time: float = 0.0
    broadcast_rate: float = 10.0
    plant: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Avoidance:
    """Obstacle avoidance settings.

    Attributes
    ----------
    safety_radius : float
        Radius of the leader's safety zone [m]; a stationary obstacle is detected when it enters it.
    protected_distance : float
        Distance every team member keeps from moving obstacles [m].
    safety_distance : float
        δ_d: margin added to the obstacle's circumscribed radius for the bypass arc [m].
    side_rule : str
        ``away``: bypass on the side of the path away from the obstacle's centre (fewest
        metres of detour); ``left`` / ``right``: always that side (seen along the path).
    tie_side : str
        With ``away``, the side taken when the path runs through the centre.
    member_distance : float
        Smallest distance between team members the formation geometry must keep [m].
    horizon : float
        Look-ahead of the moving-obstacle conflict prediction [s].
    margin : float
        Extra distance on top of protected_distance kept by the evasion plan [m] (covers
        estimation lag and tracking error).
    max_offset : float
        Largest lateral evasion offset of the team [m].
    offset_rate : float
        Largest rate of the lateral evasion offset [m/s].
    """

    safety_radius: float = 20.0
    protected_distance: float = 10.0
    safety_distance: float = 5.0
    side_rule: str = "away"
    tie_side: str = "right"
    member_distance: float = 5.0
    horizon: float = 40.0
    margin: float = 1.5
    max_offset: float = 30.0
    offset_rate: float = 1.0


@dataclass(frozen=True)
class Disturbance:
    """An external force/torque event on one vehicle.

    Attributes
    ----------
    vehicle : str
        Name of a team vehicle or moving obstacle.
    kind : str
        ``impulse`` (a short pulse of ``duration``) or ``step`` (held from ``time`` for
        ``duration``, default to the end of the run: inf).
    time : float
        Start [s].
    duration : float
        Length [s] (impulse default 0.1 s).
    force : (fx, fy, fz)
        Force, NED [N].
    torque : (tx, ty, tz)
        Torque, body FRD [N·m].
    """

    vehicle: str
    kind: str
    time: float
    duration: float
    force: Vec3 = (0.0, 0.0, 0.0)
    torque: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Wind:
    """Wind: constant NED velocity [m/s] plus gusts (first-order random process per axis).

    gust_std : standard deviation of the gust velocity [m/s] (0 = no gusts).
    gust_tau : correlation time of the gusts [s].
    """

    velocity: Vec3 = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_tau: float = 2.0


@dataclass(frozen=True)
class Sensors:
    """Sensor models: noise on or off, and the seed of their generator."""

    noise: bool = False
    seed: int = 0


@dataclass(frozen=True)
class Results:
    """Results folder settings: telemetry written every ``decimation``-th control step."""

    decimation: int = 1


@dataclass(frozen=True)
class Scenario:
    """A whole run. Top-level scalars: see the module docstring and ``scenarios/README.md``.

    Attributes
    ----------
    name, description : str
    duration : float
        Simulated time [s].
    dt : float
        Exchange (control and plant communication) step [s].
    mode : str
        ``lockstep`` or ``realtime``.
    speed : float
        Real-time speed factor (realtime mode).
    controller : str
        Inner loop: ``anfis`` or ``backstepping``.
    state_source : str
        ``ground_truth`` (``HIL_STATE_QUATERNION``, the paper's full state) or ``estimator``
        (each autopilot's own estimate from ``HIL_SENSOR`` and ``HIL_GPS``).
    seed : int
        Seed of every random generator of the run.
    epoch : datetime
        Wall-clock date of simulation time 0, for tlog stamps (aware, UTC).
    start : str
        ``hover`` (in flight at the formation altitude) or ``ground`` (armed and taken off by the run).
    """

    name: str
    duration: float
    team: tuple[TeamVehicle, ...]
    description: str = ""
    dt: float = 0.004
    mode: str = "lockstep"
    speed: float = 1.0
    controller: str = "anfis"
    state_source: str = "ground_truth"
    seed: int = 0
    epoch: _dt.datetime = DEFAULT_EPOCH
    start: str = "hover"
    home: Home = field(default_factory=Home)
    formation: Formation = field(default_factory=Formation)
    path: LeaderPath = field(default_factory=LeaderPath)
    obstacles: tuple[StationaryObstacle, ...] = ()
    moving_obstacles: tuple[MovingObstacle, ...] = ()
    avoidance: Avoidance = field(default_factory=Avoidance)
    disturbances: tuple[Disturbance, ...] = ()
    wind: Wind = field(default_factory=Wind)
    sensors: Sensors = field(default_factory=Sensors)
    results: Results = field(default_factory=Results)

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

    def summary(self) -> str:
        """One line: name, duration, vehicles, obstacles."""
        return (
            f"{self.name}: {self.duration:g} s at dt {self.dt * 1e3:g} ms, {self.mode}, "
            f"{self.controller} inner loop, team of {len(self.team)} ({self.formation.shape}, "
            f"{self.formation.frame} frame), {len(self.obstacles)} stationary and "
            f"{len(self.moving_obstacles)} moving obstacle(s), {len(self.disturbances)} disturbance(s), "
            f"start {self.start}"
        )


# --------------------------------------------------------------------------------------------
# Reading with error collection
# --------------------------------------------------------------------------------------------

_MISSING = object()


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Reader:
    """Takes typed values out of one TOML table, recording every problem under its field path."""

    def __init__(self, table: object, path: str, errors: list[str]) -> None:
        self.path = path
        self.errors = errors
        self.ok = isinstance(table, dict)
        if not self.ok:
            self.error(path, f"must be a table, got {_type_name(table)}", "a TOML table [..]")
            table = {}
        self.table: dict[str, Any] = dict(table)  # type: ignore[arg-type]
        self.known: list[str] = []

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, where: str, what: str, allowed: str) -> None:
        self.errors.append(f"{where}: {what}; allowed: {allowed}")

    def raw(self, name: str, default: object = _MISSING) -> object:
        self.known.append(name)
        if name in self.table:
            return self.table[name]
        if default is _MISSING:
            return _MISSING
        return default

    def has(self, name: str) -> bool:
        return name in self.table

    def required_missing(self, name: str, allowed: str) -> None:
        self.error(self.key(name), "is required but missing", allowed)

    def number(
        self,
        name: str,
        default: object = _MISSING,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        unit: str = "",
    ) -> float:
        allowed = _range_text(lo, hi, lo_open, hi_open, unit)
        v = self.raw(name, default)
        if v is _MISSING:
            self.required_missing(name, allowed)
            return math.nan
        if v is None:
            return v  # type: ignore[return-value]  # optional field left out
        if not _is_number(v):
            self.error(self.key(name), f"must be a number, got {_type_name(v)} {v!r}", allowed)
            return math.nan
        v = float(v)
        if math.isnan(v) or not _in_range(v, lo, hi, lo_open, hi_open):
            self.error(self.key(name), f"{v!r} is out of range", allowed)
        return v

    def integer(self, name: str, default: object = _MISSING, lo: int | None = None) -> int:
        allowed = "an integer" + (f" >= {lo}" if lo is not None else "")
        v = self.raw(name, default)
        if v is _MISSING:
            self.required_missing(name, allowed)
            return 0
        if not isinstance(v, int) or isinstance(v, bool):
            self.error(self.key(name), f"must be an integer, got {_type_name(v)} {v!r}", allowed)
            return 0
        if lo is not None and v < lo:
            self.error(self.key(name), f"{v!r} is out of range", allowed)
        return v

    def boolean(self, name: str, default: object = _MISSING) -> bool:
        v = self.raw(name, default)
        if v is _MISSING:
            self.required_missing(name, "true or false")
            return False
        if not isinstance(v, bool):
            self.error(self.key(name), f"must be true or false, got {_type_name(v)} {v!r}", "true or false")
            return False
        return v

    def string(self, name: str, default: object = _MISSING, choices: tuple[str, ...] | None = None,
               allowed: str = "a string") -> str:
        if choices:
            allowed = ", ".join(choices)
        v = self.raw(name, default)
        if v is _MISSING:
            self.required_missing(name, allowed)
            return ""
        if not isinstance(v, str):
            self.error(self.key(name), f"must be a string, got {_type_name(v)} {v!r}", allowed)
            return ""
        if choices and v not in choices:
            self.error(self.key(name), f"{v!r} is not allowed", allowed)
        return v

    def vector(self, name: str, sizes: tuple[int, ...], default: object = _MISSING, where: str | None = None,
               value: object = _MISSING) -> tuple[float, ...] | None:
        where = where or self.key(name)
        allowed = " or ".join(f"a list of {n} numbers" for n in sizes)
        v = self.raw(name, default) if value is _MISSING else value
        if v is _MISSING:
            self.error(where, "is required but missing", allowed)
            return None
        if not isinstance(v, (list, tuple)) or len(v) not in sizes or not all(_is_number(e) for e in v):
            self.error(where, f"must be {allowed}, got {v!r}", allowed)
            return None
        out = tuple(float(e) for e in v)
        if not all(math.isfinite(e) for e in out):
            self.error(where, f"{v!r} is not finite", "finite numbers")
        return out

    def table_of(self, name: str) -> object:
        return self.raw(name, {})

    def list_of_tables(self, name: str) -> list[tuple[str, object]]:
        v = self.raw(name, [])
        if not isinstance(v, list):
            self.error(self.key(name), f"must be an array of tables [[{name}]], got {_type_name(v)}",
                       f"[[{self.key(name)}]] tables")
            return []
        return [(f"{self.key(name)}[{i}]", item) for i, item in enumerate(v)]

    def finish(self) -> None:
        """Report keys nobody asked for."""
        for k in self.table:
            if k not in self.known:
                self.error(self.key(k), "unknown key", ", ".join(self.known) or "(no keys)")


def _type_name(v: object) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def _in_range(v: float, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> bool:
    if lo is not None and (v < lo or (lo_open and v == lo)):
        return False
    if hi is not None and (v > hi or (hi_open and v == hi)):
        return False
    return True


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is None and hi is None:
        return f"a finite number{u}"
    if hi is None:
        return f"a number {'>' if lo_open else '>='} {lo:g}{u}"
    if lo is None:
        return f"a number {'<' if hi_open else '<='} {hi:g}{u}"
    return f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"


def known_vehicle_definitions() -> tuple[str, ...]:
    """Names a scenario may use as ``vehicle``: the definitions in ``scenarios/vehicles/*.toml``."""
    return tuple(packaged_vehicles())


def _plant(r: _Reader, name: str) -> tuple[tuple[str, float], ...]:
    sub = _Reader(r.table_of(name), r.key(name), r.errors)
    allowed = plant_parameters()
    out = []
    for key in sub.table:
        if key not in allowed:
            continue
        out.append((key, sub.number(key, lo=0.0, unit="(SI)")))
    sub.known.extend(allowed)
    sub.finish()
    return tuple(sorted(out))


def _vehicle_ref(r: _Reader, known: tuple[str, ...]) -> str:
    v = r.string("vehicle", "os4", allowed=", ".join(known))
    if isinstance(v, str) and v and v not in known:
        r.error(r.key("vehicle"), f"unknown vehicle definition {v!r}", ", ".join(known))
    return v


def _check_name(r: _Reader, name: str) -> None:
    if name and not _NAME_RE.match(name):
        r.error(r.key("name"), f"{name!r} is not a valid name", "letters, digits, '_', '.', '-' (no spaces)")


def _waypoints(r: _Reader, name: str, min_count: int, required: bool) -> tuple[Vec2, ...]:
    v = r.raw(name, _MISSING if required else [])
    allowed = f"a list of at least {min_count} [x, y] pairs (NED m)"
    if v is _MISSING:
        r.required_missing(name, allowed)
        return ()
    if not isinstance(v, list):
        r.error(r.key(name), f"must be a list of [x, y] pairs, got {_type_name(v)}", allowed)
        return ()
    out = []
    for i, p in enumerate(v):
        vec = r.vector(name, (2,), where=f"{r.key(name)}[{i}]", value=p)
        if vec is not None:
            out.append(vec)
    if len(v) < min_count:
        r.error(r.key(name), f"has {len(v)} point(s)", allowed)
    return tuple(out)  # type: ignore[return-value]


def _epoch(r: _Reader) -> _dt.datetime:
    v = r.raw("epoch", DEFAULT_EPOCH)
    allowed = "a TOML date-time or ISO 8601 string with a UTC offset, e.g. 2024-01-01T00:00:00Z"
    if isinstance(v, str):
        try:
            v = _dt.datetime.fromisoformat(v.replace("Z", "+00:00"))
        except ValueError:
            r.error("epoch", f"{v!r} is not a date-time", allowed)
            return DEFAULT_EPOCH
    if not isinstance(v, _dt.datetime):
        r.error("epoch", f"must be a date-time, got {_type_name(v)} {v!r}", allowed)
        return DEFAULT_EPOCH
    if v.tzinfo is None:
        r.error("epoch", f"{v.isoformat()} has no UTC offset", allowed)
        return DEFAULT_EPOCH
    return v.astimezone(_dt.timezone.utc)


def default_triangle_offsets(n_followers: int, spacing: float) -> tuple[Vec3, ...]:
    """The V of followers behind the leader: k-th at (−a, ±a, 0), a = spacing·(k//2 + 1).

    Even k go to the +y side (east, the paper's follower 1 at (−5, +5)), odd k to −y.
    """
    out = []
    for k in range(n_followers):
        a = spacing * (k // 2 + 1)
        out.append((-a, a if k % 2 == 0 else -a, 0.0))
    return tuple(out)


def _register(r: _Reader, name: str, where: str, names: dict[str, str]) -> None:
    """Record a vehicle or obstacle name, reporting a duplicate."""
    if name in names:
        r.error(r.key("name"), f"duplicate name {name!r} (also {names[name]})", "a name used once")
    elif name:
        names[name] = where


def _top_level(r: _Reader) -> dict[str, Any]:
    top: dict[str, Any] = {
        "name": r.string("name"),
        "description": r.string("description", ""),
        "duration": r.number("duration", lo=0.0, lo_open=True, hi=86400.0, unit="s"),
        "dt": r.number("dt", 0.004, lo=1e-4, hi=0.1, unit="s"),
        "mode": r.string("mode", "lockstep", MODES),
        "speed": r.number("speed", 1.0, lo=0.0, lo_open=True, hi=1000.0, unit="(real-time factor)"),
        "controller": r.string("controller", "anfis", CONTROLLERS),
        "state_source": r.string("state_source", "ground_truth", STATE_SOURCES),
        "seed": r.integer("seed", 0, lo=0),
        "epoch": _epoch(r),
        "start": r.string("start", "hover", STARTS),
    }
    _check_name(r, top["name"])
    duration, dt = top["duration"], top["dt"]
    if math.isfinite(duration) and math.isfinite(dt) and duration > 0 and dt > 0 and dt > duration:
        r.error("dt", f"{dt!r} s is longer than duration {duration!r} s", "dt <= duration")
    return top


def _home(r: _Reader) -> Home:
    h = _Reader(r.table_of("home"), "home", r.errors)
    home = Home(
        lat=h.number("lat", Home.lat, lo=-90.0, hi=90.0, unit="deg"),
        lon=h.number("lon", Home.lon, lo=-180.0, hi=180.0, unit="deg"),
        alt=h.number("alt", Home.alt, lo=-500.0, hi=9000.0, unit="m AMSL"),
    )
    h.finish()
    return home


def _formation(r: _Reader) -> tuple[Formation, object]:
    """The formation with the offsets given in the file (not yet checked against the team),
    and the raw ``offsets`` value (None when absent)."""
    f = _Reader(r.table_of("formation"), "formation", r.errors)
    shape = f.string("shape", "triangle", SHAPES)
    spacing = f.number("spacing", 5.0, lo=0.0, lo_open=True, unit="m")
    frame = f.string("frame", "world", FRAMES)
    altitude = f.number("altitude", 10.0, lo=0.0, lo_open=True, hi=1000.0, unit="m above home")
    line_spacing = f.number("line_spacing", 10.0, lo=0.0, lo_open=True, unit="m")
    transition_time = f.number("transition_time", 8.0, lo=0.0, lo_open=True, unit="s")
    join_time = f.number("join_time", 15.0, lo=0.0, lo_open=True, unit="s")
    raw_offsets = f.raw("offsets", None)
    offsets: list[Vec3] = []
    if raw_offsets is not None:
        if shape == "line":
            f.error("formation.offsets", "is not used by shape 'line' (followers keep line_spacing along the path)",
                    "leave it out, or use shape 'triangle' or 'custom'")
        elif not isinstance(raw_offsets, list):
            f.error("formation.offsets", f"must be a list of [x, y] or [x, y, z], got {_type_name(raw_offsets)}",
                    "one [x, y] or [x, y, z] per follower (m)")
        else:
            for i, o in enumerate(raw_offsets):
                vec = f.vector("offsets", (2, 3), where=f"formation.offsets[{i}]", value=o)
                if vec is not None:
                    offsets.append((vec[0], vec[1], vec[2] if len(vec) == 3 else 0.0))
    elif shape == "custom":
        f.required_missing("offsets", "one [x, y] or [x, y, z] per follower (m) for shape 'custom'")
    f.finish()
    formation = Formation(shape, tuple(offsets), spacing, frame, altitude, line_spacing, transition_time, join_time)
    return formation, raw_offsets


def _fit_offsets(r: _Reader, formation: Formation, raw_offsets: object, team: list[TeamVehicle]) -> Formation:
    """Fill the default triangle or check one offset per follower."""
    n = sum(1 for v in team if v.role == "follower")
    if formation.shape == "line":
        return replace(formation, offsets=())
    if raw_offsets is None and formation.shape == "triangle" and math.isfinite(formation.spacing):
        return replace(formation, offsets=default_triangle_offsets(n, formation.spacing))
    if isinstance(raw_offsets, list) and len(raw_offsets) != n:
        r.error("formation.offsets", f"{len(raw_offsets)} offsets for {n} follower(s)",
                "exactly one offset per follower, in team order")
    return formation


def _team(r: _Reader, start: str, altitude: float, known: tuple[str, ...], names: dict[str, str]) -> list[TeamVehicle]:
    team: list[TeamVehicle] = []
    for where, item in r.list_of_tables("team"):
        t = _Reader(item, where, r.errors)
        name = t.string("name")
        _check_name(t, name)
        role = t.string("role", choices=ROLES)
        pos = t.vector("position", (2, 3))
        if pos is not None and len(pos) == 2:
            pos = (pos[0], pos[1], 0.0 if start == "ground" else -altitude)
        if pos is not None and start == "ground" and pos[2] != 0.0:
            t.error(t.key("position"), f"z = {pos[2]!r} m but start is 'ground'", "z = 0 (or [x, y]) when start = 'ground'")
        if pos is not None and pos[2] > 0.0:
            t.error(t.key("position"), f"z = {pos[2]!r} m is below the ground (NED, z down)", "z <= 0")
        yaw = t.number("yaw", 0.0, lo=-math.pi, hi=math.pi, unit="rad")
        vdef = _vehicle_ref(t, known)
        plant = _plant(t, "plant")
        initial = _start_state(t, start, yaw, pos[2] if pos else None) if t.has("initial") else None
        t.raw("initial")
        t.finish()
        _register(t, name, where, names)
        team.append(TeamVehicle(name, role, pos or (0.0, 0.0, 0.0), yaw, vdef, plant, initial))  # type: ignore[arg-type]
    if not team:
        r.error("team", "no vehicles", "at least one [[team]] table with role = 'leader'")
    leaders = [v.name for v in team if v.role == "leader"]
    if team and len(leaders) != 1:
        r.error("team", f"{len(leaders)} leaders ({', '.join(leaders) or 'none'})", "exactly one vehicle with role = 'leader'")
    return team


#: bounds of a team vehicle's start state (a flyable recovery, not a numerical stunt)
_MAX_START_TILT = 1.2  # rad, |φ|, |θ| (beyond ~70° the thrust can no longer hold altitude)
_MAX_START_RATE = 20.0  # rad/s, |p|, |q|, |r|
_MAX_START_SPEED = 20.0  # m/s, each velocity component
_MAX_START_OFFSET = 100.0  # m, each offset component


def _start_state(t: _Reader, start: str, yaw: float, z: float | None) -> StartState:
    """The ``[team.initial]`` table; ψ defaults to the vehicle's yaw."""
    s = _Reader(t.table_of("initial"), t.key("initial"), t.errors)
    zero = (0.0, 0.0, 0.0)
    offset = s.vector("offset", (3,), zero) or zero
    euler = s.vector("euler", (2, 3), None) if s.has("euler") else None
    s.raw("euler")
    velocity = s.vector("velocity", (3,), zero) or zero
    rates = s.vector("rates", (3,), zero) or zero
    s.finish()
    if euler is None:
        euler = (0.0, 0.0, yaw)
    elif len(euler) == 2:
        euler = (euler[0], euler[1], yaw)
    checks = (
        ("offset", offset, _MAX_START_OFFSET, "m"),
        ("velocity", velocity, _MAX_START_SPEED, "m/s"),
        ("rates", rates, _MAX_START_RATE, "rad/s"),
        ("euler", euler[:2], _MAX_START_TILT, "rad (roll and pitch)"),
    )
    for key, vec, bound, unit in checks:
        if any(math.isfinite(v) and abs(v) > bound for v in vec):
            s.error(s.key(key), f"{list(vec)!r} exceeds {bound:g} {unit}", f"components in [-{bound:g}, {bound:g}] {unit}")
    if math.isfinite(euler[2]) and abs(euler[2]) > math.pi:
        s.error(s.key("euler"), f"start yaw {euler[2]!r} rad is outside [-pi, pi]", "a yaw in [-pi, pi] rad")
    if start == "ground":
        t.error(t.key("initial"), "a start state needs an airborne start, but start is 'ground'",
                "leave [team.initial] out, or use start = 'hover'")
    elif z is not None and math.isfinite(offset[2]) and z + offset[2] >= 0.0:
        s.error(s.key("offset"), f"puts the start at z = {z + offset[2]:g} m, on or below the ground (NED, z down)",
                "an offset that keeps position z + offset z < 0")
    return StartState(offset, euler, velocity, rates)  # type: ignore[arg-type]


def _path(r: _Reader) -> LeaderPath:
    p = _Reader(r.table_of("path"), "path", r.errors)
    kind = p.string("kind", "waypoints", PATH_KINDS)
    speed = p.number("speed", 1.5, lo=0.0, lo_open=True, unit="m/s")
    vlimit = p.number("velocity_limit", 2.0, lo=0.0, lo_open=True, hi=20.0, unit="m/s")
    accel = p.number("acceleration", 0.3, lo=0.0, lo_open=True, hi=10.0, unit="m/s^2")
    corner = p.number("corner_radius", 5.0, lo=0.0, lo_open=True, unit="m")
    start_time = p.number("start_time", 0.0, lo=0.0, unit="s")
    waypoints: tuple[Vec2, ...] = ()
    heading, length = 0.0, 0.0
    if kind == "straight":
        heading = p.number("heading", 0.0, lo=-360.0, hi=360.0, unit="deg")
        length = p.number("length", lo=0.0, lo_open=True, unit="m")
        if p.has("waypoints"):
            p.error("path.waypoints", "is not used by kind 'straight'", "leave it out, or use kind 'waypoints'")
        p.raw("waypoints")
    else:
        waypoints = _waypoints(p, "waypoints", 1, required=True)
        for k in ("heading", "length"):
            if p.has(k):
                p.error(f"path.{k}", "is only used by kind 'straight'", "leave it out, or use kind 'straight'")
            p.raw(k)
    if math.isfinite(speed) and math.isfinite(vlimit) and speed > vlimit:
        p.error("path.speed", f"{speed!r} m/s exceeds velocity_limit {vlimit!r} m/s",
                f"a speed <= path.velocity_limit ({vlimit:g} m/s)")
    p.finish()
    return LeaderPath(kind, waypoints, heading, length, speed, vlimit, accel, corner, start_time)


def _obstacles(r: _Reader, names: dict[str, str]) -> list[StationaryObstacle]:
    out: list[StationaryObstacle] = []
    for where, item in r.list_of_tables("obstacles"):
        o = _Reader(item, where, r.errors)
        name = o.string("name")
        _check_name(o, name)
        box = [o.number(k, unit="m") for k in ("x_min", "x_max", "y_min", "y_max")]
        height = o.number("height", None, lo=0.0, lo_open=True, unit="m above home")
        for lo, hi, axis in ((box[0], box[1], "x"), (box[2], box[3], "y")):
            if math.isfinite(lo) and math.isfinite(hi) and not lo < hi:
                o.error(o.key(f"{axis}_max"), f"{hi!r} is not greater than {axis}_min {lo!r}", f"{axis}_max > {axis}_min")
        o.finish()
        _register(o, name, where, names)
        out.append(StationaryObstacle(name, *box, height=height))
    return out


def _moving(r: _Reader, altitude: float, known: tuple[str, ...], names: dict[str, str]) -> list[MovingObstacle]:
    out: list[MovingObstacle] = []
    for where, item in r.list_of_tables("moving_obstacles"):
        m = _Reader(item, where, r.errors)
        name = m.string("name")
        _check_name(m, name)
        wps = _waypoints(m, "waypoints", 2, required=True)
        speed = m.number("speed", lo=0.0, lo_open=True, hi=20.0, unit="m/s")
        alt = m.number("altitude", altitude, lo=0.0, lo_open=True, hi=1000.0, unit="m above home")
        vdef = _vehicle_ref(m, known)
        start_time = m.number("start_time", 0.0, lo=0.0, unit="s")
        rate = m.number("broadcast_rate", 10.0, lo=10.0, hi=1000.0, unit="Hz")
        plant = _plant(m, "plant")
        m.finish()
        _register(m, name, where, names)
        out.append(MovingObstacle(name, wps, speed, alt, vdef, start_time, rate, plant))
    return out


def _avoidance(r: _Reader, velocity_limit: float) -> Avoidance:
    a = _Reader(r.table_of("avoidance"), "avoidance", r.errors)
    avoidance = Avoidance(
        safety_radius=a.number("safety_radius", 20.0, lo=0.0, lo_open=True, unit="m"),
        protected_distance=a.number("protected_distance", 10.0, lo=0.0, lo_open=True, unit="m"),
        safety_distance=a.number("safety_distance", 5.0, lo=0.0, unit="m"),
        side_rule=a.string("side_rule", "away", SIDE_RULES),
        tie_side=a.string("tie_side", "right", TIE_SIDES),
        member_distance=a.number("member_distance", 5.0, lo=0.0, lo_open=True, unit="m"),
        horizon=a.number("horizon", 40.0, lo=0.0, lo_open=True, unit="s"),
        margin=a.number("margin", 1.5, lo=0.0, unit="m"),
        max_offset=a.number("max_offset", 30.0, lo=0.0, lo_open=True, unit="m"),
        offset_rate=a.number("offset_rate", 1.0, lo=0.0, lo_open=True, unit="m/s"),
    )
    a.finish()
    rate = avoidance.offset_rate
    if math.isfinite(rate) and math.isfinite(velocity_limit) and rate > velocity_limit:
        a.error("avoidance.offset_rate", f"{rate!r} m/s exceeds path.velocity_limit {velocity_limit!r}",
                f"a rate <= {velocity_limit:g} m/s")
    return avoidance


def _disturbances(r: _Reader, vehicles: list[str], duration: float) -> list[Disturbance]:
    out: list[Disturbance] = []
    for where, item in r.list_of_tables("disturbances"):
        d = _Reader(item, where, r.errors)
        target = d.string("vehicle", allowed="the name of a team vehicle or moving obstacle")
        if target and target not in vehicles:
            d.error(d.key("vehicle"), f"unknown vehicle {target!r}", ", ".join(vehicles) or "(no vehicles)")
        kind = d.string("kind", "impulse", DISTURBANCE_KINDS)
        time = d.number("time", lo=0.0, unit="s")
        if math.isfinite(time) and math.isfinite(duration) and time >= duration:
            d.error(d.key("time"), f"{time!r} s is not before the end of the run ({duration!r} s)",
                    f"a time in [0, {duration:g}) s")
        length = d.number("duration", 0.1 if kind != "step" else math.inf, lo=0.0, lo_open=True, unit="s")
        force = d.vector("force", (3,), (0.0, 0.0, 0.0)) or (0.0, 0.0, 0.0)
        torque = d.vector("torque", (3,), (0.0, 0.0, 0.0)) or (0.0, 0.0, 0.0)
        d.finish()
        out.append(Disturbance(target, kind, time, length, force, torque))  # type: ignore[arg-type]
    return out


def _wind_sensors_results(r: _Reader, seed: int) -> tuple[Wind, Sensors, Results]:
    w = _Reader(r.table_of("wind"), "wind", r.errors)
    wind = Wind(
        velocity=w.vector("velocity", (3,), (0.0, 0.0, 0.0)) or (0.0, 0.0, 0.0),  # type: ignore[arg-type]
        gust_std=w.number("gust_std", 0.0, lo=0.0, hi=50.0, unit="m/s"),
        gust_tau=w.number("gust_tau", 2.0, lo=0.0, lo_open=True, unit="s"),
    )
    w.finish()
    s = _Reader(r.table_of("sensors"), "sensors", r.errors)
    sensors = Sensors(noise=s.boolean("noise", False), seed=s.integer("seed", seed, lo=0))
    s.finish()
    res = _Reader(r.table_of("results"), "results", r.errors)
    results = Results(decimation=res.integer("decimation", 1, lo=1))
    res.finish()
    return wind, sensors, results


def _parse(raw: Mapping[str, Any], errors: list[str]) -> Scenario | None:
    r = _Reader(raw, "", errors)
    known = known_vehicle_definitions()
    names: dict[str, str] = {}
    top = _top_level(r)
    home = _home(r)
    formation, raw_offsets = _formation(r)  # before the team: default heights need the altitude
    team = _team(r, top["start"], formation.altitude, known, names)
    formation = _fit_offsets(r, formation, raw_offsets, team)
    path = _path(r)
    obstacles = _obstacles(r, names)
    moving = _moving(r, formation.altitude, known, names)
    avoidance = _avoidance(r, path.velocity_limit)
    disturbances = _disturbances(r, [v.name for v in team] + [m.name for m in moving], top["duration"])
    wind, sensors, results = _wind_sensors_results(r, top["seed"])
    r.finish()
    if not errors:
        _check_geometry(team, formation, avoidance, errors)
    if errors:
        return None
    return Scenario(
        team=tuple(team), home=home, formation=formation, path=path, obstacles=tuple(obstacles),
        moving_obstacles=tuple(moving), avoidance=avoidance, disturbances=tuple(disturbances), wind=wind,
        sensors=sensors, results=results, **top,
    )


def _check_geometry(team: list[TeamVehicle], formation: Formation, avoidance: Avoidance, errors: list[str]) -> None:
    """Formation slots must keep member_distance from each other and from the leader."""
    if formation.shape == "line":
        if formation.line_spacing < avoidance.member_distance:
            errors.append(f"formation.line_spacing: {formation.line_spacing:g} m is below avoidance.member_distance "
                          f"{avoidance.member_distance:g} m; allowed: a spacing >= {avoidance.member_distance:g} m")
        return
    slots = [(0.0, 0.0, 0.0), *formation.offsets]
    labels = ["the leader", *[f"formation.offsets[{i}]" for i in range(len(formation.offsets))]]
    for i in range(len(slots)):
        for j in range(i + 1, len(slots)):
            dist = math.dist(slots[i], slots[j])
            if dist < avoidance.member_distance:
                errors.append(f"{labels[j]}: {dist:.3g} m from {labels[i]}; allowed: slots at least "
                              f"avoidance.member_distance = {avoidance.member_distance:g} m apart")
    if formation.line_spacing < avoidance.member_distance:
        errors.append(f"formation.line_spacing: {formation.line_spacing:g} m is below avoidance.member_distance "
                      f"{avoidance.member_distance:g} m; allowed: a spacing >= {avoidance.member_distance:g} m")


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def parse_scenario(data: Mapping[str, Any], source: str = "scenario") -> Scenario:
    """Validate a decoded TOML document and return the Scenario.

    Raises
    ------
    ScenarioError
        Listing every problem found, each as ``field.path: problem; allowed: ...``.
    """
    errors: list[str] = []
    scenario = _parse(data, errors)
    if errors or scenario is None:
        raise ScenarioError(errors, source)
    return scenario


def loads_scenario(text: str, source: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text (see :func:`parse_scenario`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"(file): not valid TOML: {exc}; allowed: TOML 1.0 syntax"], source) from exc
    return parse_scenario(data, source)


def load_scenario(path: str | Path) -> Scenario:
    """Read, parse and validate a scenario file.

    Raises
    ------
    ScenarioError
        Listing every problem (also for a missing or unreadable file).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError([f"(file): cannot read {path}: {exc.strerror}; allowed: a readable TOML file"], str(path)) from exc
    return loads_scenario(text, str(path))


def _to_toml(value: object) -> object:
    if is_dataclass(value):
        out: dict[str, object] = {}
        for f in fields(value):
            v = getattr(value, f.name)
            if v is None:
                continue  # optional value left out (TOML has no null)
            if f.name == "plant":
                out[f.name] = {k: x for k, x in v}
                continue
            out[f.name] = _to_toml(v)
        return out
    if isinstance(value, tuple):
        return [_to_toml(v) for v in value]
    return value


def scenario_to_dict(scenario: Scenario) -> dict[str, object]:
    """The scenario as plain TOML-ready data, every default filled in."""
    data = _to_toml(scenario)
    assert isinstance(data, dict)
    if scenario.path.kind == "straight":
        data["path"].pop("waypoints", None)  # type: ignore[union-attr]
    else:
        for k in ("heading", "length"):
            data["path"].pop(k, None)  # type: ignore[union-attr]
    if scenario.formation.shape == "line":
        data["formation"].pop("offsets", None)  # type: ignore[union-attr]
    return data


def dump_scenario(scenario: Scenario) -> str:
    """TOML text of the scenario with every default filled in; ``loads_scenario`` of it is equal."""
    return tomli_w.dumps(scenario_to_dict(scenario))


def replace_in(scenario: Scenario, **changes: object) -> Scenario:
    """A copy of ``scenario`` with top-level fields changed, re-validated (e.g. ``controller='backstepping'``)."""
    data = scenario_to_dict(scenario)
    data.update(changes)
    return parse_scenario(data, scenario.name)


__all__ = [
    "Avoidance", "Disturbance", "Formation", "Home", "LeaderPath", "MovingObstacle", "Results",
    "Scenario", "ScenarioError", "Sensors", "StartState", "StationaryObstacle", "TeamVehicle", "Wind",
    "default_triangle_offsets", "dump_scenario", "known_vehicle_definitions", "load_scenario", "plant_parameters",
    "loads_scenario", "parse_scenario", "replace_in", "scenario_to_dict",
]

