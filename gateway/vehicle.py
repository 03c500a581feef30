"""One simulated vehicle, without sockets: the plant, its sensors, and the simulator side of HIL.

:class:`VehicleSim` holds the plant FMU and everything stepped with it (sensor models, wind,
disturbance events, telemetry rows, tlog) and speaks the link in bytes: :meth:`sensor_frames`
gives the frames to send for the current time, :meth:`receive` takes the autopilot's bytes.
The loops that drive it over TCP (lockstep and real time) are in :mod:`.server`.

Lockstep semantics (as PX4 and its simulators do it): sensor frames carry the simulation time
in ``time_usec``; the autopilot's ``HIL_ACTUATOR_CONTROLS`` answering them carries the same
``time_usec``; only an answer to the current frame lets the plant step (:attr:`answered`). A
late answer to an older frame is ignored and counted (``stale_answers``).

Controls are checked before they reach the FMU: a non-finite control keeps that rotor's last
good command, an out-of-range one is clamped to [0, 1]; both are counted and warned about.
A disarmed answer (``MAV_MODE_FLAG_SAFETY_ARMED`` clear) commands the rotors to zero.
Rotor speed command = control · ``omega_max`` [rad/s] of the plant.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from quadcosim.core.link.fast import (
    Encoder,
    FrameParser,
    actuator_quad_reader,
    decode_heartbeat,
    decode_hil_actuator_quad,
    encode_heartbeat,
    encode_hil_gps,
    encode_hil_sensor_values,
    fast_path,
    single_frame,
)
from quadcosim.core.link.messages import (
    MODE_FLAG_SAFETY_ARMED,
    MSG_HEARTBEAT,
    MSG_HIL_ACTUATOR_CONTROLS,
    SIMULATOR_COMPONENT_ID,
    SIMULATOR_HEARTBEAT,
    Heartbeat,
)
from quadcosim.core.spool import RowSpool
from quadcosim.core.vehicle import load_vehicle

from .config import GatewayConfig, VehicleConfig
from .disturbances import DisturbanceSchedule, WindModel
from .plant import OUTPUT_NAMES, Plant
from .sensors import SensorModel

from .tlog import TlogWriter
from .wire import FrameEncoder

log = logging.getLogger(__name__)

#: Columns of the plant telemetry rows: time [s], every FMU output (SI), applied rotor commands [rad/s].
TELEMETRY_COLUMNS = ("t",) + OUTPUT_NAMES + ("omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4")

#: Telemetry rows held in memory before they go to the binary spool (the table is written at
#: close, see :mod:`quadcosim.core.spool`: formatting a float costs more than a plant step).
TELEMETRY_BATCH = 512


def vehicle_parameters(name: str) -> dict[str, float]:
    """FMU parameters [SI, FMU names] of vehicle definition ``name`` (packaged name or path)."""
    return dict(load_vehicle(name))


class _WarnOnce:
    """Logs the first occurrence of a kind of fault, then every 1000th (floods stay readable)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.seen: dict[str, int] = {}

    def __call__(self, kind: str, message: str, *args: object) -> None:
        n = self.seen.get(kind, 0) + 1
        self.seen[kind] = n
        if n == 1 or n % 1000 == 0:
            log.warning("%s: " + message + (f" (seen {n} times)" if n > 1 else ""), self.prefix, *args)


class VehicleSim:
    """The plant of one vehicle and the simulator side of its HIL link (no sockets).

    Parameters
    ----------
    vehicle : VehicleConfig
        This vehicle.
    config : GatewayConfig
        The process settings (dt, mode, home, seed, epoch …).
    fmu_path : path-like
        ``Quadrotor.fmu``.
    """

    def __init__(self, vehicle: VehicleConfig, config: GatewayConfig, fmu_path: str | Path) -> None:
        self.vehicle = vehicle
        self.config = config
        self.sysid = vehicle.sysid
        self.label = f"vehicle {vehicle.instance} ({vehicle.name}, sysid {vehicle.sysid})"
        self.warn = _WarnOnce(self.label)
        self.dt = float(config.dt)
        self.dt_usec = int(round(self.dt * 1e6))
        if abs(self.dt_usec - self.dt * 1e6) > 1e-6 or self.dt_usec <= 0:
            raise ValueError(f"gateway.dt = {self.dt!r} s must be a whole number of microseconds")
        self.lockstep = config.mode == "lockstep"
        self.home = config.home

        params = vehicle_parameters(vehicle.vehicle)
        params.update(dict(vehicle.plant))
        params.update(vehicle.initial.fmu_parameters())
        defaults = _fmu_defaults(fmu_path, ("m", "b", "g", "omega_max"))
        m = params.get("m", defaults["m"])
        b = params.get("b", defaults["b"])
        g = params.get("g", defaults["g"])
        self.omega_max = float(params.get("omega_max", defaults["omega_max"]))
        airborne = vehicle.initial.position[2] < 0.0
        self.hover_omega = math.sqrt(m * g / (4.0 * b)) if b > 0 else 0.0
        if vehicle.initial.omega is None:
            params["omega0"] = self.hover_omega if airborne else 0.0
        self.plant = Plant(fmu_path, params, instance_name=f"{vehicle.name}")
        self.parameters = params

        seeds = np.random.SeedSequence([config.seed, vehicle.instance]).spawn(2)
        self.sensors = SensorModel(vehicle.sensors, self.home, np.random.default_rng(seeds[0]))
        self.wind = WindModel(vehicle.wind, self.dt, np.random.default_rng(seeds[1]))
        self.disturbances = DisturbanceSchedule(vehicle.disturbances)
        self.plant.set_wind(self.wind.value)
        self._constant_wind = self.wind.value if self.wind.constant else None  # NED [m/s]
        self._has_disturbances = self.disturbances.active_any

        self.encoder = Encoder(vehicle.sysid, SIMULATOR_COMPONENT_ID)
        self._wire = FrameEncoder(self.encoder, self.home)
        accepted = (MSG_HIL_ACTUATOR_CONTROLS, MSG_HEARTBEAT)
        self.parser = FrameParser(accept_sysid=vehicle.sysid, accept_msgids=accepted)
        # what the parser would deliver of the usual chunks, without it (see receive)
        self._read_answer = actuator_quad_reader(vehicle.sysid).read
        self._fast = fast_path(vehicle.sysid, accepted)
        self.tlog = self._open_tlog(vehicle, config) if vehicle.tlog else None
        self._csv = RowSpool(vehicle.telemetry, TELEMETRY_COLUMNS, block_rows=TELEMETRY_BATCH) if vehicle.telemetry else None
        self._csv_every = vehicle.telemetry_every

        self.step_index = 0
        self.answered = False
        # The command applied over the next step [rad/s]; the initial rotor speed until the first answer.
        w0 = float(params.get("omega0", 0.0))
        self.command = [w0, w0, w0, w0]
        self._last_applied = self.command  # the command of the last step taken
        self._good_controls = [w0 / self.omega_max if self.omega_max > 0 else 0.0] * 4
        self.last_frames = b""
        self.last_command_wall = time.monotonic()
        self.motors_cut = False
        self.autopilot_heartbeat: Heartbeat | None = None
        self._hb_schedule = max(1, int(round(1e6 / config.heartbeat_rate)))
        self._hb_last = -1
        self._state_every = config.state_every
        self._odometry = config.odometry
        self.counters: dict[str, int] = dict(
            steps=0, sensor_frames=0, resends=0, frames_sent=0, bytes_in=0, bytes_after_end=0, actuator_received=0,
            actuator_accepted=0, stale_answers=0, future_answers=0, duplicate_answers=0,
            heartbeats_received=0, controls_clamped=0, controls_nonfinite=0, disarmed_answers=0,
            connections=0, disconnects=0, motor_cuts=0,
        )  # fmt: skip

    def _open_tlog(self, vehicle: VehicleConfig, config: GatewayConfig):
        """The vehicle's tlog writer (a subclass may write it another way)."""
        return TlogWriter(vehicle.tlog, config.epoch_usec)

    # -- time ----------------------------------------------------------------------------------

    @property
    def time_usec(self) -> int:
        """Simulation time of the current state [µs]."""
        return self.step_index * self.dt_usec

    @property
    def t(self) -> float:
        """Simulation time of the current state [s]."""
        return self.step_index * self.dt_usec * 1e-6

    # -- outgoing ------------------------------------------------------------------------------

    def sensor_frames(self) -> bytes:
        """Frames for the current time: HIL_SENSOR, (ODOMETRY if configured,) HIL_STATE_QUATERNION, and
        HIL_GPS / HEARTBEAT when due.

        Returns them concatenated (one ``send``); each is also written to the tlog.
        """
        k = self.step_index
        t_us = k * self.dt_usec
        out = self.plant.outputs_view().tolist()  # Python floats: cheaper arithmetic than NumPy scalars
        wire = self._wire
        sensors = self.sensors
        wind = self._constant_wind if self._constant_wind is not None else self.wind.value
        values, fields = sensors.sensor_values(t_us, out, wind)
        sensor = encode_hil_sensor_values(self.encoder, t_us, values, fields)  # the models' values as they go
        if k % self._state_every == 0:
            # ODOMETRY before the state message, which closes the frame set on the autopilot's side
            frames = [sensor, wire.odometry(t_us, out), wire.state(t_us, out)] if self._odometry else [sensor, wire.state(t_us, out)]
        else:
            frames = [sensor]
        gps = sensors.gps(t_us, out)
        if gps is not None:
            frames.append(encode_hil_gps(self.encoder, gps))
        hb = t_us // self._hb_schedule
        if hb != self._hb_last:
            self._hb_last = hb
            frames.append(encode_heartbeat(self.encoder, SIMULATOR_HEARTBEAT))
        if self.tlog is not None:
            self.tlog.write_many(t_us, frames)
        data = b"".join(frames)
        self.last_frames = data
        c = self.counters
        c["sensor_frames"] += 1
        c["frames_sent"] += len(frames)
        return data

    def resend(self) -> bytes:
        """The last sensor frames again (same ``time_usec``: the autopilot sees a repeat)."""
        self.counters["resends"] += 1
        return self.last_frames

    # -- incoming ------------------------------------------------------------------------------

    def receive(self, data: bytes, now: float | None = None) -> None:
        """Take bytes from the autopilot; garbage is counted and dropped, never raised.

        In lockstep, an answer to the current sensor frame sets :attr:`answered`; in real time
        every valid answer replaces the command. ``now`` is the wall-clock time (monotonic [s]).

        A chunk that is exactly one valid frame (the usual answer, each step) skips the
        resynchronising parser, counted as the parser counts it; every frame, however it was
        read, is then handled by the same code (:meth:`_on_frame`, :meth:`_on_answer`).
        """
        self.counters["bytes_in"] += len(data)
        parser = self.parser
        if not parser.pending:
            answer = self._read_answer(data)  # one full-length HIL_ACTUATOR_CONTROLS, unpacked
            if answer is not None:
                parser.counters.frames += 1
                if self.tlog is not None:
                    self.tlog.write(self.step_index * self.dt_usec, data)
                self._on_answer(answer, now)
                return
            one = single_frame(data, self._fast)
            if one is not None:
                parser.counters.frames += 1
                self._on_frame(one[0], one[1], data, now)
                return
        for frame in parser.feed(data):
            self._on_frame(frame.msgid, frame.payload, frame.raw, now)

    def _on_frame(self, msgid: int, payload: bytes, raw: bytes, now: float | None) -> None:
        """One accepted frame (zero-padded ``payload``, ``raw`` as received) from the autopilot."""
        if self.tlog is not None:
            self.tlog.write(self.time_usec, raw)
        if msgid == MSG_HIL_ACTUATOR_CONTROLS:
            self._on_answer(decode_hil_actuator_quad(payload), now)
        else:  # heartbeat
            self.counters["heartbeats_received"] += 1
            self.autopilot_heartbeat = decode_heartbeat(payload)

    def _on_answer(self, answer: tuple[int, float, float, float, float, int], now: float | None) -> None:
        """Apply an answer ``(time_usec [µs], controls 0..3 [-], mode)``: the one place answers
        are checked (lockstep time stamp, armed, controls in range), clamped and applied."""
        t_us, u0, u1, u2, u3, mode = answer
        c = self.counters
        c["actuator_received"] += 1
        if self.lockstep:
            t_now = self.step_index * self.dt_usec
            if t_us != t_now or self.answered:
                if t_us < t_now:
                    c["stale_answers"] += 1
                elif t_us > t_now:
                    c["future_answers"] += 1
                    self.warn("future", "answer stamped %d µs is ahead of the sensor frame %d µs; ignored", t_us, t_now)
                else:
                    c["duplicate_answers"] += 1
                return
        if not mode & MODE_FLAG_SAFETY_ARMED:
            c["disarmed_answers"] += 1
            self.command = [0.0, 0.0, 0.0, 0.0]
        elif 0.0 <= u0 <= 1.0 and 0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0:  # NaN fails too
            good = self._good_controls
            good[0], good[1], good[2], good[3] = u0, u1, u2, u3
            w = self.omega_max
            self.command = [u0 * w, u1 * w, u2 * w, u3 * w]
        else:
            self._clamp_controls((u0, u1, u2, u3))
        c["actuator_accepted"] += 1
        self.answered = True
        self.last_command_wall = time.monotonic() if now is None else now
        if self.motors_cut:
            self._motors_resumed()

    def _motors_resumed(self) -> None:
        self.motors_cut = False
        log.warning("%s: actuator controls again at t = %.3f s: motors resumed", self.label, self.t)

    def _clamp_controls(self, controls: tuple[float, float, float, float]) -> None:
        """Command the rotors from controls of which one at least is out of [0, 1] or not finite."""
        good = self._good_controls
        cmd = [0.0, 0.0, 0.0, 0.0]
        for k in range(4):
            u = controls[k]
            if not math.isfinite(u):
                self.counters["controls_nonfinite"] += 1
                self.warn("nonfinite", "control %d is %r at t = %.3f s; holding its last good value %.4f", k, u, self.t, good[k])
                u = good[k]
            elif u < 0.0 or u > 1.0:
                self.counters["controls_clamped"] += 1
                self.warn("range", "control %d = %r at t = %.3f s is outside [0, 1]; clamped", k, u, self.t)
                u = 0.0 if u < 0.0 else 1.0
            good[k] = u
            cmd[k] = u * self.omega_max
        self.command = cmd

    def cut_motors(self) -> None:
        """Real time: no answer for the hold time; command zero rotor speed until answers resume."""
        if not self.motors_cut:
            self.motors_cut = True
            self.counters["motor_cuts"] += 1
            log.warning("%s: no actuator controls for %.2f s (wall) at t = %.3f s: motors cut", self.label, self.config.hold_time, self.t)
        self.command = [0.0, 0.0, 0.0, 0.0]

    # -- stepping ------------------------------------------------------------------------------

    def step(self) -> None:
        """Apply the command, disturbances and wind over [t, t + dt), step the plant, log telemetry."""
        plant = self.plant
        k = self.step_index
        if self._csv is not None and k % self._csv_every == 0:
            self._write_row(k * self.dt_usec * 1e-6)  # self.t
        command = self.command
        plant.set_rotor_commands(command)
        self._last_applied = command
        if self._has_disturbances:
            force, torque = self.disturbances.over_step(self.t, self.dt)
            plant.set_disturbance(force, torque)
        if self._constant_wind is None:  # gusts: the wind of this step, then the next one drawn
            plant.set_wind(self.wind.value)
            plant.step(self.dt)
            self.wind.advance()
        else:  # wind.advance() changes nothing
            plant.step(self.dt)
        self.step_index = k + 1
        self.counters["steps"] += 1
        self.answered = False

    def _write_row(self, t: float, command: list[float] | None = None) -> None:
        """Add the telemetry row of time ``t`` [s] (state before the step, ``command`` over it;
        default the command the next step applies)."""
        csv = self._csv
        csv.add((t,))
        csv.add_array(self.plant.outputs_view())
        csv.add(self.command if command is None else command)

    @property
    def writes_telemetry(self) -> bool:
        """True when this vehicle writes a telemetry CSV."""
        return self._csv is not None

    # -- end -----------------------------------------------------------------------------------

    def summary(self) -> dict:
        """Counters (gateway and parser), final time and state."""
        return {
            "instance": self.vehicle.instance,
            "sysid": self.sysid,
            "name": self.vehicle.name,
            "t": self.t,
            "counters": dict(self.counters),
            "parser": self.parser.counters.as_dict(),
            "ignored_messages": {str(k): v for k, v in sorted(self.parser.ignored.items())},
            "state": dict(zip(OUTPUT_NAMES, self.plant.outputs_view().tolist())) if self.plant._fmu else {},
        }

    def close(self) -> None:
        """Write the final telemetry row, flush and close files, free the FMU (idempotent)."""
        if self._csv is not None:
            if self.plant._fmu is not None and self.step_index % self._csv_every == 0:
                # No step follows the last row; it holds the last applied command, not an answer
                # that may or may not have arrived before the end (which would make reruns differ).
                self._write_row(self.t, self._last_applied)
            self._csv.close()
            self._csv = None
        if self.tlog is not None:
            self.tlog.close()
        self.plant.close()


def _fmu_defaults(fmu_path: str | Path, names: tuple[str, ...]) -> dict[str, float]:
    import fmpy

    md = fmpy.read_model_description(str(fmu_path))
    start = {v.name: v.start for v in md.modelVariables}
    missing = [n for n in names if n not in start]
    if missing:
        raise ValueError(f"{fmu_path}: FMU has no parameter(s) {missing}")
    return {n: float(start[n]) for n in names}
