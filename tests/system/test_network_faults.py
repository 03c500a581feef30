"""Real-time flight through a jittery, lossy network, reproduced for real on loopback.

Each vehicle's HIL link runs through a :class:`~netfaults.DelayingRelay` that delays every chunk
by 5 ± 2 ms (so one vehicle's older frames can arrive after another's newer ones) and holds 10 %
of them back by another 15 ms, as a lost TCP segment waits for its fast retransmission on a
10 ms round trip. Where the kernel has netem, the same flight also runs in a network namespace
the test makes itself, with ``netem delay 5ms 2ms loss 10%`` on its loopback.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

from netfaults import DelayingRelay, netem_available
from quadcosim.controller.autopilot.team_flight import fly_team
from quadcosim.core import ports
from quadcosim.core.schema.run import RunConfig
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.fmu.build import ensure_fmu
from quadcosim.gateway.server import serve
from quadcosim.flight.runner import gateway_configs

ROOT = Path(__file__).resolve().parents[2]
DURATION = 4.0  # s of simulated time, flown at ×1


def _fly_through_relays(tmp_path: Path, gw_offset: int, team_offset: int, **relay) -> tuple[dict, object, list]:
    sc = replace_in(load_scenario(ROOT / "scenarios" / "paper_scenario1.toml"), duration=DURATION, mode="realtime")
    (cfg,) = gateway_configs(sc, gw_offset, realtime=True, fmu=ensure_fmu())
    stop, ready = threading.Event(), threading.Event()
    out: dict = {}

    def gateway() -> None:
        try:
            out["summary"] = serve(cfg, ensure_fmu(), stop=stop, on_ready=lambda _info: ready.set())
        except BaseException as exc:  # handed to the test below
            out["error"] = exc
            ready.set()

    thread = threading.Thread(target=gateway, daemon=True)
    thread.start()
    assert ready.wait(60.0) and "error" not in out
    relays = [DelayingRelay(ports.hil_port(i, team_offset), ports.hil_port(i, gw_offset), seed=i, **relay)
              for i in range(len(sc.team))]  # fmt: skip
    try:
        run_cfg = RunConfig(port_offset=team_offset, traffic_port=ports.traffic_port(team_offset), controller=sc.controller,
                            spool_dir=str(tmp_path / "spools"), status_file=str(tmp_path / "status.json"), frame_timeout=60.0)  # fmt: skip
        timing = fly_team(sc, run_cfg)
    finally:
        thread.join(30.0)
        stop.set()
        for r in relays:
            r.close()
    if "error" in out:
        raise out["error"]
    return out["summary"], timing, relays


def test_realtime_team_flies_through_jitter_and_loss(tmp_path, monkeypatch, port_offset):
    monkeypatch.chdir(tmp_path)  # the gateway's files are relative to the results folder
    team_offset = ports.free_offset(8)
    summary, timing, relays = _fly_through_relays(tmp_path, port_offset, team_offset, delay=0.005, jitter=0.002,
                                                  stall=0.10, stall_time=0.015)  # fmt: skip
    assert all(r.chunks > 100 for r in relays) and sum(r.stalls for r in relays) > 0
    assert timing.steps > 0.5 * DURATION / 0.004  # the team planned to the end (before: "time went back" at t <= 0.62 s)
    for v in summary["vehicles"]:
        assert v["t"] == pytest.approx(DURATION, abs=0.01)
        assert v["counters"]["motor_cuts"] == 0
        assert abs(v["state"]["z"] + 10.0) < 0.5  # held the formation altitude (10 m, NED z = -10)


@pytest.mark.skipif(sys.platform != "linux", reason="network namespaces are Linux's")
def test_realtime_run_in_a_netem_namespace(tmp_path):
    why = netem_available()
    if why is not None:
        pytest.skip(f"no netem here: {why}")
    ns = "qcs-netem-test"
    subprocess.run(["ip", "netns", "add", ns], check=True)
    try:
        subprocess.run(["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"], check=True)
        subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", "lo", "root", "netem",
                        "delay", "5ms", "2ms", "loss", "10%"], check=True)  # fmt: skip
        scenario = tmp_path / "short.toml"
        text = (ROOT / "scenarios" / "paper_scenario1.toml").read_text(encoding="utf-8")
        scenario.write_text(text.replace("duration = 60.0", f"duration = {DURATION}"), encoding="utf-8")
        r = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-m", "quadcosim.cli", "run", str(scenario),
                            "--realtime", "--no-progress", "--out", str(tmp_path / "out"), "--port-offset", "0"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        assert r.returncode == 0, r.stderr
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
