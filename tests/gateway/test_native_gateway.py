"""The gateway's compiled step against its Python reference: the same frames, counters,
telemetry and tlog bytes for the same answers — usual ones, faulty ones, with sensor noise,
gusts and disturbances — vehicle by vehicle and through the compiled Fleet's socket loop."""

from __future__ import annotations

import math
import random
import select
import socket

import pytest

from quadcosim.core.link import framing, messages
from quadcosim.gateway import native
from quadcosim.gateway.config import config_from_mapping
from quadcosim.gateway.vehicle import VehicleSim

pytestmark = pytest.mark.skipif(not native.NATIVE, reason="the compiled gateway step is not built (pip install -e .)")


def _config(tmp, mode="lockstep", extras=None, n=1):
    vehicles = []
    for i in range(n):
        v = {"instance": i, "name": f"v{i}", "initial": {"position": [2.0 * i, 0.0, -5.0]}, "telemetry": str(tmp / f"{i}.parquet"),
             "tlog": str(tmp / "mavlink" / f"{i}.tlog"), **(extras or {})}  # fmt: skip  (a folder the tlog writer makes)
        vehicles.append(v)
    return config_from_mapping({"gateway": {"mode": mode, "end_time": 10.0, "odometry": True, "seed": 7}, "vehicle": vehicles})


def _pair(tmp_path, fmu_path, mode="lockstep", extras=None):
    """A reference and a compiled simulation of the same vehicle, writing their own files."""
    (tmp_path / "ref").mkdir()
    (tmp_path / "nat").mkdir()
    ref_cfg, nat_cfg = _config(tmp_path / "ref", mode, extras), _config(tmp_path / "nat", mode, extras)
    ref = VehicleSim(ref_cfg.vehicles[0], ref_cfg, fmu_path)
    nat = native.NativeVehicleSim(nat_cfg.vehicles[0], nat_cfg, fmu_path)
    return ref, nat


def _answers(rnd: random.Random, enc, t_us: int, dt_us: int, u0: float) -> list[bytes]:
    """One step's bytes from the autopilot: mostly the usual answer, sometimes a fault."""
    u = [u0 * (1.0 + 0.05 * rnd.uniform(-1.0, 1.0)) for _ in range(4)]

    def answer(controls=u, t=t_us, armed=True):  # noqa: ANN001, ANN202
        return messages.encode_hil_actuator_controls(enc, t, controls, armed=armed)

    bad = list(u)
    bad[rnd.randrange(4)] = rnd.choice([math.nan, math.inf, -0.25, 1.5])
    return rnd.choice([
        [answer()], [answer()], [answer()], [answer()], [answer(bad)], [answer(armed=False)],
        [answer(t=max(0, t_us - dt_us)), answer()], [answer(t=t_us + dt_us), answer()], [answer(), answer()],
        [messages.encode_heartbeat(enc, messages.autopilot_heartbeat(True)), answer()], [answer()[:30], answer()[30:]],
        [b"\xfd\x00junk" + answer()],
    ])  # fmt: skip


_EXTRAS = [
    None,
    {"sensors": {"noise": True}},
    {"wind": {"velocity": [1.0, -0.5, 0.0], "gust_std": 0.3}, "sensors": {"noise": True}},
    {"disturbances": [{"kind": "impulse", "time": 0.2, "force": [0.5, 0.0, -1.0], "duration": 0.1},
                      {"kind": "step", "time": 0.5, "torque": [0.0, 0.01, 0.0]}]},
]  # fmt: skip


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("extras", _EXTRAS, ids=["plain", "noise", "gusts", "disturbances"])
def test_a_compiled_vehicle_flies_as_the_reference(fmu_path, tmp_path, mode, extras):
    ref, nat = _pair(tmp_path, fmu_path, mode, extras)
    rnd = random.Random(3)
    enc_r = framing.Encoder(1, messages.AUTOPILOT_COMPONENT_ID)
    u0 = ref.hover_omega / ref.omega_max
    assert nat.sensor_frames() == ref.sensor_frames()
    now = 10.0
    for _ in range(400):
        for chunk in _answers(rnd, enc_r, ref.time_usec, ref.dt_usec, u0):
            now += 0.001
            ref.receive(chunk, now)
            nat.receive(chunk, now)
        assert (nat.answered, nat.command, nat.last_command_wall) == (ref.answered, ref.command, ref.last_command_wall)
        if mode == "realtime" and rnd.random() < 0.05:
            ref.cut_motors()
            nat.cut_motors()
        ref.step()
        nat.step()
        assert nat.sensor_frames() == ref.sensor_frames()
        if rnd.random() < 0.1:
            assert nat.resend() == ref.resend()
    assert nat.summary() == ref.summary()
    ref.close()
    nat.close()
    for name in ("0.parquet", "mavlink/0.tlog"):
        assert (tmp_path / "nat" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def _answer_for(sim_frames: bytes, enc, u: float) -> bytes:
    """The usual answer to a frame set (its HIL_SENSOR's time stamp)."""
    (f, *_rest) = framing.FrameParser().feed(sim_frames)
    t_us = messages.decode_hil_sensor(f.payload).time_usec
    return messages.encode_hil_actuator_quad(enc, t_us, u, u, u, u)


def test_the_fleet_serves_every_vehicles_socket_as_the_reference_loop(fmu_path, tmp_path):
    """Two vehicles: the compiled Fleet reads the answers from their sockets, steps the plants
    and sends the frames; the reference gets the same answers through receive()/step()/
    sensor_frames(). Frames on the wire, counters and files are the same."""
    for d in ("ref", "nat"):
        (tmp_path / d).mkdir()
    ref_cfg, nat_cfg = _config(tmp_path / "ref", n=2), _config(tmp_path / "nat", n=2)
    refs = [VehicleSim(v, ref_cfg, fmu_path) for v in ref_cfg.vehicles]
    nats = [native.NativeVehicleSim(v, nat_cfg, fmu_path) for v in nat_cfg.vehicles]
    fleet = native.make_fleet(nats)
    pairs = [socket.socketpair() for _ in nats]
    try:
        for k, (gw, _ap) in enumerate(pairs):
            gw.setblocking(False)
            fleet.set_fd(k, gw.fileno())
        encs = [framing.Encoder(v.sysid, messages.AUTOPILOT_COMPONENT_ID) for v in nat_cfg.vehicles]
        frames = [n.sensor_frames() for n in nats]
        assert frames == [r.sensor_frames() for r in refs]
        rnd = random.Random(11)
        now = 50.0
        for step in range(300):
            order = list(range(2))
            rnd.shuffle(order)
            events = []
            for k in order:
                u = refs[k].hover_omega / refs[k].omega_max * (1.0 + 0.01 * rnd.uniform(-1, 1))
                data = _answer_for(frames[k], encs[k], u)
                if step % 37 == 5:  # now and then a heartbeat with it: the Python path
                    data = messages.encode_heartbeat(encs[k], messages.autopilot_heartbeat(True)) + data
                pairs[k][1].sendall(data)
                events.append((pairs[k][0].fileno(), select.POLLIN))
                refs[k].receive(data, now)
            now += 0.004
            slow, done = fleet.service(events, now)
            assert slow == [] and done == 0
            for k in order:
                assert refs[k].answered
                refs[k].step()
                want = refs[k].sensor_frames()
                got = pairs[k][1].recv(1 << 16)
                assert got == want
                frames[k] = got
        for r, n in zip(refs, nats):
            assert n.summary() == r.summary()
            assert n.parser.counters.frames > 300
    finally:
        for a, b in pairs:
            a.close()
            b.close()
        for s in refs + nats:
            s.close()
    for k in range(2):
        for name in (f"{k}.parquet", f"mavlink/{k}.tlog"):
            assert (tmp_path / "nat" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


def test_a_closed_socket_is_left_to_the_python_loop(fmu_path, tmp_path):
    cfg = _config(tmp_path)
    sim = native.NativeVehicleSim(cfg.vehicles[0], cfg, fmu_path)
    fleet = native.make_fleet([sim])
    a, b = socket.socketpair()
    try:
        fleet.set_fd(0, a.fileno())
        b.close()
        slow, done = fleet.service([(a.fileno(), select.POLLIN)], 1.0)
        assert slow == [("closed", 0, 0)] and done == 0
        slow, _ = fleet.service([(12345, select.POLLIN), (a.fileno(), select.POLLIN | select.POLLHUP)], 1.0)
        assert slow == [("event", 12345, select.POLLIN), ("event", a.fileno(), select.POLLIN | select.POLLHUP)]
    finally:
        a.close()
        sim.close()
