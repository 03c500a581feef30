"""The ground-station links' compiled framing (``_gcs``, C on the generated MAVLink headers)
against pymavlink's own ``msg.pack(mav)``, the reference: the same bytes for every message of
the common dialect on fuzzed values, pymavlink's bytes or pymavlink's error for values struct
would not take as they are, and the link's telemetry streams framed alike."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation import link as link_mod
from quadcosim.controller.groundstation import telemetry_streams
from quadcosim.controller.groundstation.link import pack_message
from quadcosim.controller.groundstation.vehicle_api import BatteryState, LandedState, VehicleSnapshot

gcs = pytest.importorskip("quadcosim.controller.groundstation._gcs", reason="the compiled framing is built by pip install -e .")

#: mavlink_message_type_t of the generated headers, by pymavlink's type name
C_TYPES = {"char": 0, "uint8_t": 1, "int8_t": 2, "uint16_t": 3, "int16_t": 4, "uint32_t": 5, "int32_t": 6,
           "uint64_t": 7, "int64_t": 8, "float": 9, "double": 10}  # fmt: skip
RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1), "uint16_t": (0, 2**16 - 1),
          "int16_t": (-(2**15), 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
          "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1)}  # fmt: skip
CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
FLOAT32_MAX = 3.4028234663852886e38


def _codec(sysid: int, compid: int, seq: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


def _scalar(kind: str, wild: bool):
    """Values of one field of pymavlink type ``kind``: those struct takes (``wild``: also
    those it refuses or converts: out of range, floats for integers, huge floats …)."""
    if kind in ("float", "double"):
        base = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                         st.integers(-(2**24), 2**24), st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf]))  # fmt: skip
        if kind == "double":
            base = st.one_of(base, st.floats(allow_nan=True, allow_infinity=True))
        if wild:
            base = st.one_of(base, st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([FLOAT32_MAX * 1.5, 1e300]),
                             st.just("1.0"), st.integers(-(2**70), 2**70).map(lambda n: n * 10**300 if abs(n) > 2**69 else n),
                             st.builds(np.float64, st.floats(-1e6, 1e6)), st.builds(np.float32, st.floats(-1e6, 1e6, width=32)))  # fmt: skip
        return base
    lo, hi = RANGES[kind]
    edges = st.sampled_from([lo, hi, 0, min(hi, 1)])
    base = st.one_of(st.integers(lo, hi), edges, st.booleans(), st.builds(np.int64, st.integers(max(lo, -(2**63)), min(hi, 2**63 - 1))))
    if wild:
        base = st.one_of(base, st.integers(lo - 3, lo - 1), st.integers(hi + 1, hi + 3), st.floats(-10, 10),
                         st.just(2**80), st.just(None))  # fmt: skip
    return base


def _field(kind: str, length: int, wild: bool):
    if kind == "char" and length:
        raw = st.binary(max_size=length + (8 if wild else 0))
        return st.one_of(raw, st.binary(max_size=length).map(bytearray)) if wild else raw
    if length:
        sizes = (max(0, length - 2), length + 2) if wild else (length, length)
        return st.one_of(st.lists(_scalar(kind, wild), min_size=sizes[0], max_size=sizes[1]),
                         st.lists(_scalar(kind, wild), min_size=length, max_size=length).map(tuple))  # fmt: skip
    return _scalar(kind, wild)


def _message(data, cls, wild: bool):
    values = [data.draw(_field(t, n, wild), label=name)
              for name, t, n in zip(cls.fieldnames, cls.fieldtypes, _array_lengths(cls))]  # fmt: skip
    return cls(*values)


def _array_lengths(cls) -> list[int]:
    """The array length of each field (0: a scalar), in the constructor's (XML) order."""
    by_wire = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [by_wire[name] for name in cls.fieldnames]


def _both(msg, mav):
    """(bytes, None) or (None, exception type) of pymavlink's pack and of pack_message."""
    out = []
    for f in (lambda: msg.pack(mav), lambda: pack_message(msg, mav)):
        try:
            out.append((f(), None))
        except Exception as exc:  # noqa: BLE001 (whatever pymavlink raises, both must raise it)
            out.append((None, type(exc)))
    return out


def test_the_link_frames_with_the_compiled_module():
    assert link_mod._native_gcs is gcs


def test_the_reference_frames_when_native_is_off():
    code = "from quadcosim.controller.groundstation import link; assert link._native_gcs is None"
    env = dict(os.environ, QUADCOSIM_NATIVE="0")
    subprocess.run([sys.executable, "-c", code], env=env, check=True)


def test_the_generated_layouts_are_pymavlinks():
    """Every message: the generated table's fields are pymavlink's, in the constructor's order,
    with pymavlink's types, array lengths and wire offsets."""
    for cls in CLASSES:
        fields = gcs.fields(cls.id)
        assert fields is not None, cls.msgname
        assert [f[0] for f in fields] == list(cls.fieldnames), cls.msgname
        assert [f[1] for f in fields] == [C_TYPES[t] for t in cls.fieldtypes], cls.msgname
        assert [f[2] for f in fields] == _array_lengths(cls), cls.msgname
        offsets = {}
        at = 0
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
            offsets[name] = at
            kind = cls.fieldtypes[cls.fieldnames.index(name)]
            at += max(1, n) * {"char": 1, "uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "uint32_t": 4,
                               "int32_t": 4, "float": 4, "uint64_t": 8, "int64_t": 8, "double": 8}[kind]  # fmt: skip
        assert [f[3] for f in fields] == [offsets[name] for name in cls.fieldnames], cls.msgname
    assert gcs.fields(2**24 - 1) is None


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), cls=st.sampled_from(CLASSES), sysid=st.integers(0, 255), compid=st.integers(0, 255),
       seq=st.integers(0, 255))  # fmt: skip
def test_every_message_is_framed_as_pymavlink_frames_it(data, cls, sysid, compid, seq):
    msg = _message(data, cls, wild=False)
    mav = _codec(sysid, compid, seq)
    native = gcs.pack(msg, seq, sysid, compid)
    assert native is not None, cls.msgname
    assert native == msg.pack(mav)
    assert pack_message(msg, mav) == native


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), cls=st.sampled_from(CLASSES), seq=st.integers(0, 255))
def test_values_struct_refuses_get_pymavlinks_error_or_bytes(data, cls, seq):
    """Values out of range, of the wrong type, arrays too short or too long: the compiled path
    either frames what pymavlink frames or leaves the message to pymavlink (its error)."""
    try:
        msg = _message(data, cls, wild=True)
    except Exception:  # noqa: BLE001 (pymavlink's constructor refused the values: nothing to frame)
        return
    mav = _codec(42, 1, seq)
    (ref, ref_error), (got, got_error) = _both(msg, mav)
    assert ref_error == got_error
    assert ref == got
    native = gcs.pack(msg, seq, 42, 1)
    assert native is None or native == ref


def test_signed_links_are_framed_by_pymavlink():
    from quadcosim.controller.groundstation import signing

    mav = _codec(3, 1, 9)
    signing.enable(mav, signing.signing_key("a passphrase"), 4)
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    frame = pack_message(msg, mav)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(frame) == 12 + 9 + 13


def test_messages_pymavlink_cannot_pack_are_left_to_it():
    class NotAMessage:
        id = 0

    assert gcs.pack(NotAMessage(), 0, 1, 1) is None  # no fields to read
    mav = _codec(1, 1, 0)
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    msg.custom_mode = 1.5  # struct refuses a float for an integer
    assert gcs.pack(msg, 0, 1, 1) is None
    with pytest.raises(Exception) as ref:
        msg.pack(mav)
    with pytest.raises(ref.type):
        pack_message(msg, mav)
    with pytest.raises(ValueError):
        gcs.pack(msg, 256, 1, 1)


SNAPSHOTS = st.builds(
    lambda t, pos, vel, eul, rates, home, home_ned, yaw, armed, mode, landed, omega, thr, current, reached: VehicleSnapshot(
        sysid=1, t_sim=t, position=np.array(pos), velocity=np.array(vel), euler=np.array(eul),
        quaternion=np.array([math.cos(eul[0] / 2), 0.0, 0.0, math.sin(eul[0] / 2)]), rates=np.array(rates),
        t_wall=0.0, home=home, armed=armed, main_mode=mode[0], sub_mode=mode[1], landed_state=landed,
        home_ned=np.array(home_ned), home_yaw=yaw, rotor_speeds=np.array(omega), throttle=thr,
        mission_current=current, mission_reached=reached),
    st.floats(0, 1e5), st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3), st.lists(st.floats(-4, 4), min_size=3, max_size=3),
    st.lists(st.floats(-20, 20), min_size=3, max_size=3),
    st.tuples(st.floats(-80, 80), st.floats(-179, 179), st.floats(-100, 3000)),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3), st.floats(-4, 4), st.booleans(),
    st.sampled_from([(4, 4), (4, 3), (6, 0), (3, 0), (2, 0), (4, 6)]), st.sampled_from(list(LandedState)),
    st.lists(st.floats(0, 2000), min_size=4, max_size=4), st.floats(0, 1), st.integers(0, 70000), st.integers(-1, 50),
)  # fmt: skip
BATTERIES = st.builds(BatteryState, voltage=st.floats(0, 30), current=st.floats(-5, 400), remaining=st.floats(0, 1),
                      consumed=st.floats(0, 100), energy=st.floats(0, 1e9), time_remaining=st.floats(0, 1e7) | st.just(math.inf))  # fmt: skip


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(snap=SNAPSHOTS, battery=BATTERIES, total=st.integers(0, 100), failsafe=st.booleans(), fenced=st.booleans(),
       breached=st.booleans(), seq=st.integers(0, 255))  # fmt: skip
def test_every_telemetry_stream_is_framed_as_pymavlink_frames_it(snap, battery, total, failsafe, fenced, breached, seq):
    frame = telemetry_streams.Frame(snap, battery, total, failsafe, fence_enabled=fenced, fence_breached=breached)
    for msg_id, build in telemetry_streams.BUILDERS.items():
        try:
            msg = build(frame)
        except (OverflowError, ValueError):
            continue
        mav = _codec(7, 1, seq)
        (ref, ref_error), (got, got_error) = _both(msg, mav)
        assert (ref_error, ref) == (got_error, got), msg_id
        if ref is not None:
            assert gcs.pack(msg, seq, 7, 1) == ref, msg_id  # the streams never need pymavlink's help
