"""The gateway's state frames: each plant output in its field (pymavlink reads them back), and
the bytes of the kernel's general encoder (itself checked against pymavlink)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.core.geo import Home, ned_to_geodetic
from quadcosim.core.link import framing, messages
from quadcosim.gateway.plant import OUTPUT_INDEX, OUTPUT_NAMES
from quadcosim.gateway.wire import FrameEncoder

_f = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False) | st.sampled_from([0.0, -0.0, 0.5, -0.5, 1e6, -1e6, math.nan])


@settings(max_examples=300, deadline=None)
@given(st.lists(_f, min_size=len(OUTPUT_NAMES), max_size=len(OUTPUT_NAMES)), st.integers(0, 2**40), st.integers(0, 255))
def test_state_frames_equal_the_kernels_general_encoder(out, t_us, seq):
    home = Home(47.0, 179.9999, 400.0)  # east of here longitude wraps
    ref, fast = framing.Encoder(3, 200), framing.Encoder(3, 200)
    ref.seq = fast.seq = seq
    enc = FrameEncoder(fast, home)
    i = OUTPUT_INDEX
    pick = lambda *names: [out[i[n]] for n in names]  # noqa: E731
    assert enc.state(t_us, out) == messages.encode_hil_state_values(
        ref, t_us, pick("qw", "qx", "qy", "qz"), pick("p", "q", "r"), pick("x", "y", "z"), pick("vx", "vy", "vz"),
        pick("acc_x", "acc_y", "acc_z"), home)
    assert fast.seq == ref.seq == (seq + 1) & 0xFF


class _Sink:
    def write(self, data):  # pymavlink wants a file
        pass


def test_each_plant_output_goes_in_its_field_as_pymavlink_reads_it():
    out = [0.0] * len(OUTPUT_NAMES)
    named = {"x": 12.5, "y": -3.25, "z": -7.0, "vx": 1.5, "vy": -0.25, "vz": 0.125, "p": 0.1, "q": -0.2, "r": 0.3,
             "qw": 0.9, "qx": 0.1, "qy": -0.3, "qz": 0.2, "acc_x": 0.5, "acc_y": -0.25, "acc_z": -9.80665,
             "phi": 9.0, "theta": 9.0, "psi": 9.0}  # fmt: skip  (the Euler angles are not sent)
    for name, value in named.items():
        out[OUTPUT_INDEX[name]] = value
    home = Home()
    frame = FrameEncoder(framing.Encoder(2, messages.SIMULATOR_COMPONENT_ID), home).state(8000, out)
    m = mavlink.MAVLink(_Sink())
    (msg,) = m.parse_buffer(frame)
    lat, lon, alt = ned_to_geodetic(12.5, -3.25, -7.0, home)
    assert msg.get_type() == "HIL_STATE_QUATERNION" and msg.get_srcSystem() == 2 and msg.get_srcComponent() == 200
    assert (msg.time_usec, msg.lat, msg.lon, msg.alt) == (8000, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3))
    assert (msg.vx, msg.vy, msg.vz, msg.ind_airspeed, msg.true_airspeed) == (150, -25, 12, 0, 0)  # 12.5 cm/s: half to even
    assert (msg.xacc, msg.yacc, msg.zacc) == (round(500 / 9.80665), round(-250 / 9.80665), -1000)
    assert list(msg.attitude_quaternion) == pytest.approx([0.9, 0.1, -0.3, 0.2], rel=1e-7)
    assert (msg.rollspeed, msg.pitchspeed, msg.yawspeed) == pytest.approx((0.1, -0.2, 0.3), rel=1e-7)
