"""The autopilot side of one vehicle's HIL link: a TCP client of its gateway.

:class:`HilClient` connects to the gateway of vehicle ``i`` (the simulator, a TCP server on
``127.0.0.1:4560 + i + offset``), retrying until it listens, and speaks PX4's side of the
simulator interface (DESIGN.md, "MAVLink"):

- it reads without blocking into :class:`quadcosim.core.link.framing.FrameParser`, which drops garbage
  (counted) and resynchronises;
- it exposes the latest decoded state as a :class:`~quadcosim.controller.laws.types.VehicleState`
  together with the ``time_usec`` of the sensor frame to answer: the exact ground truth of
  ``ODOMETRY`` (float32; the paper assumes the full state) when the client is made with
  ``odometry=True``, else ``HIL_STATE_QUATERNION`` (what a PX4 in HIL gets: position quantised to
  about 1.1 cm, velocity to 1 cm/s), or an estimate from the sensors;
- :meth:`HilClient.send_controls` answers with ``HIL_ACTUATOR_CONTROLS`` echoing that
  ``time_usec`` (lockstep flag set, ``SAFETY_ARMED`` when armed);
- it sends its own ``HEARTBEAT`` at 1 Hz of simulation time;
- a frame set the gateway re-sends (same ``time_usec``: the gateway lost our answer, e.g. to
  garbage on the link) is answered again with the same controls.

A *frame set* is what the gateway sends for one simulation time: ``HIL_SENSOR``, ``ODOMETRY``
when the gateway is configured to send it, then ``HIL_STATE_QUATERNION`` (and ``HIL_GPS`` /
``HEARTBEAT`` when due). It is complete once both the sensor and the state message of that time
are in (the gateway sends ``ODOMETRY`` before the state message).

Controls are rotor speed commands over the rotor limit, ``Ω_cmd / Ω_max``, clipped to [0, 1];
non-finite values are refused (replaced by the last good value, counted) before they reach
the wire.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
import struct
import time
from collections.abc import Sequence

import numpy as np
from quadcosim.controller.laws.types import VehicleState
from quadcosim.core.geo import FlatEarth, Home, flat_earth
from quadcosim.core.link import fast, messages
from quadcosim.core.link.fast import (
    decode_hil_gps,
    decode_hil_sensor,
    decode_hil_state_values,
    decode_odometry_values,
    encode_hil_actuator_quad,
)
from quadcosim.core.link.messages import (
    MSG_HEARTBEAT,
    MSG_HIL_GPS,
    MSG_HIL_SENSOR,
    MSG_HIL_STATE_QUATERNION,
    MSG_ODOMETRY,
)

log = logging.getLogger(__name__)

_RECV_SIZE = 1 << 16
HEARTBEAT_PERIOD_USEC = 1_000_000


_U64 = struct.Struct("<Q")


def state_values(payload: bytes, home: Home | FlatEarth) -> tuple[float, ...]:
    """``(t [s], x, y, z [m NED], vx, vy, vz [m/s], φ, θ, ψ [rad], p, q, r [rad/s])`` of a
    (zero-padded) ``HIL_STATE_QUATERNION`` payload, as plain floats (``VehicleState.values``):
    :func:`quadcosim.core.link.messages.decode_hil_state_values` about ``home``."""
    return decode_hil_state_values(payload, home if type(home) is FlatEarth else flat_earth(home))


def state_from_payload(payload: bytes, home: Home | FlatEarth) -> VehicleState:
    """The :class:`VehicleState` of a (zero-padded) ``HIL_STATE_QUATERNION`` payload.

    The same values as ``state_of_sample(messages.decode_hil_state_quaternion(payload, home))``
    (tests check it), decoded in one pass because it runs every step for every vehicle.
    """
    return VehicleState.from_values(state_values(payload, home))


def state_of_sample(sample: messages.StateSample) -> VehicleState:
    """A decoded ``HIL_STATE_QUATERNION`` as the laws' :class:`VehicleState` (SI, NED, ZYX)."""
    return VehicleState(t=sample.t, position=sample.position, velocity=sample.velocity, euler=sample.euler,
                        rates=sample.rates)


class LinkClosed(ConnectionError):
    """The gateway closed the HIL link (end of its run, or it died)."""


def controls_from_omega(omega: Sequence[float] | np.ndarray, omega_max: float) -> tuple[list[float], int]:
    """Normalised controls ``Ω_cmd / Ω_max`` clipped to [0, 1], and how many were clipped.

    Parameters
    ----------
    omega : sequence of 4 float
        Rotor speed commands Ω1…Ω4 [rad/s].
    omega_max : float
        Rotor speed limit [rad/s] (> 0).

    A non-finite command stays non-finite (:meth:`HilClient.send_controls` refuses it).

    Raises
    ------
    ValueError
        If ``omega_max`` is not a positive finite number.
    """
    if not (math.isfinite(omega_max) and omega_max > 0.0):
        raise ValueError(f"omega_max must be a finite rotor speed limit > 0 [rad/s], got {omega_max!r}")
    out = []
    clipped = 0
    for w in omega:
        u = float(w) / omega_max
        if u < 0.0 or u > 1.0:
            clipped += 1
            u = 0.0 if u < 0.0 else 1.0
        out.append(u)
    return out, clipped


class HilClient:
    """The HIL link of one vehicle, autopilot side (TCP client, non-blocking reads).

    Parameters
    ----------
    sysid : int
        MAVLink system id of the vehicle (vehicle ``i`` is ``i + 1``); frames from other
        systems are dropped and counted.
    port : int
        The gateway's TCP port (``quadcosim.core.ports.hil_port(i, offset)``).
    host : str
        The gateway's address.
    home : Home
        Geodetic origin of NED, as the gateway's (positions arrive as lat/lon/alt).
    name : str
        For messages.
    estimator : quadcosim.controller.estimation.estimator.StateEstimator, optional
        When given, :attr:`values` is its estimate from ``HIL_SENSOR`` and ``HIL_GPS`` instead
        of the ground truth of ``HIL_STATE_QUATERNION`` (which stands in only until the
        estimator has initialised itself). Each frame set's sensor sample is fused when the
        set completes; a ``HIL_GPS`` frame, which the gateway sends behind its set, is fused
        when the next set completes (before its sensor sample): the estimate of a time never
        depends on how the bytes were split on the way.
    odometry : bool
        Fly on the exact state of each set's ``ODOMETRY`` (the gateway's ``odometry`` setting);
        a set without one falls back to its ``HIL_STATE_QUATERNION`` (counted: ``no_odometry``).

    Attributes
    ----------
    counters : dict
        ``frame_sets`` (complete sets received), ``repeats`` (re-sent sets seen again),
        ``answers`` (HIL_ACTUATOR_CONTROLS sent), ``reanswers`` (answers to re-sent sets),
        ``heartbeats_sent``, ``controls_clipped``, ``controls_refused``, ``no_odometry``.
    """

    def __init__(self, sysid: int, port: int, host: str = "127.0.0.1", home: Home | None = None, name: str = "",
                 estimator=None, odometry: bool = False) -> None:  # fmt: skip
        self.sysid = int(sysid)
        self.port = int(port)
        self.host = host
        self.home = home if home is not None else Home()
        self._geo = FlatEarth(self.home)
        self.name = name or f"sysid {sysid}"
        self.sock: socket.socket | None = None
        self.encoder = fast.Encoder(self.sysid, messages.AUTOPILOT_COMPONENT_ID)
        accept = (MSG_HIL_SENSOR, MSG_HIL_STATE_QUATERNION, MSG_HIL_GPS, MSG_HEARTBEAT, MSG_ODOMETRY)
        self.parser = fast.FrameParser(accept_sysid=self.sysid, accept_msgids=accept)
        self._fast = fast.fast_path(self.sysid, accept)
        self.closed = False
        #: time_usec of the latest complete frame set (-1: none yet)
        self.time_usec = -1
        #: the latest state as :func:`state_values` floats (None: none yet)
        self.values: tuple[float, ...] | None = None
        self._state: VehicleState | None = None
        self._sensor_payload = b""
        self._state_payload = b""
        self._gps_payload = b""
        self.odometry = bool(odometry)
        self._odometry_payload = b""
        self._odometry_usec = -3
        self.estimator = estimator
        self._gps_pending: bytes | None = None
        self._sensor_usec = -1
        self._state_usec = -2
        self._answered_usec = -1
        self._last_answer = b""
        self._pending_repeat = False
        self._hb_next = 0
        self._good = [0.0, 0.0, 0.0, 0.0]
        self.counters = dict(frame_sets=0, repeats=0, answers=0, reanswers=0, heartbeats_sent=0,
                             controls_clipped=0, controls_refused=0, no_odometry=0)  # fmt: skip

    # -- connection ------------------------------------------------------------------------------

    def connect(self, timeout: float = 30.0, retry: float = 0.05) -> None:
        """Connect to the gateway, retrying until it listens or ``timeout`` [s wall] passes.

        Raises
        ------
        ConnectionError
            Naming the vehicle, the address and the fix, when no gateway listened in time.
        """
        deadline = time.monotonic() + timeout
        last: OSError | None = None
        while True:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.connect((self.host, self.port))
            except OSError as exc:
                s.close()
                last = exc
                if time.monotonic() >= deadline:
                    raise ConnectionError(
                        f"{self.name}: no gateway listens on {self.host}:{self.port} after {timeout:g} s "
                        f"({exc.strerror or exc}); start the gateway first or check the port offset"
                    ) from last
                time.sleep(retry)
                continue
            break
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self.sock = s
        self.closed = False
        log.info("%s: connected to gateway %s:%d", self.name, self.host, self.port)

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else -1

    def close(self) -> None:
        """Close the link (idempotent)."""
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
            self.sock = None
        self.closed = True

    # -- receiving -------------------------------------------------------------------------------

    def receive(self) -> bool:
        """Read what is there without blocking; True when a new or repeated frame set is complete.

        Raises
        ------
        LinkClosed
            When the gateway closed the connection.
        """
        if self.sock is None:
            raise LinkClosed(f"{self.name}: gateway {self.host}:{self.port} closed the HIL link")
        got = False
        while True:
            try:
                data = self.sock.recv(_RECV_SIZE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.close()
                raise LinkClosed(f"{self.name}: HIL link to {self.host}:{self.port} lost ({exc.strerror or exc})") from exc
            if not data:
                # The gateway closes every link once its run is over, possibly right behind
                # the last frame set: deliver that set first, report the close on the next call.
                self.close()
                if got:
                    return True
                raise LinkClosed(f"{self.name}: gateway {self.host}:{self.port} closed the HIL link")
            if self.feed(data):
                got = True
            if len(data) < _RECV_SIZE:
                break
        return got

    def feed(self, data: bytes) -> bool:
        """Decode bytes from the gateway (no socket); True when a frame set became complete."""
        frames = fast.whole_frames(data, self._fast) if not self.parser.pending else None
        if frames is None:
            frames = [(f.msgid, f.payload) for f in self.parser.feed(data)]
        else:
            self.parser.counters.frames += len(frames)  # counted as the parser counts them
        got = False
        for mid, payload in frames:
            if mid == MSG_HIL_SENSOR:
                # only the stamp is needed every step; the rest is decoded on demand (.sensor)
                self._sensor_payload = payload
                self._sensor_usec = _U64.unpack_from(payload)[0]
            elif mid == MSG_HIL_STATE_QUATERNION:
                self._state_payload = payload
                self._state_usec = _U64.unpack_from(payload)[0]
            elif mid == MSG_ODOMETRY:
                self._odometry_payload = payload
                self._odometry_usec = _U64.unpack_from(payload)[0]
                continue
            elif mid == MSG_HIL_GPS:
                self._gps_payload = payload
                if self.estimator is not None:
                    self._gps_pending = payload
                continue
            else:
                continue
            # complete when a sensor and a state message of one time have both come in since
            # the last complete set (a re-sent set repeats both)
            if self._sensor_usec == self._state_usec >= 0:
                t_us = self._sensor_usec
                self._sensor_usec = -1
                self._state_usec = -2
                if t_us == self.time_usec:
                    # The gateway re-sent the set: our answer was lost. Answer it again.
                    self.counters["repeats"] += 1
                    self._pending_repeat = True
                    got = True
                elif t_us > self.time_usec:
                    self.time_usec = t_us
                    if self.odometry and self._odometry_usec == t_us:
                        self.values = decode_odometry_values(self._odometry_payload)
                    else:
                        if self.odometry:
                            self.counters["no_odometry"] += 1
                        self.values = decode_hil_state_values(self._state_payload, self._geo)
                    if self.estimator is not None:
                        self.values = self._estimate(self.values)
                    self._state = None
                    self.counters["frame_sets"] += 1
                    got = True
        return got

    def _estimate(self, truth: tuple[float, ...]) -> tuple[float, ...]:
        """Fuse the pending GPS fix and this set's sensor sample; the estimate once it has one."""
        est = self.estimator
        if self._gps_pending is not None:
            est.update_gps(decode_hil_gps(self._gps_pending))
            self._gps_pending = None
        est.update_sensor(decode_hil_sensor(self._sensor_payload))
        return est.values() if est.initialised else truth

    @property
    def state(self) -> VehicleState | None:
        """The latest ground-truth state (from ``HIL_STATE_QUATERNION``), None before the first."""
        if self._state is None and self.values is not None:
            self._state = VehicleState.from_values(self.values)
        return self._state

    @property
    def sample(self) -> messages.StateSample | None:
        """The latest ``HIL_STATE_QUATERNION`` in SI (ground truth)."""
        return messages.decode_hil_state_quaternion(self._state_payload, self.home) if self._state_payload else None

    @property
    def sensor(self) -> messages.SensorSample | None:
        """The latest ``HIL_SENSOR`` in SI."""
        return decode_hil_sensor(self._sensor_payload) if self._sensor_payload else None

    @property
    def gps(self) -> messages.GpsSample | None:
        """The latest ``HIL_GPS`` in SI."""
        return decode_hil_gps(self._gps_payload) if self._gps_payload else None

    @property
    def fresh(self) -> bool:
        """A complete frame set is waiting for its answer."""
        return self.time_usec >= 0 and self.time_usec != self._answered_usec

    @property
    def t(self) -> float:
        """Simulation time of the latest frame set [s]."""
        return self.time_usec * 1e-6

    def answer_repeat(self) -> bool:
        """Send the last answer again if the gateway re-sent the frame set it answered."""
        if self._pending_repeat:
            self._pending_repeat = False
            if self._answered_usec == self.time_usec and self._last_answer:
                self._send(self._last_answer)
                self.counters["reanswers"] += 1
                return True
        return False

    # -- the state a compiled team step mirrors ------------------------------------------------

    def link_state(self) -> tuple:
        """The link state a compiled team step (:mod:`.compiled_team`) flies on, as its
        ``Team.adopt`` takes it after the vehicle's index: descriptor (-1 closed), ``time_usec``,
        the pending sensor, state and odometry stamps, the answered stamp, the next heartbeat,
        :attr:`values`, the last good controls, the last answer, a re-sent set pending, and
        whether the parser holds bytes."""
        return (self.fileno(), self.time_usec, self._sensor_usec, self._state_usec, self._odometry_usec,
                self._answered_usec, self._hb_next, self.values, self._good, self._last_answer, self._pending_repeat,
                bool(self.parser.pending))  # fmt: skip

    def set_link_state(self, exported: tuple) -> None:
        """Take the link state a compiled team step flew on (its ``Team.export``): the fields of
        :meth:`link_state`, the counters it added since, the payloads it received since."""
        (t, s, st, o, a, hb, values, good, last, repeat, (sets, answers, hbs, frames),
         (sensor, state, odometry, gps)) = exported  # fmt: skip
        self.time_usec, self._sensor_usec, self._state_usec, self._odometry_usec = t, s, st, o
        self._answered_usec, self._hb_next = a, hb
        self.values = values
        self._state = None
        self._good[:] = good
        self._last_answer = last
        self._pending_repeat = repeat
        c = self.counters
        c["frame_sets"] += sets
        c["answers"] += answers
        c["heartbeats_sent"] += hbs
        self.parser.counters.frames += frames
        if sensor is not None:
            self._sensor_payload = sensor
        if state is not None:
            self._state_payload = state
        if odometry is not None:
            self._odometry_payload = odometry
        if gps is not None:
            self._gps_payload = gps
            if self.estimator is not None:
                self._gps_pending = gps

    # -- sending ----------------------------------------------------------------------------------

    def send_controls(self, controls: Sequence[float], armed: bool = True, lockstep: bool = True) -> None:
        """Answer the current frame set with ``HIL_ACTUATOR_CONTROLS``.

        Parameters
        ----------
        controls : sequence of 4 float
            Rotor commands Ω_cmd / Ω_max; clipped to [0, 1]; a non-finite value is refused and
            replaced by that rotor's last good value (counted in ``controls_refused``).
        armed : bool
            ``MAV_MODE_FLAG_SAFETY_ARMED``; disarmed rotors are stopped by the gateway.
        lockstep : bool
            ``flags`` bit 0.
        """
        good = self._good
        values = []
        for k in range(4):
            u = float(controls[k])
            if not math.isfinite(u):
                self.counters["controls_refused"] += 1
                log.warning("%s: control %d is %r at t = %.3f s; sending its last good value %.4f", self.name, k, u, self.t, good[k])
                u = good[k]
            elif u < 0.0 or u > 1.0:
                self.counters["controls_clipped"] += 1
                u = 0.0 if u < 0.0 else 1.0
            good[k] = u
            values.append(u)
        t_us = self.time_usec
        frame = fast.encode_hil_actuator_controls(self.encoder, t_us, values, armed=armed, lockstep=lockstep)
        self._send(self._answer(frame, t_us, armed))

    def send_rotor_speeds(
        self, w1: float, w2: float, w3: float, w4: float, omega_max: float, armed: bool = True, lockstep: bool = True
    ) -> None:
        """Answer the current frame set with rotor speed commands Ω1…Ω4 [rad/s].

        The same bytes as ``send_controls(controls_from_omega((w1, w2, w3, w4), omega_max)[0], …)``
        (normalised by ``omega_max`` [rad/s] > 0, clipped to [0, 1], non-finite values refused),
        in one ``send``; this is the team's hot path.
        """
        if omega_max > 0.0:
            u1, u2, u3, u4 = w1 / omega_max, w2 / omega_max, w3 / omega_max, w4 / omega_max
            ok = 0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0 and 0.0 <= u4 <= 1.0
        else:
            ok = False
        if not ok:
            # out of range or not finite: the checked path (clips, refuses, counts, warns)
            u, _ = controls_from_omega((w1, w2, w3, w4), omega_max)
            self.send_controls(u, armed=armed, lockstep=lockstep)
            return
        self._good[:] = (u1, u2, u3, u4)
        t_us = self.time_usec
        frame = self._answer(encode_hil_actuator_quad(self.encoder, t_us, u1, u2, u3, u4, armed, lockstep), t_us, armed)
        sock = self.sock
        if sock is not None:
            try:
                n = sock.send(frame)
            except OSError:
                n = 0  # full buffer or a broken link: _send waits or reports it with its reason
            if n == len(frame):
                return
            frame = frame[n:]
        self._send(frame)

    def _answer(self, frame: bytes, t_us: int, armed: bool) -> bytes:
        """Record ``frame`` as the answer to the frame set at ``t_us`` [µs]; returns it with a
        heartbeat appended when one is due."""
        if t_us >= self._hb_next:
            self._hb_next = (t_us // HEARTBEAT_PERIOD_USEC + 1) * HEARTBEAT_PERIOD_USEC
            frame += fast.encode_heartbeat(self.encoder, messages.autopilot_heartbeat(armed))
            self.counters["heartbeats_sent"] += 1
        self._last_answer = frame
        self._answered_usec = t_us
        self._pending_repeat = False
        self.counters["answers"] += 1
        return frame

    def _send(self, data: bytes) -> None:
        sock = self.sock
        if sock is None:
            if self.closed:
                return  # the gateway closed the link after its last frame set; nobody listens
            raise LinkClosed(f"{self.name}: not connected")
        view = memoryview(data)
        deadline = None
        while view:
            try:
                n = sock.send(view)
            except BlockingIOError:
                # the gateway is not reading; wait briefly rather than lose the answer
                if deadline is None:
                    deadline = time.monotonic() + 5.0
                elif time.monotonic() > deadline:
                    raise LinkClosed(f"{self.name}: gateway stopped reading the HIL link") from None
                time.sleep(0.001)
                continue
            except OSError as exc:
                self.close()
                if exc.errno in (errno.EPIPE, errno.ECONNRESET):
                    raise LinkClosed(f"{self.name}: gateway {self.host}:{self.port} closed the HIL link") from exc
                raise LinkClosed(f"{self.name}: HIL link lost ({exc.strerror or exc})") from exc
            view = view[n:]
