"""The gateway's per-step work in compiled code, with :mod:`.vehicle` as its reference.

:class:`NativeVehicleSim` is a :class:`~.vehicle.VehicleSim` whose hot state (step index,
command, answered flag, sensor schedules, the link's time stamps …) and per-step work (the plant
exchange through the FMU's own ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal``, the sensor
models, the frames, the tlog, the telemetry rows) live in a compiled ``Core``
(``native/gateway_module.c``); the server's loops hand the poll events of every vehicle to one
compiled ``Fleet`` call (:func:`make_fleet`). What is rare stays the reference's Python: an
answer that is not the usual one goes to :meth:`~.vehicle.VehicleSim.receive`, noise and gusts
are drawn from the vehicle's numpy generators, disturbances are evaluated by their schedule.

The compiled path is used when the compiled codec is (``QUADCOSIM_NATIVE`` not ``0``, see
:mod:`quadcosim.core.link.fast`) and the plant's outputs are laid out as the contract says (real
outputs first, one Boolean); otherwise :func:`make_vehicle_sim` gives the reference. The
telemetry, tlogs and frames are the reference's, byte for byte (the tests fly both).
"""

from __future__ import annotations

import ctypes
import logging
from pathlib import Path

import numpy as np

from quadcosim.core import geo as _geo
from quadcosim.core.geo import FlatEarth
from quadcosim.core.link import fast

from .config import GatewayConfig, VehicleConfig
from .plant import INPUT_NAMES, OUTPUT_INDEX, OUTPUT_NAMES
from .vehicle import VehicleSim

log = logging.getLogger(__name__)


# the compiled step encodes with the compiled codec: without it, the reference runs
_gateway = fast.load_native("quadcosim.gateway._gateway", "gateway step") if fast.NATIVE else None
#: True when the gateway's per-step work runs compiled
NATIVE = _gateway is not None


class _CoreField:
    """An attribute of the vehicle kept in its Core once there is one (before: in the instance)."""

    def __init__(self, core_name: str) -> None:
        self.core_name = core_name

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj, owner=None):  # noqa: ANN001
        if obj is None:
            return self
        core = obj.__dict__.get("_core")
        if core is None:
            return obj.__dict__[self.name]
        return getattr(core, self.core_name)

    def __set__(self, obj, value) -> None:  # noqa: ANN001
        core = obj.__dict__.get("_core")
        if core is None:
            obj.__dict__[self.name] = value
        else:
            setattr(core, self.core_name, value)


class _GoodControls:
    """The last good controls as the reference's list, written through to the Core
    (``_on_answer`` and ``_clamp_controls`` assign its items)."""

    __slots__ = ("core",)

    def __init__(self, core) -> None:  # noqa: ANN001
        self.core = core

    def __getitem__(self, k: int) -> float:
        return self.core.good[k]

    def __setitem__(self, k: int, value: float) -> None:
        good = self.core.good
        good[k] = value
        self.core.good = good


class _GoodField(_CoreField):
    def __get__(self, obj, owner=None):  # noqa: ANN001
        if obj is None:
            return self
        core = obj.__dict__.get("_core")
        return obj.__dict__[self.name] if core is None else _GoodControls(core)


class _CoreTlog:
    """The vehicle's tlog as the reference's TlogWriter, written by its Core (one file, records
    in the order they happen whichever side writes them)."""

    __slots__ = ("sim",)

    def __init__(self, sim: NativeVehicleSim) -> None:
        self.sim = sim

    def write(self, sim_time_usec: int, frame: bytes) -> None:
        self.sim._core.tlog_write(sim_time_usec, frame)

    def write_many(self, sim_time_usec: int, frames: list[bytes]) -> None:
        for f in frames:
            self.sim._core.tlog_write(sim_time_usec, f)

    @property
    def records(self) -> int:
        return self.sim._core.tlog_records

    def close(self) -> None:
        core = self.sim.__dict__.get("_core")
        if core is not None:
            core.tlog_close()


def native_possible(sim: VehicleSim) -> bool:
    """Whether a vehicle's plant is laid out as the compiled step reads it."""
    p = sim.plant
    return bool(p._contiguous) and p._bool_slot is not None and len(p._bool_slots) == 1


class NativeVehicleSim(VehicleSim):
    """A :class:`~.vehicle.VehicleSim` whose per-step work runs in a compiled Core (module docstring)."""

    step_index = _CoreField("step_index")
    answered = _CoreField("answered")
    command = _CoreField("command")
    _last_applied = _CoreField("last_applied")
    _good_controls = _GoodField("good")
    last_command_wall = _CoreField("last_command_wall")
    motors_cut = _CoreField("motors_cut")
    _hb_last = _CoreField("hb_last")
    last_frames = _CoreField("last_frames")

    def __init__(self, vehicle: VehicleConfig, config: GatewayConfig, fmu_path: str | Path) -> None:
        super().__init__(vehicle, config, fmu_path)
        if not native_possible(self):
            raise ValueError(f"{self.label}: the plant's outputs are not laid out as the compiled step reads them")
        core = _gateway.Core(self._spec(vehicle, config))
        d = self.__dict__
        for name, core_name in (("step_index", "step_index"), ("answered", "answered"), ("command", "command"),
                                ("_last_applied", "last_applied"), ("_good_controls", "good"),
                                ("last_command_wall", "last_command_wall"), ("motors_cut", "motors_cut"),
                                ("_hb_last", "hb_last")):  # fmt: skip
            setattr(core, core_name, d.pop(name))
        d.pop("last_frames", None)
        d["_core"] = core

    def _open_tlog(self, vehicle: VehicleConfig, config: GatewayConfig) -> _CoreTlog:
        Path(vehicle.tlog).parent.mkdir(parents=True, exist_ok=True)  # as TlogWriter does
        return _CoreTlog(self)  # the Core opens the file (see _spec)

    def _spec(self, vehicle: VehicleConfig, config: GatewayConfig) -> dict:
        p = self.plant
        cfg = vehicle.sensors
        s = self.sensors
        home = self.home
        g = FlatEarth(home)
        hb = self._sim_heartbeat()
        fn = p._fn
        gusty = self._constant_wind is None
        i = OUTPUT_INDEX
        address = ctypes.addressof
        pointer = lambda name: ctypes.cast(fn[name], ctypes.c_void_p).value  # noqa: E731
        return dict(
            sim=self, plant=p, encoder=self.encoder, counters=self.counters, parser_counters=self.parser.counters,
            pending=self.parser.pending, rng=s.rng,
            exo_before=self._exo_before if (self._has_disturbances or gusty) else None,
            exo_after=self.wind.advance if gusty else None, wind_now=self._wind_now if gusty else None,
            dt_usec=self.dt_usec, dt=self.dt, lockstep=int(self.lockstep), sysid=self.sysid, omega_max=self.omega_max,
            geo=(g.lat, g.lon, g.alt, g.rn, g.re), odometry=int(self._odometry), state_every=self._state_every,
            hb_period=self._hb_schedule, heartbeat=(hb.custom_mode, hb.type, hb.autopilot, hb.base_mode, hb.system_status,
                                                    hb.mavlink_version),
            imu_period=s._imu.period, mag_period=s._mag.period, baro_period=s._baro.period, gps_period=s._gps.period,
            noise=int(bool(cfg.noise)), accel_bias=tuple(cfg.accel_bias), gyro_bias=tuple(cfg.gyro_bias),
            mag_bias=tuple(cfg.mag_bias), mag_field=tuple(cfg.mag_field), baro_bias=cfg.baro_bias, accel_std=cfg.accel_std,
            gyro_std=cfg.gyro_std, mag_std=cfg.mag_std, baro_std=cfg.baro_std, gps_h_std=cfg.gps_h_std,
            gps_v_std=cfg.gps_v_std, gps_vel_std=cfg.gps_vel_std, gps_eph=cfg.gps_eph, gps_epv=cfg.gps_epv,
            gps_satellites=int(cfg.gps_satellites), home_alt=home.alt,
            wind=tuple(self._constant_wind) if not gusty else (0.0, 0.0, 0.0),
            isa=(_geo.ISA_P0, _geo.ISA_T0, _geo.ISA_LAPSE, _geo.ISA_EXPONENT, _geo.ISA_RHO0),
            **{f"i_{k}": i[n] for k, n in (("x", "x"), ("y", "y"), ("z", "z"), ("vx", "vx"), ("vy", "vy"), ("vz", "vz"),
                                           ("p", "p"), ("q", "q"), ("r", "r"), ("qw", "qw"), ("qx", "qx"), ("qy", "qy"),
                                           ("qz", "qz"), ("ax", "acc_x"), ("ay", "acc_y"), ("az", "acc_z"))},
            component=p._cp.value, fmi2SetReal=pointer("fmi2SetReal"), fmi2GetReal=pointer("fmi2GetReal"),
            fmi2GetBoolean=pointer("fmi2GetBoolean"), fmi2DoStep=pointer("fmi2DoStep"), in_vr=address(p._in_vr),
            real_vr=address(p._real_out_vr), bool_vr=address(p._bool_out_vr), in_buf=address(p._in_buf),
            out_buf=address(p._out_buf), n_in=len(INPUT_NAMES), n_real=p._n_real_out, n_out=len(OUTPUT_NAMES),
            bool_slot=p._bool_slot, time=p._time, rows=self._csv is not None, row_every=self._csv_every,
            tlog=str(vehicle.tlog) if vehicle.tlog else None, epoch_usec=int(config.epoch_usec),
        )  # fmt: skip

    @staticmethod
    def _sim_heartbeat():
        from quadcosim.core.link.messages import SIMULATOR_HEARTBEAT

        return SIMULATOR_HEARTBEAT

    def _exo_before(self) -> None:
        """What :meth:`VehicleSim.step` applies before the plant step besides the command."""
        if self._has_disturbances:
            force, torque = self.disturbances.over_step(self.t, self.dt)
            self.plant.set_disturbance(force, torque)
        if self._constant_wind is None:
            self.plant.set_wind(self.wind.value)

    def _wind_now(self) -> tuple[float, float, float]:
        return self.wind.value

    # -- the reference's per-step methods, compiled --------------------------------------------

    def sensor_frames(self) -> bytes:
        return self._core.frames()

    def step(self) -> None:
        self._core.step()

    def _write_row(self, t: float, command: list[float] | None = None) -> None:
        self._core.add_row(t, tuple(self.command if command is None else command))

    def drain_rows(self) -> None:
        """Move the telemetry rows the Core made into the spool (the reference adds them one by one)."""
        csv = self._csv
        if csv is None:
            return
        data = self._core.take_rows()
        if data:
            csv.add_array(np.frombuffer(data, dtype=np.float64))
            csv.add(())  # the spool's block and flush checks

    def close(self) -> None:
        core = self.__dict__.get("_core")
        if core is not None and self._csv is not None:
            if self.plant._fmu is not None and self.step_index % self._csv_every == 0:
                self._write_row(self.t, self._last_applied)
            self.drain_rows()
            self._csv.close()
            self._csv = None
        super().close()


def make_vehicle_sim(vehicle: VehicleConfig, config: GatewayConfig, fmu_path: str | Path) -> VehicleSim:
    """The vehicle's simulation: compiled when it can be (:data:`NATIVE`), else the reference."""
    if NATIVE:
        try:
            return NativeVehicleSim(vehicle, config, fmu_path)
        except ValueError as exc:
            if "laid out" not in str(exc):
                raise
            log.info("%s; the Python reference steps it", exc)
    return VehicleSim(vehicle, config, fmu_path)


def make_fleet(sims: list[VehicleSim]):
    """One compiled Fleet over the vehicles' Cores, or None when one of them runs the reference."""
    if not NATIVE or not sims or not all(isinstance(s, NativeVehicleSim) for s in sims):
        return None
    return _gateway.Fleet([s._core for s in sims])
