"""Real-time control (pause, resume, speed) of a real gateway process, and its graceful close."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from gateway_support import make_config
from hover_autopilot import HoverAutopilot

from quadcosim.core.link import messages
from quadcosim.gateway.cli import CONTROL_PREFIX, READY_PREFIX
from quadcosim.gateway.config import dump_config
from quadcosim.gateway.control import ControlError, LineBuffer, RealTimeControl


def test_control_lines_set_pause_and_speed_and_refuse_bad_ones():
    c = RealTimeControl(2.0)
    assert c.apply("pause") == "pause" and c.paused and c.version == 1
    assert c.apply("  speed 8 ") == "speed" and c.speed == 8.0 and c.paused
    assert c.apply("RESUME") == "resume" and not c.paused
    assert c.apply("status") == "status" and c.version == 3
    for bad in ("speed -1", "speed 0", "speed nan", "speed inf", "speed 1001", "speed fast", "faster", "", "pause now"):
        with pytest.raises(ControlError):
            c.apply(bad)
    assert (c.speed, c.paused, c.version) == (8.0, False, 3)


def test_line_buffer_joins_split_lines_and_drops_overlong_ones():
    b = LineBuffer()
    assert b.feed(b"pau") == []
    assert b.feed(b"se\nspeed 2\n\nres") == ["pause", "speed 2"]
    assert b.feed(b"ume\n") == ["resume"]
    assert b.feed(b"x" * 300) == []
    assert b.feed(b"\nstatus\n") == ["status"]


class _Recorder:
    """An autopilot on its own thread: answers every state frame, records each one's time stamp."""

    def __init__(self, port: int) -> None:
        self.ap = HoverAutopilot(port=port)
        self.ap.connect()
        self.times: list[tuple[float, int]] = []  # (wall monotonic [s], time_usec)
        self.lock = threading.Lock()
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        sock, ap = self.ap.sock, self.ap
        sock.settimeout(0.2)
        while not self.stop:
            try:
                data = sock.recv(65536)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            if not data:
                return
            for frame in ap.parser.feed(data):
                if frame.msgid == messages.MSG_HIL_STATE_QUATERNION:
                    s = messages.decode_hil_state_quaternion(frame.payload)
                    with self.lock:
                        self.times.append((time.monotonic(), s.time_usec))
                    ap._answer(s)

    def latest(self) -> int:
        with self.lock:
            return self.times[-1][1] if self.times else -1

    def close(self) -> None:
        self.stop = True
        self.thread.join(5.0)
        self.ap.close()


def _read_line(proc: subprocess.Popen, prefix: str, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith(prefix):
                return json.loads(line[len(prefix):])
    raise AssertionError(f"no {prefix.strip()} line from the gateway within {timeout} s")


def test_realtime_gateway_pauses_resumes_and_changes_speed_on_stdin(port_offset, tmp_path, fmu_path):
    cfg = make_config(port_offset, end_time=None, mode="realtime", hold_time=0.3, give_up_after=60.0)
    path = tmp_path / "gw.toml"
    path.write_text(dump_config(cfg), encoding="utf-8")
    summary = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadcosim.gateway.cli", "--config", str(path), "--control", "stdin",
         "--fmu", str(fmu_path), "--summary-file", str(summary)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    rec = None
    try:
        _read_line(proc, READY_PREFIX)
        rec = _Recorder(cfg.vehicles[0].port(cfg.port_offset))

        def send(line: str) -> dict | None:
            proc.stdin.write(line + "\n")
            proc.stdin.flush()
            return _read_line(proc, CONTROL_PREFIX) if not line.startswith("speed -") else None

        time.sleep(0.5)
        assert rec.latest() > 0  # running at speed 1
        paused = send("pause")
        assert paused["paused"] is True and paused["speed"] == 1.0
        t_pause = round(paused["t"] * 1e6)
        time.sleep(0.6)  # longer than hold_time: a pause must not cut the motors
        assert rec.latest() <= t_pause  # not one step while paused
        assert send("speed 4")["paused"] is True
        time.sleep(0.2)
        assert rec.latest() <= t_pause  # a new speed does not resume
        send("speed -1")  # refused, with a warning; the gateway goes on
        resumed = send("resume")
        assert resumed["paused"] is False and resumed["speed"] == 4.0
        assert round(resumed["t"] * 1e6) == t_pause  # the clock did not move during the pause
        w0, s0 = time.monotonic(), rec.latest()
        time.sleep(1.5)
        w1, s1 = time.monotonic(), rec.latest()
        rate = (s1 - s0) * 1e-6 / (w1 - w0)
        assert 2.0 < rate < 4.5, rate  # about 4 sim s per wall s (loose: a loaded machine falls behind)
        assert send("status")["speed"] == 4.0
        proc.stdin.close()  # end of file only closes the channel
        time.sleep(0.2)
        assert proc.poll() is None and rec.latest() > s1
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(20.0)
        if rec is not None:
            rec.close()
    assert rc == 0
    counters = json.loads(summary.read_text())["vehicles"][0]["counters"]
    assert counters["motor_cuts"] == 0


def test_lockstep_end_closes_gracefully_so_the_last_frames_arrive(gateway, port_offset):
    # The autopilot sends more bytes right behind its last answer: a gateway that closed with
    # them unread would reset the connection (and the autopilot could lose the last frames);
    # this one drains them, so the autopilot reads every frame up to the end time, then EOF.
    cfg = make_config(port_offset, end_time=0.2)
    g = gateway(cfg)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset))
    ap.connect()
    last = ap.fly(until_t=0.196)  # answers up to t = 0.192 s; returns the frame of 0.196 s unanswered
    assert last.time_usec == 196_000
    ap._answer(last)  # the gateway steps to 0.2 s, sends its last frames and closes
    for _ in range(20):  # bytes the gateway will not read before it closes
        ap.sock.sendall(messages.encode_heartbeat(ap.encoder, messages.autopilot_heartbeat(True)))
    ap.sock.settimeout(5.0)
    data = b""
    while True:
        chunk = ap.sock.recv(65536)  # a reset would raise ConnectionResetError here
        if not chunk:
            break
        data += chunk
    frames = ap.parser.feed(data)
    states = [messages.decode_hil_state_quaternion(f.payload) for f in frames if f.msgid == messages.MSG_HIL_STATE_QUATERNION]
    assert states and states[-1].time_usec == 200_000
    ap.close()
    assert g.join()["vehicles"][0]["t"] == pytest.approx(0.2)
