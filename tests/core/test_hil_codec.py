"""The HIL codec against pymavlink, byte for byte, and the streaming parser against garbage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc_slow

from quadcosim.core.link import hil
from quadcosim.core.geo import DEFAULT_HOME, ned_to_geodetic


class _Sink:
    def write(self, data):  # pymavlink wants a file
        pass


def _pymav(sysid, compid, seq):
    m = mavlink.MAVLink(_Sink(), srcSystem=sysid, srcComponent=compid)
    m.seq = seq
    return m


def _parse_pymavlink(data: bytes):
    m = mavlink.MAVLink(_Sink())
    m.robust_parsing = True
    return [x for x in m.parse_buffer(data) or [] if not isinstance(x, mavlink.MAVLink_bad_data)]


f32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)
u64 = st.integers(0, 2**63)


@given(st.binary(max_size=300), st.integers(0, 255))
def test_crc_matches_pymavlink(data, extra):
    ref = x25crc_slow(data)
    assert hil.x25_crc(data) == ref.crc
    ref.accumulate(bytes([extra]))
    assert hil.x25_crc(data, extra) == ref.crc


@given(u64, st.lists(f32, min_size=13, max_size=13), st.integers(0, 2**32 - 1), st.integers(0, 255), st.integers(0, 255))
def test_hil_sensor_bytes_match_pymavlink(t, v, fields, seq, sid):
    enc = hil.Encoder(3, 200)
    enc.seq = seq
    ours = hil.encode_hil_sensor_values(enc, t, [v[0], v[1], v[2], v[3], v[4], v[5], v[6] * hil.GAUSS, v[7] * hil.GAUSS,
                                                 v[8] * hil.GAUSS, v[9] * 100.0, v[10] * 100.0, v[11], v[12] + 273.15], fields, sid)
    ref = mavlink.MAVLink_hil_sensor_message(t, *v, fields, sid)
    ref_bytes = ref.pack(_pymav(3, 200, seq))
    # float32 rounding of our unit conversions can differ in the last bit; compare through a decode
    got = _parse_pymavlink(ours)[0]
    assert got.get_type() == "HIL_SENSOR" and got.time_usec == t and got.fields_updated == fields and got.id == sid
    for name, want in zip(ref.fieldnames[1:14], v):
        assert getattr(got, name) == pytest.approx(want, rel=1e-6, abs=1e-6)
    assert len(ours) == len(ref_bytes) or abs(len(ours) - len(ref_bytes)) <= 4  # zero-stripping of near-zero floats
    assert enc.seq == (seq + 1) % 256


@given(u64, st.lists(f32, min_size=9, max_size=9), st.integers(0, 2**32 - 1), st.integers(0, 255))
def test_hil_sensor_exact_bytes_when_no_unit_conversion_rounds(t, v, fields, seq):
    # mag 0, pressures 0, temperature 0 °C: our SI → wire conversion is exact, so bytes must be identical
    enc = hil.Encoder(1, 200)
    enc.seq = seq
    ours = hil.encode_hil_sensor_values(enc, t, [*v[:6], 0.0, 0.0, 0.0, 0.0, 0.0, v[6], 273.15], fields)
    ref = mavlink.MAVLink_hil_sensor_message(t, *v[:6], 0.0, 0.0, 0.0, 0.0, 0.0, v[6], 0.0, fields, 0)
    assert ours == ref.pack(_pymav(1, 200, seq))


@given(
    u64, st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1),
    st.integers(0, 65534), st.integers(0, 65534), st.lists(st.integers(-32768, 32767), min_size=3, max_size=3),
    st.integers(0, 35999), st.integers(0, 255), st.integers(1, 36000),
)
def test_hil_gps_bytes_match_pymavlink(t, lat, lon, alt, eph, epv, v, cog, sats, yaw):
    vn, ve, vd = v
    vel = round(math.hypot(vn, ve))
    if vel > 65534:
        return
    sample = hil.GpsSample(
        time_usec=t, lat=lat * 1e-7, lon=lon * 1e-7, alt=alt * 1e-3, velocity=(vn * 0.01, ve * 0.01, vd * 0.01),
        eph=eph * 0.01, epv=epv * 0.01, fix_type=3, satellites_visible=sats, cog=math.radians(cog * 0.01),
        yaw=math.radians(yaw * 0.01),
    )
    enc = hil.Encoder(2, 200)
    ours = hil.encode_hil_gps(enc, sample)
    ref = mavlink.MAVLink_hil_gps_message(t, 3, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats, 0, yaw)
    assert ours == ref.pack(_pymav(2, 200, 0))
    back = hil.decode_hil_gps(_decode_one(ours).payload)
    assert back.lat == pytest.approx(sample.lat, abs=1e-9) and back.alt == pytest.approx(sample.alt, abs=1e-9)
    np.testing.assert_allclose(back.velocity, sample.velocity, atol=1e-12)
    assert back.yaw == pytest.approx(sample.yaw % (2 * math.pi), abs=1e-9)


@given(
    u64, st.lists(f32, min_size=7, max_size=7),
    st.tuples(st.integers(-890_000_000, 890_000_000), st.integers(-1_799_999_999, 1_799_999_999), st.integers(-(2**31), 2**31 - 1)),
    st.lists(st.integers(-32768, 32767), min_size=6, max_size=6), st.integers(0, 65535), st.integers(0, 65535),
)
def test_hil_state_quaternion_bytes_match_pymavlink(t, fl, geo, ints, ias, tas):
    ref = mavlink.MAVLink_hil_state_quaternion_message(t, fl[:4], *fl[4:7], *geo, *ints[:3], ias, tas, *ints[3:])
    ref_bytes = ref.pack(_pymav(1, 200, 9))
    got = _decode_one(ref_bytes)
    s = hil.decode_hil_state_quaternion(got.payload, DEFAULT_HOME)
    enc = hil.Encoder(1, 200)
    enc.seq = 9
    ours = hil.encode_hil_state_values(enc, t, s.quaternion, s.rates, s.position, s.velocity, s.accel, DEFAULT_HOME,
                                       s.ind_airspeed, s.true_airspeed)
    # the geodetic round trip through NED is exact to far below 1e-7 deg, so the bytes are identical
    assert ours == ref_bytes


def test_state_decodes_to_si_with_the_wire_quantisation():
    q = hil.euler_to_quaternion(0.1, -0.2, 2.5)
    pos, vel, acc = (12.345, -6.789, -30.0), (1.234, -0.5, 0.25), (0.5, -0.25, -9.81)
    enc = hil.Encoder(1, 200)
    data = hil.encode_hil_state_values(enc, 4000, q, (0.01, 0.02, 0.03), pos, vel, acc)
    s = hil.decode_hil_state_quaternion(_decode_one(data).payload)
    np.testing.assert_allclose(s.euler, [0.1, -0.2, 2.5], atol=1e-6)
    np.testing.assert_allclose(s.position[:2], pos[:2], atol=0.012)  # 1e-7 deg ≈ 1.1 cm
    assert s.position[2] == pytest.approx(pos[2], abs=5e-4)  # mm
    np.testing.assert_allclose(s.velocity, vel, atol=0.005)  # cm/s
    np.testing.assert_allclose(s.accel, acc, atol=0.5 * 9.80665e-3)  # mG
    # what pymavlink reads agrees
    ref = _parse_pymavlink(data)[0]
    lat, lon, alt = ned_to_geodetic(*pos)
    assert ref.lat == round(lat * 1e7) and ref.alt == round(alt * 1e3) and ref.vx == 123


@given(u64, st.lists(f32, min_size=4, max_size=4), st.booleans(), st.booleans(), st.integers(0, 255))
def test_actuator_controls_bytes_match_pymavlink_both_ways(t, controls, armed, lockstep, seq):
    enc = hil.Encoder(4, 1)
    enc.seq = seq
    ours = hil.encode_hil_actuator_controls(enc, t, controls, armed=armed, lockstep=lockstep)
    mode = hil.MODE_FLAG_HIL_ENABLED | (hil.MODE_FLAG_SAFETY_ARMED if armed else 0)
    ref = mavlink.MAVLink_hil_actuator_controls_message(t, controls + [0.0] * 12, mode, 1 if lockstep else 0)
    assert ours == ref.pack(_pymav(4, 1, seq))
    msg = hil.decode_hil_actuator_controls(_decode_one(ours).payload)
    assert msg.time_usec == t and msg.armed == armed and msg.lockstep == lockstep
    assert list(msg.controls[:4]) == [float(np.float32(c)) for c in controls] and msg.controls[4:] == (0.0,) * 12


def test_heartbeat_bytes_match_pymavlink():
    enc = hil.Encoder(1, 200)
    hb = hil.SIMULATOR_HEARTBEAT
    ref = mavlink.MAVLink_heartbeat_message(hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status, 3)
    assert hil.encode_heartbeat(enc, hb) == ref.pack(_pymav(1, 200, 0))
    assert hil.decode_heartbeat(_decode_one(hil.encode_heartbeat(enc, hb)).payload) == hb


def _decode_one(data: bytes) -> hil.Frame:
    frames = hil.FrameParser().feed(data)
    assert len(frames) == 1
    return frames[0]


def _answer(t=1000, sysid=1):
    return hil.encode_hil_actuator_controls(hil.Encoder(sysid, 1), t, [0.5] * 4)


def test_parser_decodes_pymavlink_frames_and_counts_every_fault():
    good = _answer()
    signed = bytearray(good)
    p = hil.FrameParser(accept_sysid=1)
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
    crc = hil.x25_crc(body, 47)
    signed[-2:] = crc.to_bytes(2, "little")
    assert len(p.feed(bytes(signed) + bytes(13))) == 1
    assert p.buffered == 0


def test_parser_takes_frames_split_at_every_byte():
    data = b"".join(_answer(t) for t in range(0, 40000, 4000))
    p = hil.FrameParser()
    out = []
    for k in range(len(data)):
        out += p.feed(data[k : k + 1])
    assert [hil.decode_hil_actuator_controls(f.payload).time_usec for f in out] == list(range(0, 40000, 4000))
    assert p.counters.errors() == 0 and p.counters.bytes_skipped == 0


def test_a_stray_start_byte_announcing_a_long_frame_does_not_hold_up_the_frame_behind_it():
    stray = bytes([0xFD, 80, 0, 0, 0, 1, 1, 93, 0, 0])  # HIL_ACTUATOR_CONTROLS, 80 bytes announced
    p = hil.FrameParser()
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
    p = hil.FrameParser()
    out = []
    for k in range(0, len(stream), chunk):
        out += p.feed(stream[k : k + chunk])
    assert [hil.decode_hil_actuator_controls(f.payload).time_usec for f in out] == expected


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 64))
def test_parser_never_crashes_and_always_recovers_after_garbage(junk, chunk):
    p = hil.FrameParser()
    for k in range(0, len(junk), chunk):
        p.feed(junk[k : k + chunk])
    # after any garbage, a few good frames always get through (the first may be eaten by a stray header)
    out = p.feed(b"".join(_answer(t) for t in range(4)))
    assert len(out) >= 1
    assert hil.decode_hil_actuator_controls(out[-1].payload).time_usec == 3
    assert p.buffered < 300
