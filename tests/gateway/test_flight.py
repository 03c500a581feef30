"""Flights over real loopback TCP with the real FMU: hover, determinism, reconnect, faults."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from hover_autopilot import HoverLaw, HoverAutopilot
from gateway_support import make_config

from quadcosim.core.link import framing, messages
from quadcosim.gateway.server import AutopilotTimeout


def _fly(gateway, cfg, until=None, **ap_kwargs):
    g = gateway(cfg)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset), **ap_kwargs)
    ap.connect()
    last = ap.fly(until_t=until if until is not None else cfg.end_time + 1.0)
    ap.close()
    return g.join(), ap, last


def test_hover_holds_altitude_from_a_step_in_reference(gateway, port_offset, tmp_path):
    # Starts hovering at 5 m, told to hold 6 m: must climb and settle within 2 cm.
    cfg = make_config(port_offset, tmp_path, end_time=6.0, z0=-5.0)
    summary, ap, last = _fly(gateway, cfg, law=HoverLaw(z_ref=-6.0))
    v = summary["vehicles"][0]
    assert v["counters"]["steps"] == 1500
    assert v["t"] == pytest.approx(6.0)
    assert abs(v["state"]["z"] - (-6.0)) < 0.02
    assert abs(v["state"]["vz"]) < 0.02
    assert abs(v["state"]["x"]) < 1e-9 and abs(v["state"]["y"]) < 1e-9
    # what the autopilot saw agrees with the plant, to the wire's quantisation
    assert last.position[2] == pytest.approx(v["state"]["z"], abs=1e-3)
    assert ap.gps_seen == 61  # 10 Hz over 6 s, both ends
    assert ap.heartbeats_seen == 7  # 1 Hz
    # every frame the gateway parsed was an answer (or a heartbeat), none broken; a machine that
    # stalls past resend_after makes the gateway send a set again, and its second answer is stale
    c = v["counters"]
    assert v["parser"]["frames"] == c["actuator_received"] + c["heartbeats_received"] and v["parser"]["bad_crc"] == 0
    assert c["actuator_accepted"] == 1500 and c["actuator_received"] == 1500 + c["resends"]


def test_two_lockstep_runs_give_bit_identical_telemetry_and_tlogs(gateway, port_offset, tmp_path):
    outs = []
    for k in range(2):
        d = tmp_path / f"run{k}"
        cfg = make_config(port_offset, d, end_time=1.0)
        _fly(gateway, cfg, law=HoverLaw(z_ref=-5.5))
        outs.append(((d / "telemetry.csv").read_bytes(), (d / "link.tlog").read_bytes()))
    assert outs[0][0] == outs[1][0]
    assert outs[0][1] == outs[1][1]
    rows = outs[0][0].decode().splitlines()
    assert len(rows) == 1 + 251  # header, t = 0 … 1.0 s
    assert float(rows[-1].split(",")[0]) == pytest.approx(1.0)


def test_autopilot_reconnects_and_the_run_goes_on(gateway, port_offset):
    cfg = make_config(port_offset, end_time=1.0)
    g = gateway(cfg)
    port = cfg.vehicles[0].port(cfg.port_offset)
    ap = HoverAutopilot(port=port)
    ap.connect()
    s = ap.fly(until_t=0.4)
    ap.close()
    assert s.time_usec == 400_000
    ap2 = HoverAutopilot(port=port)
    ap2.connect()
    first = None
    last = ap2.fly(until_t=2.0)
    first = ap2.states[0]
    assert first.time_usec == 400_000  # resumes where the first autopilot left off
    summary = g.join()
    c = summary["vehicles"][0]["counters"]
    assert c["connections"] == 2 and c["disconnects"] == 1
    assert summary["vehicles"][0]["t"] == pytest.approx(1.0)
    assert last.time_usec == 1_000_000


def test_an_autopilot_that_stops_answering_ends_the_run_with_a_clear_error(gateway, port_offset):
    cfg = make_config(port_offset, end_time=5.0, give_up_after=0.5)
    g = gateway(cfg)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset))
    ap.connect()
    ap.fly(until_t=0.2)  # then stays connected and silent
    with pytest.raises(AutopilotTimeout, match=r"give_up_after.*t = 0\.200 s.*time_usec 200000"):
        g.join()
    assert ap.sock is not None
    ap.sock.settimeout(2.0)
    data = ap.sock.recv(1 << 20)  # the re-sent frames of t = 0.2 s queued up meanwhile (or EOF)
    frames = ap.parser.feed(data)
    times = {messages.decode_hil_sensor(f.payload).time_usec for f in frames if f.msgid == messages.MSG_HIL_SENSOR}
    assert times <= {200_000}
    ap.close()


def test_no_autopilot_at_all_times_out(gateway, port_offset):
    cfg = make_config(port_offset, end_time=1.0, connect_timeout=0.3)
    g = gateway(cfg)
    with pytest.raises(AutopilotTimeout, match="no autopilot connected"):
        g.join()


def _faulty(kind):
    """An answer rewriter that commits fault ``kind`` on answers 10 … 19."""
    enc = framing.Encoder(1, 1)

    def rewrite(step, frame):
        if not 10 <= step < 20:
            return frame
        t = messages.decode_hil_actuator_controls(framing.FrameParser().feed(frame)[0].payload).time_usec
        if kind == "nan":
            return messages.encode_hil_actuator_controls(enc, t, [math.nan, math.inf, -math.inf, 0.5])
        if kind == "range":
            return messages.encode_hil_actuator_controls(enc, t, [1.7, -0.3, 0.5, 0.5])
        if kind == "wrong_sysid":
            return messages.encode_hil_actuator_controls(framing.Encoder(7, 1), t, [1.0] * 4) + frame
        if kind == "unknown_id":
            return bytes([0xFD, 4, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 1, 2, 3, 4, 0, 0]) + frame
        if kind == "bad_crc":
            bad = bytearray(frame)
            bad[-1] ^= 0xFF
            return bytes(bad) + frame
        if kind == "truncated":
            return frame[:30] + frame
        if kind == "flood":
            hb = messages.encode_heartbeat(enc, messages.autopilot_heartbeat(True))
            stale = messages.encode_hil_actuator_controls(enc, max(t - 4000, 0), [0.0] * 4)
            return (hb + stale) * 200 + frame
        if kind == "random":
            return np.random.default_rng(step).bytes(300) + frame
        raise ValueError(kind)

    return rewrite


@pytest.mark.parametrize(
    "kind, counter, group",
    [
        ("nan", "controls_nonfinite", "counters"),
        ("range", "controls_clamped", "counters"),
        ("wrong_sysid", "wrong_sysid", "parser"),
        ("unknown_id", "unknown_id", "parser"),
        ("bad_crc", "bad_crc", "parser"),
        ("truncated", "truncated", "parser"),
        ("flood", "stale_answers", "counters"),
        ("random", "bytes_skipped", "parser"),
    ],
)
def _telemetry(path):
    rows = path.read_text().splitlines()
    head = rows[0].split(",")
    return head, np.array([[float(x) for x in r.split(",")] for r in rows[1:]])


@pytest.fixture(scope="module")
def clean_run(fmu_path, tmp_path_factory):
    """Final state and telemetry of a fault-free 0.4 s hover."""
    from gateway_support import GatewayThread
    from quadcosim.core.ports import free_offset

    d = tmp_path_factory.mktemp("clean")
    cfg = make_config(free_offset(1), d, end_time=0.4)
    g = GatewayThread(cfg, fmu_path)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset))
    ap.connect()
    ap.fly(until_t=1.0)
    ap.close()
    return g.join()["vehicles"][0]["state"], (d / "telemetry.csv").read_bytes()


@pytest.mark.parametrize(
    "kind, counter, group",
    [
        ("nan", "controls_nonfinite", "counters"),
        ("range", "controls_clamped", "counters"),
        ("wrong_sysid", "wrong_sysid", "parser"),
        ("unknown_id", "unknown_id", "parser"),
        ("bad_crc", "bad_crc", "parser"),
        ("truncated", "truncated", "parser"),
        ("flood", "stale_answers", "counters"),
        ("random", "bytes_skipped", "parser"),
    ],
)
def test_every_fault_is_dropped_or_clamped_counted_and_the_flight_goes_on(
    gateway, port_offset, tmp_path, clean_run, kind, counter, group
):
    cfg = make_config(port_offset, tmp_path, end_time=0.4)
    summary, ap, last = _fly(gateway, cfg, before_answer=_faulty(kind))
    v = summary["vehicles"][0]
    assert v["t"] == pytest.approx(0.4) and v["counters"]["steps"] == 100
    assert v[group][counter] >= 10
    assert all(math.isfinite(x) for x in v["state"].values())
    head, rows = _telemetry(tmp_path / "telemetry.csv")
    cmd = rows[:, head.index("omega_cmd_1") : head.index("omega_cmd_4") + 1]
    if kind == "nan":
        assert v["counters"]["controls_nonfinite"] == 30  # three non-finite controls × ten answers
        np.testing.assert_array_equal(cmd[10:20, :3], np.repeat(cmd[9:10, :3], 10, axis=0))  # last good held
        np.testing.assert_allclose(cmd[10:20, 3], 300.0)
    elif kind == "range":
        assert v["counters"]["controls_clamped"] == 20
        np.testing.assert_allclose(cmd[10:20], np.tile([600.0, 0.0, 300.0, 300.0], (10, 1)))
    else:
        # dropped traffic leaves the flight exactly as the clean run flew it
        assert v["state"] == clean_run[0]
        assert (tmp_path / "telemetry.csv").read_bytes() == clean_run[1]
    if kind == "flood":
        assert v["counters"]["heartbeats_received"] == 2000
        assert v["counters"]["stale_answers"] == 2000  # every flooded answer is one step old


def test_a_stray_header_that_swallows_the_answer_is_recovered_by_the_resend(gateway, port_offset):
    # 0xFD + a header announcing a 60-byte HIL_SENSOR payload, never completed: the answer behind
    # it is swallowed unless the parser sees through it; the run must go on either way.
    stray = bytes([0xFD, 60, 0, 0, 0, 1, 1, 107, 0, 0])

    def rewrite(step, frame):
        return stray + frame if step == 5 else frame

    cfg = make_config(port_offset, end_time=0.2)
    summary, ap, _ = _fly(gateway, cfg, before_answer=rewrite)
    v = summary["vehicles"][0]
    assert v["counters"]["steps"] == 50
    assert v["parser"]["truncated"] == 1


def test_realtime_holds_the_last_command_then_cuts_the_motors(gateway, port_offset):
    cfg = make_config(port_offset, end_time=0.6, mode="realtime", speed=1.0, hold_time=0.1)
    g = gateway(cfg)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset))
    ap.connect()
    ap.fly(until_t=0.1)  # answers for 0.1 s of sim time, then listens silently
    ap.fly(until_t=10.0, answer=False)
    summary = g.join()
    v = summary["vehicles"][0]
    assert v["counters"]["motor_cuts"] == 1
    assert v["state"]["omega_1"] < 100.0  # spinning down (motor time constant) from ~204 rad/s
    assert v["state"]["vz"] > 0.5  # falling
    ap.close()


def test_second_vehicle_in_one_process_has_its_own_port_and_sysid(gateway, port_offset):
    from quadcosim.gateway.config import config_from_mapping

    vehicles = [{"instance": i, "initial": {"position": [0.0, 2.0 * i, -5.0]}} for i in range(2)]
    cfg = config_from_mapping({"gateway": {"port_offset": port_offset, "end_time": 0.2}, "vehicle": vehicles})
    g = gateway(cfg)
    aps = [HoverAutopilot(port=4560 + i + port_offset, sysid=i + 1) for i in range(2)]
    for ap in aps:
        ap.connect()
    import threading

    threads = [threading.Thread(target=ap.fly, args=(1.0,)) for ap in aps]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    summary = g.join()
    for i, v in enumerate(summary["vehicles"]):
        assert v["sysid"] == i + 1 and v["counters"]["steps"] == 50
        assert v["state"]["y"] == pytest.approx(2.0 * i)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", 4560 + port_offset), timeout=0.5)
