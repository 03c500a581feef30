"""MAVLink 2 message signing of a vehicle's ground-station link (pymavlink's implementation).

The key is 32 bytes. A passphrase (str) is turned into a key by SHA-256, as MAVProxy's
``signing setup PASSPHRASE`` and QGroundControl do, so the same passphrase works on both
ends. With a key, everything the vehicle sends is signed, and signed messages are checked.
Unsigned (or wrongly signed) messages still reach the link so that it can answer them
(a ``COMMAND_ACK`` DENIED says why); when signing is required the link refuses them.

Replay protection is the process's, not a socket's: every channel of every vehicle of a
controller process checks incoming timestamps against one :class:`ReplayGuard`, so a signed
message captured on one port is refused when sent again to the vehicle's other port or to
another vehicle. The signature is verified *before* any replay state changes: pymavlink's own
``check_signature`` stores a new stream's timestamp first, so one forged frame stamped years
ahead would lock the real ground station out; :func:`enable` replaces that check on the
receiving codec.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

#: Seconds between the UNIX epoch and MAVLink's signing epoch, 2015-01-01.
SIGNING_EPOCH = 1420070400
#: Messages accepted unsigned even when signing is required (PX4 accepts these too).
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def signing_key(key: bytes | str) -> bytes:
    """A 32-byte signing key from raw bytes or a passphrase.

    Raises
    ------
    ValueError
        For bytes of another length than 32, or an empty passphrase.
    """
    if isinstance(key, str):
        if not key:
            raise ValueError("signing_key: the passphrase is empty")
        return hashlib.sha256(key.encode("utf-8")).digest()
    if len(key) != 32:
        raise ValueError(f"signing_key: a raw key has 32 bytes, got {len(key)} (or pass a passphrase str)")
    return bytes(key)


def parse_key(text: str) -> bytes:
    """The 32-byte key a user typed: 64 hex digits are the key itself, anything else a passphrase (SHA-256).

    Raises
    ------
    ValueError
        For an empty text.
    """
    text = text.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return signing_key(text)


def signing_timestamp(unix_time: float | None = None) -> int:
    """Signing timestamp (10 µs units since 2015-01-01) for a UNIX time [s], default now."""
    now = time.time() if unix_time is None else unix_time
    return int(max(now - SIGNING_EPOCH, 0.0) * 100_000)


#: how far behind the newest accepted timestamp of its stream a signed message may be and still
#: be accepted once [10 µs units]: messages sent by one ground station to several sockets of the
#: process are read socket by socket, not in the order they were sent
REPLAY_WINDOW = 100_000  # 1 s
#: a stream never seen before is accepted when at most this far behind our own clock (MAVLink's rule)
NEW_STREAM_LAG = 6_000_000  # 1 min
#: most timestamps kept per stream inside the window (a bound on memory, whatever arrives)
_MAX_SEEN = 4096


class ReplayGuard:
    """Which signed timestamps each stream ``(link_id, system, component)`` has used, for every
    channel that shares the guard (all ground-station channels of a process).

    A timestamp is fresh when it is newer than the stream's newest, or inside
    :data:`REPLAY_WINDOW` below it and not seen before; a new stream may start at most
    :data:`NEW_STREAM_LAG` behind ``now``. Only messages whose signature is already verified
    are passed here, so nothing a forger sends changes the state.
    """

    def __init__(self, window: int = REPLAY_WINDOW) -> None:
        self.window = window
        self._streams: dict[tuple[int, int, int], tuple[int, set[int]]] = {}
        self.replays = 0

    def fresh(self, stream: tuple[int, int, int], timestamp: int, now: int) -> bool:
        """Record ``timestamp`` [10 µs since 2015] of ``stream`` and say whether it was fresh."""
        entry = self._streams.get(stream)
        if entry is None:
            if timestamp + NEW_STREAM_LAG < now:
                self.replays += 1
                return False
            self._streams[stream] = (timestamp, {timestamp})
            return True
        newest, seen = entry
        if timestamp > newest:
            if len(seen) >= _MAX_SEEN or newest - min(seen) > self.window:
                seen = {t for t in seen if t > timestamp - self.window}
            seen.add(timestamp)
            self._streams[stream] = (timestamp, seen)
            return True
        if timestamp <= newest - self.window or timestamp in seen or len(seen) >= _MAX_SEEN:
            self.replays += 1
            return False
        seen.add(timestamp)
        return True


def signature_checker(mav: mavlink.MAVLink, key: bytes, guard: ReplayGuard) -> Callable[[bytearray, int, int], bool]:
    """A ``check_signature(msgbuf, srcSystem, srcComponent)`` for codec ``mav``: the signature
    first (constant time), then the timestamp against ``guard``; only a verified, fresh message
    moves ``mav``'s own signing timestamp."""

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        expected = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            return False
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        if not guard.fresh((msgbuf[-13], src_system, src_component), timestamp, mav.signing.timestamp):
            return False
        mav.signing.timestamp = max(mav.signing.timestamp, timestamp)
        return True

    return check_signature


def enable(mav: mavlink.MAVLink, key: bytes, link_id: int, guard: ReplayGuard | None = None) -> None:
    """Sign what ``mav`` sends and check what it parses; unsigned messages are let through to be judged.

    ``guard`` holds the replay state shared with the process's other channels (a new one for
    ``mav`` alone when None).
    """
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id & 0xFF
    mav.signing.timestamp = signing_timestamp()
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
    # an instance attribute: pymavlink's parser calls self.check_signature(...)
    mav.check_signature = signature_checker(mav, key, guard if guard is not None else ReplayGuard())


def is_trusted(msg: mavlink.MAVLink_message, require: bool) -> bool:
    """Whether a parsed message may act on the vehicle: signed with our key, or signing not required."""
    if not require:
        return True
    return bool(getattr(msg, "_signed", False)) or msg.get_msgId() in UNSIGNED_ALLOWED
