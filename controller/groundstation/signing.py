"""MAVLink 2 message signing of a vehicle's ground-station link (pymavlink's implementation).

The key is 32 bytes. A passphrase (str) is turned into a key by SHA-256, as MAVProxy's
``signing setup PASSPHRASE`` and QGroundControl do, so the same passphrase works on both
ends. With a key, everything the vehicle sends is signed, and signed messages are checked.
Unsigned (or wrongly signed) messages still reach the link so that it can answer them
(a ``COMMAND_ACK`` DENIED says why); when signing is required the link refuses them.
"""

from __future__ import annotations

import hashlib
import time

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


def enable(mav: mavlink.MAVLink, key: bytes, link_id: int) -> None:
    """Sign what ``mav`` sends and check what it parses; unsigned messages are let through to be judged."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id & 0xFF
    mav.signing.timestamp = signing_timestamp()
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True


def is_trusted(msg: mavlink.MAVLink_message, require: bool) -> bool:
    """Whether a parsed message may act on the vehicle: signed with our key, or signing not required."""
    if not require:
        return True
    return bool(getattr(msg, "_signed", False)) or msg.get_msgId() in UNSIGNED_ALLOWED
