"""The ground-station face of one vehicle: PX4's side of the MAVLink link to GCS and offboard API.

The controller process owns one :class:`GroundLink` per vehicle and, every control step,
calls :meth:`GroundLink.poll` (read and answer every datagram, without blocking) and
:meth:`GroundLink.publish` (send the streams that are due). Requests reach the process through
the :class:`~quadcosim.controller.groundstation.vehicle_api.VehicleCommands` it implements.

UDP, as PX4 SITL (DESIGN.md; ports from :mod:`quadcosim.core.ports`, all moved by ``offset``):

- ground stations: from local ``18570 + i`` to ``14550`` — QGroundControl and MAVProxy listen
  there and tell the vehicles apart by system id;
- offboard API: for the first ten vehicles from local ``14580 + i`` to ``14540 + i`` (where
  MAVSDK listens); beyond ten from a configurable base.

Like PX4, the link also answers whoever writes to it: the address a datagram came from
becomes a partner of that link and gets the streams too (until silent for 15 s), so a ground
station on another port works (e.g. MAVProxy ``--master=udpout:127.0.0.1:18570``).

Use (one link per vehicle, all in the controller process's thread; the link is not
thread-safe)::

    link = GroundLink(sysid=i + 1, commands=vehicle_i, offset=run_offset)
    link.register_param(Parameter("FORM_SPACING", get_spacing, set_spacing, ParamKind.FLOAT, 1.0, 50.0, "m"))
    while flying:                       # every control step
        link.poll()                     # answers requests, calls vehicle_i's VehicleCommands
        if link.due():                  # a stream is due: only then build the snapshot
            link.publish(VehicleSnapshot(sysid=i + 1, t_sim=t, position=..., ...))
    link.close()

The vehicle's PX4 parameters (:mod:`.px4_params`, over the :class:`.FlightSettings` it shares
with the vehicle's mode logic) act as in PX4, and any change of a parameter, by whatever route
(``PARAM_SET``, a command such as the formation shape, the vehicle itself), is broadcast as
``PARAM_VALUE`` to every partner. What the link itself does, as PX4:

- pre-flight disarm: armed on the ground without taking off for ``COM_DISARM_PRFLT`` seconds
  (default 10, simulation time; <= 0 off) → disarm, with a STATUSTEXT warning (:mod:`.auto_disarm`);
- home: ``HOME_POSITION`` is sent as soon as home moves (the vehicle sets it where it arms);
- geofence: the uploaded fence (:mod:`.geofence`: inclusion / exclusion polygons and circles)
  and ``GF_MAX_HOR_DIST`` / ``GF_MAX_VER_DIST`` are checked on every published state; a breach
  of an armed vehicle in the air sends PX4's CRITICAL STATUSTEXT and triggers ``GF_ACTION``
  (0 none, 1 warning, 2 hold, 3 return, 4 terminate: rotors off, 5 land) once per breach;
- manual control loss (``COM_RC_LOSS_T``): the sticks are centred and ``NAV_RCL_ACT`` is
  triggered in flight (1 hold, 2 return, 3 land, 5 terminate, 6 disarm, 7 hold only from a
  manual mode, without failsafe);
- ground-station loss: no ``HEARTBEAT`` of a ground station (``MAV_TYPE_GCS``) for
  ``COM_DL_LOSS_T`` wall seconds after one was seen → ``NAV_DLL_ACT`` in flight (0 off, the
  default; 1 hold, 2 return, 3 land, 5 terminate, 6 disarm);
- battery: crossing ``BAT_LOW_THR`` / ``BAT_CRIT_THR`` / ``BAT_EMERGEN_THR`` warns, and
  ``COM_LOW_BAT_ACT`` lands (2) or returns then lands (3).

Rally point lists are stored and returned, not flown (:mod:`.mission`).

Timing of everything a ground station sees (stream rates, heartbeat, failsafes, retries) is
on the wall clock ``clock`` (seconds), also when the simulation runs faster than real time;
message timestamps are simulation time (the vehicle's boot clock, as PX4 in lockstep).
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadcosim.core import ports
from quadcosim.core.link.fast import load_native

from quadcosim.controller.groundstation import commands as cmd
from quadcosim.controller.groundstation import mission as mission_mod
from quadcosim.controller.groundstation import ftp, geofence, offboard, params, px4_modes, signing, telemetry_streams
from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.auto_disarm import AutoDisarm
from quadcosim.controller.groundstation.flight_settings import FlightSettings
from quadcosim.controller.groundstation.params import Parameter
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.px4_params import px4_parameters
from quadcosim.controller.groundstation.vehicle_api import LandedState
from quadcosim.controller.groundstation.vehicle_api import Outcome, VehicleCommands, VehicleSnapshot

log = logging.getLogger(__name__)

PEER_TIMEOUT = 15.0
MAX_DATAGRAM = 65535
#: Most datagrams and bytes one poll of a channel reads and handles. Beyond them up to
#: FLOOD_DRAIN more datagrams are read unparsed and dropped (``stats["flood_dropped"]``); the
#: rest waits in the kernel's socket buffer, which drops what it cannot hold. So a flood of the
#: ground-link ports costs the control loop a bounded time per step and can never starve it.
POLL_DATAGRAMS = 16
POLL_BYTES = 16 * 1024
FLOOD_DRAIN = 256
#: Longest datagram parsed: a MAVLink 2 frame is at most 280 bytes and ground stations send one
#: or a few per datagram; a longer one is dropped unparsed (``stats["oversized"]``).
MAX_PARSED_DATAGRAM = 2048
STATUSTEXT_LEN = 50
#: Wall-clock period [s] of the scan for parameters changed by the vehicle itself (PX4 sends such
#: changes within a few milliseconds; a changed value is also sent right after any request).
PARAM_SCAN_PERIOD = 0.1
#: NAV_RCL_ACT / NAV_DLL_ACT values → failsafe action, and GF_ACTION's (0 none, 1 warning only)
LOSS_ACTIONS = {1: "hold", 2: "return", 3: "land", 5: "terminate", 6: "disarm"}
GF_ACTIONS = {2: "hold", 3: "return", 4: "terminate", 5: "land"}
#: Requests after which the parameters are scanned for changes at once (a command may change one).
PARAM_TOUCHING = frozenset({"COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "SET_MODE"})
#: Home moves by more than this [m] or [rad] before HOME_POSITION is sent again at once.
HOME_MOVED = 1e-3
#: A repeated identical STATUSTEXT is sent at most once per this wall-clock interval [s].
STATUSTEXT_REPEAT = 1.0
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF  # 0.1.0, release (PX4's packing)

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE  # fences are stored and enforced (GF_ACTION)
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY  # the protocol: rally points are stored, not flown
)

Address = tuple[str, int]

#: the compiled framing of the links' messages (``_gcs``, C on the generated MAVLink headers), or
#: None: ``QUADCOSIM_NATIVE=0`` (or a checkout without ``pip install -e .``) frames with
#: pymavlink's own ``msg.pack``, the reference (see :func:`pack_message`)
_native_gcs = load_native("quadcosim.controller.groundstation._gcs", "ground-station framing")


def pack_message(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bytes:
    """``msg.pack(mav)``: the frame of ``msg`` with ``mav``'s sequence number and ids, the
    same bytes whichever path framed it.

    Unsigned links are framed by the compiled ``_gcs.pack``; it leaves to pymavlink (its bytes,
    or its error) anything struct would not take as it is, and signed links always go to
    pymavlink (the signature, its timestamp and link id are pymavlink's state)."""
    if _native_gcs is not None and not mav.signing.sign_outgoing:
        buf = _native_gcs.pack(msg, mav.seq, mav.srcSystem, mav.srcComponent)
        if buf is not None:
            return buf
    return msg.pack(mav)


@dataclass
class _Channel:
    """One UDP socket with its codec, its stream schedule and its partners."""

    name: str
    sock: socket.socket
    tx: mavlink.MAVLink
    rx: mavlink.MAVLink
    remote: Address
    schedule: telemetry_streams.Schedule
    peers: dict[Address, float] = field(default_factory=dict)

    def destinations(self, now: float) -> list[Address]:
        for addr in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT]:
            del self.peers[addr]
        return [self.remote] + [a for a in self.peers if a != self.remote]


def _codec(sysid: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPONENT_ID)
    mav.robust_parsing = True
    return mav


def _reset_parser(mav: mavlink.MAVLink) -> int:
    """Drop a partial packet left by a datagram (a datagram holds whole packets); return its length."""
    left = len(mav.buf) - mav.buf_index
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    return left


class GroundLink:
    """PX4-style autopilot side of vehicle ``sysid``'s ground-station links.

    Parameters
    ----------
    sysid : MAVLink system id, vehicle index + 1 (component id is 1)
    commands : the process's implementation of the vehicle's commands
    offset : the run's port offset
    bind : local address of both sockets (loopback by default: ground stations on this machine)
    signing_key : MAVLink 2 signing key, 32 bytes or a passphrase; None for no signing
    require_signing : refuse unsigned / wrongly signed messages (commands get DENIED)
    clock : wall clock [s]
    instance : vehicle index for the ports, default ``sysid - 1``
    remote_host : where ground stations and the offboard API listen
    offboard_base : base of the offboard ports beyond the tenth vehicle (see ``quadcosim.core.ports``)
    battery : energy model used when snapshots carry no battery state
    replay_guard : replay state of signed messages shared with the process's other links (by
        default this link's two channels share one)
    settings : the PX4 parameters of the vehicle, shared with its mode logic; default: the
        ``settings`` of ``commands`` if it has one (:class:`~.commanded.CommandedVehicle`), else PX4's

    Raises
    ------
    ValueError
        For a bad sysid, or ``require_signing`` without a key.
    OSError
        When a port is taken; the message names it and suggests a port offset.
    """

    def __init__(
        self,
        sysid: int,
        commands: VehicleCommands,
        offset: int = 0,
        bind: str = "127.0.0.1",
        signing_key: bytes | str | None = None,
        require_signing: bool = False,
        clock: Callable[[], float] = time.monotonic,
        *,
        instance: int | None = None,
        remote_host: str = "127.0.0.1",
        offboard_base: int = 24540,
        battery: Battery | None = None,
        replay_guard: signing.ReplayGuard | None = None,
        settings: FlightSettings | None = None,
    ) -> None:
        if not isinstance(sysid, int) or not 1 <= sysid <= 255:
            raise ValueError(f"GroundLink sysid = {sysid!r}: must be an int in 1..255 (vehicle index + 1)")
        if require_signing and signing_key is None:
            raise ValueError("GroundLink require_signing=True needs a signing_key (32 bytes or a passphrase)")
        self.sysid = sysid
        self.commands = commands
        self.clock = clock
        self.require_signing = require_signing
        self.instance = sysid - 1 if instance is None else instance
        self._key = None if signing_key is None else signing.signing_key(signing_key)
        self.replay_guard = replay_guard if replay_guard is not None else signing.ReplayGuard()
        self.stats: dict[str, int] = {
            "received": 0, "garbage": 0, "not_for_us": 0, "refused_unsigned": 0, "handler_errors": 0,
            "sent": 0, "send_errors": 0, "setpoints_refused": 0, "manual_clamped": 0,
            "datagrams": 0, "flood_dropped": 0, "oversized": 0,
        }
        self._scratch = bytearray(MAX_DATAGRAM)
        now = clock()
        self._t0 = now
        local_off, remote_off = ports.offboard_ports(self.instance, offset, extra_base=offboard_base)
        self.channels: list[_Channel] = []
        try:
            self.channels.append(self._open("gcs", bind, ports.gcs_local_port(self.instance, offset),
                                            (remote_host, ports.gcs_port(offset)), telemetry_streams.GCS_INTERVALS, now))
            self.channels.append(self._open("offboard", bind, local_off, (remote_host, remote_off),
                                            telemetry_streams.OFFBOARD_INTERVALS, now))
        except OSError:
            self.close()
            raise
        self.snapshot: VehicleSnapshot | None = None
        self.battery = battery or Battery()
        own = getattr(commands, "settings", None)
        self.settings = settings if settings is not None else (own if isinstance(own, FlightSettings) else FlightSettings())
        self.params = params.ParamTable()
        self.offboard_failsafe = offboard.OffboardFailsafe()
        self.manual_watch = offboard.ManualWatch()
        self.auto_disarm = AutoDisarm()
        self._register_link_params()
        self._param_watch = params.ChangeWatch(self.params)
        self._param_scan_at = now
        self._params_touched = False
        self.mission = mission_mod.MissionProtocol(
            commands.mission_set, commands.mission_clear, self._send_token, self._refusal,
            lambda text: self.statustext(text, mavlink.MAV_SEVERITY_INFO))
        self._fence = geofence.Fence()
        self._fence_items: list | None = None
        self.breaches = geofence.BreachWatch()
        self._home_sent: tuple[float, ...] | None = None
        self._gcs_heartbeat: float | None = None
        self._gcs_lost = False
        self._battery_level = 0  # 0 ok, 1 low, 2 critical, 3 emergency
        self._recent_text: dict[str, float] = {}
        self._text_id = 0
        self._failsafe = False
        self._handlers = self._make_handlers()

    # --- sockets --------------------------------------------------------------------------
    def _open(self, name: str, bind: str, port: int, remote: Address, intervals: Mapping[int, float],
              now: float) -> _Channel:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((bind, port))
        except OSError as exc:
            sock.close()
            raise OSError(exc.errno, f"GroundLink sysid {self.sysid}: cannot bind {name} port {bind}:{port} "
                                     f"({exc.strerror}); is another run using it? choose another port offset") from None
        sock.setblocking(False)
        tx, rx = _codec(self.sysid), _codec(self.sysid)
        if self._key is not None:
            link_id = 2 * (self.instance % 128) + len(self.channels)
            signing.enable(tx, self._key, link_id)
            signing.enable(rx, self._key, link_id, self.replay_guard)
        return _Channel(name, sock, tx, rx, remote, telemetry_streams.Schedule(intervals, now))

    @property
    def local_ports(self) -> dict[str, int]:
        """Local UDP port of each link, by name ("gcs", "offboard")."""
        return {ch.name: ch.sock.getsockname()[1] for ch in self.channels}

    def close(self) -> None:
        """Close the sockets (idempotent)."""
        for ch in self.channels:
            ch.sock.close()

    def __enter__(self) -> "GroundLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, ch: _Channel, msg: mavlink.MAVLink_message, addr: Address | None = None,
              dests: list[Address] | None = None) -> None:
        """``msg`` on channel ``ch`` to ``addr``, else to ``dests`` (default: the channel's destinations now)."""
        buf = pack_message(msg, ch.tx)
        ch.tx.seq = (ch.tx.seq + 1) % 256
        if addr is not None:
            dests = [addr]
        elif dests is None:
            dests = ch.destinations(self.clock())
        for dest in dests:
            try:
                ch.sock.sendto(buf, dest)
                self.stats["sent"] += 1
            except OSError as exc:  # e.g. ICMP port unreachable from an earlier datagram
                self.stats["send_errors"] += 1
                log.debug("sysid %d %s: send to %s failed: %s", self.sysid, ch.name, dest, exc)

    def _send_token(self, token: tuple[int, Address], msg: mavlink.MAVLink_message) -> None:
        self._send(self.channels[token[0]], msg, token[1])

    def _broadcast(self, msg: mavlink.MAVLink_message) -> None:
        for ch in self.channels:
            self._send(ch, msg)

    # --- parameters of the link itself -----------------------------------------------------
    def _register_link_params(self) -> None:
        rows = px4_parameters(self.settings, sysid=self.sysid, offboard_failsafe=self.offboard_failsafe,
                              manual_watch=self.manual_watch, auto_disarm=self.auto_disarm, battery=self.battery)
        for row in rows:
            self.params.register(row)

    def register_param(self, param: Parameter) -> None:
        """Add one of the process's settings to the vehicle's parameter table (see :mod:`.params`)."""
        self.params.register(param)

    def _broadcast_changed_params(self) -> None:
        """PARAM_VALUE to every partner for each parameter changed since the last scan (PX4's broadcast)."""
        for name in self._param_watch.changed():
            self._broadcast(params.param_value_message(self.params, name))

    # --- STATUSTEXT -------------------------------------------------------------------------
    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Send a message to every ground station; long texts go in 50-character chunks."""
        now = self.clock()
        key = f"{severity}:{text}"
        if now - self._recent_text.get(key, -math.inf) < STATUSTEXT_REPEAT:
            return
        self._recent_text[key] = now
        if len(self._recent_text) > 64:
            self._recent_text = {k: t for k, t in self._recent_text.items() if now - t < STATUSTEXT_REPEAT}
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            self._broadcast(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # a full last chunk needs an empty one to end the text
        for seq, chunk in enumerate(chunks):
            self._broadcast(mavlink.MAVLink_statustext_message(severity, chunk, self._text_id, seq))

    def _refusal(self, reason: str) -> None:
        log.info("sysid %d refused: %s", self.sysid, reason)
        self.statustext(reason, mavlink.MAV_SEVERITY_WARNING)

    # --- receiving --------------------------------------------------------------------------
    def poll(self, read: bool = True) -> int:
        """Read the waiting datagrams on both links and answer them, then run the link's timers;
        never blocks.

        At most :data:`POLL_DATAGRAMS` datagrams and :data:`POLL_BYTES` bytes per channel are
        handled, the excess dropped and counted (see :data:`FLOOD_DRAIN`). Returns the number of
        messages handled. Garbage is counted in ``stats["garbage"]`` and dropped; a failing
        handler is logged and counted, never raised. ``read=False`` runs the timers only (a
        caller that polled the sockets itself and found nothing waiting: no system call here).
        """
        handled = 0
        for index, ch in enumerate(self.channels if read else ()):
            datagrams, size = 0, 0
            while True:
                if datagrams >= POLL_DATAGRAMS or size >= POLL_BYTES:
                    self._drain(ch)
                    break
                try:
                    data, addr = ch.sock.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:
                    continue  # ICMP from a partner that is not listening yet
                except OSError as exc:
                    log.warning("sysid %d %s: receive failed: %s", self.sysid, ch.name, exc)
                    break
                datagrams += 1
                size += len(data)
                if len(data) > MAX_PARSED_DATAGRAM:
                    self.stats["oversized"] += 1
                    continue
                self.stats["datagrams"] += 1
                handled += self._datagram(index, ch, data, addr)
        self._timers()
        return handled

    def _drain(self, ch: _Channel) -> None:
        """Read and drop up to FLOOD_DRAIN waiting datagrams of a flooded channel, unparsed."""
        for _ in range(FLOOD_DRAIN):
            try:
                ch.sock.recv_into(self._scratch)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # ICMP errors of earlier sends; nothing to drop
            self.stats["flood_dropped"] += 1

    def _datagram(self, index: int, ch: _Channel, data: bytes, addr: Address) -> int:
        try:
            msgs = ch.rx.parse_buffer(data) or []
        except mavlink.MAVError as exc:
            msgs = []
            self.stats["garbage"] += 1
            log.debug("sysid %d %s: bad datagram from %s: %s", self.sysid, ch.name, addr, exc)
        if _reset_parser(ch.rx):
            self.stats["garbage"] += 1
        handled = 0
        for msg in msgs:
            # pymavlink hands on a frame of an id its dialect lacks (MAVLink_unknown, "UNKNOWN_<id>")
            # without a CRC check, since the check needs the message's CRC extra: random bytes
            # often "parse" so. Nothing can be verified of such a frame, so it is garbage and
            # makes no peer.
            if msg.get_type() == "BAD_DATA" or isinstance(msg, mavlink.MAVLink_unknown):
                self.stats["garbage"] += 1
                continue
            self.stats["received"] += 1
            ch.peers[addr] = self.clock()
            try:
                self._dispatch(index, ch, msg, addr)
                handled += 1
            except Exception:  # one bad request must not take down the vehicle's autopilot
                self.stats["handler_errors"] += 1
                log.exception("sysid %d: handling %s failed", self.sysid, msg.get_type())
        return handled

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", None)
        if target is None and msg.get_type() == "MANUAL_CONTROL":
            target = msg.target
        if target is not None and target not in (0, self.sysid):
            return False
        comp = getattr(msg, "target_component", None)
        return comp is None or comp in (0, COMPONENT_ID)

    def _dispatch(self, index: int, ch: _Channel, msg: mavlink.MAVLink_message, addr: Address) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS and signing.is_trusted(msg, self.require_signing):
                self._gcs_heartbeat = self.clock()
            return
        if kind in PARAM_TOUCHING:
            self._params_touched = True
        if not self._for_us(msg):
            self.stats["not_for_us"] += 1
            return
        req = _Request(index, ch, addr, (msg.get_srcSystem(), msg.get_srcComponent()), self.clock())
        if not signing.is_trusted(msg, self.require_signing):
            self.stats["refused_unsigned"] += 1
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._ack(req, msg.command, Outcome.denied("refused: message signing is required"))
            else:
                self._refusal(f"refused unsigned {kind}: signing is required")
            return
        handler = self._handlers.get(kind)
        if handler is None:
            log.debug("sysid %d: %s ignored", self.sysid, kind)
            return
        handler(req, msg)

    def _reply(self, req: "_Request", msg: mavlink.MAVLink_message) -> None:
        self._send(req.ch, msg, req.addr)

    def _make_handlers(self) -> dict[str, Callable[["_Request", Any], None]]:
        m = self.mission
        return {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": lambda r, msg: [self._reply(r, v) for v in params.handle_request_list(self.params)],
            "PARAM_REQUEST_READ": lambda r, msg: self._on_param(r, params.handle_request_read(self.params, msg)),
            "PARAM_SET": lambda r, msg: self._on_param(r, params.handle_set(self.params, msg)),
            "MISSION_REQUEST_LIST": lambda r, msg: m.on_request_list(r.token, r.partner, msg),
            "MISSION_REQUEST_INT": lambda r, msg: m.on_request(r.token, r.partner, msg),
            "MISSION_REQUEST": lambda r, msg: m.on_request(r.token, r.partner, msg),
            "MISSION_COUNT": lambda r, msg: m.on_count(r.token, r.partner, msg, r.now),
            "MISSION_ITEM_INT": lambda r, msg: m.on_item(r.token, r.partner, msg, r.now),
            "MISSION_ITEM": lambda r, msg: m.on_item(r.token, r.partner, msg, r.now),
            "MISSION_CLEAR_ALL": lambda r, msg: m.on_clear_all(r.token, r.partner, msg),
            "MISSION_ACK": lambda r, msg: m.on_ack(r.token, msg),
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_setpoint,
            "MANUAL_CONTROL": self._on_manual,
            "FILE_TRANSFER_PROTOCOL": lambda r, msg: self._reply(r, ftp.nak_reply(msg)),
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
        }

    def _on_param(self, req: "_Request", answer: params.Answer) -> None:
        for reply in answer.replies:
            self._reply(req, reply)
        if answer.text:
            log.info("sysid %d parameters: %s", self.sysid, answer.text)
            self.statustext(answer.text, answer.severity)

    def _on_mission_set_current(self, req: "_Request", msg: Any) -> None:
        outcome = self.commands.mission_set_current(int(msg.seq))
        if outcome.accepted:
            self._reply(req, mavlink.MAVLink_mission_current_message(msg.seq, self.mission.count))
        else:
            self._refusal(f"mission set current {msg.seq}: {outcome.reason}")

    def _on_set_mode(self, req: "_Request", msg: Any) -> None:
        """The deprecated SET_MODE message: DO_SET_MODE without an ACK."""
        main, sub = px4_modes.decode_custom_mode(msg.custom_mode)
        request = cmd.CommandRequest(mavlink.MAV_CMD_DO_SET_MODE, (msg.base_mode, main, sub, 0.0, 0.0, 0.0, 0.0))
        outcome = cmd.dispatch(request, self.commands, _Services(self, req.ch))
        if not outcome.accepted:
            self._refusal(outcome.reason)

    def _on_manual(self, req: "_Request", msg: Any) -> None:
        manual, clamped = offboard.manual_from_message(msg)
        self.manual_watch.on_sample(req.now)
        outcome = self.commands.manual_input(manual)
        if clamped:
            self.stats["manual_clamped"] += 1
            self._refusal("manual control axis out of range: clamped to [-1000, 1000] (z 0..1000)")
        if not outcome.accepted:
            self._refusal(f"manual control refused: {outcome.reason}")

    def _on_timesync(self, req: "_Request", msg: Any) -> None:
        if msg.tc1 == 0:  # a request; tc1 != 0 is someone's answer
            self._reply(req, mavlink.MAVLink_timesync_message(self._time_ns(), msg.ts1))

    def _on_ping(self, req: "_Request", msg: Any) -> None:
        if msg.target_system == 0:  # a request; addressed pings are answers
            self._reply(req, mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, *req.partner))

    def _time_ns(self) -> int:
        if self.snapshot is not None:
            return int(self.snapshot.t_sim * 1e9)
        return int((self.clock() - self._t0) * 1e9)

    # --- commands ---------------------------------------------------------------------------
    def _ack(self, req: "_Request", command: int, outcome: Outcome) -> None:
        self._reply(req, mavlink.MAVLink_command_ack_message(command, outcome.result, 0, 0, *req.partner))
        if outcome.result == mavlink.MAV_RESULT_UNSUPPORTED:
            log.debug("sysid %d: %s", self.sysid, outcome.reason)
        elif not outcome.accepted:
            self._refusal(outcome.reason or f"command {command} refused (result {outcome.result})")

    def _on_command(self, req: "_Request", msg: Any) -> None:
        request = cmd.CommandRequest.from_message(msg)
        services = _Services(self, req.ch)
        outcome = cmd.dispatch(request, self.commands, services)
        self._ack(req, request.command, outcome)
        for reply in services.after_ack:
            self._reply(req, reply)

    def autopilot_version(self) -> mavlink.MAVLink_message:
        """``AUTOPILOT_VERSION``: only capabilities the link really has."""
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5143_0000_0000 + self.sysid, [0] * 18)

    # --- offboard ---------------------------------------------------------------------------
    def _on_setpoint(self, req: "_Request", msg: Any) -> None:
        snap = self.snapshot
        try:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                setpoint = offboard.setpoint_from_local(msg, float(snap.euler[2]) if snap is not None else 0.0)
            else:
                if snap is None:
                    raise offboard.SetpointError("global set-point before the vehicle has a position")
                setpoint = offboard.setpoint_from_global(msg, snap.home, snap.home[2] - float(snap.home_ned[2]))
        except offboard.SetpointError as exc:
            self.stats["setpoints_refused"] += 1
            self._refusal(str(exc))
            return
        outcome = self.commands.offboard_setpoint(setpoint)
        if outcome.accepted:
            self.offboard_failsafe.on_setpoint(req.now)
        else:
            self.stats["setpoints_refused"] += 1
            self._refusal(f"set-point refused: {outcome.reason}")

    def _timers(self) -> None:
        now = self.clock()
        self.mission.tick(now)
        if self._params_touched or now >= self._param_scan_at:
            self._params_touched = False
            self._param_scan_at = now + PARAM_SCAN_PERIOD
            self._broadcast_changed_params()
        manual_lost = self.manual_watch.lost(now)
        if manual_lost:
            self.commands.manual_input(None)
            self._refusal("manual control lost: sticks centred")
        snap = self.snapshot
        if snap is None:
            return
        if manual_lost:
            self._manual_loss_action(snap)
        self._watch_ground_station(now, snap)
        if self.auto_disarm.check(snap.t_sim, snap.armed, snap.landed_state):
            outcome = self.commands.disarm(False)
            if outcome.accepted:
                self.statustext(f"auto-disarm: no takeoff in {self.auto_disarm.timeout:g} s, COM_DISARM_PRFLT",
                                mavlink.MAV_SEVERITY_WARNING)
            else:
                log.debug("sysid %d: auto-disarm refused: %s", self.sysid, outcome.reason)
        action = self.offboard_failsafe.check(now, snap.main_mode, snap.sub_mode)
        if action == "hold":
            self._failsafe = True
            if self.commands.set_mode(MainMode.AUTO, AutoSubMode.LOITER).accepted:
                self.statustext("offboard set-points lost: holding", mavlink.MAV_SEVERITY_CRITICAL)
            else:
                self.offboard_failsafe.landed = True
                self.commands.land()
                self.statustext("offboard set-points lost: hold refused, landing", mavlink.MAV_SEVERITY_CRITICAL)
        elif action == "land":
            self.commands.land()
            self.statustext("offboard set-points lost: landing", mavlink.MAV_SEVERITY_CRITICAL)
        elif self.offboard_failsafe.holding_since is None:
            self._failsafe = False

    # --- failsafes of the link ----------------------------------------------------------------
    @staticmethod
    def _flying(snap: VehicleSnapshot) -> bool:
        return snap.armed and snap.landed_state != LandedState.ON_GROUND

    def _failsafe_action(self, action: str, why: str) -> None:
        """Run a failsafe action ("hold", "return", "land", "terminate", "disarm") and say so."""
        c = self.commands
        calls = {
            "hold": lambda: c.set_mode(MainMode.AUTO, AutoSubMode.LOITER),
            "return": c.return_to_launch,
            "land": c.land,
            "terminate": lambda: c.disarm(True),
            "disarm": lambda: c.disarm(True),
        }
        outcome = calls[action]()
        if outcome.accepted:
            self.statustext(f"Failsafe: {why}, {action}", mavlink.MAV_SEVERITY_CRITICAL)
        else:
            log.info("sysid %d: failsafe %s (%s) refused: %s", self.sysid, action, why, outcome.reason)

    def _manual_loss_action(self, snap: VehicleSnapshot) -> None:
        if not self._flying(snap):
            return
        act = self.settings.rcl_action
        if act == 7:  # hold without failsafe, and only out of a manual mode
            if snap.main_mode in (MainMode.POSCTL, MainMode.ALTCTL, MainMode.MANUAL, MainMode.STABILIZED, MainMode.ACRO):
                self.commands.set_mode(MainMode.AUTO, AutoSubMode.LOITER)
            return
        if act in LOSS_ACTIONS:
            self._failsafe_action(LOSS_ACTIONS[act], "manual control lost")

    def _watch_ground_station(self, now: float, snap: VehicleSnapshot) -> None:
        seen = self._gcs_heartbeat
        if seen is None:
            return
        lost = now - seen > self.settings.dl_loss_t
        if lost and not self._gcs_lost:
            self._gcs_lost = True
            self.statustext("Connection to ground station lost", mavlink.MAV_SEVERITY_CRITICAL)
            act = self.settings.dll_action
            if act in LOSS_ACTIONS and self._flying(snap):
                self._failsafe_action(LOSS_ACTIONS[act], "ground station lost")
        elif not lost and self._gcs_lost:
            self._gcs_lost = False
            self.statustext("Data link regained", mavlink.MAV_SEVERITY_INFO)

    def _current_fence(self) -> geofence.Fence:
        items = self.mission.stored[mission_mod.FENCE]
        if items is not self._fence_items:
            self._fence_items = items
            try:
                self._fence = geofence.parse_fence(items, self.mission.origin)
            except ValueError as exc:  # checked at upload; a list set by other means may still be wrong
                log.warning("sysid %d: geofence ignored: %s", self.sysid, exc)
                self._fence = geofence.Fence()
        return self._fence

    def _check_geofence(self, snap: VehicleSnapshot) -> None:
        s = self.settings
        if s.gf_action == 0:
            self.breaches.update((), False)
            return
        found = geofence.breach(snap.position, snap.home_ned, self._current_fence(), s.gf_max_hor_dist, s.gf_max_ver_dist)
        started = self.breaches.update(found, self._flying(snap))
        for kind in started:
            self.statustext(geofence.MESSAGES[kind], mavlink.MAV_SEVERITY_CRITICAL)
        if started and s.gf_action in GF_ACTIONS:
            self._failsafe_action(GF_ACTIONS[s.gf_action], "geofence breached")

    def _check_battery(self, snap: VehicleSnapshot, remaining: float) -> None:
        s = self.settings
        level = 3 if remaining < s.bat_emergen_thr else 2 if remaining < s.bat_crit_thr else 1 if remaining < s.bat_low_thr else 0
        if level <= self._battery_level:
            self._battery_level = level  # a recharged (or re-parametrised) pack warns again later
            return
        self._battery_level = level
        texts = {1: "Low battery level, return advised", 2: "Critical battery level, landing advised",
                 3: "Emergency battery level, land immediately"}
        self.statustext(texts[level], mavlink.MAV_SEVERITY_WARNING if level == 1 else mavlink.MAV_SEVERITY_CRITICAL)
        if not self._flying(snap):
            return
        if s.low_bat_action == 2 and level >= 2:
            self._failsafe_action("land", "battery critical")
        elif s.low_bat_action == 3:
            if level == 2:
                self._failsafe_action("return", "battery critical")
            elif level == 3:
                self._failsafe_action("land", "battery emergency")

    # --- sending telemetry ------------------------------------------------------------------
    def frame(self) -> telemetry_streams.Frame:
        """What the telemetry builders read, from the last snapshot."""
        if self.snapshot is None:
            raise RuntimeError("GroundLink: no snapshot published yet")
        snap = self.snapshot
        battery = snap.battery if snap.battery is not None else self.battery.state
        s = self.settings
        fenced = s.gf_action != 0 and (bool(self._current_fence()) or s.gf_max_hor_dist > 0 or s.gf_max_ver_dist > 0)
        return telemetry_streams.Frame(snap, battery, self.mission.count, self._failsafe,
                                       (s.bat_low_thr, s.bat_crit_thr, s.bat_emergen_thr), fenced,
                                       bool(self.breaches.active))

    @property
    def next_due(self) -> float:
        """Wall-clock time [s] the next stream is due (it changes when :meth:`poll` takes a
        ``SET_MESSAGE_INTERVAL`` and when :meth:`publish` sends)."""
        return min(ch.schedule.next_due for ch in self.channels)

    def due(self) -> bool:
        """Whether a stream is due now (wall clock): a caller may build the snapshot only then.

        The energy model integrates over the time between snapshots, so publishing at the
        stream rates instead of every control step loses nothing a ground station sees.
        """
        now = self.clock()
        return any(ch.schedule.next_due <= now for ch in self.channels)

    def publish(self, snapshot: VehicleSnapshot, early: float = 0.0) -> int:
        """Take the vehicle's new state and send every stream that is due (wall clock), and
        those due within ``early`` [s] from now (streams whose due times differ by less than a
        control step go out together; each keeps its interval).

        Returns the number of datagrams sent.

        Raises
        ------
        ValueError
            If the snapshot is of another vehicle.
        """
        if snapshot.sysid != self.sysid:
            raise ValueError(f"GroundLink sysid {self.sysid} got a snapshot of sysid {snapshot.sysid}")
        self.snapshot = snapshot
        self.mission.origin = snapshot.home
        self.mission.home_alt = snapshot.home[2] - float(snapshot.home_ned[2])
        if snapshot.battery is None:
            self.battery.update(snapshot.t_sim, snapshot.rotor_speeds)
        sent_before = self.stats["sent"]
        for text in snapshot.notices:
            self.statustext(text, mavlink.MAV_SEVERITY_INFO)
        home = (*(float(v) for v in snapshot.home_ned), float(snapshot.home_yaw))
        if self._home_sent is None or max(abs(a - b) for a, b in zip(home, self._home_sent)) > HOME_MOVED:
            if self._home_sent is not None:  # PX4 sends HOME_POSITION when home changes
                self._broadcast(telemetry_streams.home_position(self.frame()))
            self._home_sent = home
        self._check_geofence(snapshot)
        battery = snapshot.battery if snapshot.battery is not None else self.battery.state
        self._check_battery(snapshot, battery.remaining)
        reached = self.mission.reached(snapshot.mission_reached)
        if reached is not None:
            self._broadcast(reached)
        now = self.clock()
        built: dict[int, mavlink.MAVLink_message] = {}
        frame = None
        for ch in self.channels:
            due = ch.schedule.due(now + early)
            dests = ch.destinations(now) if due else []
            for msg_id in due:
                if msg_id not in built:
                    frame = frame or self.frame()
                    built[msg_id] = telemetry_streams.BUILDERS[msg_id](frame)
                self._send(ch, built[msg_id], dests=dests)
        return self.stats["sent"] - sent_before


@dataclass(frozen=True, slots=True)
class _Request:
    """Where a message came from: the channel, the sender's address and ids, and when."""

    index: int
    ch: _Channel
    addr: Address
    partner: tuple[int, int]
    now: float

    @property
    def token(self) -> tuple[int, Address]:
        return (self.index, self.addr)


class _Services:
    """:class:`~.commands.LinkServices` for a command that arrived on one channel."""

    def __init__(self, link: GroundLink, ch: _Channel) -> None:
        self.link = link
        self.ch = ch
        self.after_ack: list[mavlink.MAVLink_message] = []

    def home_altitude(self) -> float:
        snap = self.link.snapshot
        if snap is None:
            raise ValueError("no vehicle state yet")
        return snap.home[2] - float(snap.home_ned[2])

    def origin(self) -> tuple[float, float, float]:
        snap = self.link.snapshot
        if snap is None:
            raise ValueError("no vehicle state yet")
        return snap.home

    def heading(self) -> float:
        snap = self.link.snapshot
        if snap is None:
            raise ValueError("no vehicle state yet")
        return float(snap.euler[2])

    def takeoff_altitude(self) -> float:
        return self.link.settings.takeoff_alt

    def offboard_stream_ok(self) -> bool:
        return self.link.offboard_failsafe.stream_ok(self.link.clock())

    def notify(self, text: str) -> None:
        self.link.statustext(text, mavlink.MAV_SEVERITY_INFO)

    def set_message_interval(self, msg_id: int, interval_us: float) -> Outcome:
        try:
            interval = self.ch.schedule.set_interval(msg_id, interval_us, self.link.clock())
        except KeyError:
            return Outcome.unsupported(f"message {msg_id} is not a stream of this vehicle")
        except ValueError as exc:
            return Outcome.denied(f"set message interval: {exc}")
        self.after_ack.append(mavlink.MAVLink_message_interval_message(msg_id, _interval_us(interval)))
        return Outcome.ok()

    def send_message_interval(self, msg_id: int) -> Outcome:
        interval = self.ch.schedule.interval(msg_id) if msg_id in telemetry_streams.BUILDERS else 0.0
        self.after_ack.append(mavlink.MAVLink_message_interval_message(msg_id, _interval_us(interval)))
        return Outcome.ok()

    def request_message(self, msg_id: int, param2: float) -> Outcome:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.after_ack.append(self.link.autopilot_version())
            return Outcome.ok()
        if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            if not math.isfinite(param2) or param2 < 0:
                return Outcome.denied(f"request MESSAGE_INTERVAL: param2 {param2} must be a message id")
            return self.send_message_interval(int(param2))
        if msg_id not in telemetry_streams.BUILDERS:
            return Outcome.unsupported(f"message {msg_id} cannot be requested")
        if self.link.snapshot is None:
            return Outcome.temporarily_rejected("no vehicle state yet")
        self.after_ack.append(telemetry_streams.BUILDERS[msg_id](self.link.frame()))
        return Outcome.ok()


def _interval_us(interval: float) -> int:
    return -1 if interval < 0 else int(round(interval * 1e6))
