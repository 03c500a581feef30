"""MAVLink 2 framing, message-agnostic: the checksum, the frame encoder, the frame readers.

No sockets and no message layouts here (those are in :mod:`quadcosim.core.link.messages`):
bytes of a payload in, a frame out, and back. Both ends of the HIL link frame with this
module — the gateway (simulator side) and the controller's autopilot (autopilot side).

Frame layout (MAVLink 2): start byte 0xFD, payload length, incompat flags, compat flags,
sequence, system id, component id, message id (3 bytes, little-endian), the payload with its
trailing zeros stripped, the CRC (2 bytes, little-endian), and 13 signature bytes when the
incompat flag ``0x01`` is set. The CRC is CRC-16/MCRF4XX (MAVLink's "x25") over every byte
after the start byte, then the message's CRC-extra byte.

Fast path
---------
The CRC is computed with :func:`binascii.crc_hqx` on bit-reversed bytes (CRC-16/MCRF4XX is
the bit-reflected form of the CRC-CCITT that ``crc_hqx`` computes) and turned into its wire
bytes by one table look-up (:data:`CRC_WIRE`); :func:`crc_bytes` is the one place that does
it. The dialect table (CRC-extra byte and full payload length of every ``common`` message) is
read from pymavlink, so frames of messages we do not use are still validated and counted. The
readers for the link's usual traffic — :func:`whole_frames` (a chunk that is a clean run of
frames) and :class:`FullFrameReader` (a chunk that is one full-length frame of one message) —
accept a subset of what :class:`FrameParser` accepts and give what it gives; on anything else
they answer None and the caller feeds the parser. The tests check the CRC against pymavlink's
and the fast readers against the parser.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from pymavlink.dialects.v20 import common as _mavlink

STX_V2 = 0xFD
#: Incompat flag: the frame is signed (13 signature bytes follow the CRC).
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
#: Bytes before the payload (start byte included) and after it (the CRC).
HEADER_LEN = 10
CRC_LEN = 2

# -- CRC-16/MCRF4XX at C speed ------------------------------------------------------------------

#: every byte value with its bits in reverse order (a translation table)
BIT_REVERSE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data: bytes | bytearray | memoryview, extra: int | None = None) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``data`` (and the CRC-extra byte if given).

    The reflected CRC equals the bit-reversal of the plain CCITT CRC (poly 0x1021) computed on
    bit-reversed bytes with the (bit-reversed, hence unchanged) seed 0xFFFF.
    """
    tail = b"" if extra is None else BIT_REVERSE[extra : extra + 1]
    return int.from_bytes(crc_bytes(bytes(data), tail), "little")


def _crc_wire_table() -> bytes:
    """Wire bytes (little-endian) of the MAVLink CRC for every value of the plain CCITT CRC of
    the bit-reversed bytes: ``CRC_WIRE[2c : 2c + 2]`` is what follows a frame whose
    ``crc_hqx`` is ``c`` (2 bytes per entry, 128 KiB)."""
    rev = BIT_REVERSE
    out = bytearray(2 * 65536)
    for c in range(65536):
        r = (rev[c & 0xFF] << 8) | rev[c >> 8]
        out[2 * c] = r & 0xFF
        out[2 * c + 1] = r >> 8
    return bytes(out)


CRC_WIRE = _crc_wire_table()


def crc_bytes(body: bytes | bytearray, extra_byte: bytes, _crc_hqx=binascii.crc_hqx, _rev=BIT_REVERSE, _wire=CRC_WIRE) -> bytes:
    """The 2 CRC bytes, as on the wire, of a frame whose bytes after the start byte up to the CRC
    are ``body``; ``extra_byte`` is the message's bit-reversed CRC-extra byte
    (:data:`CRC_EXTRA_BYTE`), or ``b""`` for none. The only place the CRC is computed."""
    c = _crc_hqx(extra_byte, _crc_hqx(body.translate(_rev), 0xFFFF)) << 1
    return _wire[c : c + 2]


# -- the dialect table ------------------------------------------------------------------------


class MessageInfo(NamedTuple):
    """What the framing needs of a message: its CRC-extra byte and full payload length."""

    crc_extra: int
    length: int  # full MAVLink 2 payload length, extensions included


#: msgid -> :class:`MessageInfo` of every message of the ``common`` dialect (from pymavlink).
DIALECT: dict[int, MessageInfo] = {
    msgid: MessageInfo(cls.crc_extra, cls.unpacker.size) for msgid, cls in _mavlink.mavlink_map.items()
}
#: msgid -> its CRC-extra byte bit-reversed (what :func:`crc_bytes` appends).
CRC_EXTRA_BYTE: dict[int, bytes] = {msgid: BIT_REVERSE[i.crc_extra : i.crc_extra + 1] for msgid, i in DIALECT.items()}
#: msgid -> (low 16 bits, high 8 bits, CRC_EXTRA_BYTE): what :meth:`Encoder.frame` looks up once.
_FRAMING = {msgid: (msgid & 0xFFFF, msgid >> 16, extra) for msgid, extra in CRC_EXTRA_BYTE.items()}

# -- frames -------------------------------------------------------------------------------------


class Frame(NamedTuple):
    """One validated MAVLink frame.

    ``payload`` is zero-padded to the message's full length (MAVLink 2 strips trailing zeros),
    so it can be unpacked with the message's fixed layout. ``raw`` is the frame as received.
    """

    msgid: int
    sysid: int
    compid: int
    seq: int
    payload: bytes
    raw: bytes


#: the header after the start byte: length, incompat, compat, seq, sysid, compid, msgid (3 bytes)
_HEADER = struct.Struct("<BBBBBBHB")
_STX = bytes((STX_V2,))


class Encoder:
    """Packs MAVLink 2 frames for one source (system, component), numbering them in sequence.

    Parameters
    ----------
    sysid : int
        Source system id (vehicle ``i`` is ``i + 1``), 1..255.
    compid : int
        Source component id (``messages.SIMULATOR_COMPONENT_ID`` or ``AUTOPILOT_COMPONENT_ID``).
    """

    __slots__ = ("sysid", "compid", "seq")

    def __init__(self, sysid: int, compid: int) -> None:
        if not 1 <= int(sysid) <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid!r}")
        if not 0 <= int(compid) <= 255:
            raise ValueError(f"compid must be in 0..255, got {compid!r}")
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.seq = 0

    def frame(self, msgid: int, payload: bytes) -> bytes:
        """Wrap a full-length ``payload`` of message ``msgid`` in an unsigned MAVLink 2 frame
        (trailing zeros stripped, one kept) with the next sequence number."""
        lo, hi, extra = _FRAMING[msgid]
        stripped = payload.rstrip(b"\x00") or payload[:1]
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        body = _HEADER.pack(len(stripped), 0, 0, seq, self.sysid, self.compid, lo, hi) + stripped
        return _STX + body + crc_bytes(body, extra)


# -- readers of clean traffic (the lockstep link's usual chunks) -------------------------------


class FastPath(NamedTuple):
    """What :func:`whole_frames` accepts: one system's frames of a few message ids."""

    sysid: int
    #: msgid -> (bit-reversed CRC-extra byte, full payload length)
    messages: dict[int, tuple[bytes, int]]


def fast_path(sysid: int, msgids: Sequence[int]) -> FastPath:
    """The :class:`FastPath` of system ``sysid`` and message ids ``msgids`` (common dialect)."""
    return FastPath(sysid, {m: (CRC_EXTRA_BYTE[m], DIALECT[m].length) for m in msgids})


def whole_frames(data: bytes, fast: FastPath) -> list[tuple[int, bytes]] | None:
    """``(msgid, zero-padded payload)`` of every frame in ``data`` if it is exactly a run of
    valid, unsigned MAVLink 2 frames of ``fast``'s system and messages; otherwise None.

    The lockstep links carry just that (a chunk per step), so this skips the resynchronising
    :class:`FrameParser`; anything else (garbage, a split frame, another system or message, a
    signed frame) returns None and the caller feeds the parser, which counts and drops it.
    """
    n = len(data)
    i = 0
    out = []
    messages = fast.messages
    sysid = fast.sysid
    crc = crc_bytes
    while i < n:
        if n - i < 12 or data[i] != STX_V2 or data[i + 2] != 0 or data[i + 5] != sysid:
            return None
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        info = messages.get(msgid)
        if info is None:
            return None
        plen = data[i + 1]
        end = i + HEADER_LEN + plen
        if plen > info[1] or end + CRC_LEN > n:
            return None
        if crc(data[i + 1 : end], info[0]) != data[end : end + CRC_LEN]:
            return None
        payload = data[i + HEADER_LEN : end]
        if plen < info[1]:
            payload += bytes(info[1] - plen)
        out.append((msgid, payload))
        i = end + CRC_LEN
    return out


def single_frame(data: bytes, fast: FastPath) -> tuple[int, bytes] | None:
    """``(msgid, zero-padded payload)`` if ``data`` is exactly one frame :func:`whole_frames`
    accepts; otherwise None (use the parser)."""
    frames = whole_frames(data, fast)
    return frames[0] if frames is not None and len(frames) == 1 else None


class FullFrameReader:
    """Recognises the link's usual chunk: exactly one valid, unsigned frame of one message from
    one system, of the message's full length (no trailing zeros stripped), and unpacks it.

    Accepts a subset of what :func:`single_frame` accepts (the same checks, plus the full
    length), so None only means "take the general path".

    Parameters
    ----------
    sysid : int
        The sending system.
    msgid : int
        The message.
    layout : struct.Struct
        How to unpack the payload: the message's layout or a view of it of the same size
        (pad bytes for fields the reader skips).
    """

    __slots__ = ("sysid", "msgid", "frame_len", "read")

    def __init__(self, sysid: int, msgid: int, layout: struct.Struct) -> None:
        length = DIALECT[msgid].length
        if layout.size != length:
            raise ValueError(f"layout of {layout.size} bytes for message {msgid} of {length} bytes")
        self.sysid = sysid
        self.msgid = msgid
        self.frame_len = frame_len = HEADER_LEN + length + CRC_LEN
        start = bytes((STX_V2, length, 0))  # start byte, full length, unsigned
        msgid_bytes = msgid.to_bytes(3, "little")
        extra = CRC_EXTRA_BYTE[msgid]
        unpack_from = layout.unpack_from
        crc = crc_bytes

        def read(data: bytes) -> tuple | None:
            """The unpacked payload if ``data`` is exactly one such frame; otherwise None."""
            if (
                len(data) == frame_len
                and data[:3] == start
                and data[5] == sysid
                and data[7:10] == msgid_bytes
                and crc(data[1:-2], extra) == data[-2:]  # CRC_LEN, HEADER_LEN as literals: constants folded
            ):
                return unpack_from(data, 10)
            return None

        #: ``read(data)``: the unpacked payload if ``data`` is exactly one such frame, else None
        #: (a closure rather than a method: it runs for every answer the gateway receives).
        self.read = read


# -- the streaming parser -----------------------------------------------------------------------


@dataclass
class ParserCounters:
    """What a :class:`FrameParser` has seen.

    Attributes
    ----------
    frames : int
        Valid frames delivered.
    bytes_skipped : int
        Bytes discarded between frames while resynchronising (random bytes).
    bad_crc : int
        Frame candidates of full length whose checksum failed.
    truncated : int
        Frame candidates cut short by the start of a valid frame inside them.
    unknown_id : int
        Candidates whose message id is not in the ``common`` dialect.
    bad_header : int
        Candidates with impossible header fields (unknown incompat flags, length too long).
    wrong_sysid : int
        Valid frames from another system id (dropped).
    """

    frames: int = 0
    bytes_skipped: int = 0
    bad_crc: int = 0
    truncated: int = 0
    unknown_id: int = 0
    bad_header: int = 0
    wrong_sysid: int = 0

    def errors(self) -> int:
        """Every rejected candidate or frame (skipped bytes not included)."""
        return self.bad_crc + self.truncated + self.unknown_id + self.bad_header + self.wrong_sysid

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


_OK, _NEED_MORE, _BAD_CRC, _BAD_ID, _BAD_HEADER = range(5)


class FrameParser:
    """Streaming MAVLink 2 frame parser that resynchronises after garbage.

    Feed it bytes as they arrive; it returns the valid frames they complete. A candidate frame
    is checked as early as possible: start byte 0xFD, incompat flags, message id (must be in
    the ``common`` dialect), length (at most the message's full length), then the CRC with the
    message's CRC extra. On any failure the search resumes one byte after the bad start, so a
    good frame behind garbage is still found. A stray start byte that announces a frame longer
    than the bytes received so far would hold up the good frames behind it; so the parser
    looks ahead for a complete valid frame inside the pending bytes and, if it finds one,
    drops the pending candidate as truncated. MAVLink 1 frames are not part of the link and
    count as skipped bytes. Signed frames are accepted (the signature is not checked).

    Parameters
    ----------
    accept_sysid : int, optional
        Only frames from this system id are delivered; others are counted and dropped.
    accept_msgids : collection of int, optional
        Only these message ids are delivered; other valid frames are counted per id in
        :attr:`ignored` and dropped.
    """

    def __init__(self, accept_sysid: int | None = None, accept_msgids: Sequence[int] | None = None) -> None:
        self.accept_sysid = accept_sysid
        self.accept_msgids = None if accept_msgids is None else frozenset(accept_msgids)
        self.counters = ParserCounters()
        self.ignored: dict[int, int] = {}
        #: The bytes held waiting for the rest of a frame (read only; empty when none): hot
        #: paths truth-test it to know the parser holds nothing, so a chunk of whole frames
        #: may skip it.
        self.pending = bytearray()
        # End (index into the buffer) of a bad-CRC candidate not yet counted: a valid frame
        # starting before it proves the candidate was a truncated frame, not a corrupted one.
        self._bad_end = -1

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); counters are kept."""
        self._settle_bad()
        self.pending.clear()

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self.pending)

    def _settle_bad(self, at: int | None = None) -> None:
        if self._bad_end >= 0:
            if at is not None and at < self._bad_end:
                self.counters.truncated += 1
            else:
                self.counters.bad_crc += 1
            self._bad_end = -1

    def _check(self, buf: bytearray, i: int, n: int) -> tuple[int, int]:
        """Status of the candidate at ``buf[i]`` (a 0xFD byte) and its total length when known."""
        if n - i < HEADER_LEN:
            return _NEED_MORE, 0
        plen = buf[i + 1]
        iflags = buf[i + 2]
        if iflags & ~IFLAG_SIGNED:
            return _BAD_HEADER, 0
        msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        info = DIALECT.get(msgid)
        if info is None:
            return _BAD_ID, 0
        if plen > info.length:
            return _BAD_HEADER, 0
        total = HEADER_LEN + plen + CRC_LEN + (SIGNATURE_LEN if iflags & IFLAG_SIGNED else 0)
        if n - i < total:
            return _NEED_MORE, total
        end = i + HEADER_LEN + plen
        if crc_bytes(buf[i + 1 : end], CRC_EXTRA_BYTE[msgid]) != buf[end : end + CRC_LEN]:
            return _BAD_CRC, total
        return _OK, total

    def _emit(self, buf: bytearray, i: int, total: int, out: list[Frame]) -> None:
        self._settle_bad(i)
        c = self.counters
        plen = buf[i + 1]
        sysid = buf[i + 5]
        msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        if self.accept_sysid is not None and sysid != self.accept_sysid:
            c.wrong_sysid += 1
            return
        if self.accept_msgids is not None and msgid not in self.accept_msgids:
            self.ignored[msgid] = self.ignored.get(msgid, 0) + 1
            return
        payload = bytes(buf[i + HEADER_LEN : i + HEADER_LEN + plen])
        full = DIALECT[msgid].length
        if plen < full:
            payload += bytes(full - plen)
        c.frames += 1
        out.append(Frame(msgid, sysid, buf[i + 6], buf[i + 4], payload, bytes(buf[i : i + total])))

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add received bytes; return the valid, accepted frames they complete, in order."""
        buf = self.pending
        buf += data
        out: list[Frame] = []
        c = self.counters
        n = len(buf)
        i = 0
        while i < n:
            j = buf.find(_STX, i)
            if j < 0:
                j = n
            if j > i:
                if j > self._bad_end:
                    c.bytes_skipped += j - max(i, self._bad_end)
                i = j
                if i >= n:
                    break
            status, total = self._check(buf, i, n)
            if status == _OK:
                self._emit(buf, i, total, out)
                i += total
                continue
            inside = i < self._bad_end
            if status == _NEED_MORE:
                k = self._lookahead(buf, i + 1, n)
                if k < 0:
                    break  # wait for more bytes
                if not inside:
                    c.truncated += 1
                i = k
            elif status == _BAD_CRC:
                if not inside:
                    self._settle_bad()
                    self._bad_end = i + total
                i += 1
            else:
                if not inside:
                    c.unknown_id += status == _BAD_ID
                    c.bad_header += status == _BAD_HEADER
                i += 1
        if self._bad_end >= 0:
            if self._bad_end <= i:
                self._settle_bad()
            else:
                self._bad_end -= i
        del buf[:i]
        return out

    def _lookahead(self, buf: bytearray, start: int, n: int) -> int:
        k = buf.find(_STX, start)
        while k >= 0:
            if self._check(buf, k, n)[0] == _OK:
                return k
            k = buf.find(_STX, k + 1)
        return -1
