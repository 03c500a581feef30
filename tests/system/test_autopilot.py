"""The autopilot side of the HIL link, the obstacle broadcasts and the controller's log.

The gateway tests use the real gateway (real FMU through fmpy) over loopback TCP; the link
tests play the simulator with a small TCP server of their own, to make it re-send and garble.
"""

from __future__ import annotations

import math
import random
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.core.link import framing, messages
from quadcosim.core.link.messages import decode_global_position_int, encode_global_position_int

from quadcosim.core import ports
from quadcosim.controller.autopilot.hil_client import HilClient, LinkClosed, controls_from_omega, state_from_payload, state_of_sample
from quadcosim.controller.autopilot.traffic import TrafficReceiver, broadcast_stamp_ms
from quadcosim.controller.autopilot.fleet_link import FleetLink
from quadcosim.controller.autopilot.cascades import build_cascade
from quadcosim.controller.autopilot.run_config import load_run_config
from quadcosim.controller.autopilot.control_log import COLUMNS, ControlLog
from quadcosim.controller.laws.types import PositionReference
from quadcosim.core.geo import Home
from quadcosim.results.layout import CONTROL_COLUMNS

HOME = Home()


def _frames(enc: framing.Encoder, t_us: int, pos=(0.0, 0.0, -10.0), quat=(1.0, 0.0, 0.0, 0.0)) -> bytes:
    sensor = messages.encode_hil_sensor_values(enc, t_us, [0.0, 0.0, -9.81] + [0.0] * 6 + [101325.0, 0.0, 498.0, 288.15],
                                          messages.FIELDS_ALL)  # fmt: skip
    state = messages.encode_hil_state_values(enc, t_us, quat, (0.0, 0.0, 0.0), pos, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81), HOME)
    return sensor + state


class _Simulator:
    """A test peer playing the gateway: a TCP server that sends what the test says."""

    def __init__(self) -> None:
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.conn: socket.socket | None = None
        self.enc = framing.Encoder(1, messages.SIMULATOR_COMPONENT_ID)
        self.parser = framing.FrameParser(accept_msgids=(messages.MSG_HIL_ACTUATOR_CONTROLS,))

    def accept(self) -> None:
        self.conn, _ = self.server.accept()
        self.conn.settimeout(5.0)

    def answers(self, n: int) -> list[framing.Frame]:
        out: list[framing.Frame] = []
        while len(out) < n:
            out += self.parser.feed(self.conn.recv(4096))
        return out

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


@pytest.fixture
def sim():
    s = _Simulator()
    yield s
    s.close()


def _connected(sim: _Simulator) -> HilClient:
    client = HilClient(1, sim.port, home=HOME, name="vehicle 0")
    t = threading.Thread(target=sim.accept)
    t.start()
    client.connect(timeout=5.0)
    t.join()
    return client


def _wait_fresh(client: HilClient, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not client.receive():
        assert time.monotonic() < deadline
        time.sleep(0.001)


def test_answer_echoes_time_and_repeat_is_answered_again(sim):
    client = _connected(sim)
    sim.conn.sendall(_frames(sim.enc, 4000))
    _wait_fresh(client)
    assert client.fresh and client.time_usec == 4000
    client.send_controls([0.5, 0.5, 0.5, 0.5], armed=True)
    first = sim.answers(1)[0]
    msg = messages.decode_hil_actuator_controls(first.payload)
    assert msg.time_usec == 4000 and msg.lockstep and msg.armed
    assert msg.controls[:4] == (0.5, 0.5, 0.5, 0.5)
    assert not client.fresh
    # the simulator lost the answer and re-sends the same frame set: the same answer again
    sim.conn.sendall(_frames(sim.enc, 4000))
    _wait_fresh(client)
    assert not client.fresh
    assert client.answer_repeat()
    again = sim.answers(1)[0]
    assert again.raw == first.raw
    assert client.counters["repeats"] == 1 and client.counters["reanswers"] == 1
    client.close()


def test_garbage_between_frame_sets_is_dropped(sim):
    client = _connected(sim)
    rng = random.Random(3)
    junk = bytes(rng.randrange(256) for _ in range(300)).replace(b"\xfd", b"\x00")
    sim.conn.sendall(junk + _frames(sim.enc, 8000, pos=(3.0, -4.0, -12.0)) + junk[:50])
    _wait_fresh(client)
    assert client.time_usec == 8000
    assert client.state.position == pytest.approx([3.0, -4.0, -12.0], abs=0.012)  # degE7 quantisation
    assert client.parser.counters.bytes_skipped == 350
    client.close()


def test_nan_controls_are_refused_and_clipped_controls_clamped(sim):
    client = _connected(sim)
    sim.conn.sendall(_frames(sim.enc, 0))
    _wait_fresh(client)
    client.send_controls([0.4, 0.4, 0.4, 0.4])
    sim.answers(1)
    sim.conn.sendall(_frames(sim.enc, 4000))
    _wait_fresh(client)
    client.send_controls([float("nan"), 1.5, -0.2, 0.3])
    msg = messages.decode_hil_actuator_controls(sim.answers(1)[0].payload)
    assert msg.controls[:4] == pytest.approx((0.4, 1.0, 0.0, 0.3))
    assert client.counters["controls_refused"] == 1 and client.counters["controls_clipped"] == 2
    client.close()


def test_closed_link_is_reported_after_the_last_frame_set(sim):
    client = _connected(sim)
    sim.conn.sendall(_frames(sim.enc, 0))
    sim.conn.close()
    sim.conn = None
    _wait_fresh(client)  # the last frame set comes first
    with pytest.raises(LinkClosed, match="closed the HIL link"):
        for _ in range(100):
            client.receive()
            time.sleep(0.01)


def test_connect_gives_up_with_a_clear_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(ConnectionError, match=f"no gateway listens on 127.0.0.1:{port}"):
        HilClient(1, port).connect(timeout=0.3)


def test_controls_from_omega_normalises_and_clips():
    u, clipped = controls_from_omega([0.0, 300.0, 600.0, 700.0], 600.0)
    assert u == [0.0, 0.5, 1.0, 1.0] and clipped == 1
    u, clipped = controls_from_omega([-5.0, 0.0, 0.0, 0.0], 600.0)
    assert u[0] == 0.0 and clipped == 1
    with pytest.raises(ValueError, match="omega_max"):
        controls_from_omega([0.0] * 4, 0.0)


@settings(max_examples=60, deadline=None)
@given(
    q=st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(x * x for x in q) > 0.1),
    pos=st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-100, 0)),
    vel=st.tuples(*[st.floats(-20, 20)] * 3),
)
def test_fast_state_decode_equals_the_codec(q, pos, vel):
    n = math.sqrt(sum(x * x for x in q))
    quat = [x / n for x in q]
    enc = framing.Encoder(2, 200)
    frame = messages.encode_hil_state_values(enc, 123456, quat, (0.1, -0.2, 0.3), pos, vel, (0.0, 0.0, -9.81), HOME)
    payload = framing.FrameParser().feed(frame)[0].payload
    fast = state_from_payload(payload, HOME)
    ref = state_of_sample(messages.decode_hil_state_quaternion(payload, HOME))
    assert fast.t == ref.t
    for name in ("position", "velocity", "euler", "rates"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))


# -- a real gateway ------------------------------------------------------------------------------


def test_hover_through_a_real_gateway_over_tcp(port_offset, tmp_path):
    from quadcosim.gateway.config import single_vehicle_config
    from quadcosim.gateway.config import replace as _replace  # dataclasses.replace re-exported
    from quadcosim.gateway.server import serve

    cfg = single_vehicle_config(0, port_offset=port_offset, end_time=2.0, connect_timeout=30.0)
    v = _replace(cfg.vehicles[0], initial=_replace(cfg.vehicles[0].initial, position=(0.0, 0.0, -10.0)),
                 telemetry=tmp_path / "plant.csv")  # fmt: skip
    cfg = _replace(cfg, vehicles=(v,))
    summary: dict = {}
    gw = threading.Thread(target=lambda: summary.update(serve(cfg)), daemon=True)
    gw.start()
    client = HilClient(1, ports.hil_port(0, port_offset), home=HOME, name="vehicle 0")
    client.connect(timeout=30.0)
    fleet = FleetLink([client])
    cascade = build_cascade("os4", "backstepping")
    ref = PositionReference(np.array([1.0, 0.0, -10.0]))
    z = []
    while True:
        fleet.gather()
        s = client.state
        z.append(s.position[2])
        out = cascade.step(s, ref, 0.004)
        u, _ = controls_from_omega(out.omega, cascade.params.omega_max)
        client.send_controls(u)
        if client.time_usec >= 2_000_000:
            break
    gw.join(timeout=30.0)
    client.close()
    assert len(z) == 501  # t = 0 … 2 s in 4 ms steps, every one answered
    assert max(abs(zk + 10.0) for zk in z) < 0.05  # altitude held while moving 1 m north
    assert s.position[0] > 0.3
    c = summary["vehicles"][0]["counters"]
    assert c["actuator_accepted"] == 500 and c["stale_answers"] == 0 and c["controls_clamped"] == 0
    assert summary["vehicles"][0]["counters"]["heartbeats_received"] == 2  # 1 Hz of sim time, t = 0 and 1 s


# -- obstacle broadcasts ---------------------------------------------------------------------------


def test_global_position_int_matches_pymavlink_byte_for_byte():
    enc = framing.Encoder(4, 1)
    pos, vel, yaw = (12.5, -3.25, -10.0), (1.0, -0.5, 0.02), math.radians(123.4)
    ours = encode_global_position_int(enc, 7_300_000, pos, vel, yaw, HOME)
    from quadcosim.core.geo import ned_to_geodetic

    lat, lon, alt = ned_to_geodetic(*pos, HOME)
    mav = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    msg = mavlink.MAVLink_global_position_int_message(7300, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
                                                      10000, 100, -50, 2, 12340)  # fmt: skip
    assert ours == msg.pack(mav)
    ms, p, v = decode_global_position_int(framing.FrameParser().feed(ours)[0].payload, HOME)
    assert ms == 7300
    assert p == pytest.approx(pos, abs=0.012) and v == pytest.approx(vel, abs=0.005)


def test_broadcast_stamp_is_the_latest_sent_at_or_before_t():
    assert broadcast_stamp_ms(0, 100_000, 4000) == 0
    assert broadcast_stamp_ms(99_999, 100_000, 4000) == 0
    assert broadcast_stamp_ms(100_000, 100_000, 4000) == 100
    assert broadcast_stamp_ms(196_000, 100_000, 4000) == 100
    # with a step that does not divide the period, broadcast 1 goes out at 102 ms
    assert broadcast_stamp_ms(100_000, 100_000, 3000) == 0
    assert broadcast_stamp_ms(102_000, 100_000, 3000) == 102


def _obstacle_sockets(port_offset: int) -> dict[int, socket.socket]:
    """The two moving obstacles' broadcast sockets (sysid 4 and 5), bound where their pilot binds them."""
    socks = {}
    for sysid in (4, 5):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", ports.gcs_local_port(sysid - 1, port_offset)))
        socks[sysid] = s
    return socks


@pytest.fixture
def traffic(port_offset, scenarios_dir):
    """The team's receiver of paper scenario 2 (moving) and the two obstacles' broadcast sockets
    (sysid 4 and 5, bound where their pilot binds them): ``(port, receiver, sockets)``."""
    from quadcosim.core.schema.scenario import load_scenario

    sc = load_scenario(scenarios_dir / "paper_scenario2_moving.toml")
    port = ports.traffic_port(port_offset)
    rx = TrafficReceiver(sc, port, port_offset, HOME)
    tx = _obstacle_sockets(port_offset)
    yield port, rx, tx
    for s in tx.values():
        s.close()
    rx.close()


def test_traffic_receiver_waits_for_the_report_of_the_time(traffic):
    port, rx, tx = traffic
    enc = {4: framing.Encoder(4, 1), 5: framing.Encoder(5, 1), 9: framing.Encoder(9, 1)}
    for t_ms in (0, 100, 200):
        for sysid, x in ((4, 30.0), (5, 160.0)):
            tx[sysid].sendto(encode_global_position_int(enc[sysid], t_ms * 1000, (x + t_ms / 1000, 0.0, -10.0), (0, 0, 0),
                                                        0.0, HOME), ("127.0.0.1", port))  # fmt: skip
    tx[4].sendto(b"\xfd garbage", ("127.0.0.1", port))
    # a report with another system id than its socket's is forged
    tx[4].sendto(encode_global_position_int(enc[9], 100_000, (0.0, 0.0, -10.0), (0, 0, 0), 0.0, HOME), ("127.0.0.1", port))
    tracks = rx.tracks_at(196_000, wait=5.0)
    assert set(tracks) == {"slow_uav", "oncoming_uav"}
    assert tracks["slow_uav"][0] == pytest.approx(0.1)
    assert tracks["slow_uav"][1][0] == pytest.approx(30.1, abs=0.012)
    assert tracks["oncoming_uav"][1][0] == pytest.approx(160.1, abs=0.012)
    assert rx.forged == 1
    # a report never sent is asked for, then the run fails naming the obstacle pilot
    with pytest.raises(TimeoutError, match="is the obstacle pilot flying"):
        rx.tracks_at(300_000, wait=0.5)
    assert rx.requests >= 1
    # real time takes the latest report it has
    assert rx.tracks_at(300_000, wait=0.0)["slow_uav"][0] == pytest.approx(0.2)


def test_forged_reports_from_another_socket_are_dropped(traffic):
    port, rx, tx = traffic
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # any other local process
    enc = {4: framing.Encoder(4, 1), 5: framing.Encoder(5, 1)}
    far = framing.Encoder(4, 1)
    try:
        for _ in range(200):  # a flood of forged reports placing the UAV 10 km away, for the very stamp
            spoofer.sendto(encode_global_position_int(far, 100_000, (10_000.0, 0.0, -10.0), (0, 0, 0), 0.0, HOME),
                           ("127.0.0.1", port))  # fmt: skip
        for sysid, x in ((4, 30.0), (5, 160.0)):
            tx[sysid].sendto(encode_global_position_int(enc[sysid], 100_000, (x, 0.0, -10.0), (0, 0, 0), 0.0, HOME),
                             ("127.0.0.1", port))  # fmt: skip
        tracks = rx.tracks_at(100_000, wait=5.0)
        assert tracks["slow_uav"][1][0] == pytest.approx(30.0, abs=0.012)
        assert rx.forged == 200 and rx.counters()["forged"] == 200
    finally:
        spoofer.close()


def test_a_lost_broadcast_is_asked_for_and_sent_again(traffic):
    from quadcosim.controller.autopilot.traffic import TrafficBroadcaster

    port, rx, tx = traffic
    pilots = {sysid: TrafficBroadcaster(s, ("127.0.0.1", port), sysid) for sysid, s in tx.items()}
    enc = {4: framing.Encoder(4, 1), 5: framing.Encoder(5, 1)}
    stop = threading.Event()

    def serve() -> None:  # the pilots' loop: answer the team's requests
        while not stop.is_set():
            for p in pilots.values():
                p.serve_requests()
            time.sleep(0.005)

    server = threading.Thread(target=serve, daemon=True)
    try:
        pilots[5].broadcast(100, encode_global_position_int(enc[5], 100_000, (160.0, 0.0, -10.0), (0, 0, 0), 0.0, HOME))
        # obstacle 4's broadcast of 100 ms is lost on the way: kept by its pilot, never received
        pilots[4].remember(100, encode_global_position_int(enc[4], 100_000, (30.0, 0.0, -10.0), (0, 0, 0), 0.0, HOME))
        server.start()
        tracks = rx.tracks_at(100_000, wait=10.0)
        assert tracks["slow_uav"][1][0] == pytest.approx(30.0, abs=0.012)
        # the pilot counts its re-send once sendto returns: the team may have it a moment before
        deadline = time.monotonic() + 2.0
        while pilots[4].resent < 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert rx.requests >= 1 and pilots[4].resent >= 1 and rx.forged == 0
    finally:
        stop.set()
        if server.is_alive():
            server.join(2.0)


def test_control_log_columns_and_decimation(tmp_path):
    assert COLUMNS == ("t", *CONTROL_COLUMNS, "mode")
    lg = ControlLog(tmp_path / "c.csv", every=2, dt=0.004)
    for k in range(5):
        lg.write(k * 4000, (1.0, 2.0, -10.0), (0.0, 0.1, 0.0), (5.2, 0.0, 0.01, 0.0), (200.0, 201.0, 202.0, 203.0), "formation")
    lg.close()
    rows = (tmp_path / "c.csv").read_text().splitlines()
    assert rows[0].split(",") == list(COLUMNS)
    assert [r.split(",")[0] for r in rows[1:]] == ["0.0", "0.008", "0.016"]
    assert rows[1].split(",")[-1] == "formation"


def test_run_config_errors_name_the_key(tmp_path):
    p = tmp_path / "run.toml"
    p.write_text('port_offset = "x"\nspeed_up = 2\ncontroller = "pid"\n')
    with pytest.raises(ValueError) as info:
        load_run_config(p)
    msg = str(info.value)
    assert "port_offset: must be an integer" in msg and "speed_up: unknown key" in msg and "controller: 'pid'" in msg


# -- the compiled paths fly as the Python reference ----------------------------------------------


def _results(folder) -> dict[str, bytes]:
    """Every file of a results folder by its path in it, but the machine's timing."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "timing.json"}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("name, duration", [("paper_scenario2_moving", 4.0), ("paper_disturbance", 40.0),
                                            ("scenario1_estimator", 3.0)])  # fmt: skip
def test_the_compiled_paths_fly_as_the_python_reference(tmp_path, monkeypatch, flight, name, duration):
    """The same scenario flown by the compiled codec, gateway step and cascades and by the pure
    Python reference (``QUADCOSIM_NATIVE=0`` in every process of the run): telemetry, HIL and
    ground-station tlogs, ULogs, metrics and reports are byte for byte the same."""
    from quadcosim.core.link import fast
    from quadcosim.gateway import native as gateway_native

    if not (fast.NATIVE and gateway_native.NATIVE):
        pytest.skip("the compiled paths are not built (pip install -e .)")
    runs = {}
    for label, value in (("compiled", "1"), ("reference", "0")):
        monkeypatch.setenv(fast.NATIVE_ENV, value)
        result, _metrics = flight(name, tmp_path / label, duration, folder_name="run", figures=False)
        runs[label] = _results(result.folder)
    assert runs["compiled"].keys() == runs["reference"].keys()
    assert any(k.endswith(".parquet") for k in runs["compiled"]) and any(k.endswith(".tlog") for k in runs["compiled"])
    different = [k for k in runs["compiled"] if runs["compiled"][k] != runs["reference"][k]]
    assert different == []


# -- the compiled team step answers as the Python loop, unusual bytes included --------------------


def _scripted_gateway(server: socket.socket, sysid: int, steps: int, dt_us: int, pos, tricks: dict, wire: list,
                      barrier: threading.Barrier | None = None) -> None:  # fmt: skip
    """One vehicle's gateway for the team test: a frame set per step, each sent once its answer
    to the one before is in (with ``barrier``: once every vehicle's is, as a real-time gateway
    sends the whole team's sets together); ``tricks`` by step: ``garbage`` before the set,
    ``split`` in two writes, ``repeat`` (the set sent again after its answer, to be answered
    again). Every byte the controller sends is kept in ``wire``."""
    conn, _ = server.accept()
    conn.settimeout(10.0)
    enc = framing.Encoder(sysid, messages.SIMULATOR_COMPONENT_ID)
    parser = framing.FrameParser(accept_msgids=(messages.MSG_HIL_ACTUATOR_CONTROLS,))

    def answer_of(t_us: int) -> None:
        while True:
            data = conn.recv(4096)
            assert data, "the controller closed the link"
            wire.append(data)
            if any(messages.decode_hil_actuator_controls(f.payload).time_usec == t_us for f in parser.feed(data)):
                return

    try:
        for k in range(steps):
            if barrier is not None:
                barrier.wait(10.0)
            t_us = k * dt_us
            p = (pos[0] + 0.01 * k, pos[1], pos[2] - 0.002 * k)
            data = _frames(enc, t_us, p)
            trick = tricks.get(k)
            if trick == "garbage":
                conn.sendall(b"\xfd\x03garbage" + data)
            elif trick == "split":
                conn.sendall(data[:7])
                time.sleep(0.01)
                conn.sendall(data[7:])
            else:
                conn.sendall(data)
            answer_of(t_us)
            if trick == "repeat":
                conn.sendall(data)
                answer_of(t_us)
    finally:
        conn.close()


class _RecordingHook:
    """A plain-float step hook (as the ground-station links' ``step_values``) keeping every call;
    at ``retune_at`` [s] of the last vehicle it sets the team's outer-loop gain as a ground
    station's ``POS_XY_C1`` does, and counts the command served."""

    def __init__(self, retune_at: float = 0.08) -> None:
        self.calls: list[tuple] = []
        self.commands_served = 0
        self.cascades: list = []
        self.retune_at = retune_at

    def step_values(self, i: int, s, v, armed: bool, mode: str) -> None:
        from dataclasses import replace

        self.calls.append((i, tuple(s), tuple(v), bool(armed), mode))
        if i == len(self.cascades) - 1 and s[0] >= self.retune_at and not self.commands_served:
            for c in self.cascades:
                g = c.position.gains
                c.position.gains = replace(g, xy=replace(g.xy, c1=3.0 * g.xy.c1))
            self.commands_served += 1


def _fly_scripted_team(tmp_path, compiled: bool, steps: int = 40, realtime: bool = False,
                       retune: bool = True) -> tuple[list[bytes], list[bytes], dict]:  # fmt: skip
    """Scenario 1's team (3 vehicles, ANFIS) against three scripted gateways, by the compiled
    team step or by the Python loop, in lockstep or in real time (then with a recording step
    hook); returns each link's bytes, each control spool, the counters and the hook's calls."""
    from quadcosim.controller.autopilot import compiled_team
    from quadcosim.controller.autopilot.process import Status
    from quadcosim.controller.autopilot.team_flight import TeamStep, TeamTiming, _fly_lockstep, _fly_realtime
    from quadcosim.controller.team.planner import TeamPlanner
    from quadcosim.core.schema.run import RunConfig
    from quadcosim.core.schema.scenario import load_scenario, replace_in
    from pathlib import Path

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_scenario1.toml")
    if realtime:
        sc = replace_in(sc, mode="realtime")
    barrier = threading.Barrier(len(sc.team)) if realtime else None
    hook = _RecordingHook(0.08 if retune else math.inf)
    dt_us = int(round(sc.dt * 1e6))
    tricks = [{}, {3: "garbage", 6: "split", 9: "repeat", 12: "garbage", 13: "repeat"}, {20: "split"}]
    servers, wires, threads = [], [[], [], []], []
    for i, v in enumerate(sc.team):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        servers.append(s)
        pos = (float(v.position[0]), float(v.position[1]), -10.0)
        threads.append(threading.Thread(target=_scripted_gateway,
                                        args=(s, i + 1, steps, dt_us, pos, tricks[i], wires[i], barrier), daemon=True))
        threads[-1].start()
    clients = [HilClient(i + 1, s.getsockname()[1], home=HOME, name=f"vehicle {i}") for i, s in enumerate(servers)]
    for c in clients:
        c.connect(timeout=5.0)
    cascades = [build_cascade(v.vehicle, "anfis") for v in sc.team]
    hook.cascades = cascades
    logs = [ControlLog(tmp_path / f"{i}.control.spool", 1, sc.dt) for i in range(len(sc.team))]
    timing = TeamTiming()
    hooks = (hook,) if realtime else ()
    end_us = (steps - 1) * dt_us
    step = TeamStep(sc, RunConfig(), clients, cascades, TeamPlanner(sc), logs, None, hooks, end_us, Status(None), timing)
    fleet = FleetLink(clients, 10.0, end_us, 0.0)
    try:
        if compiled:
            assert compiled_team.usable(step)
            team = compiled_team.CompiledTeam(step, fleet, end_us)
            try:
                if realtime:
                    team.fly_realtime(step.planner.leader, end_us + dt_us, None)
                else:
                    team.fly(step.planner.leader, dt_us, end_us, None)
            finally:
                team.finish()
        elif realtime:
            # an end past the last set: every set is answered, then the gateways' closes end the run
            _fly_realtime(fleet, step.planner.leader, end_us + dt_us, step.plan, step.answer_all, None)
        else:
            _fly_lockstep(fleet, step.planner.leader, dt_us, end_us, step.plan, step.answer, None)
    finally:
        for lg in logs:
            lg.close()
        fleet.close()
        for t in threads:
            t.join(10.0)
        for s in servers:
            s.close()
    spools = [(tmp_path / f"{i}.control.spool").read_bytes() for i in range(len(sc.team))]
    counters = [(dict(c.counters), c.parser.counters) for c in clients]
    return [b"".join(w) for w in wires], spools, {"counters": counters, "timing": timing, "hook": hook.calls}


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_the_compiled_team_step_answers_as_the_python_loop(tmp_path, realtime):
    """Three links, one with garbage, split frames and re-sent sets: the compiled team step
    (``native/team_module.c``) sends the same bytes, writes the same control rows and counts
    the same as the Python loop over the vehicles (which hands it the unusual cases), in
    lockstep and in real time; in real time a plain-float step hook (as the ground-station
    links') gets the same calls, and a gain it sets mid-flight changes the compiled cascades'
    answers from the next step as it changes the reference's."""
    from quadcosim.controller.autopilot import compiled_team

    if not compiled_team.NATIVE:
        pytest.skip("the compiled team step is not built (pip install -e .)")
    (tmp_path / "c").mkdir()
    (tmp_path / "p").mkdir()
    wire_c, spool_c, info_c = _fly_scripted_team(tmp_path / "c", compiled=True, realtime=realtime)
    wire_p, spool_p, info_p = _fly_scripted_team(tmp_path / "p", compiled=False, realtime=realtime)
    # each vehicle's calls in order (how the team's sets group into wake-ups is the scheduler's)
    assert sorted(info_c["hook"], key=lambda c: c[0]) == sorted(info_p["hook"], key=lambda c: c[0])
    assert len(info_c["hook"]) == (3 * 40 if realtime else 0)  # every step of every vehicle (a re-sent set is no step)
    if realtime:
        # the retune showed: the same flight without it answers otherwise after 0.08 s
        (tmp_path / "n").mkdir()
        wire_n, _spool_n, _info_n = _fly_scripted_team(tmp_path / "n", compiled=True, realtime=True, retune=False)
        assert wire_n != wire_c
    assert [len(w) for w in wire_c] == [len(w) for w in wire_p]
    assert wire_c == wire_p
    assert spool_c == spool_p
    assert info_c["counters"] == info_p["counters"]
    assert info_c["counters"][1][0]["reanswers"] == 2 and info_c["counters"][1][1].bad_header + \
        info_c["counters"][1][1].bytes_skipped > 0  # fmt: skip
    assert info_c["timing"].team > 0.0 and info_p["timing"].team == 0.0
