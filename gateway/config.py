"""What a gateway process runs: its vehicles and its loop settings, as frozen dataclasses.

:func:`load_config` reads a TOML file (the scenario runner writes one per gateway process),
:func:`config_from_mapping` takes the same content as a dict, :func:`dump_config` writes a
config back as TOML (every default filled in). Every problem is collected and reported at
once in a :class:`ConfigError`, each as ``field.path: what is wrong; allowed: …``.

Schema (units beside every value; all keys optional unless marked)
------------------------------------------------------------------
::

    [gateway]
    mode = "lockstep"          # "lockstep" | "realtime"
    speed = 1.0                # real time only: sim seconds per wall second (> 0)
    dt = 0.004                 # s, plant step = sensor period (250 Hz)
    port_offset = 0            # vehicle N listens on TCP 4560 + N + port_offset
    bind = "127.0.0.1"         # listening address
    resend_after = 0.02        # s wall, lockstep: re-send the last sensor frame when unanswered
    give_up_after = 10.0       # s wall, lockstep: end with an error when still unanswered
    connect_timeout = 60.0     # s wall: end with an error if no autopilot connects (0 = wait for ever)
    hold_time = 0.5            # s wall, real time: hold the last command, then cut the motors
    epoch_usec = 1704067200000000  # µs since 1970: tlog time = epoch + sim time
    seed = 0                   # seeds sensor noise and gusts (per vehicle: (seed, instance))
    end_time = 60.0            # s sim time: stop there (absent = run until stopped)
    heartbeat_rate = 1.0       # Hz sim time
    state_every = 1            # send HIL_STATE_QUATERNION every N steps
    spin_wait = 0.0005         # s wall, lockstep: non-blocking polls before a wait blocks (quadcosim.core.waiting)
    fmu = "path/Quadrotor.fmu" # default: built by quadcosim.fmu.build.ensure_fmu()
    ready_file = "path.json"   # written once every vehicle listens (see quadcosim.gateway.server)
    summary_file = "path.json" # written at exit: counters and end state per vehicle

    [home]                     # geodetic origin of NED
    lat = 47.397742            # deg
    lon = 8.545594             # deg
    alt = 488.0                # m AMSL

    [wind]                     # default for vehicles without their own [vehicle.wind]
    velocity = [0.0, 0.0, 0.0] # m/s NED, mean wind
    gust_std = 0.0             # m/s, standard deviation of each gust component (0 = none)
    gust_tau = 2.0             # s, correlation time of the gusts

    [[vehicle]]                # one table per simulated vehicle (at least one)
    instance = 0               # REQUIRED, ≥ 0; unique; port 4560 + instance + offset
    sysid = 1                  # default instance + 1
    name = "leader"            # default "vehicle<instance>"; [A-Za-z0-9_.-]
    vehicle = "os4"            # vehicle definition (quadcosim.core.vehicle.load_vehicle)
    telemetry = "out/1_leader.csv"   # plant telemetry CSV (absent = none)
    tlog = "out/1_leader.tlog"       # MAVLink log (absent = none)
    telemetry_every = 1        # write every N-th step
    [vehicle.plant]            # FMU parameter overrides by name, SI (m, Ixx, omega_max, …)
    [vehicle.initial]
    position = [0.0, 0.0, 0.0] # m NED (z ≤ 0; 0 = on the ground)
    velocity = [0.0, 0.0, 0.0] # m/s NED
    euler = [0.0, 0.0, 0.0]    # rad, (roll, pitch, yaw) ZYX
    rates = [0.0, 0.0, 0.0]    # rad/s body FRD
    omega = "auto"             # rad/s, every rotor; "auto" = hover speed when airborne, else 0
    [vehicle.sensors]          # see quadcosim.gateway.sensors.SensorConfig for every key
    noise = false
    [vehicle.wind]             # as [wind]
    [[vehicle.disturbance]]
    kind = "impulse"           # "impulse" (pulse of duration) | "step" (held for duration)
    time = 5.0                 # s, start
    duration = 0.1             # s (impulse default 0.1; step default inf)
    force = [1.0, 0.0, 0.0]    # N, NED
    torque = [0.0, 0.0, 0.0]   # N·m, body FRD
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from quadcosim.core.geo import Home
from quadcosim.core.ports import HIL_BASE
from quadcosim.core import waiting

from .sensors import SensorConfig

MODES = ("lockstep", "realtime")
DISTURBANCE_KINDS = ("impulse", "step")
DEFAULT_EPOCH_USEC = 1_704_067_200_000_000  # 2024-01-01T00:00:00Z
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")

Vec3 = tuple[float, float, float]


class ConfigError(ValueError):
    """A gateway configuration is invalid; ``errors`` lists every problem found."""

    def __init__(self, errors: list[str], source: str = "gateway config") -> None:
        self.errors = list(errors)
        super().__init__(f"{source}: {len(errors)} error(s)\n" + "\n".join(f"  - {e}" for e in errors))


@dataclass(frozen=True)
class InitialState:
    """Initial state of the plant (sets the FMU's x0…omega0 parameters).

    position [m] NED, velocity [m/s] NED, euler (φ, θ, ψ) [rad] ZYX, rates (p, q, r) [rad/s]
    body FRD, omega [rad/s] every rotor (None = hover speed when airborne, 0 on the ground).
    """

    position: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    euler: Vec3 = (0.0, 0.0, 0.0)
    rates: Vec3 = (0.0, 0.0, 0.0)
    omega: float | None = None

    def fmu_parameters(self) -> dict[str, float]:
        """The FMU parameters of this state (``omega0`` only when given)."""
        out = {}
        for key, names in (
            ("position", ("x0", "y0", "z0")),
            ("velocity", ("vx0", "vy0", "vz0")),
            ("euler", ("phi0", "theta0", "psi0")),
            ("rates", ("p0", "q0", "r0")),
        ):
            out.update(zip(names, getattr(self, key)))
        if self.omega is not None:
            out["omega0"] = self.omega
        return out


@dataclass(frozen=True)
class DisturbanceEvent:
    """External force/torque event: ``force`` [N] NED and ``torque`` [N·m] body FRD, applied
    from ``time`` [s] for ``duration`` [s] (``impulse``: a short pulse; ``step``: held)."""

    kind: str
    time: float
    duration: float
    force: Vec3 = (0.0, 0.0, 0.0)
    torque: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class WindConfig:
    """Mean wind ``velocity`` [m/s] NED plus gusts of ``gust_std`` [m/s] and correlation ``gust_tau`` [s]."""

    velocity: Vec3 = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_tau: float = 2.0


@dataclass(frozen=True)
class VehicleConfig:
    """One simulated vehicle (see the module docstring for every key)."""

    instance: int
    sysid: int
    name: str
    vehicle: str = "os4"
    plant: tuple[tuple[str, float], ...] = ()
    initial: InitialState = field(default_factory=InitialState)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    disturbances: tuple[DisturbanceEvent, ...] = ()
    telemetry: Path | None = None
    tlog: Path | None = None
    telemetry_every: int = 1

    def port(self, offset: int) -> int:
        """TCP port of this vehicle's HIL link."""
        return HIL_BASE + self.instance + offset


@dataclass(frozen=True)
class GatewayConfig:
    """A gateway process: its vehicles and loop settings (see the module docstring)."""

    vehicles: tuple[VehicleConfig, ...]
    mode: str = "lockstep"
    speed: float = 1.0
    dt: float = 0.004
    port_offset: int = 0
    bind: str = "127.0.0.1"
    resend_after: float = 0.02
    give_up_after: float = 10.0
    connect_timeout: float = 60.0
    hold_time: float = 0.5
    epoch_usec: int = DEFAULT_EPOCH_USEC
    home: Home = field(default_factory=Home)
    seed: int = 0
    end_time: float | None = None
    heartbeat_rate: float = 1.0
    state_every: int = 1
    spin_wait: float = waiting.DEFAULT_SPIN
    fmu: Path | None = None
    ready_file: Path | None = None
    summary_file: Path | None = None


# -- reading ----------------------------------------------------------------------------------


class _Reader:
    """Typed access to one TOML table, collecting errors with the full key path."""

    def __init__(self, table: object, path: str, errors: list[str]) -> None:
        self.path = path
        self.errors = errors
        if table is None:
            table = {}
        if not isinstance(table, Mapping):
            errors.append(f"{path}: must be a table, got {type(table).__name__}; allowed: a TOML table")
            table = {}
        self.table = dict(table)
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, what: str, allowed: str) -> None:
        self.errors.append(f"{self.key(name)}: {what}; allowed: {allowed}")

    def raw(self, name: str, default: object) -> object:
        self.used.add(name)
        return self.table.get(name, default)

    def number(self, name: str, default: float | None, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, unit: str = "", allow_inf: bool = False) -> float | None:
        v = self.raw(name, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.error(name, f"must be a number, got {type(v).__name__} {v!r}", _range(lo, hi, lo_open, unit))
            return default
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            self.error(name, f"must be finite, got {v!r}", _range(lo, hi, lo_open, unit))
            return default
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            self.error(name, f"{v:g} is out of range", _range(lo, hi, lo_open, unit))
            return default
        return v

    def integer(self, name: str, default: int | None, lo: int | None = None, hi: int | None = None) -> int | None:
        v = self.raw(name, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            self.error(name, f"must be an integer, got {type(v).__name__} {v!r}", _range(lo, hi, False, ""))
            return default
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.error(name, f"{v} is out of range", _range(lo, hi, False, ""))
            return default
        return v

    def boolean(self, name: str, default: bool) -> bool:
        v = self.raw(name, default)
        if not isinstance(v, bool):
            self.error(name, f"must be true or false, got {v!r}", "true, false")
            return default
        return v

    def string(self, name: str, default: str | None, choices: tuple[str, ...] | None = None) -> str | None:
        v = self.raw(name, default)
        if v is None:
            return None
        if not isinstance(v, str):
            self.error(name, f"must be a string, got {type(v).__name__} {v!r}", ", ".join(choices) if choices else "a string")
            return default
        if choices and v not in choices:
            self.error(name, f"{v!r} is not a known choice", ", ".join(choices))
            return default
        return v

    def path_(self, name: str) -> Path | None:
        v = self.string(name, None)
        return None if v is None or v == "" else Path(v)

    def vec3(self, name: str, default: Vec3, unit: str = "") -> Vec3:
        v = self.raw(name, default)
        ok = isinstance(v, (list, tuple)) and len(v) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
        )
        if not ok:
            self.error(name, f"must be three finite numbers, got {v!r}", f"[x, y, z] {unit}".strip())
            return default
        return (float(v[0]), float(v[1]), float(v[2]))

    def table_of(self, name: str) -> object:
        return self.raw(name, None)

    def finish(self) -> None:
        for k in sorted(set(self.table) - self.used):
            self.errors.append(f"{self.key(k)}: unknown key; allowed: {', '.join(sorted(self.used))}")


def _range(lo: float | None, hi: float | None, lo_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"{lo:g} {'<' if lo_open else '≤'} value ≤ {hi:g}{u}"
    if lo is not None:
        return f"value {'>' if lo_open else '≥'} {lo:g}{u}"
    if hi is not None:
        return f"value ≤ {hi:g}{u}"
    return f"a number{u}"


def _wind(r: _Reader, default: WindConfig) -> WindConfig:
    w = WindConfig(
        velocity=r.vec3("velocity", default.velocity, "m/s NED"),
        gust_std=r.number("gust_std", default.gust_std, lo=0.0, unit="m/s"),
        gust_tau=r.number("gust_tau", default.gust_tau, lo=0.0, lo_open=True, unit="s"),
    )
    r.finish()
    return w


def _sensors(r: _Reader) -> SensorConfig:
    kwargs: dict[str, Any] = {}
    for f in fields(SensorConfig):
        if f.name not in r.table:
            continue
        if f.type in ("bool", bool):
            kwargs[f.name] = r.boolean(f.name, f.default)
        elif isinstance(f.default, tuple):
            kwargs[f.name] = r.vec3(f.name, f.default)
        else:
            lo_open = f.name.endswith("_rate")
            kwargs[f.name] = r.number(f.name, f.default, lo=0.0, lo_open=lo_open)
    r.finish()
    return SensorConfig(**kwargs)


def _initial(r: _Reader) -> InitialState:
    pos = r.vec3("position", (0.0, 0.0, 0.0), "m NED")
    if pos[2] > 0.0:
        r.error("position", f"z = {pos[2]:g} m is below the ground", "z ≤ 0 (NED, up is negative)")
    omega_raw = r.raw("omega", "auto")
    omega: float | None = None
    if omega_raw != "auto":
        omega = r.number("omega", None, lo=0.0, unit="rad/s")
    st = InitialState(
        position=pos,
        velocity=r.vec3("velocity", (0.0, 0.0, 0.0), "m/s NED"),
        euler=r.vec3("euler", (0.0, 0.0, 0.0), "rad"),
        rates=r.vec3("rates", (0.0, 0.0, 0.0), "rad/s"),
        omega=omega,
    )
    r.finish()
    return st


def _disturbance(r: _Reader) -> DisturbanceEvent:
    kind = r.string("kind", None, DISTURBANCE_KINDS)
    if kind is None:
        r.error("kind", "is required", ", ".join(DISTURBANCE_KINDS))
        kind = "impulse"
    default_duration = 0.1 if kind == "impulse" else math.inf
    ev = DisturbanceEvent(
        kind=kind,
        time=r.number("time", 0.0, lo=0.0, unit="s"),
        duration=r.number("duration", default_duration, lo=0.0, lo_open=True, unit="s", allow_inf=kind == "step"),
        force=r.vec3("force", (0.0, 0.0, 0.0), "N NED"),
        torque=r.vec3("torque", (0.0, 0.0, 0.0), "N·m body"),
    )
    r.finish()
    return ev


def _vehicle(r: _Reader, default_wind: WindConfig) -> VehicleConfig | None:
    instance = r.integer("instance", None, lo=0, hi=60000)
    if instance is None:
        r.error("instance", "is required", "an integer ≥ 0 (vehicle N listens on 4560 + N + offset)")
        instance = 0
    sysid = r.integer("sysid", instance + 1, lo=1, hi=255)
    name = r.string("name", f"vehicle{instance}")
    if not _NAME_RE.match(name or ""):
        r.error("name", f"{name!r} is not a valid name", "letters, digits, _ . - (not starting with . or -)")
    plant_r = _Reader(r.table_of("plant"), r.key("plant"), r.errors)
    plant = []
    for k, v in plant_r.table.items():
        val = plant_r.number(k, None)
        if val is not None:
            plant.append((k, val))
    initial = _initial(_Reader(r.table_of("initial"), r.key("initial"), r.errors))
    sensors = _sensors(_Reader(r.table_of("sensors"), r.key("sensors"), r.errors))
    wind_t = r.table_of("wind")
    wind = default_wind if wind_t is None else _wind(_Reader(wind_t, r.key("wind"), r.errors), default_wind)
    dist_raw = r.raw("disturbance", [])
    events = []
    if not isinstance(dist_raw, list):
        r.error("disturbance", "must be an array of tables", "[[vehicle.disturbance]] tables")
        dist_raw = []
    for k, t in enumerate(dist_raw):
        events.append(_disturbance(_Reader(t, f"{r.key('disturbance')}[{k}]", r.errors)))
    vc = VehicleConfig(
        instance=instance,
        sysid=sysid,
        name=name,
        vehicle=r.string("vehicle", "os4"),
        plant=tuple(plant),
        initial=initial,
        sensors=sensors,
        wind=wind,
        disturbances=tuple(sorted(events, key=lambda e: e.time)),
        telemetry=r.path_("telemetry"),
        tlog=r.path_("tlog"),
        telemetry_every=r.integer("telemetry_every", 1, lo=1),
    )
    r.finish()
    return vc


def config_from_mapping(raw: Mapping[str, Any], source: str = "gateway config") -> GatewayConfig:
    """Validate a config given as a mapping (the parsed TOML); raise :class:`ConfigError` listing every problem."""
    errors: list[str] = []
    top = _Reader(raw, "", errors)
    g = _Reader(top.table_of("gateway"), "gateway", errors)
    h = _Reader(top.table_of("home"), "home", errors)
    home_vals = dict(
        lat=h.number("lat", 47.397742, lo=-89.0, hi=89.0, unit="deg"),
        lon=h.number("lon", 8.545594, lo=-180.0, hi=180.0, unit="deg"),
        alt=h.number("alt", 488.0, lo=-500.0, hi=10000.0, unit="m AMSL"),
    )
    h.finish()
    wind = _wind(_Reader(top.table_of("wind"), "wind", errors), WindConfig())
    vraw = top.raw("vehicle", None)
    vehicles: list[VehicleConfig] = []
    if not isinstance(vraw, list) or not vraw:
        errors.append("vehicle: at least one [[vehicle]] table is required; allowed: [[vehicle]] with instance = N")
        vraw = []
    for k, t in enumerate(vraw):
        v = _vehicle(_Reader(t, f"vehicle[{k}]", errors), wind)
        if v is not None:
            vehicles.append(v)
    for key in ("instance", "sysid", "name"):
        seen: dict[object, int] = {}
        for k, v in enumerate(vehicles):
            val = getattr(v, key)
            if val in seen:
                errors.append(f"vehicle[{k}].{key}: {val!r} is also used by vehicle[{seen[val]}]; allowed: a unique {key}")
            seen.setdefault(val, k)
    dt = g.number("dt", 0.004, lo=0.0, lo_open=True, hi=0.1, unit="s")
    end_time = g.number("end_time", None, lo=0.0, lo_open=True, unit="s")
    cfg = GatewayConfig(
        vehicles=tuple(vehicles),
        mode=g.string("mode", "lockstep", MODES),
        speed=g.number("speed", 1.0, lo=0.0, lo_open=True, hi=1000.0),
        dt=dt,
        port_offset=g.integer("port_offset", 0, lo=0, hi=60000),
        bind=g.string("bind", "127.0.0.1"),
        resend_after=g.number("resend_after", 0.02, lo=0.0, lo_open=True, unit="s"),
        give_up_after=g.number("give_up_after", 10.0, lo=0.0, lo_open=True, unit="s"),
        connect_timeout=g.number("connect_timeout", 60.0, lo=0.0, unit="s"),
        hold_time=g.number("hold_time", 0.5, lo=0.0, unit="s"),
        epoch_usec=g.integer("epoch_usec", DEFAULT_EPOCH_USEC, lo=0),
        home=Home(**home_vals),
        seed=g.integer("seed", 0, lo=0),
        end_time=end_time,
        heartbeat_rate=g.number("heartbeat_rate", 1.0, lo=0.0, lo_open=True, unit="Hz"),
        state_every=g.integer("state_every", 1, lo=1),
        spin_wait=g.number("spin_wait", waiting.DEFAULT_SPIN, lo=0.0, hi=0.01, unit="s"),
        fmu=g.path_("fmu"),
        ready_file=g.path_("ready_file"),
        summary_file=g.path_("summary_file"),
    )
    g.finish()
    top.finish()
    for k, v in enumerate(cfg.vehicles):
        if v.port(cfg.port_offset) > 65535:
            errors.append(f"vehicle[{k}].instance: port {v.port(cfg.port_offset)} exceeds 65535; allowed: instance + port_offset ≤ {65535 - HIL_BASE}")
    if errors:
        raise ConfigError(errors, source)
    return cfg


def load_config(path: str | Path) -> GatewayConfig:
    """Read and validate a gateway config TOML file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError([f"{path}: no such file"], str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"not valid TOML: {exc}"], str(path)) from None
    return config_from_mapping(raw, str(path))


def config_to_mapping(cfg: GatewayConfig) -> dict[str, Any]:
    """The config as a TOML-ready mapping (paths as strings, ``None`` values left out)."""

    def clean(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {k: clean(v) for k, v in obj.items() if v is not None}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        if isinstance(obj, Path):
            return str(obj)
        return obj

    g = {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name not in ("vehicles", "home")}
    vehicles = []
    for v in cfg.vehicles:
        d = asdict(v)
        d["plant"] = dict(v.plant)
        d["disturbance"] = d.pop("disturbances")
        if v.initial.omega is None:
            d["initial"]["omega"] = "auto"
        for ev in d["disturbance"]:
            if math.isinf(ev["duration"]):
                ev["duration"] = math.inf
        vehicles.append(d)
    return clean({"gateway": g, "home": asdict(cfg.home), "vehicle": vehicles})


def dump_config(cfg: GatewayConfig) -> str:
    """The config as TOML text, every default filled in; :func:`load_config` reads it back equal."""
    import tomli_w

    return tomli_w.dumps(config_to_mapping(cfg))


def single_vehicle_config(instance: int = 0, **gateway: Any) -> GatewayConfig:
    """A config of one default vehicle (``instance``) with gateway settings overridden by keyword."""
    vehicle = VehicleConfig(instance=instance, sysid=instance + 1, name=f"vehicle{instance}")
    return replace(GatewayConfig(vehicles=(vehicle,)), **gateway)
