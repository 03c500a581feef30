"""What a gateway process runs: its vehicles and its loop settings, as frozen pydantic models.

The scenario runner builds a :class:`GatewayConfig` per gateway process from the scenario and
writes it with :func:`dump_config`; the process (``quadcosim gateway --config FILE``, also for
users running a gateway alone) reads it back with :func:`load_config`, the same model. Every
problem is collected and reported at once in a :class:`ConfigError`, each as
``field.path: what is wrong; allowed: …``.

The file (keys, units, defaults: the declarations below; ``quadcosim schema --gateway`` writes
its JSON Schema)::

    [gateway]                  # loop settings: mode, speed, dt, port_offset, bind, resend_after,
                               # give_up_after, connect_timeout, hold_time, epoch_usec, seed,
                               # end_time, heartbeat_rate, state_every, odometry, spin_wait, fmu,
                               # ready_file, summary_file
    [home]                     # lat, lon [deg], alt [m AMSL]: geodetic origin of NED
    [wind]                     # velocity [m/s NED], gust_std [m/s], gust_tau [s]: the default
                               # of vehicles without their own [vehicle.wind]
    [[vehicle]]                # one table per simulated vehicle (at least one)
    instance = 0               # REQUIRED, ≥ 0; unique; port 4560 + instance + offset
    [vehicle.plant]            # FMU parameter overrides by name, SI (m, Ixx, omega_max, …)
    [vehicle.initial]          # position, velocity, euler, rates; omega = "auto" | rad/s
    [vehicle.sensors]          # the sensor models' settings (SensorConfig)
    [vehicle.wind]             # as [wind]
    [[vehicle.disturbance]]    # kind, time, duration, force, torque
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any

import tomli_w
from pydantic import AfterValidator, BeforeValidator, ValidationError, WithJsonSchema, model_validator

from quadcosim.core import waiting
from quadcosim.core.geo import MAG_FIELD_NED
from quadcosim.core.ports import HIL_BASE
from quadcosim.core.schema.common import (
    MODES,
    Bool,
    DisturbanceEvent,
    FilePath,
    Home,
    Integer,
    Mode,
    Name,
    Number,
    SchemaModel,
    Text,
    Vec3,
    Wind,
    dt_key,
    integer,
    is_number,
    key,
    mode_key,
    number,
    replace,
    seed_key,
    speed_key,
    type_name,
)
from quadcosim.core.schema.errors import ConfigError, Loc, problem, problems
from quadcosim.core.schema.messages import explain, messages
from quadcosim.core.schema.plant import PlantOverrides

#: what a plant telemetry file may be (the table its spool becomes, see quadcosim.core.spool)
TELEMETRY_SUFFIXES = (".parquet", ".csv", ".spool")


def _telemetry_suffix(path: Path | None) -> Path | None:
    if path is not None and path.suffix not in TELEMETRY_SUFFIXES:
        raise ValueError(f"{str(path)!r} must end in one of {', '.join(TELEMETRY_SUFFIXES)}")
    return path


TelemetryPath = Annotated[FilePath, AfterValidator(_telemetry_suffix)]

DEFAULT_EPOCH_USEC = 1_704_067_200_000_000  # 2024-01-01T00:00:00Z
#: the tables of a gateway config file besides [gateway]
FILE_TABLES = ("home", "wind", "vehicle")


class SensorConfig(SchemaModel):
    """The sensor models' settings (:mod:`quadcosim.gateway.sensors`): SI, standard deviations per
    sample, rates in Hz of simulation time, body FRD, world NED."""

    noise: Bool = key(False, "Add the Gaussian noise of the standard deviations below (off by default)")
    accel_std: Number = number(0.05, "Accelerometer noise of each component", "m/s²", ge=0.0)
    gyro_std: Number = number(0.005, "Gyroscope noise of each component", "rad/s", ge=0.0)
    mag_std: Number = number(5e-7, "Magnetometer noise of each component", "T", ge=0.0)
    baro_std: Number = number(1.0, "Barometer pressure noise", "Pa", ge=0.0)
    gps_h_std: Number = number(0.3, "GPS horizontal position noise", "m", ge=0.0)
    gps_v_std: Number = number(0.5, "GPS vertical position noise", "m", ge=0.0)
    gps_vel_std: Number = number(0.05, "GPS velocity noise", "m/s", ge=0.0)
    accel_bias: Vec3 = key((0.0, 0.0, 0.0), "Constant accelerometer bias (always applied), body FRD", "m/s²")
    gyro_bias: Vec3 = key((0.0, 0.0, 0.0), "Constant gyroscope bias (always applied), body FRD", "rad/s")
    mag_bias: Vec3 = key((0.0, 0.0, 0.0), "Constant magnetometer bias (always applied), body FRD", "T")
    baro_bias: Number = number(0.0, "Constant pressure bias (always applied)", "Pa", ge=0.0)
    imu_rate: Number = number(250.0, "IMU update rate; at or above the step rate: every step", "Hz", gt=0.0)
    mag_rate: Number = number(100.0, "Magnetometer update rate", "Hz", gt=0.0)
    baro_rate: Number = number(50.0, "Barometer update rate", "Hz", gt=0.0)
    gps_rate: Number = number(10.0, "GPS update rate", "Hz", gt=0.0)
    gps_eph: Number = number(1.0, "Reported horizontal dilution of precision", "-", ge=0.0)
    gps_epv: Number = number(1.0, "Reported vertical dilution of precision", "-", ge=0.0)
    gps_satellites: Number = number(10.0, "Reported satellites in view", ge=0.0)
    mag_field: Vec3 = key(MAG_FIELD_NED, "Local geomagnetic field, NED (default: near the default home, Zürich)", "T")


def _omega(v: object) -> float | None:
    if v is None or v == "auto":
        return None
    if not is_number(v):
        raise problem(f"must be a number or \"auto\", got {type_name(v)} {v!r}", "\"auto\" or a number >= 0 rad/s")
    if not 0.0 <= v < float("inf"):
        raise problem(f"{float(v)!r} is out of range", "\"auto\" or a number >= 0 rad/s")  # type: ignore[arg-type]
    return float(v)  # type: ignore[arg-type]


Omega = Annotated[float | None, BeforeValidator(_omega),
                  WithJsonSchema({"anyOf": [{"const": "auto"}, {"type": "number", "minimum": 0}]})]
Events = Annotated[tuple[DisturbanceEvent, ...], AfterValidator(lambda evs: tuple(sorted(evs, key=lambda e: e.time)))]


class InitialState(SchemaModel):
    """Initial state of the plant (sets the FMU's x0 … omega0 parameters)."""

    position: Vec3 = key((0.0, 0.0, 0.0), "Start position, NED (z ≤ 0; 0 = on the ground)", "m")
    velocity: Vec3 = key((0.0, 0.0, 0.0), "Start velocity, NED", "m/s")
    euler: Vec3 = key((0.0, 0.0, 0.0), "Start attitude (roll, pitch, yaw), ZYX", "rad")
    rates: Vec3 = key((0.0, 0.0, 0.0), "Start body rates (p, q, r), FRD", "rad/s")
    omega: Omega = key(None, "Speed of every rotor; \"auto\": the hover speed when airborne, else 0", "rad/s",
                       default_doc="\"auto\"")

    @model_validator(mode="after")
    def _above_ground(self) -> InitialState:
        z = self.position[2]
        if z > 0.0:
            raise problems("InitialState", [(("position",), f"z = {z:g} m is below the ground", "z ≤ 0 (NED, up is negative)")])
        return self

    def to_toml(self) -> dict[str, Any]:
        out = super().to_toml()
        out["omega"] = "auto" if self.omega is None else self.omega
        return out

    def fmu_parameters(self) -> dict[str, float]:
        """The FMU parameters of this state (``omega0`` only when given)."""
        out = {}
        for key_, names in (
            ("position", ("x0", "y0", "z0")),
            ("velocity", ("vx0", "vy0", "vz0")),
            ("euler", ("phi0", "theta0", "psi0")),
            ("rates", ("p0", "q0", "r0")),
        ):
            out.update(zip(names, getattr(self, key_)))
        if self.omega is not None:
            out["omega0"] = self.omega
        return out


class VehicleConfig(SchemaModel):
    """One simulated vehicle of a gateway process."""

    instance: Integer = integer(..., "Vehicle instance: its HIL port is 4560 + instance + port_offset; unique",
                                ge=0, le=60000, allowed="an integer >= 0 (vehicle N listens on 4560 + N + offset)")
    sysid: Integer = integer(1, "MAVLink system id of the vehicle's HIL link (point to point: ids may repeat across "
                                "a process's vehicles)", ge=1, le=255, default_doc="instance mod 254 + 1")
    name: Name = key("vehicle0", "Name, in file names and logs; unique", default_doc="\"vehicle<instance>\"")
    vehicle: Text = key("os4", "Vehicle definition: a name in `scenarios/vehicles/` or a TOML file "
                               "(quadcosim.core.vehicle.load_vehicle)")
    plant: PlantOverrides = key((), "FMU parameter overrides by name", "SI", default_doc="{}", extra={"default": {}})
    initial: InitialState = key(InitialState(), "Initial state of the plant")
    sensors: SensorConfig = key(SensorConfig(), "Sensor models")
    wind: Wind = key(Wind(), "Wind on this vehicle", default_doc="the config's [wind]")
    disturbances: Events = key((), "External force/torque events (sorted by time)", alias="disturbance")
    telemetry: TelemetryPath = key(None, "Plant telemetry file: .parquet, .csv, or .spool (binary rows, see quadcosim.core.spool; "
                                        "absent: none)", default_doc="none")
    tlog: FilePath = key(None, "MAVLink log of the HIL link (absent: none)", default_doc="none")
    telemetry_every: Integer = integer(1, "Write telemetry every n-th step", ge=1)

    @model_validator(mode="before")
    @classmethod
    def _defaults_from_instance(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("instance"), int) and not isinstance(data["instance"], bool):
            n = data["instance"]
            data = {"sysid": n % 254 + 1, "name": f"vehicle{n}", **data}
        return data

    def port(self, offset: int) -> int:
        """TCP port of this vehicle's HIL link."""
        return HIL_BASE + self.instance + offset


#: the loop settings, the keys of the file's [gateway] table
SETTINGS = ("mode", "speed", "dt", "port_offset", "bind", "resend_after", "give_up_after", "connect_timeout",
            "hold_time", "epoch_usec", "seed", "end_time", "heartbeat_rate", "state_every", "odometry", "spin_wait",
            "fmu", "ready_file", "summary_file")


class GatewayConfig(SchemaModel):
    """A gateway process: its vehicles and loop settings (in the file, the settings are the
    [gateway] table; see the module docstring)."""

    vehicles: tuple[VehicleConfig, ...] = key((), "The simulated vehicles, one [[vehicle]] table each (at least one)",
                                              alias="vehicle")
    mode: Mode = mode_key()
    speed: Number = speed_key()
    dt: Number = dt_key()
    port_offset: Integer = integer(0, "Added to every port: vehicle N listens on TCP 4560 + N + port_offset", ge=0,
                                   le=60000)
    bind: Text = key("127.0.0.1", "Listening address")
    resend_after: Number = number(0.02, "Lockstep: re-send the last sensor frame when unanswered this long (wall "
                                        "clock)", "s", gt=0.0)
    give_up_after: Number = number(10.0, "Lockstep: end with an error when still unanswered (wall clock)", "s", gt=0.0)
    connect_timeout: Number = number(60.0, "End with an error if no autopilot connects (0 = wait for ever; wall "
                                           "clock)", "s", ge=0.0)
    hold_time: Number = number(0.5, "Real time: hold the last command this long, then cut the motors (wall clock)",
                               "s", ge=0.0)
    epoch_usec: Integer = integer(DEFAULT_EPOCH_USEC, "Wall-clock time of simulation time 0 since 1970 [µs]: tlog "
                                                      "time = epoch + sim time", ge=0)
    home: Home = key(Home(), "Geodetic origin of NED")
    seed: Integer = seed_key("Seeds sensor noise and gusts (per vehicle: (seed, instance))")
    end_time: Number | None = number(None, "Stop at this simulation time (absent: run until stopped)", "s", gt=0.0,
                                     default_doc="none")
    heartbeat_rate: Number = number(1.0, "HEARTBEAT rate, simulation time", "Hz", gt=0.0)
    state_every: Integer = integer(1, "Send HIL_STATE_QUATERNION every n-th step", ge=1)
    odometry: Bool = key(False, "Also send the plant's exact state as ODOMETRY (float32: position NED, quaternion, "
                                "body velocity and rates) before each HIL_STATE_QUATERNION, for autopilots that fly "
                                "on ground truth")
    spin_wait: Number = number(waiting.DEFAULT_SPIN, "Lockstep: non-blocking polls before a wait blocks "
                                                     "(quadcosim.core.waiting; wall clock)", "s", ge=0.0, le=0.01)
    fmu: FilePath = key(None, "Quadrotor.fmu (absent: built by quadcosim.fmu.build.ensure_fmu())", default_doc="none")
    ready_file: FilePath = key(None, "Written once every vehicle listens (quadcosim.gateway.server)", default_doc="none")
    summary_file: FilePath = key(None, "Written at exit: counters and end state per vehicle", default_doc="none")
    wind: Wind = key(Wind(), "Default wind of vehicles without their own")

    @model_validator(mode="wrap")
    @classmethod
    def _file_and_vehicles(cls, data: Any, handler: Any) -> GatewayConfig:
        """Read the file's shape (settings in [gateway], each vehicle's wind defaulting to [wind]);
        check instances, system ids and names are unique, also when other keys are wrong."""
        data = _flatten(data)
        clashes = _clashes(data)
        try:
            cfg = handler(data)
        except ValidationError as exc:
            if not clashes:
                raise
            raise problems("GatewayConfig", [explain(e, cls, _file_keys) for e in exc.errors()] + clashes) from None
        found = list(clashes)
        if not cfg.vehicles:
            found.append((("vehicle",), "at least one [[vehicle]] table is required", "[[vehicle]] with instance = N"))
        for k, v in enumerate(cfg.vehicles):
            if v.port(cfg.port_offset) > 65535:
                found.append((("vehicle", k, "instance"), f"port {v.port(cfg.port_offset)} exceeds 65535",
                              f"instance + port_offset ≤ {65535 - HIL_BASE}"))
        if found:
            raise problems("GatewayConfig", found)
        return cfg

    def to_file(self) -> dict[str, Any]:
        """The config in the file's shape: [gateway], [home], [wind], [[vehicle]]."""
        flat = self.to_toml()
        out: dict[str, Any] = {"gateway": {k: flat[k] for k in SETTINGS if k in flat}}
        out.update({k: flat[k] for k in FILE_TABLES})
        return out


def _flatten(data: Any) -> Any:
    """The file's [gateway] settings as top-level keys (a [gateway] key named like a table is
    kept apart, as ``gateway.<key>``, to be reported unknown); vehicles' wind from [wind]."""
    if not isinstance(data, dict):
        return data
    data = dict(data)
    if "gateway" in data:
        settings = data.pop("gateway")
        if not isinstance(settings, dict):
            raise problems("GatewayConfig", [(("gateway",), f"must be a table, got {type_name(settings)}", "a TOML table [..]")])
        for k, v in settings.items():
            data[f"gateway.{k}" if k in FILE_TABLES or k == "vehicles" else k] = v
    wind = data.get("wind")
    vehicles = data.get("vehicle", data.get("vehicles"))
    if isinstance(wind, dict) and isinstance(vehicles, list):
        filled = [{**v, "wind": {**wind, **v["wind"]} if isinstance(v.get("wind"), dict) else v.get("wind", wind)}
                  if isinstance(v, dict) else v for v in vehicles]
        data["vehicle" if "vehicle" in data else "vehicles"] = filled
    return data


def _clashes(data: Any) -> list[tuple[Loc, str, str | None]]:
    """Instances, system ids and names used by more than one vehicle (read before validation)."""
    vehicles = data.get("vehicle", data.get("vehicles")) if isinstance(data, dict) else None
    if not isinstance(vehicles, (list, tuple)):
        return []
    rows = []
    for v in vehicles:
        get = v.get if isinstance(v, dict) else (lambda k, d=None, v=v: getattr(v, k, d))
        n = get("instance")
        if not isinstance(n, int) or isinstance(n, bool):
            rows.append(None)
            continue
        rows.append({"instance": n, "name": get("name", f"vehicle{n}")})
    found: list[tuple[Loc, str, str | None]] = []
    for key_ in ("instance", "name"):  # system ids may repeat: each HIL link is a connection of its own
        seen: dict[object, int] = {}
        for k, row in enumerate(rows):
            if row is None or not isinstance(row[key_], (int, str)):
                continue
            val = row[key_]
            if val in seen:
                found.append((("vehicle", k, key_), f"{val!r} is also used by vehicle[{seen[val]}]", f"a unique {key_}"))
            seen.setdefault(val, k)
    return found


def _file_keys(model: type) -> list[str] | None:
    """The keys of the file's [gateway] table, where the model has the settings at its top."""
    return list(SETTINGS) if model is GatewayConfig else None


def _file_loc(loc: Loc) -> Loc:
    """A model location as the file's: settings are under [gateway]."""
    if loc and isinstance(loc[0], str):
        if loc[0].startswith("gateway."):
            return ("gateway", loc[0][len("gateway."):], *loc[1:])
        if loc[0] not in FILE_TABLES:
            return ("gateway", *loc)
    return loc


def config_from_mapping(raw: Any, source: str = "gateway config") -> GatewayConfig:
    """Validate a config given as a mapping (the parsed TOML); raise :class:`ConfigError` listing every problem."""
    if not isinstance(raw, dict):
        raise ConfigError([f"(file): must be a table, got {type_name(raw)}; allowed: a TOML document"], source)
    unknown = [f"{k}: unknown key; allowed: gateway, {', '.join(FILE_TABLES)}" for k in raw
               if k not in ("gateway", *FILE_TABLES)]
    try:
        cfg = GatewayConfig.model_validate({k: v for k, v in raw.items() if k in ("gateway", *FILE_TABLES)})
    except ValidationError as exc:
        raise ConfigError(unknown + messages(exc, GatewayConfig, _file_loc, _file_keys), source) from None
    if unknown:
        raise ConfigError(unknown, source)
    return cfg


def load_config(path: str | Path) -> GatewayConfig:
    """Read and validate a gateway config TOML file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError([f"(file): cannot read {path}: {exc.strerror}; allowed: a readable TOML file"], str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"(file): not valid TOML: {exc}; allowed: TOML 1.0 syntax"], str(path)) from None
    return config_from_mapping(raw, str(path))


def config_to_mapping(cfg: GatewayConfig) -> dict[str, Any]:
    """The config as a TOML-ready mapping in the file's shape (paths as strings, absent values left out)."""
    return cfg.to_file()


def dump_config(cfg: GatewayConfig) -> str:
    """The config as TOML text, every default filled in; :func:`load_config` reads it back equal."""
    return tomli_w.dumps(config_to_mapping(cfg))


def single_vehicle_config(instance: int = 0, **gateway: Any) -> GatewayConfig:
    """A config of one default vehicle (``instance``) with gateway settings overridden by keyword."""
    return replace(GatewayConfig(vehicles=(VehicleConfig(instance=instance),)), **gateway)


__all__ = [
    "MODES", "ConfigError", "DisturbanceEvent", "GatewayConfig", "InitialState", "SensorConfig", "VehicleConfig",
    "Wind", "config_from_mapping", "config_to_mapping", "dump_config", "load_config", "single_vehicle_config",
]
