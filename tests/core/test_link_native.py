"""The compiled MAVLink codec against the Python reference: the same frames for the same values,
the same values for the same payloads, the same frames and counters from the parser for the
same bytes — on fuzzed inputs, garbage included."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.core.geo import FlatEarth, Home
from quadcosim.core.link import fast, framing, messages

codec = pytest.importorskip("quadcosim.core.link._codec", reason="the compiled codec is built by pip install -e .")

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
HOMES = st.builds(Home, st.floats(-89, 89), st.floats(-180, 180), st.floats(-500, 9000))


def _bits(values) -> bytes:
    """The values' exact bits, every NaN one (the sign of a NaN made of NaNs is the hardware's
    choice of operand), -0.0 apart from 0.0."""
    return b"".join(struct.pack("<d", math.nan if v != v else float(v)) if isinstance(v, float) else repr(v).encode()
                    for v in values)  # fmt: skip


def _both(ref, native, *args):
    """(result, None) of each implementation, or (None, exception type) when it raised."""
    out = []
    for f in (ref, native):
        try:
            out.append((f(*args), None))
        except (OverflowError, ValueError, struct.error) as exc:
            out.append((None, type(exc)))
    return out


def _encoders(sysid=7, compid=200, seq=0):
    a, b = framing.Encoder(sysid, compid), codec.Encoder(sysid, compid)
    a.seq = b.seq = seq
    return a, b


def _fields(frame: bytes) -> tuple:
    """The frame's header bytes and its payload's fields (NaNs made one, see _bits)."""
    msgid = int.from_bytes(frame[7:10], "little")
    layout = messages.LAYOUTS[msgid]
    payload = frame[10:-2] + bytes(layout.size - (len(frame) - 12))
    return frame[:10], _bits(layout.unpack(payload))


def _same_frames(ref_fn, native_fn, *args, seq=0):
    """Both encoders give the same frame, or both refuse the values. The frames are equal byte
    for byte, except that a float field computed from NaNs may carry a NaN of the other sign
    (the hardware's choice of operand): then the fields are compared with NaNs made one."""
    a, b = _encoders(seq=seq)
    (ra, ea), (rb, eb) = _both(lambda *x: ref_fn(a, *x), lambda *x: native_fn(b, *x), *args)
    assert (ea is None) == (eb is None), (ea, eb)
    if ra != rb:
        assert ra is not None and rb is not None and len(ra) == len(rb)
        assert _fields(ra) == _fields(rb)
        assert any(v != v for v in messages.LAYOUTS[int.from_bytes(ra[7:10], "little")].unpack(
            ra[10:-2] + bytes(messages.LAYOUTS[int.from_bytes(ra[7:10], "little")].size - (len(ra) - 12))))  # fmt: skip
    assert a.seq == b.seq  # a refused frame takes no sequence number in either


def test_the_fast_module_flies_the_compiled_codec():
    assert fast.NATIVE and fast.Encoder is codec.Encoder


def test_the_generated_dialect_table_is_pymavlinks():
    for msgid, cls in mavlink.mavlink_map.items():
        assert codec.message_info(msgid) == (cls.crc_extra, cls.unpacker.size) == tuple(framing.DIALECT[msgid])
    assert sum(codec.message_info(m) is not None for m in range(20000)) == len(mavlink.mavlink_map)


@given(st.binary(max_size=300), st.integers(0, 255) | st.none())
def test_crc_is_the_references(data, extra):
    assert codec.crc(data, extra) == framing.x25_crc(data, extra)


@settings(max_examples=300)
@given(st.sampled_from(sorted(mavlink.mavlink_map)), st.data(), st.integers(1, 255), st.integers(0, 255), st.integers(0, 255))
def test_encoder_frames_any_message_as_the_reference(msgid, data, sysid, compid, seq):
    length = framing.DIALECT[msgid].length
    payload = data.draw(st.binary(min_size=0, max_size=length) | st.just(bytes(length)))
    a, b = framing.Encoder(sysid, compid), codec.Encoder(sysid, compid)
    a.seq = b.seq = seq
    assert b.frame(msgid, payload) == a.frame(msgid, payload)
    assert (b.sysid, b.compid, b.seq) == (a.sysid, a.compid, a.seq)


def test_encoder_refuses_what_the_reference_refuses():
    for sysid, compid in ((0, 1), (256, 1), (1, -1), (1, 256)):
        with pytest.raises(ValueError):
            framing.Encoder(sysid, compid)
        with pytest.raises(ValueError):
            codec.Encoder(sysid, compid)
    with pytest.raises(KeyError):
        codec.Encoder(1, 1).frame(10000, b"\x01")


@settings(max_examples=400)
@given(st.integers(0, 2**64 - 1), st.lists(ANY_FLOAT | st.floats(-1e5, 1e5), min_size=13, max_size=13),
       st.integers(0, 2**32 - 1), st.integers(0, 255), st.integers(0, 255))  # fmt: skip
def test_hil_sensor_frames_are_the_references(t, v, fields, sid, seq):
    _same_frames(messages.encode_hil_sensor_values, codec.encode_hil_sensor_values, t, v, fields, sid, seq=seq)


@settings(max_examples=400)
@given(st.integers(0, 2**64 - 1), st.lists(ANY_FLOAT | st.floats(-1e3, 1e3), min_size=18, max_size=18), HOMES,
       st.booleans(), st.integers(0, 255))  # fmt: skip
def test_hil_state_frames_are_the_references(t, s, home, airspeed, seq):
    if not airspeed:
        s[13] = s[14] = 0.0  # the usual case: no airspeed sensor
    geo = FlatEarth(home)
    _same_frames(lambda e, *x: messages.encode_hil_state_fields(e, geo, *x),
                 lambda e, *x: codec.encode_hil_state_fields(e, geo, *x), t, *s, seq=seq)  # fmt: skip


@settings(max_examples=400)
@given(st.integers(0, 2**64 - 1), st.lists(ANY_FLOAT | st.floats(-1e3, 1e3), min_size=13, max_size=13), st.integers(0, 255))
def test_odometry_frames_are_the_references(t, s, seq):
    _same_frames(messages.encode_odometry_fields, codec.encode_odometry_fields, t, *s, seq=seq)


GPS = st.builds(
    messages.GpsSample, st.integers(0, 2**64 - 1), ANY_FLOAT | st.floats(-90, 90), ANY_FLOAT | st.floats(-180, 180),
    ANY_FLOAT | st.floats(-1e3, 1e4), st.tuples(*[ANY_FLOAT | st.floats(-400, 400)] * 3), ANY_FLOAT | st.floats(0, 700),
    ANY_FLOAT | st.floats(0, 700), st.integers(0, 255), st.integers(0, 255), ANY_FLOAT | st.floats(-10, 10),
    ANY_FLOAT | st.floats(-10, 10), st.integers(0, 255),
)  # fmt: skip


@settings(max_examples=400)
@given(GPS, st.integers(0, 255))
def test_hil_gps_frames_are_the_references(g, seq):
    _same_frames(messages.encode_hil_gps, fast.encode_hil_gps, g, seq=seq)


@given(st.builds(messages.Heartbeat, *[st.integers(0, 255)] * 3, st.integers(0, 2**32 - 1), st.integers(0, 255),
                 st.integers(0, 255)), st.integers(0, 255))  # fmt: skip
def test_heartbeat_frames_are_the_references(hb, seq):
    _same_frames(messages.encode_heartbeat, fast.encode_heartbeat, hb, seq=seq)


@settings(max_examples=300)
@given(st.integers(0, 2**64 - 1), st.lists(ANY_FLOAT, max_size=16), st.booleans(), st.booleans(), st.integers(0, 255))
def test_actuator_frames_are_the_references(t, controls, armed, lockstep, seq):
    _same_frames(messages.encode_hil_actuator_controls, fast.encode_hil_actuator_controls, t, controls, armed, lockstep, seq=seq)
    quad = (controls + [0.0] * 4)[:4]
    _same_frames(messages.encode_hil_actuator_quad, codec.encode_hil_actuator_quad, t, *quad, armed, lockstep, seq=seq)


def _payload(msgid: int):
    n = framing.DIALECT[msgid].length
    return st.binary(min_size=n, max_size=n)


@settings(max_examples=300)
@given(_payload(messages.MSG_HIL_STATE_QUATERNION), _payload(messages.MSG_ODOMETRY), _payload(messages.MSG_HIL_SENSOR),
       _payload(messages.MSG_HIL_GPS), _payload(messages.MSG_HIL_ACTUATOR_CONTROLS), _payload(messages.MSG_HEARTBEAT),
       HOMES)  # fmt: skip
def test_decoders_give_the_references_values(state, odo, sensor, gps, act, hb, home):
    geo = FlatEarth(home)
    assert _bits(codec.decode_hil_state_values(state, geo)) == _bits(messages.decode_hil_state_values(state, geo))
    assert _bits(codec.decode_odometry_values(odo)) == _bits(messages.decode_odometry_values(odo))
    assert _bits(codec.decode_hil_actuator_quad(act)) == _bits(messages.decode_hil_actuator_quad(act))
    a, b = fast.decode_hil_actuator_controls(act), messages.decode_hil_actuator_controls(act)
    assert (a.time_usec, a.mode, a.flags, _bits(a.controls)) == (b.time_usec, b.mode, b.flags, _bits(b.controls))
    a, b = fast.decode_hil_sensor(sensor), messages.decode_hil_sensor(sensor)
    for name in ("accel", "gyro", "mag"):
        assert _bits(getattr(a, name)) == _bits(getattr(b, name))
    assert _bits([a.abs_pressure, a.diff_pressure, a.pressure_alt, a.temperature]) == \
        _bits([b.abs_pressure, b.diff_pressure, b.pressure_alt, b.temperature])  # fmt: skip
    assert (a.time_usec, a.fields_updated, a.sensor_id) == (b.time_usec, b.fields_updated, b.sensor_id)
    a, b = fast.decode_hil_gps(gps), messages.decode_hil_gps(gps)
    assert _bits([a.lat, a.lon, a.alt, *a.velocity, a.eph, a.epv, a.cog, a.yaw]) == \
        _bits([b.lat, b.lon, b.alt, *b.velocity, b.eph, b.epv, b.cog, b.yaw])  # fmt: skip
    assert (a.time_usec, a.fix_type, a.satellites_visible, a.sensor_id) == (b.time_usec, b.fix_type, b.satellites_visible,
                                                                             b.sensor_id)  # fmt: skip
    assert fast.decode_heartbeat(hb) == messages.decode_heartbeat(hb)


# -- readers and the parser -------------------------------------------------------------------

_SENT = (messages.MSG_HIL_SENSOR, messages.MSG_ODOMETRY, messages.MSG_HIL_STATE_QUATERNION, messages.MSG_HIL_GPS,
         messages.MSG_HEARTBEAT)  # fmt: skip


def _link_frames(t_us: int, values: list[float], seq: int, sysid: int = 4) -> list[bytes]:
    enc = framing.Encoder(sysid, messages.SIMULATOR_COMPONENT_ID)
    enc.seq = seq
    geo = FlatEarth(Home())
    v = [x * 0.01 for x in values]
    return [
        messages.encode_hil_sensor_values(enc, t_us, values[:13], 0x1FFF),
        messages.encode_odometry_fields(enc, t_us, *v[:13]),
        messages.encode_hil_state_fields(enc, geo, t_us, *v[:18]),
        messages.encode_hil_gps(enc, messages.GpsSample(t_us, 47.0 + v[0], 8.0 + v[1], 500.0, v[2:5])),
        messages.encode_heartbeat(enc, messages.SIMULATOR_HEARTBEAT),
        messages.encode_hil_actuator_quad(framing.Encoder(sysid, 1), t_us, *v[:4]),
    ]


def _mutate(chunk: bytes, flips: list[tuple[int, int]]) -> bytes:
    b = bytearray(chunk)
    for pos, val in flips:
        if b:
            b[pos % len(b)] = val
    return bytes(b)


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 2**50), st.lists(st.floats(-1e3, 1e3), min_size=18, max_size=18), st.integers(0, 255),
       st.lists(st.integers(0, 5), max_size=8), st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), max_size=3),
       st.integers(0, 60))  # fmt: skip
def test_whole_frames_and_readers_are_the_references(t_us, values, seq, picks, flips, cut):
    frames = _link_frames(t_us, values, seq)
    chunk = _mutate(b"".join(frames[k] for k in picks), flips)
    for data in (chunk, chunk[: max(0, len(chunk) - cut)], chunk + chunk[:cut]):
        for fp in (framing.fast_path(4, _SENT), framing.fast_path(5, _SENT), framing.fast_path(4, (messages.MSG_HIL_GPS,))):
            assert fast.whole_frames(data, fp) == framing.whole_frames(data, fp)
            assert fast.single_frame(data, fp) == framing.single_frame(data, fp)
        for sysid in (4, 5):
            got = fast.actuator_quad_reader(sysid).read(data)
            want = messages.actuator_quad_reader(sysid).read(data)
            assert (got is None) == (want is None) and (got is None or _bits(got) == _bits(want))


def _feed_both(stream: bytes, chunk: int, sysid, msgids):
    ref = framing.FrameParser(accept_sysid=sysid, accept_msgids=msgids)
    nat = fast.FrameParser(accept_sysid=sysid, accept_msgids=msgids)
    out_r, out_n = [], []
    for k in range(0, len(stream), chunk):
        out_r += ref.feed(stream[k : k + chunk])
        out_n += nat.feed(stream[k : k + chunk])
    assert out_n == out_r
    assert nat.counters == ref.counters and nat.ignored == ref.ignored
    assert bytes(nat.pending) == bytes(ref.pending) and nat._bad_end == ref._bad_end
    nat.reset()
    ref.reset()
    assert nat.counters == ref.counters


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=40), st.integers(0, 5), st.integers(0, 2)), max_size=10),
       st.lists(st.tuples(st.integers(0, 5000), st.integers(0, 255)), max_size=6), st.integers(1, 80),
       st.sampled_from([None, 4, 5]), st.sampled_from([None, _SENT, (messages.MSG_HIL_ACTUATOR_CONTROLS,)]))  # fmt: skip
def test_parser_gives_the_references_frames_and_counters_on_garbage(parts, flips, chunk, sysid, msgids):
    stream = b""
    for k, (junk, pick, sender) in enumerate(parts):
        stream += junk + _link_frames(4000 * k, [0.5 * k] * 18, k, sysid=4 + sender)[pick]
    stream = _mutate(stream, flips)
    _feed_both(stream, chunk, sysid, msgids)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600), st.integers(1, 64))
def test_parser_counts_random_bytes_as_the_reference(junk, chunk):
    # start bytes and plausible headers, so candidates of every kind appear
    stream = junk.replace(b"\x01", b"\xfd")
    _feed_both(stream, chunk, None, None)
    _feed_both(stream + _link_frames(0, [1.0] * 18, 0)[5], chunk, 4, _SENT)


def test_a_signed_frame_and_a_long_stray_header_are_handled_as_the_reference():
    good = messages.encode_hil_actuator_quad(framing.Encoder(1, 1), 1000, 0.5, 0.5, 0.5, 0.5)
    signed = bytearray(good)
    signed[2] = 1
    signed[-2:] = framing.x25_crc(bytes(signed[1:-2]), 47).to_bytes(2, "little")
    stray = bytes([0xFD, 80, 0, 0, 0, 1, 1, 93, 0, 0])
    _feed_both(bytes(signed) + bytes(13) + stray + good + good[:30] + good, 7, 1, None)
    assert math.isfinite(codec.decode_hil_actuator_quad(good[10:-2])[1])
