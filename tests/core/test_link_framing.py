"""MAVLink 2 framing against pymavlink (CRC, frames), the streaming parser against garbage, and
the fast readers of clean traffic against the parser."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc_slow

from quadcosim.core.geo import Home
from quadcosim.core.link import framing, messages


class _Sink:
    def write(self, data):  # pymavlink wants a file
        pass


def _parse_pymavlink(data: bytes):
    m = mavlink.MAVLink(_Sink())
    m.robust_parsing = True
    return [x for x in m.parse_buffer(data) or [] if not isinstance(x, mavlink.MAVLink_bad_data)]


@given(st.binary(max_size=300), st.integers(0, 255))
def test_crc_matches_pymavlink(data, extra):
    ref = x25crc_slow(data)
    assert framing.x25_crc(data) == ref.crc
    ref.accumulate(bytes([extra]))
    assert framing.x25_crc(data, extra) == ref.crc
    assert framing.crc_bytes(data, framing.BIT_REVERSE[extra : extra + 1]) == ref.crc.to_bytes(2, "little")


def test_the_dialect_table_is_pymavlinks():
    for msgid, cls in mavlink.mavlink_map.items():
        assert framing.DIALECT[msgid] == (cls.crc_extra, cls.unpacker.size)
        assert framing.CRC_EXTRA_BYTE[msgid] == framing.BIT_REVERSE[cls.crc_extra : cls.crc_extra + 1]


@settings(max_examples=300)
@given(st.sampled_from(sorted(mavlink.mavlink_map)), st.data(), st.integers(1, 255), st.integers(0, 255), st.integers(0, 255))
def test_encoder_frames_any_message_as_pymavlink_does(msgid, data, sysid, compid, seq):
    """Any message of the dialect, any payload: the frame is pymavlink's, byte for byte."""
    length = framing.DIALECT[msgid].length
    payload = data.draw(st.binary(min_size=length, max_size=length) | st.just(bytes(length)))
    enc = framing.Encoder(sysid, compid)
    enc.seq = seq
    ours = enc.frame(msgid, payload)
    m = mavlink.MAVLink(_Sink(), srcSystem=sysid, srcComponent=compid)
    m.seq = seq
    stripped = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 keeps one byte of an all-zero payload
    header = mavlink.MAVLink_header(msgid, incompat_flags=0, compat_flags=0, mlen=len(stripped), seq=seq,
                                    srcSystem=sysid, srcComponent=compid)  # fmt: skip
    body = header.pack(force_mavlink1=False) + stripped
    crc = x25crc_slow(body[1:])
    crc.accumulate(bytes([mavlink.mavlink_map[msgid].crc_extra]))
    assert ours == body + struct.pack("<H", crc.crc)
    (theirs,) = _parse_pymavlink(ours)  # pymavlink's parser accepts it, checksum and all
    assert (theirs.get_msgId(), theirs.get_srcSystem(), theirs.get_srcComponent(), theirs.get_seq()) == (msgid, sysid, compid, seq)
    assert enc.seq == (seq + 1) & 0xFF
    (frame,) = framing.FrameParser().feed(ours)
    assert (frame.msgid, frame.sysid, frame.compid, frame.seq, frame.payload, frame.raw) == (msgid, sysid, compid, seq, payload, ours)


def test_encoder_refuses_impossible_ids():
    with pytest.raises(ValueError, match="sysid"):
        framing.Encoder(0, 1)
    with pytest.raises(ValueError, match="compid"):
        framing.Encoder(1, 256)


def _answer(t=1000, sysid=1):
    return messages.encode_hil_actuator_controls(framing.Encoder(sysid, 1), t, [0.5] * 4)


def _time_of(frame: framing.Frame) -> int:
    return messages.decode_hil_actuator_controls(frame.payload).time_usec


def test_parser_decodes_pymavlink_frames_and_counts_every_fault():
    good = _answer()
    signed = bytearray(good)
    p = framing.FrameParser(accept_sysid=1)
    assert [f.raw for f in p.feed(good)] == [good]
    bad = bytearray(good)
    bad[20] ^= 1
    p.feed(bytes(bad) + good)
    assert p.counters.bad_crc == 1 and p.counters.frames == 2
    p.feed(good[:25] + good)
    assert p.counters.truncated == 1 and p.counters.frames == 3
    unknown = bytes([0xFD, 2, 0, 0, 0, 1, 1, 0x10, 0x27, 0, 7, 7, 0, 0])  # msgid 10000
    p.feed(unknown + good)
    assert p.counters.unknown_id == 1 and p.counters.frames == 4
    p.feed(_answer(sysid=2) + good)
    assert p.counters.wrong_sysid == 1 and p.counters.frames == 5
    skipped = p.counters.bytes_skipped  # so far: the 13 bytes of the unknown frame after its start byte
    assert skipped == 13
    p.feed(b"\x00\x01junk" + good)
    assert p.counters.bytes_skipped - skipped == 6 and p.counters.frames == 6
    # a signed frame (incompat flag 1 and 13 signature bytes) is accepted
    signed[2] = 1
    body = bytes(signed[1:-2])
    crc = framing.x25_crc(body, 47)
    signed[-2:] = crc.to_bytes(2, "little")
    assert len(p.feed(bytes(signed) + bytes(13))) == 1
    assert p.buffered == 0
    assert p.counters.errors() == 4 and set(p.counters.as_dict()) == {
        "frames", "bytes_skipped", "bad_crc", "truncated", "unknown_id", "bad_header", "wrong_sysid"}  # fmt: skip


def test_parser_counts_ignored_messages_per_id():
    hb = messages.encode_heartbeat(framing.Encoder(1, 1), messages.autopilot_heartbeat(True))
    p = framing.FrameParser(accept_msgids=(messages.MSG_HIL_ACTUATOR_CONTROLS,))
    assert [_time_of(f) for f in p.feed(hb + _answer(8) + hb)] == [8]
    assert p.ignored == {messages.MSG_HEARTBEAT: 2} and p.counters.frames == 1


def test_parser_takes_frames_split_at_every_byte():
    data = b"".join(_answer(t) for t in range(0, 40000, 4000))
    p = framing.FrameParser()
    out = []
    for k in range(len(data)):
        out += p.feed(data[k : k + 1])
    assert [_time_of(f) for f in out] == list(range(0, 40000, 4000))
    assert p.counters.errors() == 0 and p.counters.bytes_skipped == 0


def test_a_stray_start_byte_announcing_a_long_frame_does_not_hold_up_the_frame_behind_it():
    stray = bytes([0xFD, 80, 0, 0, 0, 1, 1, 93, 0, 0])  # HIL_ACTUATOR_CONTROLS, 80 bytes announced
    p = framing.FrameParser()
    assert len(p.feed(stray + _answer())) == 1
    assert p.counters.truncated == 1


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=60), st.booleans()), max_size=12), st.integers(1, 64))
def test_parser_finds_every_good_frame_among_random_garbage_in_any_chunking(parts, chunk):
    # Garbage never contains a start byte here, so no good frame can be swallowed: all must come out.
    stream, expected = b"", []
    for k, (junk, with_frame) in enumerate(parts):
        stream += junk.replace(b"\xfd", b"\x00")
        if with_frame:
            stream += _answer(4000 * k)
            expected.append(4000 * k)
    p = framing.FrameParser()
    out = []
    for k in range(0, len(stream), chunk):
        out += p.feed(stream[k : k + chunk])
    assert [_time_of(f) for f in out] == expected


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 64))
def test_parser_never_crashes_and_always_recovers_after_garbage(junk, chunk):
    p = framing.FrameParser()
    for k in range(0, len(junk), chunk):
        p.feed(junk[k : k + chunk])
    # after any garbage, a few good frames always get through (the first may be eaten by a stray header)
    out = p.feed(b"".join(_answer(t) for t in range(4)))
    assert len(out) >= 1
    assert _time_of(out[-1]) == 3
    assert p.buffered < 300


# -- the fast readers of clean traffic ---------------------------------------------------------

_SENT = (messages.MSG_HIL_SENSOR, messages.MSG_HIL_STATE_QUATERNION, messages.MSG_HIL_GPS, messages.MSG_HEARTBEAT)


def _simulator_frames(t_us: int, values: list[float], seq: int) -> list[bytes]:
    """A simulator's frames of one time: HIL_SENSOR, HIL_STATE_QUATERNION, HEARTBEAT."""
    enc = framing.Encoder(4, messages.SIMULATOR_COMPONENT_ID)
    enc.seq = seq
    v = [x * 0.01 for x in values]
    return [messages.encode_hil_sensor_values(enc, t_us, values[:13], 0x1FFF),
            messages.encode_hil_state_values(enc, t_us, v[0:4], v[4:7], v[7:10], v[10:13], v[13:16], Home()),
            messages.encode_heartbeat(enc, messages.SIMULATOR_HEARTBEAT)]  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**50), st.lists(st.floats(-1e3, 1e3), min_size=24, max_size=24), st.integers(0, 255),
       st.lists(st.integers(0, 2), max_size=6), st.binary(max_size=8), st.integers(0, 40))  # fmt: skip
def test_whole_frames_equal_the_parser_or_defer_to_it(t_us, values, seq, picks, garbage, cut):
    """Where whole_frames answers it gives the parser's frames; garbage, cuts and foreign
    frames make it answer None (the parser then counts and drops them)."""
    frames = _simulator_frames(t_us, values, seq)
    fast = framing.fast_path(4, _SENT)
    chunk = b"".join(frames[k] for k in picks)
    got = framing.whole_frames(chunk, fast)
    parsed = framing.FrameParser(accept_sysid=4, accept_msgids=_SENT).feed(chunk)
    assert got == [(f.msgid, f.payload) for f in parsed]
    one = framing.single_frame(chunk, fast)
    assert one == (got[0] if len(got) == 1 else None)
    if chunk:
        assert framing.whole_frames(chunk + garbage[:1] if garbage else chunk[:-1], fast) is None
        part = chunk[: max(0, len(chunk) - 1 - cut)]  # cut inside a frame, or at a frame's end
        whole = framing.whole_frames(part, fast)
        assert whole is None or whole == [(f.msgid, f.payload) for f in framing.FrameParser(4, _SENT).feed(part)]
        assert framing.whole_frames(chunk, framing.fast_path(5, _SENT)) is None  # another system
        assert framing.whole_frames(chunk, framing.fast_path(4, (messages.MSG_HIL_GPS,))) is None  # other messages
    if garbage:
        assert framing.whole_frames(garbage + chunk, fast) is None or garbage + chunk == chunk


_QUAD = struct.Struct("<Q8x4f48xB")  # a reader's view: time_usec, controls[0..3], mode


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(width=32) | st.just(0.0), min_size=0, max_size=16), st.integers(0, 2**63), st.booleans(),
       st.integers(1, 255), st.integers(0, 255))  # fmt: skip
def test_full_frame_reader_gives_the_parsers_payload_or_defers_to_it(controls, t_us, armed, sysid, seq):
    enc = framing.Encoder(sysid, 1)
    enc.seq = seq
    frame = messages.encode_hil_actuator_controls(enc, t_us, controls, armed=armed)
    (parsed,) = framing.FrameParser(accept_sysid=sysid).feed(frame)
    reader = framing.FullFrameReader(sysid, messages.MSG_HIL_ACTUATOR_CONTROLS, _QUAD)
    got = reader.read(frame)
    one = framing.single_frame(frame, framing.fast_path(sysid, (messages.MSG_HIL_ACTUATOR_CONTROLS,)))
    assert one == (parsed.msgid, parsed.payload)
    if got is None:  # only a frame shortened by trailing zeros may defer
        assert len(frame) < reader.frame_len
    else:
        assert struct.pack("<Q4fB", *got) == struct.pack("<Q4fB", *_QUAD.unpack(parsed.payload))
    full = messages.encode_hil_actuator_controls(framing.Encoder(sysid, 1), t_us, [0.5] * 4, armed=armed)
    assert reader.read(full) is not None
    assert framing.FullFrameReader(sysid % 255 + 1, messages.MSG_HIL_ACTUATOR_CONTROLS, _QUAD).read(full) is None  # system
    assert reader.read(full[:-1] + bytes([full[-1] ^ 1])) is None  # bad CRC
    assert reader.read(full + full) is None and reader.read(full[:-1]) is None  # two frames, truncated
    hb = messages.encode_heartbeat(framing.Encoder(sysid, 1), messages.autopilot_heartbeat(armed))
    assert reader.read(hb) is None  # another message


def test_full_frame_reader_refuses_a_layout_of_another_size():
    with pytest.raises(ValueError, match="bytes"):
        framing.FullFrameReader(1, messages.MSG_HIL_ACTUATOR_CONTROLS, struct.Struct("<Q"))
