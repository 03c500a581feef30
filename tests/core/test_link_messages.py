"""The HIL messages (and GLOBAL_POSITION_INT) against pymavlink, byte for byte, and each hot-path
form against the general one."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.core.geo import DEFAULT_HOME, FlatEarth, Home, ned_to_geodetic
from quadcosim.core.link import framing, messages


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


def _decode_one(data: bytes) -> framing.Frame:
    frames = framing.FrameParser().feed(data)
    assert len(frames) == 1
    return frames[0]


f32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)
u64 = st.integers(0, 2**63)


def test_layouts_are_pymavlinks():
    assert set(messages.LAYOUTS) == {0, 33, 76, 93, 107, 113, 115, 331}
    for msgid, layout in messages.LAYOUTS.items():
        assert layout.format == mavlink.mavlink_map[msgid].unpacker.format
        assert layout.size == framing.DIALECT[msgid].length


@given(u64, st.lists(f32, min_size=13, max_size=13), st.integers(0, 2**32 - 1), st.integers(0, 255), st.integers(0, 255))
def test_hil_sensor_bytes_match_pymavlink(t, v, fields, seq, sid):
    enc = framing.Encoder(3, 200)
    enc.seq = seq
    g = messages.GAUSS
    ours = messages.encode_hil_sensor_values(enc, t, [v[0], v[1], v[2], v[3], v[4], v[5], v[6] * g, v[7] * g, v[8] * g,
                                                      v[9] * 100.0, v[10] * 100.0, v[11], v[12] + 273.15], fields, sid)  # fmt: skip
    ref = mavlink.MAVLink_hil_sensor_message(t, *v, fields, sid)
    # float32 rounding of our unit conversions can differ in the last bit; compare through a decode
    got = _parse_pymavlink(ours)[0]
    assert got.get_type() == "HIL_SENSOR" and got.time_usec == t and got.fields_updated == fields and got.id == sid
    for name, want in zip(ref.fieldnames[1:14], v):
        assert getattr(got, name) == pytest.approx(want, rel=1e-6, abs=1e-6)
    assert enc.seq == (seq + 1) % 256
    back = messages.decode_hil_sensor(_decode_one(ours).payload)
    assert back.time_usec == t and back.fields_updated == fields and back.sensor_id == sid
    np.testing.assert_allclose(back.mag, np.array(v[6:9]) * g, rtol=1e-6, atol=1e-12)
    assert back.temperature == pytest.approx(v[12] + 273.15, abs=1e-3)


@given(u64, st.lists(f32, min_size=9, max_size=9), st.integers(0, 2**32 - 1), st.integers(0, 255))
def test_hil_sensor_exact_bytes_when_no_unit_conversion_rounds(t, v, fields, seq):
    # mag 0, pressures 0, temperature 0 °C: our SI → wire conversion is exact, so bytes must be identical
    enc = framing.Encoder(1, 200)
    enc.seq = seq
    ours = messages.encode_hil_sensor_values(enc, t, [*v[:6], 0.0, 0.0, 0.0, 0.0, 0.0, v[6], 273.15], fields)
    ref = mavlink.MAVLink_hil_sensor_message(t, *v[:6], 0.0, 0.0, 0.0, 0.0, 0.0, v[6], 0.0, fields, 0)
    assert ours == ref.pack(_pymav(1, 200, seq))
    sample = messages.SensorSample(t, np.array(v[:3]), np.array(v[3:6]), np.zeros(3), 0.0, 0.0, v[6], 273.15, fields)
    enc.seq = seq
    assert messages.encode_hil_sensor(enc, sample) == ours


@given(
    u64, st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1),
    st.integers(0, 65534), st.integers(0, 65534), st.lists(st.integers(-32768, 32767), min_size=3, max_size=3),
    st.integers(0, 35999), st.integers(0, 255), st.integers(1, 36000),
)  # fmt: skip
def test_hil_gps_bytes_match_pymavlink(t, lat, lon, alt, eph, epv, v, cog, sats, yaw):
    vn, ve, vd = v
    vel = round(math.hypot(vn, ve))
    if vel > 65534:
        return
    sample = messages.GpsSample(
        time_usec=t, lat=lat * 1e-7, lon=lon * 1e-7, alt=alt * 1e-3, velocity=(vn * 0.01, ve * 0.01, vd * 0.01),
        eph=eph * 0.01, epv=epv * 0.01, fix_type=3, satellites_visible=sats, cog=math.radians(cog * 0.01),
        yaw=math.radians(yaw * 0.01),
    )
    enc = framing.Encoder(2, 200)
    ours = messages.encode_hil_gps(enc, sample)
    ref = mavlink.MAVLink_hil_gps_message(t, 3, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats, 0, yaw)
    assert ours == ref.pack(_pymav(2, 200, 0))
    back = messages.decode_hil_gps(_decode_one(ours).payload)
    assert back.lat == pytest.approx(sample.lat, abs=1e-9) and back.alt == pytest.approx(sample.alt, abs=1e-9)
    np.testing.assert_allclose(back.velocity, sample.velocity, atol=1e-12)
    assert back.yaw == pytest.approx(sample.yaw % (2 * math.pi), abs=1e-9)


def test_hil_gps_unknowns_go_on_the_wire_as_pymavlink_reads_them():
    sample = messages.GpsSample(5, 47.0, 8.0, 400.0, (0.0, 0.0, 0.0), eph=math.nan, epv=-1.0)
    got = _parse_pymavlink(messages.encode_hil_gps(framing.Encoder(1, 200), sample))[0]
    assert (got.eph, got.epv, got.cog, got.yaw) == (0xFFFF, 0xFFFF, 0xFFFF, 0)
    back = messages.decode_hil_gps(_decode_one(messages.encode_hil_gps(framing.Encoder(1, 200), sample)).payload)
    assert math.isnan(back.eph) and math.isnan(back.epv) and math.isnan(back.cog) and math.isnan(back.yaw)


@given(
    u64, st.lists(f32, min_size=7, max_size=7),
    st.tuples(st.integers(-890_000_000, 890_000_000), st.integers(-1_799_999_999, 1_799_999_999), st.integers(-(2**31), 2**31 - 1)),
    st.lists(st.integers(-32768, 32767), min_size=6, max_size=6), st.integers(0, 65535), st.integers(0, 65535),
)  # fmt: skip
def test_hil_state_quaternion_bytes_match_pymavlink(t, fl, geo, ints, ias, tas):
    ref = mavlink.MAVLink_hil_state_quaternion_message(t, fl[:4], *fl[4:7], *geo, *ints[:3], ias, tas, *ints[3:])
    ref_bytes = ref.pack(_pymav(1, 200, 9))
    got = _decode_one(ref_bytes)
    s = messages.decode_hil_state_quaternion(got.payload, DEFAULT_HOME)
    enc = framing.Encoder(1, 200)
    enc.seq = 9
    ours = messages.encode_hil_state_values(enc, t, s.quaternion, s.rates, s.position, s.velocity, s.accel, DEFAULT_HOME,
                                            s.ind_airspeed, s.true_airspeed)  # fmt: skip
    # the geodetic round trip through NED is exact to far below 1e-7 deg, so the bytes are identical
    assert ours == ref_bytes
    enc.seq = 9
    assert messages.encode_hil_state_quaternion(enc, s, DEFAULT_HOME) == ref_bytes


_wild = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e4, 1e4) | st.sampled_from([0.0, -0.0, 0.5, -0.5, 1e9])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(width=32), min_size=7, max_size=7), st.lists(_wild, min_size=11, max_size=11), st.integers(0, 2**40),
       st.sampled_from([DEFAULT_HOME, Home(47.0, 179.9999, 400.0)]))  # fmt: skip
def test_hil_state_fields_saturate_as_clamp_int_does(floats, v, t_us, home):
    """The one packer inlines clamp_int's in-range case: its integers are clamp_int's, for any value."""
    enc = framing.Encoder(2, 200)
    qw, qx, qy, qz, p, q, r = floats
    x, y, z, vn, ve, vd, ias, tas, ax, ay, az = v
    frame = messages.encode_hil_state_fields(enc, FlatEarth(home), t_us, qw, qx, qy, qz, p, q, r, x, y, z, vn, ve, vd,
                                             ias, tas, ax, ay, az)  # fmt: skip
    got = struct.unpack("<Q4ffffiiihhhHHhhh", _decode_one(frame).payload)
    lat, lon, alt = ned_to_geodetic(x, y, z, home)
    ci, big, k = messages.clamp_int, 2**31, 1000.0 / messages.GRAVITY
    want = (ci(lat * 1e7, -big, big - 1), ci(lon * 1e7, -big, big - 1), ci(alt * 1e3, -big, big - 1),
            *(ci(w * 100.0, -32768, 32767) for w in (vn, ve, vd)), ci(ias * 100.0, 0, 0xFFFF), ci(tas * 100.0, 0, 0xFFFF),
            *(ci(a * k, -32768, 32767) for a in (ax, ay, az)))  # fmt: skip
    assert got[8:] == want
    assert got[0] == t_us and struct.pack("<7f", *got[1:8]) == struct.pack("<7f", qw, qx, qy, qz, p, q, r)


def test_state_decodes_to_si_with_the_wire_quantisation():
    q = messages.euler_to_quaternion(0.1, -0.2, 2.5)
    pos, vel, acc = (12.345, -6.789, -30.0), (1.234, -0.5, 0.25), (0.5, -0.25, -9.81)
    enc = framing.Encoder(1, 200)
    data = messages.encode_hil_state_values(enc, 4000, q, (0.01, 0.02, 0.03), pos, vel, acc)
    s = messages.decode_hil_state_quaternion(_decode_one(data).payload)
    np.testing.assert_allclose(s.euler, [0.1, -0.2, 2.5], atol=1e-6)
    np.testing.assert_allclose(s.position[:2], pos[:2], atol=0.012)  # 1e-7 deg ≈ 1.1 cm
    assert s.position[2] == pytest.approx(pos[2], abs=5e-4)  # mm
    np.testing.assert_allclose(s.velocity, vel, atol=0.005)  # cm/s
    np.testing.assert_allclose(s.accel, acc, atol=0.5 * 9.80665e-3)  # mG
    # what pymavlink reads agrees
    ref = _parse_pymavlink(data)[0]
    lat, lon, alt = ned_to_geodetic(*pos)
    assert ref.lat == round(lat * 1e7) and ref.alt == round(alt * 1e3) and ref.vx == 123


@settings(max_examples=300, deadline=None)
@given(u64, st.lists(f32, min_size=7, max_size=7),
       st.tuples(st.integers(-890_000_000, 890_000_000), st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1)),
       st.lists(st.integers(-32768, 32767), min_size=3, max_size=3),
       st.sampled_from([DEFAULT_HOME, Home(47.0, 179.9999, 400.0), Home(-60.0, -180.0, 0.0)]))  # fmt: skip
def test_state_values_are_the_general_decoders_numbers(t, fl, geo, vel, home):
    """decode_hil_state_values (the autopilot's hot path) gives decode_hil_state_quaternion's floats, bit for bit."""
    norm = math.sqrt(sum(x * x for x in fl[:4])) or 1.0
    quat = [x / norm for x in fl[:4]]
    ref = mavlink.MAVLink_hil_state_quaternion_message(t, quat, *fl[4:7], *geo, *vel, 0, 0, 0, 0, 0)
    payload = _decode_one(ref.pack(_pymav(1, 200, 0))).payload
    s = messages.decode_hil_state_quaternion(payload, home)
    got = messages.decode_hil_state_values(payload, FlatEarth(home))
    want = (s.t, *s.position, *s.velocity, *s.euler, *s.rates)
    assert struct.pack("<13d", *got) == struct.pack("<13d", *want)


@given(u64, st.lists(f32, min_size=4, max_size=4), st.booleans(), st.booleans(), st.integers(0, 255))
def test_actuator_controls_bytes_match_pymavlink_both_ways(t, controls, armed, lockstep, seq):
    enc = framing.Encoder(4, 1)
    enc.seq = seq
    ours = messages.encode_hil_actuator_controls(enc, t, controls, armed=armed, lockstep=lockstep)
    mode = messages.MODE_FLAG_HIL_ENABLED | (messages.MODE_FLAG_SAFETY_ARMED if armed else 0)
    ref = mavlink.MAVLink_hil_actuator_controls_message(t, controls + [0.0] * 12, mode, 1 if lockstep else 0)
    assert ours == ref.pack(_pymav(4, 1, seq))
    enc.seq = seq
    assert messages.encode_hil_actuator_quad(enc, t, *controls, armed, lockstep) == ours  # the hot path's bytes
    payload = _decode_one(ours).payload
    msg = messages.decode_hil_actuator_controls(payload)
    assert msg.time_usec == t and msg.armed == armed and msg.lockstep == lockstep
    assert list(msg.controls[:4]) == [float(np.float32(c)) for c in controls] and msg.controls[4:] == (0.0,) * 12
    assert messages.decode_hil_actuator_quad(payload) == (t, *msg.controls[:4], msg.mode)
    assert messages.actuator_quad_reader(4).read(ours) == (t, *msg.controls[:4], msg.mode)  # every answer is full length


def test_actuator_controls_refuse_more_than_sixteen():
    with pytest.raises(ValueError, match="16"):
        messages.encode_hil_actuator_controls(framing.Encoder(1, 1), 0, [0.0] * 17)


@pytest.mark.parametrize("hb", [messages.SIMULATOR_HEARTBEAT, messages.autopilot_heartbeat(True), messages.autopilot_heartbeat(False)])
def test_heartbeat_bytes_match_pymavlink(hb):
    enc = framing.Encoder(1, 200)
    ref = mavlink.MAVLink_heartbeat_message(hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status, 3)
    assert messages.encode_heartbeat(enc, hb) == ref.pack(_pymav(1, 200, 0))
    assert messages.decode_heartbeat(_decode_one(messages.encode_heartbeat(enc, hb)).payload) == hb


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**41), st.lists(st.floats(-5e3, 5e3), min_size=3, max_size=3),
       st.lists(st.floats(-400.0, 400.0), min_size=3, max_size=3), st.floats(-10.0, 10.0), st.integers(1, 255))  # fmt: skip
def test_global_position_int_matches_pymavlink_both_ways(t_us, pos, vel, yaw, sysid):
    home = Home(47.0, 179.99, 300.0)
    ours = messages.encode_global_position_int(framing.Encoder(sysid, 1), t_us, pos, vel, yaw, home)
    lat, lon, alt = ned_to_geodetic(*pos, home)
    vx, vy, vz = (max(-32768, min(32767, round(v * 100.0))) for v in vel)
    ref = mavlink.MAVLink_global_position_int_message((t_us // 1000) & 0xFFFFFFFF, round(lat * 1e7), round(lon * 1e7),
                                                      round(alt * 1e3), round(-pos[2] * 1e3), vx, vy, vz,
                                                      round(math.degrees(yaw) * 100.0) % 36000)  # fmt: skip
    assert ours == ref.pack(_pymav(sysid, 1, 0))
    ms, p, v = messages.decode_global_position_int(_decode_one(ours).payload, home)
    assert ms == (t_us // 1000) & 0xFFFFFFFF
    np.testing.assert_allclose(p, pos, atol=0.012)
    np.testing.assert_array_equal(v, np.array([vx, vy, vz]) * 0.01)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_and_quaternion_round_trip(phi, theta, psi):
    q = messages.euler_to_quaternion(phi, theta, psi)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(messages.quaternion_to_euler(q), [phi, theta, psi], atol=1e-6)
    assert messages.euler_of_quaternion(*q.tolist()) == tuple(messages.quaternion_to_euler(q))


def test_clamp_int_saturates_and_maps_nan_to_zero():
    ci = messages.clamp_int
    assert (ci(2.5, 0, 10), ci(3.5, 0, 10), ci(-1.0, 0, 10), ci(11.0, 0, 10), ci(math.nan, -5, 5)) == (2, 4, 0, 10, 0)
    assert (ci(math.inf, -5, 5), ci(-math.inf, -5, 5), ci(0.0, 0, 10)) == (5, -5, 0)


def test_request_message_command_matches_pymavlink():
    from pymavlink.dialects.v20 import common as mavlink

    from quadcosim.core.link import framing, messages

    enc = framing.Encoder(1, 1)
    data = messages.encode_request_message(enc, 4, messages.MSG_GLOBAL_POSITION_INT, 5300)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = ref.parse_buffer(data)[0]
    assert msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
    assert (msg.target_system, msg.target_component, msg.param1, msg.param2) == (4, 1, 33.0, 5300.0)
    theirs = bytes(mavlink.MAVLink_command_long_message(4, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 33.0, 5300.0,
                                                        0, 0, 0, 0, 0).pack(ref))  # fmt: skip
    assert data == theirs  # same sequence number (0), same bytes
    cmd = messages.decode_command_long(framing.FrameParser().feed(data)[0].payload)
    assert cmd.command == mavlink.MAV_CMD_REQUEST_MESSAGE and cmd.params[:2] == (33.0, 5300.0) and cmd.target_system == 4


@given(u64, st.lists(st.floats(-1e3, 1e3, allow_nan=False, width=32), min_size=12, max_size=12),
       st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=4, max_size=4).filter(lambda q: sum(c * c for c in q) > 0.1))  # fmt: skip
def test_odometry_is_pymavlinks_message_and_round_trips_the_exact_state(t, v, q):
    n = math.sqrt(sum(c * c for c in q))
    qw, qx, qy, qz = (c / n for c in q)
    x, y, z, vn, ve, vd, p, qr, r = v[:9]
    enc = framing.Encoder(2, 200)
    frame = messages.encode_odometry_fields(enc, t, x, y, z, qw, qx, qy, qz, vn, ve, vd, p, qr, r)
    got = _parse_pymavlink(frame)[0]
    assert got.get_type() == "ODOMETRY" and got.time_usec == t
    assert got.frame_id == mavlink.MAV_FRAME_LOCAL_NED and got.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert math.isnan(got.pose_covariance[0]) and math.isnan(got.velocity_covariance[0]) and got.quality == 100
    assert (got.x, got.y, got.z) == (x, y, z)  # float32 inputs: exact
    # the twist is in the body frame: its speed is the NED speed
    assert math.hypot(got.vx, got.vy, got.vz) == pytest.approx(math.hypot(vn, ve, vd), rel=1e-5, abs=1e-4)
    back = messages.decode_odometry_values(_decode_one(frame).payload)
    assert back[0] == t * 1e-6 and back[1:4] == (x, y, z)
    np.testing.assert_allclose(back[4:7], (vn, ve, vd), rtol=1e-5, atol=2e-4)
    want = messages.quaternion_to_euler(np.array([qw, qx, qy, qz]))
    got_euler = np.array(back[7:10])
    assert np.allclose(np.cos(got_euler - want), 1.0, atol=1e-9) or abs(abs(want[1]) - math.pi / 2) < 1e-3
    assert back[10:13] == pytest.approx((p, qr, r), rel=1e-7)
