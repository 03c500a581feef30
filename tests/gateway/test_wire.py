"""The gateway's fast frame paths agree byte for byte with quadcosim.core.link.hil (itself checked against pymavlink)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.core.link import hil
from quadcosim.gateway.plant import OUTPUT_INDEX, OUTPUT_NAMES
from quadcosim.gateway.wire import FrameEncoder, single_actuator_frame
from quadcosim.core.geo import Home

_f = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False) | st.sampled_from([0.0, -0.0, 0.5, -0.5, 1e6, -1e6, math.nan])


@settings(max_examples=300, deadline=None)
@given(st.lists(_f, min_size=len(OUTPUT_NAMES), max_size=len(OUTPUT_NAMES)), st.lists(_f, min_size=13, max_size=13),
       st.integers(0, 2**40), st.integers(0, 255))
def test_fast_sensor_and_state_frames_equal_hil_encoders(out, values, t_us, seq):
    home = Home(47.0, 179.9999, 400.0)  # east of here longitude wraps
    ref, fast = hil.Encoder(3, 200), hil.Encoder(3, 200)
    ref.seq = fast.seq = seq
    enc = FrameEncoder(fast, home)
    i = OUTPUT_INDEX
    pick = lambda *names: [out[i[n]] for n in names]  # noqa: E731
    assert enc.sensor(t_us, values, 0x1FFF) == hil.encode_hil_sensor_values(ref, t_us, values, 0x1FFF)
    assert enc.state(t_us, out) == hil.encode_hil_state_values(
        ref, t_us, pick("qw", "qx", "qy", "qz"), pick("p", "q", "r"), pick("x", "y", "z"), pick("vx", "vy", "vz"),
        pick("acc_x", "acc_y", "acc_z"), home)
    assert fast.seq == ref.seq == (seq + 2) & 0xFF


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(width=32), min_size=4, max_size=16), st.integers(0, 2**63), st.booleans())
def test_single_actuator_frame_matches_the_parser(controls, t_us, armed):
    frame = hil.encode_hil_actuator_controls(hil.Encoder(2, 1), t_us, controls, armed=armed)
    parsed = hil.FrameParser(accept_sysid=2).feed(frame)
    assert single_actuator_frame(frame, 2) == parsed[0].payload
    assert single_actuator_frame(frame, 3) is None  # another system: the parser decides
    assert single_actuator_frame(frame[:-1], 2) is None  # truncated
    assert single_actuator_frame(frame + frame, 2) is None  # two frames
    bad = bytearray(frame)
    bad[12] ^= 0x40
    assert single_actuator_frame(bytes(bad), 2) is None  # bad CRC
    hb = hil.encode_heartbeat(hil.Encoder(2, 1), hil.autopilot_heartbeat(True))
    assert single_actuator_frame(hb, 2) is None  # another message


_SENT = (hil.MSG_HIL_SENSOR, hil.MSG_HIL_STATE_QUATERNION, hil.MSG_HIL_GPS, hil.MSG_HEARTBEAT)


def _gateway_frames(t_us: int, values: list[float], seq: int) -> list[bytes]:
    enc = hil.Encoder(4, hil.SIMULATOR_COMPONENT_ID)
    enc.seq = seq
    fe = FrameEncoder(enc, Home())
    out = [v * 0.01 for v in values[:len(OUTPUT_NAMES)]] + [0.0] * max(0, len(OUTPUT_NAMES) - len(values))
    return [fe.sensor(t_us, values[:13], 0x1FFF), fe.state(t_us, out),
            hil.encode_heartbeat(enc, hil.SIMULATOR_HEARTBEAT)]


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**50), st.lists(st.floats(-1e3, 1e3), min_size=24, max_size=24), st.integers(0, 255),
       st.lists(st.integers(0, 2), max_size=6), st.binary(max_size=8), st.integers(0, 40))
def test_whole_frames_equal_the_parser_or_defer_to_it(t_us, values, seq, picks, garbage, cut):
    """Where whole_frames answers it gives the parser's frames; garbage, cuts and foreign
    frames make it answer None (the parser then counts and drops them)."""
    frames = _gateway_frames(t_us, values, seq)
    fast = hil.fast_path(4, _SENT)
    chunk = b"".join(frames[k] for k in picks)
    got = hil.whole_frames(chunk, fast)
    parsed = hil.FrameParser(accept_sysid=4, accept_msgids=_SENT).feed(chunk)
    assert got == [(f.msgid, f.payload) for f in parsed]
    if chunk:
        assert hil.whole_frames(chunk + garbage[:1] if garbage else chunk[:-1], fast) is None
        part = chunk[: max(0, len(chunk) - 1 - cut)]  # cut inside a frame, or at a frame's end
        whole = hil.whole_frames(part, fast)
        assert whole is None or whole == [(f.msgid, f.payload) for f in hil.FrameParser(4, _SENT).feed(part)]
        assert hil.whole_frames(chunk, hil.fast_path(5, _SENT)) is None  # another system
        assert hil.whole_frames(chunk, hil.fast_path(4, (hil.MSG_HIL_GPS,))) is None  # other messages
    if garbage:
        assert hil.whole_frames(garbage + chunk, fast) is None or garbage + chunk == chunk
