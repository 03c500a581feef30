"""A small test autopilot: TCP client of a gateway holding altitude on HIL_STATE_QUATERNION.

Altitude hold in NED (z down): the total thrust that gives the desired vertical acceleration
``a_z = −kp·(z − z_ref) − kd·v_z`` is ``T = m·(g − a_z) / (cos φ cos θ)``; shared equally by the
four rotors, each runs at ``Ω = √(T / 4b)``, sent as ``Ω / Ω_max``. Equal rotors give no
moment, so the attitude stays level.

The autopilot answers every HIL_STATE_QUATERNION it receives, repeats included (a repeat
means its previous answer was lost), with the time stamp of that frame. Hooks let a test
corrupt the stream: ``before_answer(step, answer) -> bytes`` returns what to send instead of
the answer (garbage around it, a NaN control …).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from quadcosim.core.link import framing, messages
from quadcosim.core.geo import DEFAULT_HOME, Home


@dataclass
class HoverLaw:
    """PD altitude hold; parameters SI (nominal OS4 values)."""

    z_ref: float = -5.0
    kp: float = 4.0
    kd: float = 3.0
    m: float = 0.53
    b: float = 3.13e-5
    g: float = 9.81
    omega_max: float = 600.0

    def controls(self, s: messages.StateSample) -> list[float]:
        phi, theta, _ = s.euler
        az = -self.kp * (s.position[2] - self.z_ref) - self.kd * s.velocity[2]
        thrust = self.m * (self.g - az) / max(0.5, math.cos(phi) * math.cos(theta))
        omega = math.sqrt(max(thrust, 0.0) / (4.0 * self.b))
        u = omega / self.omega_max
        return [u, u, u, u]


@dataclass
class HoverAutopilot:
    """Client of one vehicle's HIL link (sysid ``sysid``, component 1)."""

    port: int
    sysid: int = 1
    host: str = "127.0.0.1"
    law: HoverLaw = field(default_factory=HoverLaw)
    home: Home = DEFAULT_HOME
    before_answer: Callable[[int, bytes], bytes] | None = None
    sock: socket.socket | None = None
    answered: int = 0
    states: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.encoder = framing.Encoder(self.sysid, messages.AUTOPILOT_COMPONENT_ID)
        self.parser = framing.FrameParser(accept_sysid=self.sysid)
        self.last_state: messages.StateSample | None = None
        self.sensors_seen = 0
        self.repeats = 0
        self.gps_seen = 0
        self.heartbeats_seen = 0

    def connect(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.sock = socket.create_connection((self.host, self.port), timeout=2.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.02)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(5.0)
        self.parser.reset()

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def fly(self, until_t: float, answer: bool = True) -> messages.StateSample | None:
        """Answer state frames until one stamped ≥ ``until_t`` [s] arrives (that one is not answered).

        Returns the last state received, or None when the gateway closed the link first.
        """
        last_t = -1
        while True:
            try:
                data = self.sock.recv(65536)
            except (ConnectionResetError, TimeoutError, socket.timeout):
                return self.last_state
            if not data:
                return self.last_state
            for frame in self.parser.feed(data):
                if frame.msgid == messages.MSG_HIL_SENSOR:
                    self.sensors_seen += 1
                elif frame.msgid == messages.MSG_HIL_GPS:
                    self.gps_seen += 1
                elif frame.msgid == messages.MSG_HEARTBEAT:
                    self.heartbeats_seen += 1
                elif frame.msgid == messages.MSG_HIL_STATE_QUATERNION:
                    s = messages.decode_hil_state_quaternion(frame.payload, self.home)
                    if s.time_usec == last_t:
                        self.repeats += 1
                    else:
                        self.states.append(s)
                    last_t = s.time_usec
                    self.last_state = s
                    if s.time_usec >= round(until_t * 1e6):
                        return s
                    if answer:
                        self._answer(s)

    def _answer(self, s: messages.StateSample) -> None:
        frame = messages.encode_hil_actuator_controls(self.encoder, s.time_usec, self.law.controls(s))
        if self.before_answer is not None:
            frame = self.before_answer(self.answered, frame)
        self.answered += 1
        if frame:
            self.sock.sendall(frame)
