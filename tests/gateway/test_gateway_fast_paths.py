"""The gateway's fast paths give what its general paths give: same bytes, same counters."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.core.link import framing, messages
from quadcosim.gateway.config import config_from_mapping
from quadcosim.gateway.server import end_step
from quadcosim.gateway.vehicle import VehicleSim

_control = st.one_of(st.floats(-2.0, 2.0, width=32), st.sampled_from([0.0, 1.0, math.nan, math.inf, -math.inf]))


@settings(max_examples=200, deadline=None)
@given(controls=st.lists(_control, min_size=4, max_size=16), t_us=st.integers(0, 2**63 - 1), armed=st.booleans(),
       sysid=st.integers(1, 255))  # fmt: skip
def test_the_answer_reader_agrees_with_the_general_decoder(controls, t_us, armed, sysid):
    frame = messages.encode_hil_actuator_controls(framing.Encoder(sysid, 1), t_us, controls, armed=armed)
    quad = messages.actuator_quad_reader(sysid).read(frame)
    one = framing.single_frame(frame, framing.fast_path(sysid, (messages.MSG_HIL_ACTUATOR_CONTROLS, messages.MSG_HEARTBEAT)))
    assert one is not None and one[0] == messages.MSG_HIL_ACTUATOR_CONTROLS
    if quad is None:  # only a frame shortened by trailing zeros may take the general path
        assert len(frame) < 93
        return
    msg = messages.decode_hil_actuator_controls(one[1])
    t, u0, u1, u2, u3, mode = quad
    assert (t, mode) == (msg.time_usec, msg.mode)
    assert [u0, u1, u2, u3] == pytest.approx(list(msg.controls[:4]), nan_ok=True, rel=0, abs=0)
    assert messages.actuator_quad_reader(sysid % 255 + 1).read(frame) is None  # another system
    assert messages.actuator_quad_reader(sysid).read(frame[:-1] + bytes([frame[-1] ^ 1])) is None  # bad CRC
    assert messages.actuator_quad_reader(sysid).read(frame + frame) is None  # two frames


def _sim(tmp, name, mode, fmu_path):
    v = {"instance": 0, "name": "v0", "initial": {"position": [0.0, 0.0, -5.0]},
         "telemetry": str(tmp / f"{name}.csv"), "tlog": str(tmp / f"{name}.tlog"),
         "wind": {"gust_std": 0.2}, "sensors": {"noise": True}}  # fmt: skip
    cfg = config_from_mapping({"gateway": {"mode": mode, "end_time": 10.0}, "vehicle": [v]})
    return VehicleSim(cfg.vehicles[0], cfg, fmu_path)


def _chunks(rnd: random.Random, enc: framing.Encoder, t_us: int, dt_us: int, u0: float) -> list[bytes]:
    """This step's bytes from the autopilot: usually one good answer, sometimes a fault."""
    u = [u0 * (1.0 + 0.05 * rnd.uniform(-1.0, 1.0)) for _ in range(4)]

    def answer(controls=u, t=t_us, armed=True):  # noqa: ANN001, ANN202
        return messages.encode_hil_actuator_controls(enc, t, controls, armed=armed)

    bad = list(u)
    bad[rnd.randrange(4)] = rnd.choice([math.nan, math.inf, -0.25, 1.5])
    return rnd.choice([
        [answer()], [answer()], [answer()], [answer(bad)], [answer(armed=False)],
        [answer(t=max(0, t_us - dt_us)), answer()], [answer(t=t_us + dt_us), answer()], [answer(), answer()],
        [messages.encode_heartbeat(enc, messages.autopilot_heartbeat(True)), answer()],
    ])  # fmt: skip


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_usual_answers_take_the_fast_path_with_the_general_paths_results(fmu_path, tmp_path, mode):
    # Sim "whole" gets each chunk as it is (a lone full answer takes the fast path); sim "split"
    # gets every chunk in two pieces, so all of it goes through the resynchronising parser.
    whole, split = _sim(tmp_path, "whole", mode, fmu_path), _sim(tmp_path, "split", mode, fmu_path)
    rnd = random.Random(5)
    enc = framing.Encoder(1, messages.AUTOPILOT_COMPONENT_ID)
    u0 = whole.hover_omega / whole.omega_max
    assert whole.sensor_frames() == split.sensor_frames()
    now = 100.0
    for _ in range(300):
        for chunk in _chunks(rnd, enc, whole.time_usec, whole.dt_usec, u0):
            now += 0.001
            whole.receive(chunk, now)
            cut = rnd.randrange(1, len(chunk))
            split.receive(chunk[:cut], now)
            split.receive(chunk[cut:], now)
        assert whole.answered and split.answered
        assert (whole.command, whole.last_command_wall) == (split.command, split.last_command_wall)
        whole.step()
        split.step()
        assert whole.sensor_frames() == split.sensor_frames()
    a, b = whole.summary(), split.summary()
    assert a == b
    c = a["counters"]
    assert c["actuator_accepted"] >= 300 and c["controls_clamped"] + c["controls_nonfinite"] > 0 and c["disarmed_answers"] > 0
    if mode == "lockstep":
        assert c["stale_answers"] > 0 and c["future_answers"] > 0 and c["duplicate_answers"] > 0
    whole.close()
    split.close()
    assert (tmp_path / "whole.csv").read_bytes() == (tmp_path / "split.csv").read_bytes()
    assert (tmp_path / "whole.tlog").read_bytes() == (tmp_path / "split.tlog").read_bytes()


@pytest.mark.parametrize("dt_us", [1000, 2500, 4000, 10000])
@pytest.mark.parametrize("end_time", [0.001, 0.004, 0.006, 1.0, 6.0, 59.998, 123.4567])
def test_end_step_is_the_first_step_whose_time_reaches_the_end(end_time, dt_us):
    dt = dt_us * 1e-6

    def reached(k):  # the server's end test on VehicleSim.t
        return k * dt_us * 1e-6 >= end_time - 0.5 * dt

    k = end_step(end_time, dt, dt_us)
    assert reached(k) and (k == 0 or not reached(k - 1))
    assert end_step(None, dt, dt_us) is None
